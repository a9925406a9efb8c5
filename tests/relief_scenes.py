"""Natural-relief scenes for perception tests and ``benchmarks/perception_relief.py`` (evaluation only).

Scenes are StereoPath-v0 episodes with a user ``heightmap``: windows of the shipped DEM
(``shared/external/dem/hydrosheds_dem.npy``, ~90 m cells) resampled bilinearly to the arena's
0.0625 m cells and rescaled to a relief span (min 0 m), and tilted planes (ramps). Scoring reads
the env's ground truth (``Terrain.kind`` and the true surface): tests and evaluation only.

Found like ``tests/real_ground.py`` finds external data: ``../shared/external`` from the project
root, one level deeper for a worktree, or ``$STEREOPATH_EXTERNAL``.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

_ROOT = Path(__file__).resolve().parents[1]
_DEM_REL = "shared/external/dem/hydrosheds_dem.npy"
CELL_M = 0.0625
SIDE = 161  # (161 - 1) * 0.0625 = 10 m, the default arena


def dem_path() -> Path | None:
    env = os.environ.get("STEREOPATH_EXTERNAL")
    cands = [Path(env) / "dem" / "hydrosheds_dem.npy"] if env else []
    cands += [d / _DEM_REL for d in (_ROOT.parent, _ROOT.parent.parent)]
    return next((p for p in cands if p.is_file()), None)


def dem_window(seed: int, relief_m: tuple[float, float] = (0.25, 1.0), window_cells: tuple[int, int] = (12, 40)
               ) -> np.ndarray:
    """A (161, 161) heightmap [m]: a random DEM window, bilinear to the grid, relief span drawn from ``relief_m``."""
    path = dem_path()
    if path is None:
        raise FileNotFoundError(f"the DEM ({_DEM_REL}) is not found; set STEREOPATH_EXTERNAL")
    dem = np.load(path).astype(np.float64)
    rng = np.random.default_rng(seed)
    n = int(rng.integers(window_cells[0], window_cells[1] + 1))
    r0 = int(rng.integers(0, dem.shape[0] - n))
    c0 = int(rng.integers(0, dem.shape[1] - n))
    win = dem[r0:r0 + n + 1, c0:c0 + n + 1]
    h = cv2.resize(win, (SIDE, SIDE), interpolation=cv2.INTER_LINEAR)
    h = np.rot90(h, int(rng.integers(4)))
    span = float(h.max() - h.min())
    relief = float(rng.uniform(*relief_m))
    return np.ascontiguousarray((h - h.min()) / max(span, 1e-9) * relief)


def ramp(slope_deg: float, azimuth_deg: float = 30.0) -> np.ndarray:
    """A tilted plane through z = 0 at the arena's centre [m]."""
    ax = np.linspace(-5.0, 5.0, SIDE)
    xs, ys = np.meshgrid(ax, ax)
    a = math.radians(azimuth_deg)
    return math.tan(math.radians(slope_deg)) * (math.cos(a) * xs + math.sin(a) * ys)


def true_surface(terrain: Any, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    pts = np.stack([xs.ravel(), ys.ravel()], axis=1)
    h = terrain.height_at(pts).reshape(xs.shape)
    for b in terrain.boxes:
        c, s = math.cos(b.yaw_rad), math.sin(b.yaw_rad)
        dx, dy = xs - b.center_xy_m[0], ys - b.center_xy_m[1]
        inside = (np.abs(c * dx + s * dy) <= b.size_xy_m[0] / 2) & (np.abs(-s * dx + c * dy) <= b.size_xy_m[1] / 2)
        ground = float(terrain.height_at(np.array([b.center_xy_m]))[0])
        h[inside] = ground + b.height_m - 0.01
    return h


@dataclass
class Score:
    name: str
    recall: float
    precision: float
    height_median_m: float
    true_obstacle_share: float
    start_error_m: float  # nan when no start was found
    start_ground_error_m: float  # perceived minus true ground height under the UGV [m]
    noise_m: float  # the traversability map's noise estimate [m]
    flags: tuple[str, ...]
    tp: int
    fn: int
    fp: int


def truth_maps(gt: Any, xs: np.ndarray, ys: np.ndarray, climbable_slope_deg: float, climbable_step_m: float
               ) -> dict[str, np.ndarray]:
    """The truths an obstacle grid is scored against, as bool obstacle masks at the cells (xs, ys):

    ``vehicle``: ``Terrain.kind``'s failing cells (the heading-aware C-space map of the UGV's centre, failing at
    some heading; boxes: their footprint) and the ground they cut off from the main ground
    (``envs.truth.reachable_ground``: the vehicle grid marks what its UGV cannot reach);
    ``shape``: the former geometric map (``Terrain.kind_shape``; recomputed from the true heights by
    ``envs.truth.shape_kind_map`` where a family leaves it None, the boxes added);
    ``vehicle_box``: ``vehicle`` plus the cells where the same rule on the true surface WITH the boxes
    fails (the box's own C-space: the body would touch it; the truth scores that as a contact instead).
    """
    from stereopath.envs.truth import reachable_ground, shape_kind_map
    from stereopath.vehicle import VehicleCapability, traversable

    pts = np.stack([xs.ravel(), ys.ravel()], axis=1)
    shape_map = gt.kind_shape
    if shape_map is None:
        shape_map = shape_kind_map(gt.heights_m, gt.cell_size_m, climbable_slope_deg, climbable_step_m)
        shape_map[gt.kind == 3] = 3
    rc = gt.world_to_cell(pts)
    rows, cols = shape_map.shape
    inside = (rc[:, 0] >= 0) & (rc[:, 0] < rows) & (rc[:, 1] >= 0) & (rc[:, 1] < cols)
    shape = np.ones(len(pts), bool)
    shape[inside] = shape_map[rc[inside, 0], rc[inside, 1]] != 0
    # the truth's obstacles as the vehicle grid is built: failing cells and the ground cut off by them (the
    # grid marks what its UGV cannot reach; the heading-aware truth keeps that ground as ground); beyond the
    # grid, obstacle (the arena's edge)
    vehicle = np.ones(len(pts), bool)
    vehicle[inside] = ~reachable_ground(gt.kind)[rc[inside, 0], rc[inside, 1]]
    vehicle = vehicle.reshape(xs.shape)
    cap = VehicleCapability(climbable_slope_deg=float(climbable_slope_deg), climbable_step_m=float(climbable_step_m))
    cell = float(xs[0, 1] - xs[0, 0]) if xs.shape[1] > 1 else gt.cell_size_m
    ok, _ = traversable(true_surface(gt, xs, ys), cell, cap)
    return {"vehicle": vehicle, "shape": shape.reshape(xs.shape), "vehicle_box": vehicle | ~ok}


def score(name: str, scene: Any, gt: Any, grid: str = "obstacles", truth_mask: np.ndarray | None = None) -> Score:
    """Obstacle recall / precision (pooled over the arena) and height median error against the truth.

    ``grid``: the scene's grid scored (``"obstacles"``: the geometric grid, ``"vehicle_obstacles"``: the
    C-space grid); ``truth_mask``: the truth's obstacle cells (default ``Terrain.kind != 0``)."""
    xs, ys = scene.grid.centres_m()
    kind = gt.kind_at(np.stack([xs.ravel(), ys.ravel()], axis=1)).reshape(xs.shape)
    surface = true_surface(gt, xs, ys)
    pose = np.asarray(gt.ugv_pose, float)
    truth = kind != 0 if truth_mask is None else np.asarray(truth_mask, bool)
    obs = np.asarray(getattr(scene, grid), bool)
    tp, fn, fp = int((obs & truth).sum()), int((~obs & truth).sum()), int((obs & ~truth).sum())
    not_ugv = np.hypot(xs - pose[0], ys - pose[1]) > 0.35
    use = scene.valid & not_ugv
    err = float(np.median(np.abs(scene.height_m - surface)[use])) if use.any() else float("nan")
    s = scene.start
    if s is not None:
        start_err = math.hypot(s.x_m - pose[0], s.y_m - pose[1])
        gz = float(gt.height_at(np.array([[pose[0], pose[1]]]))[0])
        ground_err = s.ground_z_m - gz
    else:
        start_err = ground_err = float("nan")
    noise = scene.traversability.noise_m if scene.traversability is not None else float("nan")
    return Score(name, tp / max(tp + fn, 1) if tp + fn else 1.0, tp / max(tp + fp, 1) if tp + fp else 1.0, err,
                 float(truth.mean()), start_err, ground_err, float(noise), tuple(scene.reliability.flags), tp, fn, fp)


def run_scene(name: str, seed: int, perceive_fn: Any = None, **env_kwargs: Any) -> tuple[Score, Any, Any]:
    """Reset StereoPath-v0 with ``env_kwargs`` at ``seed``, perceive, score. Returns (score, scene, truth)."""
    import gymnasium as gym

    import stereopath.envs  # noqa: F401  (registers the env)
    from stereopath.perception import PerceptionConfig, perceive

    fn = perceive if perceive_fn is None else perceive_fn
    env = gym.make("StereoPath-v0", **env_kwargs)
    try:
        obs, info = env.reset(seed=seed)
        scene = fn(obs["left"], obs["right"], info["calibration"], PerceptionConfig.from_ugv_info(info["ugv"]))
        gt = env.unwrapped.ground_truth()
    finally:
        env.close()
    return score(name, scene, gt), scene, gt


def heightmap_kwargs(hm: np.ndarray) -> dict[str, Any]:
    return {"heightmap": hm, "heightmap_cell_m": CELL_M}
