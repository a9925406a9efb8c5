"""The env's vehicle-aware truth against PyBullet: drive the real UGV over sampled patches at every heading.

**Semantics.** The env's truth map (``classify_heightmap`` with the env's default config: the rule of
``stereopath/vehicle.py`` at ``ugv_climbable_slope_deg`` / ``ugv_climbable_step_m``) marks a cell
untraversable when the UGV centred there fails at ONE of the rule's 8 headings (0, 45, ..., 315 deg).
So each patch is driven at every one of those headings (or at a representative of each class of
headings that a symmetry of the patch makes equivalent, below), and the patch is *physically
traversable* iff every drive passes; it is *truth-traversable* iff every cell the centre crosses on
those drives is ground in the env's truth map of the patch. The two are compared.

**Patches**: 3.5 x 3.5 m height grids at the env's 0.0625 m cell, the feature at the centre.
**Drives**: the real UGV (``assets/ugv.urdf`` through :class:`~stereopath.envs.sim.Sim`, the env's wheel
motors, friction and solver settings) spawned settled 1.2 m before the centre, then driven 2.4 m
straight through it at 0.3 m/s (wheel velocity targets; a P-controller holds the line and the heading).

**Symmetry** (drives of a class are equivalent; one representative is driven):
- ``x1d`` features whose heights depend on x only (ramp, smooth ramp, step, ditch, ridge): the mirror
  y -> -y maps the grid, the feature and the UGV (left-right symmetric: wheels at +-y, caster on the
  axis) onto themselves, so heading t and -t are equivalent: 0, 45 (= 315), 135 (= 225) and 180 are
  driven across the feature. A drive at 90 (= 270) runs along the contours and samples one x only, so
  it is driven on the centre lane and on up to three lanes at the x where the rule fails at 90 or 270
  deg (the least, median and largest such x on the centre row): the map's claims at those headings are
  driven where it makes them;
- ``plane_y`` (a cross slope, heights from y only): x -> -x and translation: 0 (= 180), 45 (= 135),
  90, 225 (= 315), 270;
- ``d4`` (a mound centred on a grid node: the square's 8 symmetries): 0 (= 90, 180, 270), 45 (= ...);
- ``none`` (rough patches, windows of scenes): all 8 headings.
PyBullet triangulates each heightfield quad along one diagonal, which the mirrors do not preserve: the
equivalence is exact for the rule and holds up to that triangulation in physics. On a 2-D patch a cell
off the centre lies on the drives of two headings only (t and t + 180): the map's verdict there at the
other headings is not driven; ``truth_pose`` (the rule at each drive's own heading on its own path)
separates the rule's accuracy from that coverage.

**Truth per cell.** The truth compared is the rule's per-cell verdict at the env's capability, the
cells ``classify_heightmap`` makes obstacles before its connectivity labelling (ground cut off from
the main ground by obstacle cells is labelled hill/pit too): that labelling depends on the whole arena,
and on a patch a line of rule cells across it cuts it in two, so it is reported (``truth_kind``) but not
compared.

A drive **passes** when the UGV reaches the end and none of these happens (checked every physics step by
the env's own detector, :class:`~stereopath.envs.physical_events.PhysicalEventDetector`, fed the progress
along the line; the 3x-nominal-time rule is this benchmark's):
- *stall*: less than 0.10 m of progress in any 2.0 s window, or 3x the nominal time used;
- *tip*: the body's up axis more than 40 deg from vertical;
- *wheel contact lost*: a driven wheel without a contact point on the terrain for 0.25 s in a row;
- *body contact*: the chassis box touching the terrain (a contact point <= 1 mm: high-centring, a nose or
  tail strike) for 0.1 s in a row.

**Families** (``--families``; each ``(rng, n) -> list[Patch]`` in :data:`FAMILIES`): ``synthetic``
(``--per-kind`` of each of 8 near-limit features, their parameter drawn within 3 deg of the slope
limit, 1 cm of the step limit or 1 cm of the body clearance; ramps within 3 deg of the approach angle),
``blobs``, ``natural`` (windows of the env's generated scenes of that family, half of them centred on a
feature: a flank, ramp, mound, ditch or rough patch) and ``dem`` (windows of the env's dem family on the
shipped HydroSHEDS DEM at the config's relief), ``--windows`` each.

    python benchmarks/truth_vs_physics.py --per-kind 16 --windows 24 --seed 0 --out docs/results/truth_vs_physics
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np

from stereopath.envs.config import StereoPathConfig
from stereopath.envs.physical_events import (
    BODY_CONTACT_S,
    CONTACT_M,
    EVENT_KINDS,
    STALL_MIN_M,
    STALL_WINDOW_S,
    TIP_DEG,
    WHEEL_LOSS_S,
    PhysicalEventDetector,
)
from stereopath.envs.sim import SOLVER_ITERATIONS, Sim, wheel_targets
from stereopath.envs.terrain import GROUND, Terrain, classify_heightmap, generate
from stereopath.vehicle import REASON_NAMES, VehicleCapability, approach_angle_deg, traversable

CFG = StereoPathConfig()
CELL_M = CFG.terrain_cell_m
SIDE_M = 3.5  # patch side [m]
DRIVE_M = 2.4  # drive length through the centre [m]
SPEED_MPS = 0.3
PHYSICS_HZ = CFG.physics_hz
ALL8 = [(float(h), 0.0) for h in range(0, 360, 45)]
DRIVES: dict[str, list[tuple[float, float]]] = {
    "x1d": [(0.0, 0.0), (45.0, 0.0), (135.0, 0.0), (180.0, 0.0), (90.0, 0.0)],  # + lanes at 90 (x1d_drives)
    "plane_y": [(0.0, 0.0), (45.0, 0.0), (90.0, 0.0), (225.0, 0.0), (270.0, 0.0)],
    "d4": [(0.0, 0.0), (45.0, 0.0)],
    "none": ALL8,
}


def env_capability(cfg: StereoPathConfig = CFG) -> VehicleCapability:
    """The rule's limits the env's truth uses (``classify_heightmap``: one climbable slope for pitch and roll)."""
    s = cfg.ugv_climbable_slope_deg
    return VehicleCapability(climbable_slope_deg=s, climbable_roll_deg=s, climbable_step_m=cfg.ugv_climbable_step_m)


@dataclass
class Patch:
    family: str
    kind: str
    heights_m: np.ndarray  # (rows ~ y, cols ~ x), SIDE_M square, the feature at the centre
    params: dict = field(default_factory=dict)
    near_limit: str = ""  # "slope" / "step" / "clearance" / "approach" when a parameter lies near its limit
    symmetry: str = "none"  # a key of DRIVES
    drives: list[tuple[float, float]] | None = None  # (heading [deg], lane [m]); None = DRIVES[symmetry]

    def __post_init__(self) -> None:
        if self.drives is None:
            self.drives = x1d_drives(self.heights_m) if self.symmetry == "x1d" else list(DRIVES[self.symmetry])


def grid(side_m: float = SIDE_M) -> tuple[np.ndarray, np.ndarray]:
    n = int(round(side_m / CELL_M)) + 1
    c = -side_m / 2 + CELL_M * np.arange(n)
    return np.meshgrid(c, c)


def x1d_drives(heights: np.ndarray, cfg: StereoPathConfig | None = None) -> list[tuple[float, float]]:
    """The x1d drives: 0, 45, 135, 180 and 90 on the centre lane, plus 90 on up to three lanes at the x
    where the env's rule fails at 90 or 270 deg on the centre row (lane = -x: the lane is to the left)."""
    ok, _ = traversable(heights, CELL_M, env_capability(cfg or CFG), headings_rad=[0.5 * math.pi, 1.5 * math.pi])
    X, _ = grid()
    row = heights.shape[0] // 2
    bad_x = np.sort(X[row][~ok[row] & (np.abs(X[row]) <= SIDE_M / 2 - 0.5)])
    lanes = sorted({float(bad_x[i]) for i in ((0, len(bad_x) // 2, -1) if len(bad_x) else ())} - {0.0})
    return list(DRIVES["x1d"]) + [(90.0, -x) for x in lanes]


# --- patch sources ---------------------------------------------------------------------------------
def _near(kind: str, value: float, limit: float, band: float) -> str:
    return kind if abs(value - limit) <= band else ""


SYNTHETIC_KINDS = ("ramp", "smooth_ramp", "cross_slope", "step", "ditch", "ridge", "rough", "mound")


def synthetic(rng: np.random.Generator, n: int) -> list[Patch]:
    """Near-limit features at the patch centre; ``n`` split evenly over :data:`SYNTHETIC_KINDS`."""
    cap = env_capability()
    slope, step, clear = cap.climbable_slope_deg, cap.climbable_step_m, cap.ground_clearance_m
    approach = approach_angle_deg()
    X, Y = grid()
    U = X  # the 1-D features vary along x (symmetry class x1d)
    out: list[Patch] = []
    for i in range(n):
        k = SYNTHETIC_KINDS[i % len(SYNTHETIC_KINDS)]
        if k == "ramp":  # flat -> crease -> plane ramp -> crease -> plateau: the nose meets the crease
            a = float(rng.uniform(approach - 3.0, approach + 3.0))
            rise = float(rng.uniform(0.06, 0.12))
            run = rise / math.tan(math.radians(a))
            h = np.clip((U + run / 2) * math.tan(math.radians(a)), 0, rise)
            p = Patch("synthetic", k, h, {"slope_deg": a, "rise_m": rise}, _near("approach", a, approach, 3.0), "x1d")
        elif k == "smooth_ramp":  # a ramp whose ends are rounded (Gaussian, sigma 0.15 m), ~0.4 m rise,
            # its heights scaled so that its steepest slope is the one drawn
            a = float(rng.uniform(slope - 3.0, slope + 3.0))
            run = 0.4 / math.tan(math.radians(a))
            h = np.clip((U + run / 2) * math.tan(math.radians(a)), 0, 0.4)
            h = _steepest_at(cv2.GaussianBlur(h, (0, 0), sigmaX=0.15 / CELL_M, borderType=cv2.BORDER_REPLICATE), a)
            p = Patch("synthetic", k, h, {"slope_deg": a, "rise_m": float(np.ptp(h))}, _near("slope", a, slope, 3.0),
                      "x1d")
        elif k == "cross_slope":  # a plane rising along y: pitch, roll and diagonal tilt at the 8 headings
            a = float(rng.uniform(slope - 3.0, slope + 3.0))
            h = Y * math.tan(math.radians(a))
            p = Patch("synthetic", k, h, {"slope_deg": a}, _near("slope", a, slope, 3.0), "plane_y")
        elif k == "step":
            s = float(rng.uniform(step - 0.01, step + 0.01))
            h = np.where(U >= 0.0, s, 0.0)
            p = Patch("synthetic", k, h, {"step_m": s}, _near("step", s, step, 0.01), "x1d")
        elif k == "ditch":  # a trench narrower than the UGV is long, its depth near the clearance
            w = float(rng.uniform(0.1, 0.35))
            d = float(rng.uniform(clear - 0.01, clear + 0.01))
            h = np.where(np.abs(U) <= w / 2, -d, 0.0)
            p = Patch("synthetic", k, h, {"width_m": w, "depth_m": d},
                      _near("clearance", d, clear, 0.01) or _near("step", d, step, 0.01), "x1d")
        elif k == "ridge":  # a triangular ridge (sides 15-40 deg) whose crest is near the clearance
            hr = float(rng.uniform(clear - 0.01, clear + 0.01))
            side = float(rng.uniform(15.0, 40.0))
            h = np.clip(hr - np.abs(U) * math.tan(math.radians(side)), 0.0, None)
            p = Patch("synthetic", k, h, {"height_m": hr, "side_deg": side}, _near("clearance", hr, clear, 0.01), "x1d")
        elif k == "rough":  # smoothed noise over a 1.1 m disc, its largest step near the step limit
            noise = cv2.GaussianBlur(rng.standard_normal(X.shape), (0, 0), 1.0)
            band = np.clip((1.1 - np.hypot(X, Y)) / 0.2, 0, 1)
            target = float(rng.uniform(step - 0.01, step + 0.01))
            h = noise * band
            s = max(float(np.max(np.abs(np.diff(h, axis=0)))), float(np.max(np.abs(np.diff(h, axis=1)))))
            h *= target / s
            p = Patch("synthetic", k, h, {"max_step_m": target}, _near("step", target, step, 0.01), "none")
        else:  # mound: a truncated cone (0.2-0.3 m high) with rounded foot and top (Gaussian, sigma 0.12 m):
            # the flank's steepest slope (measured after rounding) near the slope limit, not a crease
            a = float(rng.uniform(slope - 3.0, slope + 3.0))
            height = float(rng.uniform(0.2, 0.3))
            radius = 0.3 + height / math.tan(math.radians(a))
            h = np.clip((radius - np.hypot(X, Y)) * math.tan(math.radians(a)), 0.0, height)
            h = _steepest_at(cv2.GaussianBlur(h, (0, 0), sigmaX=0.12 / CELL_M, borderType=cv2.BORDER_REPLICATE), a)
            p = Patch("synthetic", k, h, {"slope_deg": a, "height_m": float(np.ptp(h))},
                      _near("slope", a, slope, 3.0), "d4")
        out.append(p)
    return out


def _window(h: np.ndarray, rng: np.random.Generator, center_rc: tuple[int, int] | None = None) -> np.ndarray:
    """A SIDE_M square window of ``h`` (around ``center_rc`` if given, inside ``h``), randomly transposed/flipped."""
    X, _ = grid()
    n = X.shape[0]
    if center_rc is None:
        r0, c0 = int(rng.integers(0, h.shape[0] - n)), int(rng.integers(0, h.shape[1] - n))
    else:
        r0 = int(np.clip(center_rc[0] - n // 2, 0, h.shape[0] - n))
        c0 = int(np.clip(center_rc[1] - n // 2, 0, h.shape[1] - n))
    w = h[r0:r0 + n, c0:c0 + n]
    if rng.random() < 0.5:
        w = w.T
    if rng.random() < 0.5:
        w = w[:, ::-1]
    return np.ascontiguousarray(w - np.median(w), dtype=float)


def _steepest_at(h: np.ndarray, slope_deg: float) -> np.ndarray:
    """``h`` scaled so that its steepest central-difference slope is ``slope_deg``."""
    return h * (math.tan(math.radians(slope_deg)) / math.tan(math.radians(float(np.max(_slope_deg(h))))))


def _slope_deg(h: np.ndarray) -> np.ndarray:
    gy, gx = np.gradient(h, CELL_M)
    return np.degrees(np.arctan(np.hypot(gx, gy)))


def _scene_windows(cfg: StereoPathConfig, family: str, rng: np.random.Generator, n: int) -> list[Patch]:
    """Windows of the env's generated scenes (boxes left out: they are geometric, not the rule's);
    every second one centred on a cell whose slope lies within 3 deg of the limit (a flank, ramp,
    mound or ditch edge) when the scene has one, else anywhere."""
    lim = cfg.ugv_climbable_slope_deg
    out: list[Patch] = []
    while len(out) < n:
        t = generate(cfg, rng, 0.29)
        sl = _slope_deg(t.heights_m)
        m = int(round(SIDE_M / CELL_M)) // 2 + 2
        inner = np.zeros(sl.shape, bool)
        inner[m:-m, m:-m] = True
        for j in range(4):
            if len(out) >= n:
                break
            near = np.argwhere(inner & (np.abs(sl - lim) <= 3.0))
            if j % 2 == 0 and len(near):
                rc = near[rng.integers(len(near))]
                w = _window(t.heights_m, rng, (int(rc[0]), int(rc[1])))
                out.append(Patch(family, "near_slope", w, {"relief_m": float(np.ptp(w)),
                                                           "centre_slope_deg": float(sl[rc[0], rc[1]])}, "slope"))
            else:
                w = _window(t.heights_m, rng)
                out.append(Patch(family, "window", w, {"relief_m": float(np.ptp(w))}))
    return out


def blobs(rng: np.random.Generator, n: int) -> list[Patch]:
    return _scene_windows(replace(CFG, n_blocks=(0, 0), n_walls=(0, 0)), "blobs", rng, n)


def natural(rng: np.random.Generator, n: int) -> list[Patch]:
    return _scene_windows(replace(CFG, terrain="natural", n_blocks=(0, 0), n_walls=(0, 0)), "natural", rng, n)


def external_dem() -> Path | None:
    env = os.environ.get("STEREOPATH_EXTERNAL")
    root = Path(__file__).resolve().parents[1]
    cands = ([Path(env) / "dem/hydrosheds_dem.npy"] if env else []) + [
        d / "shared/external/dem/hydrosheds_dem.npy" for d in (root.parent, root.parent.parent)]
    return next((c for c in cands if c.exists()), None)


def dem(rng: np.random.Generator, n: int) -> list[Patch]:
    path = external_dem()
    if path is None:
        raise FileNotFoundError("the DEM (shared/external/dem/hydrosheds_dem.npy) is missing; set STEREOPATH_EXTERNAL")
    cfg = replace(CFG, terrain="dem", dem_path=str(path), n_blocks=(0, 0), n_walls=(0, 0))
    return _scene_windows(cfg, "dem", rng, n)


FAMILIES: dict[str, Callable[[np.random.Generator, int], list[Patch]]] = {
    "synthetic": synthetic, "blobs": blobs, "natural": natural, "dem": dem}


# --- truth and physics --------------------------------------------------------------------------------
def drive_line(heading_deg: float, lane_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(start, end, unit direction) of a drive through the patch centre, ``lane_m`` to its left."""
    t = math.radians(heading_deg)
    d = np.array([math.cos(t), math.sin(t)])
    nrm = np.array([-d[1], d[0]])
    return -0.5 * DRIVE_M * d + lane_m * nrm, 0.5 * DRIVE_M * d + lane_m * nrm, d


def path_cells(heights: np.ndarray, heading_deg: float, lane_m: float) -> np.ndarray:
    """(k, 2) unique (row, col) cells the centre crosses on a drive (sampled every quarter cell)."""
    a, b, _ = drive_line(heading_deg, lane_m)
    s = np.linspace(0.0, 1.0, int(math.ceil(DRIVE_M / (0.25 * CELL_M))) + 1)[:, None]
    pts = a + s * (b - a)
    n = heights.shape[0]
    rc = np.rint((pts[:, ::-1] + SIDE_M / 2) / CELL_M).astype(int).clip(0, n - 1)
    return np.unique(rc, axis=0)


def truth(patch: Patch, cfg: StereoPathConfig = CFG) -> dict:
    """The env's rule per cell on the patch's drives ("map": worst of the 8 headings), the rule at each
    drive's own heading ("pose"), and ``classify_heightmap``'s labels of the patch ("kind", not compared)."""
    drives = patch.drives
    cap = env_capability(cfg)
    ok, reasons = traversable(patch.heights_m, CELL_M, cap)
    kind = classify_heightmap(patch.heights_m, CELL_M, cfg.ugv_climbable_slope_deg, cfg.ugv_climbable_step_m)
    cells = np.concatenate([path_cells(patch.heights_m, h, o) for h, o in drives])
    r = int(np.bitwise_or.reduce(reasons[cells[:, 0], cells[:, 1]]))
    out = {"truth_map": bool(np.all(ok[cells[:, 0], cells[:, 1]])),
           "reasons_map": "+".join(v for b, v in REASON_NAMES.items() if r & b),
           "truth_kind": bool(np.all(kind[cells[:, 0], cells[:, 1]] == GROUND))}
    pose_ok, pose_r = True, 0
    for h, o in drives:
        ok1, rs = traversable(patch.heights_m, CELL_M, cap, headings_rad=[math.radians(h)])
        c = path_cells(patch.heights_m, h, o)
        pose_ok &= bool(np.all(ok1[c[:, 0], c[:, 1]]))
        pose_r |= int(np.bitwise_or.reduce(rs[c[:, 0], c[:, 1]]))
    out["truth_pose"] = pose_ok
    out["reasons_pose"] = "+".join(v for b, v in REASON_NAMES.items() if pose_r & b)
    return out


def _terrain_of(h: np.ndarray) -> Terrain:
    return Terrain(np.asarray(h, float), np.zeros(h.shape, np.uint8), CELL_M, (-SIDE_M / 2, -SIDE_M / 2),
                   (0.0, 0.0), 0.0, (SIDE_M, SIDE_M), 0.01, np.full((4, 4, 3), 128, np.uint8))


FAILS = EVENT_KINDS  # ("stall", "tip", "wheel_loss", "body_contact")


def drive(sim: Sim, terrain: Terrain, heading_deg: float, lane_m: float = 0.0) -> dict:
    """Drive the UGV along one line through ``terrain``'s centre; the measured verdict and its causes.

    The env's detector (:class:`~stereopath.envs.physical_events.PhysicalEventDetector`) is fed every
    physics step with the progress along the line as its stall coordinate; the drive stops at its first
    event (the cause recorded: the first of tip, wheel loss, body contact, stall entered at that step).
    Not reaching the end within 3x the nominal time is a stall too (this benchmark's own rule)."""
    start, end, d = drive_line(heading_deg, lane_m)
    nrm = np.array([-d[1], d[0]])
    yaw0 = math.radians(heading_deg)
    sim.reset_world()
    sim.load_terrain(terrain)
    sim.load_ugv((float(start[0]), float(start[1])), yaw0, 0.0, 0, terrain=terrain)
    sim.settle_ugv()
    dt = 1.0 / PHYSICS_HZ
    nominal_s = DRIVE_M / SPEED_MPS
    det = PhysicalEventDetector(dt)
    res = {k: False for k in FAILS} | {"max_tilt_deg": 0.0}
    t = 0.0
    reached = False
    while t < 3.0 * nominal_s:
        pose = sim.ugv_pose()
        rel = pose[:2] - start
        prog = float(rel @ d)
        if prog >= DRIVE_M:
            reached = True
            break
        yaw_err = math.atan2(math.sin(pose[5] - yaw0), math.cos(pose[5] - yaw0))
        omega = float(np.clip(-2.0 * yaw_err - 2.0 * float(rel @ nrm), -1.0, 1.0))
        sim.set_wheel_speeds_radps(*wheel_targets(SPEED_MPS, omega))
        sim.step()
        t += dt
        wheels, chassis = sim.ugv_terrain_contacts(CONTACT_M)
        new = det.update(pose[:2], sim.ugv_rotation(), wheels, chassis, SPEED_MPS, progress_m=prog)
        res["max_tilt_deg"] = det.max_tilt_deg
        cause = next((k for k in ("tip", "wheel_loss", "body_contact", "stall") if k in new), None)
        if cause is not None:
            res[cause] = True
            break
    if not reached and not (res["tip"] or res["wheel_loss"] or res["body_contact"]):
        res["stall"] = True
    res["pass"] = reached and not (res["tip"] or res["wheel_loss"] or res["body_contact"] or res["stall"])
    res["time_s"] = t
    return res


def physics(sim: Sim, patch: Patch, drives: list[tuple[float, float]] | None = None,
            earlier: list[tuple[float, float, dict]] | None = None) -> dict:
    """The patch's drives (``drives``, default ``patch.drives``; ``earlier`` results are kept):
    traversable iff all pass. ``"results"`` holds every (heading, lane, result)."""
    terrain = _terrain_of(patch.heights_m)
    results = list(earlier or []) + [(h, o, drive(sim, terrain, h, o)) for h, o in (drives or patch.drives)]
    failed = [(h, o, r) for h, o, r in results if not r["pass"]]
    causes = sorted({k for _, _, r in failed for k in FAILS if r[k]})
    return {"drives": ";".join(f"{h:g}" + (f"@{o:+.2f}" if o else "") for h, o, _ in results),
            "n_drives": len(results), "physics": not failed, "physics_fail": "+".join(causes),
            "failed_headings": ";".join(f"{h:g}" + (f"@{o:+.2f}" if o else "") for h, o, _ in failed),
            "max_tilt_deg": max(r["max_tilt_deg"] for _, _, r in results),
            # the narrower definition (body contact alone is not a failure)
            "physics_no_body": not any(r[k] for _, _, r in results for k in ("stall", "tip", "wheel_loss")),
            "results": results}


def sample(families: list[str], per_kind: int, windows: int, seed: int) -> list[Patch]:
    """``per_kind`` synthetic patches of each kind and ``windows`` of each scene family, from one generator."""
    rng = np.random.default_rng(seed)
    patches: list[Patch] = []
    for f in families:
        if f not in FAMILIES:
            raise ValueError(f"unknown family {f!r}; have {sorted(FAMILIES)}")
        n = per_kind * len(SYNTHETIC_KINDS) if f == "synthetic" else windows
        patches += FAMILIES[f](rng, n)
    return patches


def claim_drives(patch: Patch, cfg: StereoPathConfig = CFG, per_heading: int = 3,
                 max_extra: int = 8) -> list[tuple[float, float]]:
    """Drives through the map's untested claims: cells on the patch's drives that the rule rejects at a
    heading no drive through them was driven at; per such heading, lanes through the least, median and
    largest of those cells (a line at that heading through the cell's centre), at most ``max_extra``."""
    cap = env_capability(cfg)
    n = patch.heights_m.shape[0]
    on_path = {}
    for h, o in patch.drives:
        k = int(round(h / 45.0)) % 8
        m = on_path.setdefault(k, np.zeros((n, n), bool))
        c = path_cells(patch.heights_m, h, o)
        m[c[:, 0], c[:, 1]] = True
    cells = np.concatenate([path_cells(patch.heights_m, h, o) for h, o in patch.drives])
    extra: list[tuple[float, float]] = []
    for k in range(8):
        ok, _ = traversable(patch.heights_m, CELL_M, cap, headings_rad=[k * math.pi / 4])
        driven = on_path.get(k, np.zeros((n, n), bool))
        claim = cells[~ok[cells[:, 0], cells[:, 1]] & ~driven[cells[:, 0], cells[:, 1]]]
        if len(claim) == 0:
            continue
        t = math.radians(45.0 * k)
        xy = np.column_stack([claim[:, 1], claim[:, 0]]) * CELL_M - SIDE_M / 2
        lanes = np.unique(np.round(xy @ np.array([-math.sin(t), math.cos(t)]) / (0.25 * CELL_M)) * 0.25 * CELL_M)
        picks = sorted({float(lanes[i]) for i in (0, len(lanes) // 2, -1)})[:per_heading]
        extra += [(45.0 * k, lane) for lane in picks]
    return extra[:max_extra]


def run(patches: list[Patch], cfg: StereoPathConfig = CFG) -> list[dict]:
    """Truth and physics of every patch. When every drive passes but the map rejects a cell on them, the
    map's claims at the headings not driven there are driven too (:func:`claim_drives`): the patch is
    physically traversable only if those pass as well (its truth is already "untraversable")."""
    sim = Sim(PHYSICS_HZ)
    rows = []
    try:
        for i, p in enumerate(patches):
            row = {"i": i, "family": p.family, "kind": p.kind, "near_limit": p.near_limit, "symmetry": p.symmetry,
                   "params": ";".join(f"{k}={v:.4g}" for k, v in p.params.items())}
            row.update(truth(p, cfg))
            phys = physics(sim, p)
            row["claim_drives"] = 0
            if phys["physics"] and not row["truth_map"]:
                extra = claim_drives(p, cfg)
                if extra:
                    phys = physics(sim, p, extra, phys["results"])
                    row["claim_drives"] = len(extra)
            del phys["results"]
            row.update(phys)
            rows.append(row)
    finally:
        sim.close()
    return rows


def agreement(rows: list[dict], truth_key: str = "truth_map", phys_key: str = "physics") -> dict:
    trav = [r for r in rows if r[phys_key]]
    untrav = [r for r in rows if not r[phys_key]]
    return {"n": len(rows), "n_traversable": len(trav), "n_untraversable": len(untrav),
            "agree_traversable": (sum(r[truth_key] for r in trav) / len(trav)) if trav else math.nan,
            "agree_untraversable": (sum(not r[truth_key] for r in untrav) / len(untrav)) if untrav else math.nan}


def summary(rows: list[dict], fams: list[str], wall_s: float) -> list[str]:
    near = {k: sum(r["near_limit"] == k for r in rows) for k in ("slope", "step", "clearance", "approach")}
    strict = near["slope"] + near["step"] + near["clearance"]
    cap = env_capability()
    lines = [f"patches {len(rows)}, drives {sum(int(r['n_drives']) for r in rows)} (of them "
             f"{sum(int(r.get('claim_drives', 0)) for r in rows)} through the map's untested claims on "
             f"{sum(int(r.get('claim_drives', 0)) > 0 for r in rows)} patches), wall {wall_s:.0f} s",
             f"near a limit: {strict} within 3 deg of the slope limit, 1 cm of the step limit or 1 cm of the body "
             f"clearance (slope {near['slope']}, step {near['step']}, clearance {near['clearance']}); "
             f"+ {near['approach']} ramps within 3 deg of the approach angle ({approach_angle_deg():.1f} deg)",
             f"truth: the env's rule (classify_heightmap at the default config): climbable slope "
             f"{cap.climbable_slope_deg} deg (pitch and roll), step {cap.climbable_step_m} m, clearance "
             f"{cap.ground_clearance_m:.3f} m, worst of {cap.n_headings} headings, per cell on the drives' paths",
             f"physics: {SPEED_MPS} m/s, {PHYSICS_HZ} Hz, numSolverIterations {SOLVER_ITERATIONS}, every heading of "
             "the rule's set (symmetry classes: benchmark doc); pass = reach the end without stall (progress < "
             f"{STALL_MIN_M} m in {STALL_WINDOW_S} s, or 3x the nominal time), tip > {TIP_DEG:g} deg, wheel contact "
             f"lost {WHEEL_LOSS_S} s, body contact {BODY_CONTACT_S} s (envs/physical_events.py)"]
    for tk in ("truth_map", "truth_kind", "truth_pose"):
        for pk in ("physics", "physics_no_body"):
            g = agreement(rows, tk, pk)
            lines.append(f"{tk:10s} vs {pk:15s}: traversable {g['n_traversable']:3d} agree {g['agree_traversable']:.3f}"
                         f" | untraversable {g['n_untraversable']:3d} agree {g['agree_untraversable']:.3f}")
    for f in fams:
        sub = [r for r in rows if r["family"] == f]
        g = agreement(sub)
        lines.append(f"  {f:10s} n={g['n']:3d} trav {g['n_traversable']:3d} ({g['agree_traversable']:.3f}) "
                     f"untrav {g['n_untraversable']:3d} ({g['agree_untraversable']:.3f})")
    for r in [r for r in rows if r["truth_map"] != r["physics"]]:
        lines.append(f"  truth_map disagrees #{r['i']} {r['family']}/{r['kind']} {r['params']} truth={r['truth_map']} "
                     f"({r['reasons_map']}; at the drives' own headings {r['truth_pose']}) physics={r['physics']} "
                     f"({r['physics_fail']} at {r['failed_headings']})")
    return lines


def read_rows(path: Path) -> list[dict]:
    """``patches.csv`` back into rows (booleans and counts typed as :func:`run` makes them)."""
    rows = []
    with open(path, newline="") as f:
        for r in csv.DictReader(f):
            for k in ("truth_map", "truth_kind", "truth_pose", "physics", "physics_no_body"):
                r[k] = r[k] == "True"
            r["n_drives"] = int(r["n_drives"])
            r["claim_drives"] = int(r.get("claim_drives") or 0)
            rows.append(r)
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--per-kind", type=int, default=16, help="synthetic patches per kind (8 kinds)")
    ap.add_argument("--windows", type=int, default=24, help="windows per scene family")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--families", default="synthetic,blobs,natural,dem")
    ap.add_argument("--out", type=Path, default=None)
    a = ap.parse_args(argv)
    fams = [f.strip() for f in a.families.split(",") if f.strip()]
    t0 = time.perf_counter()
    patches = sample(fams, a.per_kind, a.windows, a.seed)
    rows = run(patches)
    lines = summary(rows, fams, time.perf_counter() - t0)
    print("\n".join(lines))
    if a.out is not None:
        a.out.mkdir(parents=True, exist_ok=True)
        with open(a.out / "patches.csv", "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
        cmd = "python benchmarks/truth_vs_physics.py " + " ".join(argv if argv is not None else sys.argv[1:])
        (a.out / "summary.md").write_text("# Vehicle-aware truth vs PyBullet\n\n```\n" + cmd + "\n```\n\n```\n"
                                          + "\n".join(lines) + "\n```\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
