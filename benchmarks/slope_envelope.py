"""The UGV's slope envelope in PyBullet: the steepest slope it drives on, by direction of travel.

For each direction phi (deg from the uphill direction: 0 = straight up, 90 = across, 180 = straight down)
the real UGV is driven with the validation benchmark's own ``drive`` (0.3 m/s, 240 Hz, the env's motors and
friction; fail = stall, tip, wheel-contact loss or body contact) on two surfaces, and the slope at which it
first fails is bisected to ``--tol`` deg on each: ``ramp``, arriving from flat ground over a 0.4 m smooth
ramp (``truth_vs_physics.smooth_ramp``: Gaussian-rounded ends, its steepest slope the one drawn), and
``plane``, starting from rest on a plane of that slope. The envelope is the lower of the two per direction:
``stereopath.vehicle``'s ``SLOPE_ENVELOPE_DEG`` (the vehicle is left-right symmetric, so 0-180 deg covers
every heading).

    python benchmarks/slope_envelope.py [--tol 0.07] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import truth_vs_physics as tvp  # noqa: E402

from stereopath.envs.sim import Sim  # noqa: E402
from stereopath.vehicle import SLOPE_ENVELOPE_DEG, SLOPE_ENVELOPE_PHI_DEG  # noqa: E402


def passes(sim: Sim, surface: str, slope_deg: float, phi_deg: float) -> bool:
    X, _ = tvp.grid()
    h = tvp.smooth_ramp(slope_deg, X) if surface == "ramp" else X * math.tan(math.radians(slope_deg))
    return bool(tvp.drive(sim, tvp._terrain_of(h), phi_deg, 0.0)["pass"])


def bisect(sim: Sim, surface: str, phi_deg: float, lo: float, hi: float, tol: float) -> tuple[float, float]:
    """(last passing, first failing) slope [deg]; the bracket is widened until lo passes and hi fails."""
    while not passes(sim, surface, lo, phi_deg):
        lo -= 2.0
    while passes(sim, surface, hi, phi_deg):
        hi += 2.0
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if passes(sim, surface, mid, phi_deg) else (lo, mid)
    return lo, hi


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--tol", type=float, default=0.07, help="bisection tolerance [deg]")
    ap.add_argument("--json", type=Path, default=None)
    a = ap.parse_args(argv)
    sim = Sim(tvp.PHYSICS_HZ)
    out = []
    try:
        for phi, committed in zip(SLOPE_ENVELOPE_PHI_DEG, SLOPE_ENVELOPE_DEG, strict=True):
            row: dict = {"phi_deg": phi, "committed_deg": committed}
            for surface in ("ramp", "plane"):
                lo, hi = bisect(sim, surface, phi, committed - 1.0, committed + 2.0, a.tol)
                row[surface] = {"pass_deg": lo, "fail_deg": hi, "limit_deg": round(0.5 * (lo + hi), 2)}
            row["limit_deg"] = min(row["ramp"]["limit_deg"], row["plane"]["limit_deg"])
            out.append(row)
            print(f"phi {phi:6.1f} deg: ramp {row['ramp']['limit_deg']:.2f}, plane {row['plane']['limit_deg']:.2f} "
                  f"-> limit {row['limit_deg']:.2f} deg (stereopath.vehicle.SLOPE_ENVELOPE_DEG: {committed})",
                  flush=True)
    finally:
        sim.close()
    if a.json is not None:
        a.json.write_text(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
