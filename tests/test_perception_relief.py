"""Perception on natural relief (issue 13, item 5), fixed seeds, against the env's ground truth.

Scenes (``tests/relief_scenes.py``): windows of the shipped DEM (relief 0.25-1.0 m over the 10 m
arena), a 4 deg ramp with a correct baseline, a flat ground seen through a 5 cm baseline error, and
cones with 22 deg (an obstacle by slope alone: no step) and 12 deg (climbable) flanks. The truth is
``Terrain.kind`` and the true surface (tests only; perception never sees them).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("gymnasium")
pytest.importorskip("stereopath.envs.stereo_path_env")

import relief_scenes as rs  # noqa: E402

from stereopath.envs.config import StereoPathConfig  # noqa: E402
from stereopath.perception import PerceptionConfig, detect_start, perceive  # noqa: E402

DEM_WINDOWS = (0, 1, 2, 3)
# cone flanks relative to the UGV's capability (the config's ugv_climbable_slope_deg, 21 deg): well
# above it, and well below it
_LIMIT_DEG = StereoPathConfig().ugv_climbable_slope_deg
STEEP_DEG = _LIMIT_DEG + 7.0
GENTLE_DEG = _LIMIT_DEG - 9.0


def cones(slope_deg: float) -> np.ndarray:
    """Two truncated cones (0.5 m and 0.4 m high, flat tops of 0.3 m radius) on flat ground."""
    ax = np.linspace(-5.0, 5.0, rs.SIDE)
    xs, ys = np.meshgrid(ax, ax)
    h = np.zeros_like(xs)
    for cx, cy, top in ((-2.0, 1.5, 0.5), (2.0, -1.0, 0.4)):
        r = np.hypot(xs - cx, ys - cy)
        h = np.maximum(h, np.clip(top - math.tan(math.radians(slope_deg)) * (r - 0.3), 0.0, top))
    return h


def _run(name: str, seed: int, **kwargs):
    import gymnasium as gym

    env = gym.make("StereoPath-v0", **kwargs)
    try:
        obs, info = env.reset(seed=seed)
        cfg = PerceptionConfig.from_ugv_info(info["ugv"])
        scene = perceive(obs["left"], obs["right"], info["calibration"], cfg)
        gt = env.unwrapped.ground_truth()
    finally:
        env.close()
    return {"score": rs.score(name, scene, gt), "scene": scene, "gt": gt, "obs": obs, "info": info, "cfg": cfg}


@pytest.fixture(scope="module")
def scenes() -> dict:
    out = {}
    if rs.dem_path() is not None:
        for w in DEM_WINDOWS:
            out[f"dem{w}"] = _run(f"dem{w}", w, **rs.heightmap_kwargs(rs.dem_window(w)))
    out["ramp"] = _run("ramp", 3, **rs.heightmap_kwargs(rs.ramp(4.0)))
    out["baseline"] = _run("baseline", 3, **rs.heightmap_kwargs(np.zeros((rs.SIDE, rs.SIDE))), baseline_error_m=0.05)
    out["cones_steep"] = _run("cones_steep", 0, **rs.heightmap_kwargs(cones(STEEP_DEG)))
    out["cones_gentle"] = _run("cones_gentle", 0, **rs.heightmap_kwargs(cones(GENTLE_DEG)))
    if rs.dem_path() is not None:  # the same 22 deg cones on relief: no plane for an elevation filter
        out["dem_cones_steep"] = _run("dem_cones_steep", 0, **rs.heightmap_kwargs(rs.dem_window(0) + cones(STEEP_DEG)))
    return out


def _dem(scenes: dict) -> list[dict]:
    got = [scenes[k] for k in scenes if k.startswith("dem") and "cones" not in k]
    if not got:
        pytest.skip("the DEM (shared/external/dem/hydrosheds_dem.npy) is not found; set STEREOPATH_EXTERNAL")
    return got


def _true_noise(item: dict) -> float:
    """Robust std of the smoothed map's error against the true surface on measured ground cells."""
    sc, gt = item["scene"], item["gt"]
    xs, ys = sc.grid.centres_m()
    err = sc.traversability.relative_height_m + sc.ground_plane.height_at(xs, ys) - rs.true_surface(gt, xs, ys)
    pose = np.asarray(gt.ugv_pose, float)
    kind = gt.kind_at(np.stack([xs.ravel(), ys.ravel()], axis=1)).reshape(xs.shape)
    use = sc.measured & np.isfinite(err) & (np.hypot(xs - pose[0], ys - pose[1]) > 0.4) & (kind == 0)
    e = err[use]
    return 1.4826 * float(np.median(np.abs(e - np.median(e))))


def test_noise_estimate_is_not_inflated_by_relief(scenes: dict) -> None:
    for item in [*_dem(scenes), scenes["ramp"]]:
        est, true = item["score"].noise_m, _true_noise(item)
        # (the ground-plane residual read 5-13 cm on these windows, 1.5 cm true)
        assert 0.6 * true <= est <= 1.4 * true, (item["score"].name, est, true)
        assert est <= 0.025, (item["score"].name, est)


def test_dem_windows_heights_start_and_obstacle_precision(scenes: dict) -> None:
    tp = fp = fn = 0
    for item in _dem(scenes):
        s = item["score"]
        assert s.height_median_m <= 0.035, (s.name, s.height_median_m)
        assert s.start_error_m <= 0.03, (s.name, s.start_error_m)
        assert abs(s.start_ground_error_m) <= 0.03, (s.name, s.start_ground_error_m)
        assert "ground_plane_offset_corrected" not in s.flags, (s.name, s.flags)  # relief is not a baseline error
        tp, fp, fn = tp + s.tp, fp + s.fp, fn + s.fn
    precision = tp / max(tp + fp, 1)
    # recall against today's per-cell truth stays short of the 95 % target (README, Perception on relief)
    assert precision >= 0.85, f"pooled obstacle precision {precision:.3f} (recall {tp / max(tp + fn, 1):.3f})"


def test_a_ramp_is_not_a_baseline_error_and_a_baseline_error_is(scenes: dict) -> None:
    ramp, base = scenes["ramp"]["score"], scenes["baseline"]["score"]
    assert "ground_plane_offset_corrected" not in ramp.flags, ramp.flags
    assert ramp.height_median_m <= 0.035 and ramp.start_error_m <= 0.03, ramp
    assert "ground_plane_offset_corrected" in base.flags, base.flags
    assert base.height_median_m <= 0.035 and base.start_error_m <= 0.03, base


def _truths(item: dict) -> dict:
    if "truths" not in item:
        xs, ys = item["scene"].grid.centres_m()
        u = item["cfg"].ugv
        item["truths"] = rs.truth_maps(item["gt"], xs, ys, u.climbable_slope_deg, u.climbable_step_m)
    return item["truths"]


def test_slope_only_obstacles_are_found_and_climbable_slopes_are_not(scenes: dict) -> None:
    """The geometric grid against the geometric map (``Terrain.kind_shape``: slope or step above the limit,
    what this grid is; the planners inflate it), the C-space grid against ``Terrain.kind``."""
    steep = rs.score("cones_steep", scenes["cones_steep"]["scene"], scenes["cones_steep"]["gt"], "obstacles",
                     _truths(scenes["cones_steep"])["shape"])
    gentle = rs.score("cones_gentle", scenes["cones_gentle"]["scene"], scenes["cones_gentle"]["gt"], "obstacles",
                      _truths(scenes["cones_gentle"])["shape"])
    # (recall 0.78 with the 21 deg capability and 28 deg cones; 0.82 at 15 / 22 deg: the outer flank reads
    # shallower than it is)
    assert steep.recall >= 0.75 and steep.precision >= 0.95, steep
    assert gentle.true_obstacle_share == 0.0
    # gentle flanks (12 deg) rise 0.4-0.5 m above the plane: not obstacles (the plane-relative elevation
    # filter alone marked 6175 cells of them)
    assert gentle.fp <= 0.002 * rs.SIDE * rs.SIDE, gentle.fp
    # the C-space grid finds the steep cones in the vehicle-aware truth (the geometric grid: recall 0.67)
    steep_v = rs.score("cones_steep", scenes["cones_steep"]["scene"], scenes["cones_steep"]["gt"], "vehicle_obstacles",
                       _truths(scenes["cones_steep"])["vehicle"])
    assert steep_v.recall >= 0.75 and steep_v.precision >= 0.95, steep_v  # 0.78 measured (21 deg)
    if "dem_cones_steep" in scenes:  # on relief the slope filters alone find them (0.53 before: 0.74 now)
        item = scenes["dem_cones_steep"]
        sc = item["scene"]
        xs, ys = sc.grid.centres_m()
        cone = (np.hypot(xs + 2.0, ys - 1.5) < 1.6) | (np.hypot(xs - 2.0, ys + 1.0) < 1.4)
        for grid, truth_name in (("obstacles", "shape"), ("vehicle_obstacles", "vehicle")):
            truth = _truths(item)[truth_name] & cone
            obs = getattr(sc, grid)
            found = obs & truth
            assert found.sum() >= 0.7 * truth.sum(), (grid, found.sum() / truth.sum())
            assert found.sum() >= 0.95 * (obs & cone).sum(), (grid, found.sum() / (obs & cone).sum())


def _tracking_fix(item: dict, ground):
    obs, info = item["obs"], item["info"]
    cal = dict(info["calibration"])
    u0, v0 = (float(o) for o in obs["tracking_origin_px"])
    k = np.array(cal["K"], dtype=float)
    k[0, 2] -= u0
    k[1, 2] -= v0
    cal.update(K=k, cx=float(k[0, 2]), cy=float(k[1, 2]),
               image_size=(obs["tracking"].shape[1], obs["tracking"].shape[0]))
    return detect_start(obs["tracking"], cal, item["cfg"], ground)


def test_tracking_fixes_stand_on_the_perceived_ground(scenes: dict) -> None:
    body_r = scenes["ramp"]["cfg"].ugv.footprint_radius_m
    worst_flat = 0.0
    for item in [*_dem(scenes), scenes["ramp"]]:
        sc, pose = item["scene"], np.asarray(item["gt"].ugv_pose, float)
        fix = _tracking_fix(item, lambda x, y, sc=sc: float(sc.ground_z_at(np.array([[x, y]]), body_r)[0]))
        flat = _tracking_fix(item, 0.0)
        assert fix is not None and flat is not None
        err = math.hypot(fix.x_m - pose[0], fix.y_m - pose[1])
        assert err <= 0.03, (item["score"].name, err)
        worst_flat = max(worst_flat, math.hypot(flat.x_m - pose[0], flat.y_m - pose[1]))
    assert worst_flat > 0.05  # the scenes do test it: on Z = 0 the fix would be off


def test_overlay_draws_at_the_perceived_height(scenes: dict) -> None:
    from stereopath.episode import ground_pixels, left_camera

    for name in ("ramp", *(k for k in scenes if k.startswith("dem") and "cones" not in k)):
        item = scenes[name]
        sc, gt = item["scene"], item["gt"]
        cam = left_camera(item["info"]["calibration"])
        xs, ys = sc.grid.centres_m()
        off_nadir = (np.hypot(xs, ys) > 3.0) & (np.hypot(xs, ys) < 4.5) & sc.measured
        pts = np.stack([xs[off_nadir], ys[off_nadir]], axis=1)[::7]
        where = cam.project(np.c_[pts, gt.height_at(pts)])  # where these ground points are in the image
        drawn = ground_pixels(cam, pts, sc)
        on_zero = ground_pixels(cam, pts, None)
        err = np.hypot(*(drawn - where).T)
        assert np.median(err) <= 0.5, (name, np.median(err))
        if name == "ramp":  # (0.2-0.3 m of height 3-4.5 m off nadir: several pixels)
            assert np.median(np.hypot(*(on_zero - where).T)) > 3.0


# --- the vehicle-aware truth on the natural and dem families (issue 13 item 5) ----------------------------
FAMILY_SEEDS = {"natural": (0, 1, 2, 3), "dem": (0, 1, 2, 3)}
# (recall, precision) floors of the C-space grid pooled over these seeds against Terrain.kind, and its least
# recall gain over the geometric grid: regression floors, far below the issue's 0.95 / 0.85 (README "Perception
# on natural relief"). Measured on the smoothed natural relief and the 8-48 sample dem windows: natural 0.722 /
# 0.783 against the geometric grid's 0.103; dem 0.823 / 0.124 against 0.766 (the dem truth's obstacles are now
# mostly the rocks, which both grids find; the C-space grid's false cells are the rocks' C-space, which the truth
# scores by contact instead: precision 0.328 against kind + the boxes' C-space)
# natural lowered from (0.70, 0.76) for the heading-aware truth (issue 21: more cells fail at some heading; these
# seeds measure 0.674 / 0.753 against it, scored with the ground the failing cells cut off as the grid does)
VEHICLE_GRID_FLOOR = {"natural": (0.66, 0.74), "dem": (0.78, 0.10)}
VEHICLE_GRID_GAIN = {"natural": 0.5, "dem": 0.03}


@pytest.fixture(scope="module")
def family_scenes() -> dict:
    out: dict = {}
    for fam, seeds in FAMILY_SEEDS.items():
        extra: dict = {}
        if fam == "dem":
            if rs.dem_path() is None:
                continue
            extra["dem_path"] = str(rs.dem_path())
        for s in seeds:
            item = _run(f"{fam}{s}", s, terrain=fam, **extra)
            xs, ys = item["scene"].grid.centres_m()
            u = item["cfg"].ugv
            item["truths"] = rs.truth_maps(item["gt"], xs, ys, u.climbable_slope_deg, u.climbable_step_m)
            out.setdefault(fam, []).append(item)
    return out


def _pooled(items: list[dict], grid: str, truth: str) -> tuple[float, float]:
    tp = fn = fp = 0
    for item in items:
        s = rs.score(item["score"].name, item["scene"], item["gt"], grid, item["truths"][truth])
        tp, fn, fp = tp + s.tp, fn + s.fn, fp + s.fp
    return tp / max(tp + fn, 1), tp / max(tp + fp, 1)


@pytest.mark.parametrize("fam", sorted(FAMILY_SEEDS))
def test_vehicle_grid_against_the_vehicle_aware_truth(family_scenes: dict, fam: str) -> None:
    if fam not in family_scenes:
        pytest.skip("the DEM (shared/external/dem/hydrosheds_dem.npy) is not found; set STEREOPATH_EXTERNAL")
    items = family_scenes[fam]
    for item in items:
        s = item["score"]
        assert s.height_median_m <= 0.035, (s.name, s.height_median_m)
        assert item["scene"].vehicle_obstacles is not None
    recall, precision = _pooled(items, "vehicle_obstacles", "vehicle")
    geo_recall, geo_precision = _pooled(items, "obstacles", "vehicle")
    floor_r, floor_p = VEHICLE_GRID_FLOOR[fam]
    assert recall >= floor_r and precision >= floor_p, (fam, recall, precision)
    # the C-space grid finds what the geometric grid misses
    assert recall >= geo_recall + VEHICLE_GRID_GAIN[fam], (fam, recall, geo_recall)
    # and it has the truth's semantics: against the former geometric map it over-reaches (C-space growth)
    shape_recall, shape_precision = _pooled(items, "vehicle_obstacles", "shape")
    assert shape_recall > recall and shape_precision < precision, (fam, shape_recall, shape_precision)
