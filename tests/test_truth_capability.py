"""One capability and the centre's free space: the env's truth rule reads the config's climbable slope
(pitch and roll) and step; the blobs scenes do not depend on it; natural's ramps follow it; natural and
dem keep the geometric map (``kind_shape``); ``free_for_ugv`` erodes boxes and the edge by the footprint
but not the vehicle-aware relief cells, which already hold the body."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from stereopath.envs.config import StereoPathConfig, preset
from stereopath.envs.scoring import Scorer
from stereopath.envs.stereo_path_env import UGV_FOOTPRINT_RADIUS_M
from stereopath.envs.terrain import (
    BOX,
    FEASIBILITY_MARGIN_M,
    GROUND,
    classify_heightmap,
    free_space_cspace,
    generate,
)
from stereopath.envs.terrain_natural import natural_heights
from stereopath.vehicle import VehicleCapability

CELL = 0.0625
ROOT = Path(__file__).resolve().parents[1]


def _dem() -> Path | None:
    import os

    env = os.environ.get("STEREOPATH_EXTERNAL")
    cands = ([Path(env) / "dem/hydrosheds_dem.npy"] if env else []) + [
        d / "shared/external/dem/hydrosheds_dem.npy" for d in (ROOT.parent, ROOT.parent.parent)]
    return next((c for c in cands if c.exists()), None)


DEM = _dem()
needs_dem = pytest.mark.skipif(DEM is None, reason="external DEM missing: ../shared/external/dem/hydrosheds_dem.npy "
                               "(or $STEREOPATH_EXTERNAL/dem/)")


def test_the_config_capability_is_the_rules_limit() -> None:
    cfg = StereoPathConfig()
    cap = VehicleCapability()
    assert cfg.ugv_climbable_slope_deg == cap.climbable_slope_deg
    # the measured envelope at its nominal rating: downhill binds (just below it), across is steeper
    assert cap.worst_slope_deg <= cap.climbable_slope_deg < cap.climbable_roll_deg
    assert cfg.ugv_climbable_step_m == cap.climbable_step_m
    n = 49
    xs = (np.arange(n) - n // 2) * CELL
    X, Y = np.meshgrid(xs, xs)
    for lim in (cfg.ugv_climbable_slope_deg, 15.0):  # the field moves the rule's limit (pitch and roll)
        for d_deg, expect in ((-1.0, True), (1.0, False)):
            for direction in (X, Y, (X + Y) / math.sqrt(2)):
                h = direction * math.tan(math.radians(lim + d_deg))
                kind = classify_heightmap(h, CELL, lim, cfg.ugv_climbable_step_m)
                assert np.all(kind[10:-10, 10:-10] == GROUND) == expect, (lim, d_deg)
                assert np.any(kind[10:-10, 10:-10] == GROUND) == expect, (lim, d_deg)


def test_blobs_scenes_do_not_depend_on_the_slope_field() -> None:
    for diff in ("default", "hard"):
        for seed in range(3):
            a = generate(preset(diff), np.random.default_rng(seed), UGV_FOOTPRINT_RADIUS_M)
            b = generate(preset(diff, ugv_climbable_slope_deg=15.0), np.random.default_rng(seed),
                         UGV_FOOTPRINT_RADIUS_M)
            np.testing.assert_array_equal(a.heights_m, b.heights_m)
            assert (a.start_xy_m, a.start_yaw_rad, a.goal_xy_m, a.boxes, a.reliefs, a.distractors) == \
                (b.start_xy_m, b.start_yaw_rad, b.goal_xy_m, b.boxes, b.reliefs, b.distractors)
            np.testing.assert_array_equal(a.kind_shape, b.kind_shape)
            # the flank bound (2x the field, 42 deg at 21) still holds at the default field
            lo = preset(diff).obstacle_min_flank_deg
            assert all(math.degrees(math.atan(abs(r.height_m) / r.flank_width_m)) >= lo - 1e-9 for r in a.reliefs)


def test_natural_ramps_and_mounds_follow_the_slope_field() -> None:
    for lim in (StereoPathConfig().ugv_climbable_slope_deg, 15.0):
        cfg = StereoPathConfig(terrain="natural", ugv_climbable_slope_deg=lim)
        drawn = []
        for seed in range(4):
            feats: dict = {}
            natural_heights(cfg, np.random.default_rng(seed), feats)
            drawn += [s for _, s in feats["ramp"] + feats["mound"]]
        assert all(lim - 6.0 <= s <= lim + 6.0 for s in drawn)
        assert min(drawn) < lim < max(drawn)  # on both sides of the limit


def _families() -> list[object]:
    return ["natural", pytest.param("dem", marks=needs_dem)]


def _cfg(family: str) -> StereoPathConfig:
    return StereoPathConfig(terrain=family, **({"dem_path": str(DEM)} if family == "dem" else {}))


@pytest.mark.parametrize("family", _families())
def test_natural_and_dem_keep_the_shape_map_and_free_space_counts_the_body_once(family: str) -> None:
    cfg = _cfg(family)
    for seed in range(2):
        t = generate(cfg, np.random.default_rng(seed), UGV_FOOTPRINT_RADIUS_M)
        assert t.kind_shape is not None and t.kind_shape.shape == t.kind.shape
        shape = classify_heightmap(t.heights_m, t.cell_size_m, cfg.ugv_climbable_slope_deg, cfg.ugv_climbable_step_m,
                                   vehicle=False)
        relief = t.kind_shape != BOX
        np.testing.assert_array_equal(t.kind_shape[relief], shape[relief])
        np.testing.assert_array_equal(t.kind_shape == BOX, t.kind == BOX)
        assert np.any(t.kind_shape != t.kind)  # the vehicle-aware map is another map
        _free_space_counts_the_body_once(t)


def test_blobs_free_space_counts_the_body_once() -> None:
    for seed in range(3):
        _free_space_counts_the_body_once(generate(preset("hard"), np.random.default_rng(seed), UGV_FOOTPRINT_RADIUS_M))


def _free_space_counts_the_body_once(t) -> None:
    free = t.free_for_ugv
    np.testing.assert_array_equal(free, free_space_cspace(t.kind, t.cell_size_m, UGV_FOOTPRINT_RADIUS_M))
    assert not np.any(free & (t.kind != GROUND))
    rows, cols = np.indices(t.kind.shape)
    boxes = np.argwhere(t.kind == BOX)
    reach = UGV_FOOTPRINT_RADIUS_M + FEASIBILITY_MARGIN_M
    # ground cells next to a hill/pit cell, far from every box and the edge, are free (no second erosion)
    relief = (t.kind != GROUND) & (t.kind != BOX)  # failing at every heading (hill, pit) or at some
    near_relief = np.zeros_like(relief)
    near_relief[1:-1, 1:-1] = (relief[:-2, 1:-1] | relief[2:, 1:-1] | relief[1:-1, :-2] | relief[1:-1, 2:])
    edge_m = np.minimum.reduce([rows, cols, t.kind.shape[0] - 1 - rows, t.kind.shape[1] - 1 - cols]) * t.cell_size_m
    far = edge_m > reach + t.cell_size_m
    if len(boxes):
        d_box = np.full(t.kind.shape, np.inf)
        for r, c in boxes[:: max(1, len(boxes) // 400)]:  # a subsample of the box cells (bounded time)
            d_box = np.minimum(d_box, np.hypot(rows - r, cols - c) * t.cell_size_m)
        far &= d_box > reach + 2 * t.cell_size_m
    cand = near_relief & (t.kind == GROUND) & far
    assert cand.sum() > 0 and np.all(free[cand])
    # but a box keeps the footprint radius: no free cell within it
    if len(boxes):
        r, c = boxes[len(boxes) // 2]
        close = (np.hypot(rows - r, cols - c) * t.cell_size_m <= UGV_FOOTPRINT_RADIUS_M)
        assert not np.any(free & close)
    # the score's optimal length is measured on this free space
    sc = Scorer(t, 1.0, UGV_FOOTPRINT_RADIUS_M)
    assert math.isfinite(sc.score.optimal_length_m) and sc.score.optimal_length_m > 0
