"""How far the vehicle rule's limits can move the drive-by-drive agreement: a grid of settings on one run.

The committed validation run (``docs/results/truth_vs_physics/``: its patches, drives, physics verdicts and
driven traces) is judged again (``truth_vs_physics.rescore``, no driving) with the rule's three limits set
over settings of the body clearance (``ground_clearance_m``), the step (``climbable_step_m``) and the slope
envelope's scale (``climbable_slope_deg``, which scales every direction alike): each moved alone from its
default, or (``--full``) the whole grid. For each setting it prints
the agreement of the physically passing and of the physically failing drives, and at the end the settings
on the Pareto front. It answers whether any setting of the rule as it is reaches the issue's 0.97 / 0.97.

    python benchmarks/truth_rule_sweep.py [--run docs/results/truth_vs_physics] [--full] [--json PATH]
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import truth_vs_physics as tvp  # noqa: E402

CLEARANCES_M = (0.030, 0.035, 0.040, 0.045)
STEPS_M = (0.030, 0.035, 0.040, 0.045)
SLOPES_DEG = (20.5, 21.0, 21.5)
DEFAULT = (0.040, 0.040, 21.0)


def settings(full: bool) -> list[tuple[float, float, float]]:
    """The grid (``full``), or each limit moved alone from the default (the other two at their defaults)."""
    if full:
        return list(itertools.product(CLEARANCES_M, STEPS_M, SLOPES_DEG))
    c0, s0, a0 = DEFAULT
    out = [(c, s0, a0) for c in CLEARANCES_M] + [(c0, s, a0) for s in STEPS_M if s != s0]
    return out + [(c0, s0, a) for a in SLOPES_DEG if a != a0]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", type=Path, default=Path(__file__).resolve().parents[1] / "docs/results/truth_vs_physics")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--full", action="store_true", help="the whole grid (48 settings) instead of one limit at a time")
    a = ap.parse_args(argv)
    rows = tvp.read_rows(a.run / "drives.csv")
    patches = tvp.load_patches(a.run / "patches.npz")
    with np.load(a.run / "traces.npz") as z:
        traces = [z[f"t{i}"] for i in range(len(z.files))]
    base = tvp.env_capability()
    out = []
    for clear, step, slope in settings(a.full):
        cap = dataclasses.replace(base, ground_clearance_m=clear, climbable_step_m=step, climbable_slope_deg=slope)
        tvp.env_capability = lambda cfg=None, cap=cap: cap  # the rescore reads the rule's limits from here
        g = tvp.confusion(tvp.rescore(rows, patches, traces=traces, truth16=False))
        out.append({"ground_clearance_m": clear, "climbable_step_m": step, "climbable_slope_deg": slope,
                    "agree_pass": g["agree_pass"], "agree_fail": g["agree_fail"]})
        print(f"clearance {clear:.3f} m, step {step:.3f} m, slope {slope:4.1f} deg: passing {g['agree_pass']:.3f}, "
              f"failing {g['agree_fail']:.3f}", flush=True)
    front = [r for r in out if not any(o["agree_pass"] >= r["agree_pass"] and o["agree_fail"] >= r["agree_fail"]
                                       and o is not r and (o["agree_pass"], o["agree_fail"]) != (r["agree_pass"],
                                                                                                  r["agree_fail"])
                                       for o in out)]
    print("Pareto front (passing, failing):")
    for r in sorted(front, key=lambda r: r["agree_pass"]):
        print(f"  {r['agree_pass']:.3f}, {r['agree_fail']:.3f}  (clearance {r['ground_clearance_m']}, step "
              f"{r['climbable_step_m']}, slope {r['climbable_slope_deg']})")
    reach = [r for r in out if r["agree_pass"] >= 0.97 and r["agree_fail"] >= 0.97]
    print(f"settings reaching 0.97 / 0.97: {len(reach)} of {len(out)}")
    if a.json is not None:
        a.json.write_text(json.dumps({"grid": out, "front": front}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
