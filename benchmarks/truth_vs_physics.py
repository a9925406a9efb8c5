"""The env's heading-aware truth against PyBullet, drive by drive: the real UGV over sampled patches.

**What is compared, per drive.** A drive is the real UGV (``assets/ugv.urdf`` through
:class:`~stereopath.envs.sim.Sim`, the env's wheel motors, friction and solver settings) spawned settled
1.2 m before a line's midpoint and driven 2.4 m along it at 0.3 m/s (wheel velocity targets; a
P-controller holds the line and the heading). Its **physics verdict** is pass or fail (below), with the
place where it failed. Its **rule verdict** is :func:`stereopath.vehicle.traversable_by_heading` at the
drive's own heading (the env's capability: ``ugv_climbable_slope_deg`` / ``ugv_climbable_step_m``) on
the cells the centre crosses; ``truth16`` is the env's truth as scoring reads it (the nearest of its 16
headings). They **agree** when both pass, or when both fail and the physical failure happened within
``CLAIM_RADIUS_M`` (0.3 m) of a cell the rule fails on that drive (a failure elsewhere is a
disagreement). The headline is the confusion matrix over drives, per family and per boundary class.

**Drives per patch**: the fixed headings of its symmetry class (below; chosen without the rule) and
``--random`` drives whose heading (uniform in [0, 360) deg) and lane (uniform in +-``LANE_MAX_M``) are
drawn from the run's generator, at least as many as the fixed ones; every lane keeps the spawn pose and
the end pose (with the footprint) inside the patch.

- ``x1d`` features whose heights depend on x only (ramp, smooth ramp, step, ditch, ridge): 0, 45, 90,
  135 and 180 deg (the mirror y -> -y maps heading t to -t);
- ``plane_y`` (a cross slope rising along y): 0, 45, 90, 225, 270;
- ``d4`` (a mound on a grid node): 0, 22.5, 45;
- ``none`` (rough patches, windows of scenes): 0, 45, ..., 315.

**Patches** (``--families``; each ``(rng, n) -> list[Patch]`` in :data:`FAMILIES`): 3.5 x 3.5 m height
grids, the feature at the centre. ``synthetic``: ``--per-kind`` of each of 8 features with their parameter
drawn across where physics switches (slope kinds over the whole measured envelope +- 2 deg: 18.8-33.9 deg;
steps 2.1-5.1 cm around the measured 3.1 cm (down) and 4.1 cm (up) switches; ramps within 3 deg of the
~11.5 deg approach angle; ditches and ridges within 1 cm of the 4 cm clearance); ``blobs``, ``natural``,
``dem`` (windows of the env's generated scenes of that family, every second one centred on a cell whose
slope lies within 2 deg of the envelope: 18.8-33.9 deg); ``heightmap`` (windows of dem-family scenes
generated at a cell drawn from 0.10-0.25 m, as a user's coarse heightmap, refined as the env refines one);
``--heightmap FILE --heightmap-cell-m M`` and ``--dem FILE`` add windows of any terrain (``file``). A
patch is a **boundary** patch when its parameter lies in those bands (windows: the centred ones);
``--windows`` windows per scene family.

A drive **fails** when one of the env's physical events happens (the env's own detector,
:class:`~stereopath.envs.physical_events.PhysicalEventDetector`, fed every physics step):
*stall* (less than 0.10 m of progress in a 2.0 s window while driven, or 3x the nominal
time used), *tip* (up axis more than 40 deg from vertical), *wheel contact lost* (a driven wheel without
a terrain contact for 0.25 s), *body contact* (the chassis touching the terrain for 0.1 s); the place of a
failure is the centre where the event's condition began.

    python benchmarks/truth_vs_physics.py --per-kind 12 --windows 16 --random 8 --seed 0 \
        --out docs/results/truth_vs_physics
"""

from __future__ import annotations

import argparse
import csv
import json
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
    STALL_WINDOW_S,
    TIP_DEG,
    WHEEL_LOSS_S,
    PhysicalEventDetector,
)
from stereopath.envs.sim import SOLVER_ITERATIONS, Sim, wheel_targets
from stereopath.envs.terrain import Terrain, generate, vehicle_capability
from stereopath.envs.truth import vehicle_truth
from stereopath.vehicle import (
    REASON_NAMES,
    SLOPE_ENVELOPE_DEG,
    VehicleCapability,
    approach_angle_deg,
    heading_index,
    resample_to_rule_cell,
    traversable_by_heading,
)

CFG = StereoPathConfig()
CELL_M = CFG.terrain_cell_m
SIDE_M = 3.5  # patch side [m]
DRIVE_M = 2.4  # drive length through the centre [m]
SPEED_MPS = 0.3
PHYSICS_HZ = CFG.physics_hz
CLAIM_RADIUS_M = 0.3  # a physical failure agrees with the rule's when it lies this close to a failing cell
LANE_MAX_M = 0.5  # random lanes are drawn in +- this [m]
EDGE_KEEP_M = 0.35  # drive ends keep this far from the patch edge (footprint radius 0.29 m + margin)
ENV_MIN, ENV_MAX = min(SLOPE_ENVELOPE_DEG), max(SLOPE_ENVELOPE_DEG)
SLOPE_BAND = (ENV_MIN - 2.0, ENV_MAX + 2.0)  # slopes within 2 deg of where physics switches at some heading
FIXED: dict[str, list[float]] = {
    "x1d": [0.0, 45.0, 90.0, 135.0, 180.0],
    "plane_y": [0.0, 45.0, 90.0, 225.0, 270.0],
    "d4": [0.0, 22.5, 45.0],
    "none": [float(h) for h in range(0, 360, 45)],
}


def env_capability(cfg: StereoPathConfig = CFG) -> VehicleCapability:
    """The rule's limits the env's truth uses (``envs.terrain.vehicle_capability`` of the config)."""
    return vehicle_capability(cfg.ugv_climbable_slope_deg, cfg.ugv_climbable_step_m)


@dataclass
class Patch:
    family: str
    kind: str
    heights_m: np.ndarray  # (rows ~ y, cols ~ x), about SIDE_M square, the feature at the centre
    params: dict = field(default_factory=dict)
    boundary: str = ""  # "slope" / "step" / "clearance" / "approach" when a parameter lies near a switch
    symmetry: str = "none"  # a key of FIXED
    cell_m: float = CELL_M

    @property
    def side_m(self) -> float:
        return (self.heights_m.shape[0] - 1) * self.cell_m


def grid(side_m: float = SIDE_M, cell_m: float = CELL_M) -> tuple[np.ndarray, np.ndarray]:
    n = int(round(side_m / cell_m)) + 1
    c = -(n - 1) * cell_m / 2 + cell_m * np.arange(n)
    return np.meshgrid(c, c)


# --- patch sources ---------------------------------------------------------------------------------
def _in(value: float, lo: float, hi: float, name: str) -> str:
    return name if lo <= value <= hi else ""


SYNTHETIC_KINDS = ("ramp", "smooth_ramp", "cross_slope", "step", "ditch", "ridge", "rough", "mound")
STEP_SWITCH_M = (0.031, 0.041)  # measured: a 3.1 cm step down and a 4.1 cm step up stop the UGV (committed run)


def synthetic(rng: np.random.Generator, n: int) -> list[Patch]:
    """Features at the patch centre, their parameter across where physics switches; ``n`` split evenly
    over :data:`SYNTHETIC_KINDS`."""
    cap = env_capability()
    clear = cap.ground_clearance_m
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
            p = Patch("synthetic", k, h, {"slope_deg": a, "rise_m": rise}, "approach", "x1d")
        elif k == "smooth_ramp":  # a ramp whose ends are rounded (Gaussian, sigma 0.15 m), ~0.4 m rise,
            # its heights scaled so that its steepest slope is the one drawn
            a = float(rng.uniform(*SLOPE_BAND))
            p = Patch("synthetic", k, smooth_ramp(a, X), {"slope_deg": a}, "slope", "x1d")
        elif k == "cross_slope":  # a plane rising along y
            a = float(rng.uniform(*SLOPE_BAND))
            p = Patch("synthetic", k, Y * math.tan(math.radians(a)), {"slope_deg": a}, "slope", "plane_y")
        elif k == "step":
            s = float(rng.uniform(STEP_SWITCH_M[0] - 0.01, STEP_SWITCH_M[1] + 0.01))
            h = np.where(U >= 0.0, s, 0.0)
            p = Patch("synthetic", k, h, {"step_m": s}, "step", "x1d")
        elif k == "ditch":  # a trench narrower than the UGV is long, its depth near the clearance
            w = float(rng.uniform(0.1, 0.35))
            d = float(rng.uniform(clear - 0.01, clear + 0.01))
            h = np.where(np.abs(U) <= w / 2, -d, 0.0)
            p = Patch("synthetic", k, h, {"width_m": w, "depth_m": d}, "clearance", "x1d")
        elif k == "ridge":  # a triangular ridge (sides 15-40 deg) whose crest is near the clearance
            hr = float(rng.uniform(clear - 0.03, clear + 0.01))
            side = float(rng.uniform(15.0, 40.0))
            h = np.clip(hr - np.abs(U) * math.tan(math.radians(side)), 0.0, None)
            p = Patch("synthetic", k, h, {"height_m": hr, "side_deg": side},
                      _in(hr, clear - 0.01, clear + 0.01, "clearance"), "x1d")
        elif k == "rough":  # smoothed noise over a 1.1 m disc, its largest step 1-5 cm
            noise = cv2.GaussianBlur(rng.standard_normal(X.shape), (0, 0), 1.0)
            band = np.clip((1.1 - np.hypot(X, Y)) / 0.2, 0, 1)
            target = float(rng.uniform(0.01, 0.05))
            h = noise * band
            s = max(float(np.max(np.abs(np.diff(h, axis=0)))), float(np.max(np.abs(np.diff(h, axis=1)))))
            h *= target / s
            p = Patch("synthetic", k, h, {"max_step_m": target}, _in(target, 0.021, 0.051, "step"), "none")
        else:  # mound: a truncated cone (0.2-0.3 m high) with rounded foot and top (Gaussian, sigma 0.12 m):
            # the flank's steepest slope (measured after rounding) across the envelope
            a = float(rng.uniform(*SLOPE_BAND))
            height = float(rng.uniform(0.2, 0.3))
            radius = 0.3 + height / math.tan(math.radians(a))
            h = np.clip((radius - np.hypot(X, Y)) * math.tan(math.radians(a)), 0.0, height)
            h = _steepest_at(cv2.GaussianBlur(h, (0, 0), sigmaX=0.12 / CELL_M, borderType=cv2.BORDER_REPLICATE), a)
            p = Patch("synthetic", k, h, {"slope_deg": a, "height_m": float(np.ptp(h))}, "slope", "d4")
        out.append(p)
    return out


def smooth_ramp(slope_deg: float, X: np.ndarray, cell_m: float = CELL_M) -> np.ndarray:
    """A 0.4 m ramp rising along x, its ends rounded (Gaussian, sigma 0.15 m), steepest at ``slope_deg``."""
    run = 0.4 / math.tan(math.radians(slope_deg))
    h = np.clip((X + run / 2) * math.tan(math.radians(slope_deg)), 0, 0.4)
    return _steepest_at(cv2.GaussianBlur(h, (0, 0), sigmaX=0.15 / cell_m, borderType=cv2.BORDER_REPLICATE),
                        slope_deg, cell_m)


def _window(h: np.ndarray, rng: np.random.Generator, n: int, center_rc: tuple[int, int] | None = None) -> np.ndarray:
    """An ``n`` x ``n`` window of ``h`` (around ``center_rc`` if given, inside ``h``), randomly transposed/flipped."""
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


def _steepest_at(h: np.ndarray, slope_deg: float, cell_m: float = CELL_M) -> np.ndarray:
    """``h`` scaled so that its steepest central-difference slope is ``slope_deg``."""
    return h * (math.tan(math.radians(slope_deg)) / math.tan(math.radians(float(np.max(_slope_deg(h, cell_m))))))


def _slope_deg(h: np.ndarray, cell_m: float = CELL_M) -> np.ndarray:
    gy, gx = np.gradient(h, cell_m)
    return np.degrees(np.arctan(np.hypot(gx, gy)))


def windows_of(heights: np.ndarray, cell_m: float, family: str, rng: np.random.Generator, n: int) -> list[Patch]:
    """``n`` SIDE_M windows of one height grid; every second one centred on a cell whose slope lies in
    :data:`SLOPE_BAND` (a boundary patch) when the grid has one, else anywhere."""
    sl = _slope_deg(heights, cell_m)
    m = int(round(SIDE_M / cell_m)) + 1
    half = m // 2 + 2
    inner = np.zeros(sl.shape, bool)
    inner[half:-half, half:-half] = True
    near = np.argwhere(inner & (sl >= SLOPE_BAND[0]) & (sl <= SLOPE_BAND[1]))
    out: list[Patch] = []
    for j in range(n):
        if j % 2 == 0 and len(near):
            rc = near[rng.integers(len(near))]
            w = _window(heights, rng, m, (int(rc[0]), int(rc[1])))
            out.append(Patch(family, "near_slope", w, {"relief_m": float(np.ptp(w)), "cell_m": cell_m,
                                                       "centre_slope_deg": float(sl[rc[0], rc[1]])}, "slope",
                             cell_m=cell_m))
        else:
            w = _window(heights, rng, m)
            out.append(Patch(family, "window", w, {"relief_m": float(np.ptp(w)), "cell_m": cell_m}, cell_m=cell_m))
    return out


def _scene_windows(cfg: StereoPathConfig, family: str, rng: np.random.Generator, n: int) -> list[Patch]:
    """Windows of the env's generated scenes (boxes left out: they are geometric, not the rule's), 4 a scene."""
    out: list[Patch] = []
    while len(out) < n:
        t = generate(cfg, rng, 0.29)
        out += windows_of(t.heights_m, t.cell_size_m, family, rng, min(4, n - len(out)))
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


def _dem_cfg(path: str | Path | None = None, **kw: object) -> StereoPathConfig:
    p = path or external_dem()
    if p is None:
        raise FileNotFoundError("the DEM (shared/external/dem/hydrosheds_dem.npy) is missing; set STEREOPATH_EXTERNAL")
    return replace(CFG, terrain="dem", dem_path=str(p), n_blocks=(0, 0), n_walls=(0, 0), **kw)


def dem(rng: np.random.Generator, n: int) -> list[Patch]:
    return _scene_windows(_dem_cfg(), "dem", rng, n)


HEIGHTMAP_CELLS_M = (0.10, 0.125, 0.15, 0.20, 0.25)


def heightmap(rng: np.random.Generator, n: int) -> list[Patch]:
    """Windows of dem scenes generated at a coarse cell drawn from :data:`HEIGHTMAP_CELLS_M` (a user's
    heightmap at 0.10-0.25 m), refined as the env refines a user's coarse heightmap (``envs.terrain.
    from_heightmap``: bilinear to at most 0.0625 m, truth and PyBullet on the refined grid), 4 a scene."""
    out: list[Patch] = []
    while len(out) < n:
        cell = float(HEIGHTMAP_CELLS_M[int(rng.integers(len(HEIGHTMAP_CELLS_M)))])
        t = generate(_dem_cfg(terrain_cell_m=cell), rng, 0.29)
        for p in windows_of(t.heights_m, cell, "heightmap", rng, min(4, n - len(out))):
            p.heights_m, p.cell_m, _ = resample_to_rule_cell(p.heights_m, cell)  # as the env loads a user map
            out.append(p)
    return out


FAMILIES: dict[str, Callable[[np.random.Generator, int], list[Patch]]] = {
    "synthetic": synthetic, "blobs": blobs, "natural": natural, "dem": dem, "heightmap": heightmap}


def file_patches(rng: np.random.Generator, n: int, heightmap_path: str | None, cell_m: float | None,
                 dem_path: str | None) -> list[Patch]:
    """Windows of any terrain: a heightmap file at ``cell_m`` (the env's loader: .npy, .npz, GeoTIFF/PNG),
    or scenes of the dem family cut from ``dem_path``."""
    if dem_path is not None:
        return _scene_windows(_dem_cfg(dem_path), "file", rng, n)
    from stereopath.envs.terrain_dem import load_elevation

    if cell_m is None:
        raise ValueError("--heightmap needs --heightmap-cell-m (the map's sample spacing [m])")
    h = load_elevation(heightmap_path, "heightmap")
    return windows_of(np.asarray(h, float) - float(np.median(h)), float(cell_m), "file", rng, n)


# --- drives --------------------------------------------------------------------------------------------
def drive_line(heading_deg: float, lane_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(start, end, unit direction) of a drive through the patch centre, ``lane_m`` to its left."""
    t = math.radians(heading_deg)
    d = np.array([math.cos(t), math.sin(t)])
    nrm = np.array([-d[1], d[0]])
    return -0.5 * DRIVE_M * d + lane_m * nrm, 0.5 * DRIVE_M * d + lane_m * nrm, d


def lane_inside(patch: Patch, heading_deg: float, lane_m: float) -> bool:
    """Both ends of the drive keep :data:`EDGE_KEEP_M` from the patch's edge."""
    a, b, _ = drive_line(heading_deg, lane_m)
    lim = patch.side_m / 2 - EDGE_KEEP_M
    return bool(np.all(np.abs(a) <= lim) and np.all(np.abs(b) <= lim))


def drives_of(patch: Patch, rng: np.random.Generator, n_random: int) -> list[tuple[float, float, str]]:
    """(heading [deg], lane [m], "fixed" | "random"): the symmetry class's headings on the centre lane, then
    ``max(n_random, their count)`` drawn at random (rejection-sampled until their lane is inside); none at
    random when ``n_random`` is 0 (the CI test's clear-cut patches)."""
    fixed = [(h, 0.0, "fixed") for h in FIXED[patch.symmetry]]
    rand: list[tuple[float, float, str]] = []
    while n_random > 0 and len(rand) < max(n_random, len(fixed)):
        h, o = float(rng.uniform(0.0, 360.0)), float(rng.uniform(-LANE_MAX_M, LANE_MAX_M))
        if lane_inside(patch, h, o):
            rand.append((h, o, "random"))
    return fixed + rand


def path_points(heading_deg: float, lane_m: float, cell_m: float) -> np.ndarray:
    """(k, 2) world points [m] the centre passes on a drive, a quarter cell apart."""
    a, b, _ = drive_line(heading_deg, lane_m)
    s = np.linspace(0.0, 1.0, int(math.ceil(DRIVE_M / (0.25 * cell_m))) + 1)[:, None]
    return a + s * (b - a)


def to_cells(patch: Patch, xy: np.ndarray) -> np.ndarray:
    n = patch.heights_m.shape[0]
    return np.rint((xy[:, ::-1] + patch.side_m / 2) / patch.cell_m).astype(int).clip(0, n - 1)


def rule_on_drive(patch: Patch, heading_deg: float, lane_m: float, cap: VehicleCapability,
                  ok16: np.ndarray | None = None, trace: np.ndarray | None = None) -> dict:
    """The rule at the drive's own heading on its cells (the line's and the driven trace's: a UGV that
    slid off its line is judged where it went): pass?, the failing cells' places and reasons; and the
    env's truth (nearest of its 16 headings, ``ok16`` from :func:`vehicle_truth`) on the same cells."""
    ok_bits, reasons = traversable_by_heading(patch.heights_m, patch.cell_m, cap,
                                              headings_rad=[math.radians(heading_deg)])
    pts = path_points(heading_deg, lane_m, patch.cell_m)
    if trace is not None and len(trace):
        pts = np.concatenate([pts, np.asarray(trace, float)])
    rc = np.unique(to_cells(patch, pts), axis=0)
    bad = (ok_bits[rc[:, 0], rc[:, 1]] & 1) == 0
    n = patch.heights_m.shape[0]
    fail_xy = (rc[bad][:, ::-1] * patch.cell_m - (n - 1) * patch.cell_m / 2).astype(float)
    r = int(np.bitwise_or.reduce(reasons[rc[bad, 0], rc[bad, 1]])) if bad.any() else 0
    out = {"rule": not bool(bad.any()), "rule_fail_xy": fail_xy,
           "rule_reasons": "+".join(v for b_, v in REASON_NAMES.items() if r & b_)}
    if ok16 is not None:
        k = heading_index(math.radians(heading_deg), 16)
        out["truth16"] = bool(np.all((ok16[rc[:, 0], rc[:, 1]] >> np.uint32(k)) & 1))
    return out


def _terrain_of(h: np.ndarray, cell_m: float = CELL_M) -> Terrain:
    side = (h.shape[0] - 1) * cell_m
    return Terrain(np.asarray(h, float), np.zeros(h.shape, np.uint8), cell_m, (-side / 2, -side / 2),
                   (0.0, 0.0), 0.0, (side, side), 0.01, np.full((4, 4, 3), 128, np.uint8))


FAILS = EVENT_KINDS
#: steps back from an event's firing to where its condition began (the place a failure is judged at)
ONSET_STEPS = {"tip": 0, "wheel_loss": round(WHEEL_LOSS_S * PHYSICS_HZ),
               "body_contact": round(BODY_CONTACT_S * PHYSICS_HZ), "stall": round(STALL_WINDOW_S * PHYSICS_HZ)}
TRACE_EVERY = 8  # the driven trace keeps every 8th physics step (~1 cm at 0.3 m/s)


def drive(sim: Sim, terrain: Terrain, heading_deg: float, lane_m: float = 0.0) -> dict:
    """Drive the UGV along one line through ``terrain``'s centre; the measured verdict, its cause, the
    centre's place where the failing condition began (``fail_xy``, None when it passed) and the driven
    trace (``trace``, (k, 2) [m]).

    The env's detector (:class:`~stereopath.envs.physical_events.PhysicalEventDetector`) is fed every
    physics step with the progress along the line as its stall coordinate; the drive stops at its first
    event (the cause: the first of tip, wheel loss, body contact, stall entered at that step). Not reaching
    the end within 3x the nominal time is a stall too (this benchmark's own rule)."""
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
    res: dict = {k: False for k in FAILS} | {"max_tilt_deg": 0.0, "fail_xy": None}
    xys: list[np.ndarray] = [sim.ugv_pose()[:2].copy()]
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
        xys.append(pose[:2].copy())
        res["max_tilt_deg"] = det.max_tilt_deg
        cause = next((k for k in ("tip", "wheel_loss", "body_contact", "stall") if k in new), None)
        if cause is not None:
            res[cause] = True
            res["fail_xy"] = xys[max(0, len(xys) - 1 - ONSET_STEPS[cause])]
            break
    if not reached and not any(res[k] for k in FAILS):
        res["stall"], res["fail_xy"] = True, xys[-1]
    res["pass"] = reached and not any(res[k] for k in FAILS)
    res["time_s"] = t
    res["trace"] = np.array(xys[::TRACE_EVERY] + [xys[-1]])
    return res


def verdict(rule: dict, phys: dict) -> str:
    """``"pass"`` (both pass), ``"fail"`` (both fail, the physical failure within CLAIM_RADIUS_M of a cell
    the rule fails), ``"fail_elsewhere"``, ``"false_alarm"`` (rule fails, physics passes) or ``"miss"``."""
    if phys["pass"]:
        return "pass" if rule["rule"] else "false_alarm"
    if rule["rule"]:
        return "miss"
    d = np.hypot(*(rule["rule_fail_xy"] - np.asarray(phys["fail_xy"])[None, :]).T)
    return "fail" if float(d.min()) <= CLAIM_RADIUS_M else "fail_elsewhere"


def sample(families: list[str], per_kind: int, windows: int, seed: int, extra: dict | None = None) -> list[Patch]:
    """``per_kind`` synthetic patches of each kind and ``windows`` of each scene family, from one generator
    (``extra``: ``heightmap_path`` / ``cell_m`` / ``dem_path`` for ``file`` windows)."""
    rng = np.random.default_rng(seed)
    patches: list[Patch] = []
    for f in families:
        if f == "file":
            e = extra or {}
            patches += file_patches(rng, windows, e.get("heightmap_path"), e.get("cell_m"), e.get("dem_path"))
            continue
        if f not in FAMILIES:
            raise ValueError(f"unknown family {f!r}; have {sorted(FAMILIES) + ['file']}")
        n = per_kind * len(SYNTHETIC_KINDS) if f == "synthetic" else windows
        patches += FAMILIES[f](rng, n)
    return patches


def run(patches: list[Patch], n_random: int = 8, seed: int = 0, cfg: StereoPathConfig = CFG,
        progress: Callable[[int, int], None] | None = None, traces: list | None = None) -> list[dict]:
    """One row per drive: the patch, the drive, the rule's and physics' verdicts and their agreement. The
    random drives draw from their own generator (``seed``), independent of the rule; ``traces`` (a list)
    receives each drive's driven trace."""
    cap = env_capability(cfg)
    rng = np.random.default_rng([seed, 1])
    sim = Sim(PHYSICS_HZ)
    rows = []
    traces = [] if traces is None else traces
    try:
        for i, p in enumerate(patches):
            ok16 = vehicle_truth(p.heights_m, p.cell_m, cap).heading_ok
            terrain = _terrain_of(p.heights_m, p.cell_m)
            for h, o, how in drives_of(p, rng, n_random):
                phys = drive(sim, terrain, h, o)
                rule = rule_on_drive(p, h, o, cap, ok16, phys["trace"])
                traces.append(phys["trace"])
                rows.append({
                    "patch": i, "family": p.family, "kind": p.kind, "boundary": p.boundary, "cell_m": p.cell_m,
                    "params": ";".join(f"{k}={v:.4g}" for k, v in p.params.items()),
                    "heading_deg": round(h, 3), "lane_m": round(o, 4), "drive": how,
                    "rule": rule["rule"], "truth16": rule["truth16"], "rule_reasons": rule["rule_reasons"],
                    "physics": phys["pass"], "physics_fail": "+".join(k for k in FAILS if phys[k]),
                    "fail_x_m": "" if phys["fail_xy"] is None else round(float(phys["fail_xy"][0]), 3),
                    "fail_y_m": "" if phys["fail_xy"] is None else round(float(phys["fail_xy"][1]), 3),
                    "max_tilt_deg": round(phys["max_tilt_deg"], 2), "verdict": verdict(rule, phys),
                })
            if progress is not None:
                progress(i + 1, len(patches))
    finally:
        sim.close()
    return rows


def confusion(rows: list[dict]) -> dict:
    """The per-drive confusion matrix and the two agreements (of the physically passing and failing drives)."""
    v = [r["verdict"] for r in rows]
    n_pass = sum(bool(r["physics"]) for r in rows)
    n_fail = len(rows) - n_pass
    return {"n": len(rows), "physics_pass": n_pass, "physics_fail": n_fail,
            "both_pass": v.count("pass"), "false_alarm": v.count("false_alarm"), "both_fail": v.count("fail"),
            "fail_elsewhere": v.count("fail_elsewhere"), "miss": v.count("miss"),
            "agree_pass": v.count("pass") / n_pass if n_pass else math.nan,
            "agree_fail": v.count("fail") / n_fail if n_fail else math.nan}


def _line(name: str, g: dict) -> str:
    return (f"{name:26s} drives {g['n']:5d} | physics passes {g['physics_pass']:5d}: rule passes {g['both_pass']:5d} "
            f"({g['agree_pass']:.3f}), fails {g['false_alarm']:4d} | physics fails {g['physics_fail']:5d}: rule fails "
            f"there {g['both_fail']:5d} ({g['agree_fail']:.3f}), elsewhere {g['fail_elsewhere']:3d}, passes "
            f"{g['miss']:3d}")


def summary(rows: list[dict], wall_s: float) -> list[str]:
    cap = env_capability()
    n_patches = len({r["patch"] for r in rows})
    boundary = [r for r in rows if r["boundary"]]
    lines = [
        f"drives {len(rows)} on {n_patches} patches ({sum(r['drive'] == 'random' for r in rows)} with heading and "
        f"lane drawn at random), {len(boundary)} on {len({r['patch'] for r in boundary})} boundary patches; "
        f"wall {wall_s:.0f} s",
        f"rule: stereopath.vehicle.traversable_by_heading at the drive's own heading on the cells its centre "
        f"crosses; climbable slope {cap.climbable_slope_deg} deg (the measured envelope: "
        f"{', '.join(f'{v:g}' for v in SLOPE_ENVELOPE_DEG)} deg at 0, 22.5, ..., 180 deg from uphill), "
        f"step {cap.climbable_step_m} m, clearance {cap.ground_clearance_m:.3f} m; a failure agrees within "
        f"{CLAIM_RADIUS_M} m of a failing cell",
        f"physics: {SPEED_MPS} m/s, {PHYSICS_HZ} Hz, numSolverIterations {SOLVER_ITERATIONS}; fail = stall, tip > "
        f"{TIP_DEG:g} deg, wheel contact lost {WHEEL_LOSS_S} s, body contact {BODY_CONTACT_S} s",
        "",
        _line("ALL", confusion(rows)),
        _line("random drives", confusion([r for r in rows if r["drive"] == "random"])),
        _line("boundary patches", confusion(boundary)),
    ]
    t16 = [dict(r, verdict=("pass" if r["physics"] and r["truth16"] else "false_alarm" if r["physics"]
                            else "miss" if r["truth16"] else r["verdict"])) for r in rows]
    lines.append(_line("env truth (16 headings)", confusion(t16)))
    lines.append("")
    for f in sorted({r["family"] for r in rows}):
        lines.append(_line(f"family {f}", confusion([r for r in rows if r["family"] == f])))
    for b in sorted({r["boundary"] for r in rows}):
        lines.append(_line(f"boundary {b or '-'}", confusion([r for r in rows if r["boundary"] == b])))
    for k in sorted({r["kind"] for r in rows}):
        lines.append(_line(f"kind {k}", confusion([r for r in rows if r["kind"] == k])))
    lines.append("")
    bad = [r for r in rows if r["verdict"] not in ("pass", "fail")]
    lines.append(f"disagreements ({len(bad)}):")
    for r in bad:
        lines.append(f"  #{r['patch']} {r['family']}/{r['kind']} {r['params']} heading {r['heading_deg']:g} lane "
                     f"{r['lane_m']:+.2f}: {r['verdict']} (rule {r['rule_reasons'] or 'pass'}; physics "
                     f"{r['physics_fail'] or 'pass'} at ({r['fail_x_m']}, {r['fail_y_m']}))")
    return lines


def read_rows(path: Path) -> list[dict]:
    """``drives.csv`` back into rows (booleans typed as :func:`run` makes them)."""
    rows = []
    with open(path, newline="") as f:
        for r in csv.DictReader(f):
            for k in ("rule", "truth16", "physics"):
                r[k] = r[k] == "True"
            r["patch"] = int(r["patch"])
            r["heading_deg"], r["lane_m"] = float(r["heading_deg"]), float(r["lane_m"])
            rows.append(r)
    return rows


def save_patches(patches: list[Patch], path: Path) -> None:
    """The patches of a run (heights and metadata), so that :func:`rescore` can judge its drives again."""
    meta = [{"family": p.family, "kind": p.kind, "params": p.params, "boundary": p.boundary, "symmetry": p.symmetry,
             "cell_m": p.cell_m} for p in patches]
    np.savez_compressed(path, meta=np.array(json.dumps(meta)), **{f"h{i}": p.heights_m for i, p in enumerate(patches)})


def load_patches(path: Path) -> list[Patch]:
    with np.load(path) as z:
        meta = json.loads(str(z["meta"]))
        return [Patch(m["family"], m["kind"], z[f"h{i}"], m["params"], m["boundary"], m["symmetry"], m["cell_m"])
                for i, m in enumerate(meta)]


def rescore(rows: list[dict], patches: list[Patch], cfg: StereoPathConfig = CFG,
            traces: list[np.ndarray] | None = None, truth16: bool = True) -> list[dict]:
    """The rule's verdicts of a run's drives again, on its saved patches and physics (a changed rule is judged
    without driving again; the physics columns are kept; ``truth16=False`` skips the env truth's column)."""
    cap = env_capability(cfg)
    out = []
    ok16: dict[int, np.ndarray | None] = {}
    for j, r in enumerate(rows):
        p = patches[r["patch"]]
        if r["patch"] not in ok16:
            ok16[r["patch"]] = vehicle_truth(p.heights_m, p.cell_m, cap).heading_ok if truth16 else None
        rule = rule_on_drive(p, r["heading_deg"], r["lane_m"], cap, ok16[r["patch"]],
                             None if traces is None else traces[j])
        fail = None if r["physics"] else np.array([float(r["fail_x_m"]), float(r["fail_y_m"])])
        out.append(dict(r, rule=rule["rule"], truth16=rule.get("truth16", r["truth16"]),
                        rule_reasons=rule["rule_reasons"],
                        verdict=verdict(rule, {"pass": r["physics"], "fail_xy": fail})))
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--per-kind", type=int, default=12, help="synthetic patches per kind (8 kinds)")
    ap.add_argument("--windows", type=int, default=16, help="windows per scene family")
    ap.add_argument("--random", type=int, default=8, help="random drives per patch (at least the fixed ones)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--families", default="synthetic,blobs,natural,dem,heightmap")
    ap.add_argument("--heightmap", default=None, help="windows of this heightmap file too (needs --heightmap-cell-m)")
    ap.add_argument("--heightmap-cell-m", type=float, default=None)
    ap.add_argument("--dem", default=None, help="windows of dem-family scenes cut from this DEM file too")
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--rescore", type=Path, default=None,
                    help="judge the drives of an earlier run's folder (drives.csv, patches.npz) with the rule as it "
                         "is now, without driving again; prints the summary (development aid)")
    a = ap.parse_args(argv)
    if a.rescore is not None:
        tr = a.rescore / "traces.npz"
        traces = None
        if tr.exists():
            with np.load(tr) as z:
                traces = [z[f"t{i}"] for i in range(len(z.files))]
        rows = rescore(read_rows(a.rescore / "drives.csv"), load_patches(a.rescore / "patches.npz"), traces=traces)
        print("\n".join(summary(rows, 0.0)))
        return 0
    fams = [f.strip() for f in a.families.split(",") if f.strip()]
    if a.heightmap or a.dem:
        fams.append("file")
    t0 = time.perf_counter()
    patches = sample(fams, a.per_kind, a.windows, a.seed,
                     {"heightmap_path": a.heightmap, "cell_m": a.heightmap_cell_m, "dem_path": a.dem})
    traces: list[np.ndarray] = []
    rows = run(patches, a.random, a.seed,
               progress=lambda i, n: print(f"patch {i}/{n}", file=sys.stderr, flush=True), traces=traces)
    lines = summary(rows, time.perf_counter() - t0)
    print("\n".join(lines))
    if a.out is not None:
        a.out.mkdir(parents=True, exist_ok=True)
        save_patches(patches, a.out / "patches.npz")
        np.savez_compressed(a.out / "traces.npz", **{f"t{i}": t_.astype(np.float32) for i, t_ in enumerate(traces)})
        with open(a.out / "drives.csv", "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
        cmd = "python benchmarks/truth_vs_physics.py " + " ".join(argv if argv is not None else sys.argv[1:])
        (a.out / "summary.md").write_text("# Heading-aware truth vs PyBullet, drive by drive\n\n```\n" + cmd
                                          + "\n```\n\n```\n" + "\n".join(lines) + "\n```\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
