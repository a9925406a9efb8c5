"""Terrain families (blobs, natural, dem), user heightmaps at any elevation offset, and the CLI's --heightmap.

The DEM is ``../shared/external/dem/hydrosheds_dem.npy`` / ``.tif`` (found as tests/real_ground.py finds
external data: relative to the project root, one level deeper for a worktree, or ``$STEREOPATH_EXTERNAL``);
the DEM tests skip with the reason when it is missing.
"""

from __future__ import annotations

import dataclasses
import math
import os
from pathlib import Path

import cv2
import gymnasium as gym
import numpy as np
import pytest
from scipy import ndimage

from stereopath.cli import main
from stereopath.envs.config import StereoPathConfig
from stereopath.envs.stereo_path_env import UGV_FOOTPRINT_RADIUS_M
from stereopath.envs.terrain import BOX, GROUND, classify_heightmap, free_space_cspace, generate
from stereopath.envs.terrain_dem import (
    bilinear,
    dem_heights,
    draw_window,
    load_elevation,
    rescale_relief,
    window_source_points,
)
from stereopath.envs.terrain_natural import add_blobs, natural_heights

SMALL = dict(image_width_px=320, image_height_px=320, tracking_roi_px=128)
_ROOT = Path(__file__).resolve().parents[1]


def _external_dem(name: str) -> Path | None:
    cands = [d / "shared/external/dem" / name for d in (_ROOT.parent, _ROOT.parent.parent)]
    if os.environ.get("STEREOPATH_EXTERNAL"):
        cands.insert(0, Path(os.environ["STEREOPATH_EXTERNAL"]) / "dem" / name)
    return next((p for p in cands if p.is_file()), None)


DEM_NPY, DEM_TIF = _external_dem("hydrosheds_dem.npy"), _external_dem("hydrosheds_dem.tif")
needs_dem = pytest.mark.skipif(DEM_NPY is None, reason="external DEM missing: ../shared/external/dem/"
                               "hydrosheds_dem.npy (or set STEREOPATH_EXTERNAL)")


def _cfg(family: str, **kw: object) -> StereoPathConfig:
    if family == "dem":
        kw.setdefault("dem_path", str(DEM_NPY))
    return StereoPathConfig(terrain=family, **kw)


def _families() -> list[object]:
    return ["blobs", "natural", pytest.param("dem", marks=needs_dem), "mixed"]


def _step_map(h: np.ndarray) -> np.ndarray:
    """Largest height difference [m] of each cell to a 4-neighbour."""
    s = np.zeros_like(h)
    dr, dc = np.abs(np.diff(h, axis=0)), np.abs(np.diff(h, axis=1))
    s[:-1] = np.maximum(s[:-1], dr)
    s[1:] = np.maximum(s[1:], dr)
    s[:, :-1] = np.maximum(s[:, :-1], dc)
    s[:, 1:] = np.maximum(s[:, 1:], dc)
    return s


def _slope_deg(h: np.ndarray, cell: float) -> np.ndarray:
    gy, gx = np.gradient(h, cell)
    return np.degrees(np.arctan(np.hypot(gx, gy)))


# --- config -------------------------------------------------------------------------------------------
def test_terrain_fields_reject_bad_values_naming_the_field(tmp_path: Path) -> None:
    bad = [(dict(terrain="rocky"), "^terrain="), (dict(terrain_relief_m=(0.0, 0.5)), "^terrain_relief_m="),
           (dict(terrain_relief_m=(0.6, 0.3)), "^terrain_relief_m="), (dict(terrain="dem"), "^dem_path=None"),
           (dict(terrain="dem", dem_path=str(tmp_path / "missing.npy")), "^dem_path=.*cannot read"),
           (dict(dem_path=str(tmp_path / "x.npy")), "^dem_path=.*terrain='blobs'"),
           (dict(heightmap_datum_m=3.0), "heightmap_datum_m.*need"), (dict(heightmap_datum_m=math.nan),
                                                                       "^heightmap_datum_m=nan"),
           (dict(heightmap=np.zeros((161, 161)), heightmap_cell_m=0.0625, terrain="natural"), "^terrain='natural'"),
           (dict(heightmap_path=str(tmp_path / "missing.npy"), heightmap_cell_m=0.0625), "^heightmap_path=")]
    (tmp_path / "junk.npy").write_text("not an array")
    bad.append((dict(terrain="dem", dem_path=str(tmp_path / "junk.npy")), "^dem_path=.*not a readable"))
    cv2.imwrite(str(tmp_path / "rgb.png"), np.zeros((32, 32, 3), np.uint8))
    bad.append((dict(terrain="dem", dem_path=str(tmp_path / "rgb.png")), "^dem_path=.*one channel"))
    np.save(tmp_path / "tiny.npy", np.zeros((4, 4)))
    bad.append((dict(terrain="dem", dem_path=str(tmp_path / "tiny.npy")), "^dem_path=.*sides >= 16"))
    for kw, match in bad:
        with pytest.raises(ValueError, match=match):
            StereoPathConfig(**kw)


# --- determinism and feasibility -------------------------------------------------------------------------
@pytest.mark.parametrize("family", _families())
def test_same_seed_same_scene_other_seed_another(family: str) -> None:
    cfg = _cfg(family)
    a, b = (generate(cfg, np.random.default_rng(5), UGV_FOOTPRINT_RADIUS_M) for _ in range(2))
    c = generate(cfg, np.random.default_rng(6), UGV_FOOTPRINT_RADIUS_M)
    np.testing.assert_array_equal(a.heights_m, b.heights_m)
    np.testing.assert_array_equal(a.kind, b.kind)
    np.testing.assert_array_equal(a.texture_rgb, b.texture_rgb)
    assert (a.start_xy_m, a.start_yaw_rad, a.goal_xy_m, a.boxes, a.distractors) == \
        (b.start_xy_m, b.start_yaw_rad, b.goal_xy_m, b.boxes, b.distractors)
    assert not np.array_equal(a.heights_m, c.heights_m) and a.start_xy_m != c.start_xy_m


def _feasible(t, cfg: StereoPathConfig) -> None:
    free = free_space_cspace(t.kind, t.cell_size_m, UGV_FOOTPRINT_RADIUS_M)  # the truth's C-space: boxes eroded
    labels, _ = ndimage.label(free, structure=np.ones((3, 3)))  # 8-connected, independent of cv2
    rc = t.world_to_cell(np.array([t.start_xy_m, t.goal_xy_m]))
    assert free[tuple(rc[0])] and free[tuple(rc[1])]
    assert labels[tuple(rc[0])] == labels[tuple(rc[1])] != 0
    sep = math.dist(t.start_xy_m, t.goal_xy_m)
    lo, hi = cfg.start_goal_separation_m
    assert lo - 0.5 <= sep <= hi + 0.5
    assert t.kind_at(np.array([t.goal_xy_m]))[0] == GROUND
    if cfg.terrain != "blobs":  # as far from the arena's edge as the blobs family keeps them
        edge = cfg.arena_size_m / 2 - 0.9 - UGV_FOOTPRINT_RADIUS_M
        assert max(map(abs, (*t.start_xy_m, *t.goal_xy_m))) <= edge + t.cell_size_m
    for d in t.distractors:
        assert t.kind_at(np.array([d.center_xy_m]))[0] == GROUND


@pytest.mark.parametrize("family", ["natural", pytest.param("dem", marks=needs_dem)])
def test_twenty_seeds_are_feasible_and_the_kind_map_is_the_truth_rule(family: str) -> None:
    cfg = _cfg(family)
    for seed in range(20):
        t = generate(cfg, np.random.default_rng(seed), UGV_FOOTPRINT_RADIUS_M)
        _feasible(t, cfg)
        relief = classify_heightmap(t.heights_m, t.cell_size_m, cfg.ugv_climbable_slope_deg, cfg.ugv_climbable_step_m)
        box = t.kind == BOX
        np.testing.assert_array_equal(t.kind[~box], relief[~box])  # relief: the one truth function; boxes on top
        assert box.any() == bool(t.boxes)
        counts = t.obstacle_counts()
        assert counts["block"]["placed"] <= counts["block"]["requested"] <= cfg.n_blocks[1]
        assert counts["wall"]["placed"] <= counts["wall"]["requested"] <= cfg.n_walls[1]
        assert abs(float(np.median(t.heights_m))) < 1e-9  # z = 0 at the median


def test_infeasible_settings_raise_naming_the_fields_to_relax() -> None:
    cfg = StereoPathConfig(terrain="natural", terrain_relief_m=(5.0, 5.0), start_goal_separation_m=(12.0, 12.7))
    with pytest.raises(RuntimeError, match="terrain_relief_m.*n_blocks.*n_walls.*start_goal_separation_m"):
        generate(cfg, np.random.default_rng(0), UGV_FOOTPRINT_RADIUS_M)


# --- natural: the promised features --------------------------------------------------------------------------
def test_natural_holds_ridges_cliffs_ditches_ramps_and_rough_patches() -> None:
    cfg = StereoPathConfig(terrain="natural")
    cell, lim, step = cfg.terrain_cell_m, cfg.ugv_climbable_slope_deg, cfg.ugv_climbable_step_m
    below = above = 0
    for seed in range(10):
        feats: dict[str, list] = {}
        h = natural_heights(cfg, np.random.default_rng(seed), feats)
        slope, steps = _slope_deg(h, cell), _step_map(h)
        # slopes near the limit on both sides of it, on a measurable share of the arena (at the 21 deg
        # limit 0.7-4 % of it on each side over these seeds: the ramps and mounds, steeper means narrower)
        assert np.mean((slope > lim - 3) & (slope <= lim)) > 0.005, seed
        assert np.mean((slope > lim) & (slope < lim + 3)) > 0.005, seed
        # ramps and mounds: the measured flank slope is the drawn one; drawn on both sides of the limit
        for mask, drawn in feats["mound"] + feats["ramp"]:
            if mask.sum() < 40:
                continue
            measured = float(np.median(slope[mask]))
            if abs(measured - drawn) < 2.5:
                below += measured < lim - 1
                above += measured > lim + 1
        # ditches narrower than the UGV is long (0.40 m), and lower than their banks
        assert feats["ditch"]
        for mask, width, depth in feats["ditch"]:
            inscribed = cv2.distanceTransform(np.pad(mask, 1).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
            width_cells = 2 * float(inscribed.max()) - 1  # a band k cells wide has an inscribed radius (k + 1) / 2
            assert width_cells * cell < 0.40, (seed, width)
            banks = cv2.dilate(mask.astype(np.uint8), np.ones((9, 9), np.uint8)).astype(bool) & ~mask
            assert np.median(h[banks]) - np.median(h[mask]) > max(0.5 * depth, 2 * step)
        # rough patches: many steps within 1 cm of the climbable step
        assert feats["rough"]
        for mask, _block in feats["rough"]:
            assert np.mean(np.abs(steps[mask] - step) <= 0.01) > 0.15, seed
        # plateaus end in cliffs: most of a plateau's rim is a step above the limit
        assert feats["plateau"]
        for mask, top in feats["plateau"]:
            rim = mask & ~cv2.erode(mask.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
            assert top >= 3 * step and np.mean(steps[rim] > step) > 0.4, seed
        # valleys: in the large-scale relief, the floor lies below the ground beside it
        large = feats["large"][0]
        assert feats["valley"] and abs(np.ptp(large) - 0.45) <= 0.15 + 1e-9  # terrain_relief_m's span
        depths = [np.median(large[(dist > 1.2 * w) & (dist < 2.0 * w)]) - np.median(large[dist < 0.3 * w])
                  for dist, w in feats["valley"]]  # (two valleys may cross: one of them is enough)
        assert max(depths) > 0.02, (seed, depths)
        # ridges: sharp crests, i.e. the smoothed relief curves both ways (not one bowl or dome)
        lap = cv2.Laplacian(cv2.GaussianBlur(h, (0, 0), 8), cv2.CV_64F)
        assert np.mean(lap < 0) > 0.2 and np.mean(lap > 0) > 0.2
    assert below >= 3 and above >= 3, (below, above)


def test_natural_feature_fields_set_what_is_drawn() -> None:
    # counts: exactly what the ranges allow; none of a feature at (0, 0)
    cfg = StereoPathConfig(terrain="natural", n_valleys=(0, 0), n_plateaus=(0, 0), n_mounds=(4, 4), n_ditches=(3, 3),
                           n_rough_patches=(0, 0), near_limit_band_deg=1.0, ditch_width_m=(0.2, 0.25),
                           ditch_depth_m=(0.1, 0.12))
    lim = cfg.ugv_climbable_slope_deg
    for seed in range(3):
        feats: dict[str, list] = {}
        natural_heights(cfg, np.random.default_rng(seed), feats)
        assert not feats["valley"] and not feats["plateau"] and not feats["ramp"] and not feats["rough"]
        assert len(feats["mound"]) == 4 and len(feats["ditch"]) == 3
        assert all(abs(drawn - lim) <= 1.0 for _, drawn in feats["mound"])  # within the band of the limit
        assert all(0.2 <= w <= 0.25 and 0.1 <= d <= 0.12 for _, w, d in feats["ditch"])
    # the rough patches' steps scale with rough_step_scale (a block is up by scale x the step, or not)
    step = cfg.ugv_climbable_step_m
    for scale in ((0.5, 0.5), (2.0, 2.0)):
        rough = StereoPathConfig(terrain="natural", n_valleys=(0, 0), n_plateaus=(0, 0), n_mounds=(0, 0),
                                 n_ditches=(0, 0), n_rough_patches=(1, 1), rough_step_scale=scale,
                                 terrain_relief_m=(0.01, 0.01))
        feats = {}
        h = natural_heights(rough, np.random.default_rng(5), feats)
        (mask, _block), = feats["rough"]
        inner = cv2.erode(mask.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
        jumps = _step_map(h)[inner]
        big = jumps[jumps > 0.5 * scale[0] * step]  # the block edges (the large relief adds < 1 mm per cell)
        assert big.size > 20 and abs(float(np.median(big)) - scale[0] * step) < 0.1 * scale[0] * step


def test_mixed_is_natural_relief_with_the_blobs_hills_and_pits_on_it() -> None:
    from stereopath.envs.config import TERRAIN_FAMILIES
    from stereopath.envs.terrain import HILL, PIT
    from stereopath.episode_cmd import add_terrain_options

    cfg = StereoPathConfig(terrain="mixed", n_hills=(2, 2), n_pits=(1, 1), n_blocks=(0, 0), n_walls=(0, 0))
    natural = StereoPathConfig(terrain="natural", n_blocks=(0, 0), n_walls=(0, 0))
    for seed in range(4):
        t = generate(cfg, np.random.default_rng(seed), UGV_FOOTPRINT_RADIUS_M)
        counts = t.obstacle_counts()
        assert counts["hill"]["requested"] == 2 and counts["pit"]["requested"] == 1
        assert counts["hill"]["placed"] + counts["pit"]["placed"] >= 2, counts  # room for most of them
        for rel in t.reliefs:  # a steep blob: its flank is the truth's hill or pit (every heading fails; its
            # plateau or floor may be ground, ground wherever it lies)
            c = np.array(rel.center_xy_m)
            on_flank = c + (rel.radius_m - 0.5 * rel.flank_width_m) * np.array([[1, 0], [0, 1], [-1, 0], [0, -1]])
            assert np.all(np.isin(t.kind_at(on_flank), (HILL, PIT))), (seed, rel)
        # the relief under them is the natural family's: the same draws, the blobs added on top
        rng = np.random.default_rng(seed)
        h = natural_heights(cfg, rng)
        before = h.copy()
        reliefs, _ = add_blobs(cfg, rng, h)
        assert h.shape == natural_heights(natural, np.random.default_rng(seed)).shape
        np.testing.assert_array_equal(before, natural_heights(natural, np.random.default_rng(seed)))
        coords = -5.0 + cfg.terrain_cell_m * np.arange(h.shape[0])
        xs, ys = np.meshgrid(coords, coords)
        inside = np.zeros(h.shape, bool)
        for rel in reliefs:
            disc = np.hypot(xs - rel.center_xy_m[0], ys - rel.center_xy_m[1]) < rel.radius_m
            inside |= disc
            core = np.hypot(xs - rel.center_xy_m[0], ys - rel.center_xy_m[1]) < rel.radius_m - rel.flank_width_m
            assert np.allclose((h - before)[core], rel.height_m)  # a blob's plateau or floor, on the relief
        np.testing.assert_array_equal(h[~inside], before[~inside])
    # the CLI offers every family (its list is spelled out: the CLI does not import the env to start)
    import argparse

    ap = argparse.ArgumentParser()
    add_terrain_options(ap)
    terrain = next(a for a in ap._actions if a.dest == "terrain")
    assert tuple(terrain.choices) == TERRAIN_FAMILIES


def test_natural_large_scale_relief_has_no_crease_lines() -> None:
    # the relief without its local features (valleys kept) is gentle ground: the ridged noise's crests and the
    # valleys' bends are rounded, so no one-cell line fails the vehicle rule (with the kinks: 0.4-2.9 % of the
    # arena on these seeds, nearly all the nose's approach check)
    from stereopath.envs.terrain_natural import smooth_abs, smooth_min

    cfg = StereoPathConfig(terrain="natural", n_plateaus=(0, 0), n_mounds=(0, 0), n_ditches=(0, 0),
                           n_rough_patches=(0, 0), n_blocks=(0, 0), n_walls=(0, 0))
    shares = [float(np.mean(generate(cfg, np.random.default_rng(s), UGV_FOOTPRINT_RADIUS_M).kind != GROUND))
              for s in range(8)]
    assert max(shares) < 0.005 and np.mean(shares) < 0.002, shares
    x = np.linspace(-1.0, 1.0, 201)
    assert np.allclose(smooth_abs(x, 0.2)[np.abs(x) > 0.9], np.abs(x)[np.abs(x) > 0.9] - 0.2, atol=0.03)
    assert smooth_abs(np.zeros(1), 0.2)[0] == 0.0 and np.all(np.abs(np.diff(smooth_abs(x, 0.2), 2)) < 0.01)
    m = smooth_min(x, np.zeros_like(x), 0.4)
    far = np.abs(x) >= 0.4
    assert np.all(m <= np.minimum(x, 0.0) + 1e-12) and np.allclose(m[far], np.minimum(x, 0.0)[far])
    assert np.min(m - np.minimum(x, 0.0)) >= -0.1 - 1e-12  # at most k / 4 below


def test_a_family_field_outside_its_family_is_an_error_not_ignored() -> None:
    from stereopath.envs.config import preset

    for kw, match in [(dict(terrain="natural", n_hills=(3, 3)),
                       r"^n_hills=\(3, 3\) applies to terrain='blobs' or 'mixed' only, not terrain='natural'"),
                      (dict(terrain="dem", dem_path="unread.npy", flank_slope_deg=(50.0, 55.0)),
                       "^flank_slope_deg=.*terrain='blobs' or 'mixed' only, not terrain='dem'"),
                      (dict(n_mounds=(1, 1)),
                       "^n_mounds=.*terrain='natural' or 'mixed' only, not terrain='blobs'.*default \\(2, 3\\)"),
                      (dict(terrain="natural", dem_window_samples=(8.0, 20.0)), "^dem_window_samples=.*'dem' only"),
                      (dict(terrain="mixed", p_relief_on_line=0.2), "^p_relief_on_line=.*'blobs' only"),
                      (dict(terrain="dem", dem_path="unread.npy", n_mounds=(1, 1)), "^n_mounds=.*'natural' or 'mixed'"),
                      (dict(terrain_relief_m=(0.2, 0.3)), "^terrain_relief_m=.*'natural' or 'dem' or 'mixed' only")]:
        with pytest.raises(ValueError, match=match):
            StereoPathConfig(**kw)
    # a preset's own blobs fields are dropped for another family (hard's n_hills does not apply to natural);
    # its other fields stay
    # a user heightmap is the scene: the generator's fields would be ignored, so they are refused; a
    # preset's own are dropped
    flat = dict(heightmap=np.zeros((161, 161)), heightmap_cell_m=0.0625)
    for name, value in (("n_distractors", 0), ("n_blocks", (2, 2)), ("start_goal_separation_m", (5.0, 6.0))):
        with pytest.raises(ValueError, match=f"^{name}=.*does not apply to a user heightmap"):
            StereoPathConfig(**flat, **{name: value})
    on_map = preset("hard", **flat)
    assert on_map.n_blocks == StereoPathConfig().n_blocks and on_map.n_distractors == StereoPathConfig().n_distractors
    hard = preset("hard", terrain="natural")
    assert hard.n_hills == StereoPathConfig().n_hills and hard.n_blocks == preset("hard").n_blocks
    assert preset("hard").n_hills == (2, 3)


def test_natural_relief_scales_with_terrain_relief_m() -> None:
    lo = StereoPathConfig(terrain="natural", terrain_relief_m=(0.2, 0.2))
    hi = StereoPathConfig(terrain="natural", terrain_relief_m=(1.2, 1.2))
    spans = [np.ptp(cv2.GaussianBlur(natural_heights(c, np.random.default_rng(1)), (0, 0), 10)) for c in (lo, hi)]
    assert spans[1] > 2.5 * spans[0]


# --- dem -----------------------------------------------------------------------------------------------
@needs_dem
def test_dem_files_read_the_same_heights(tmp_path: Path) -> None:
    npy = load_elevation(str(DEM_NPY))
    assert npy.shape == (359, 367) and 140 < npy.min() < npy.max() < 300
    if DEM_TIF is not None:
        np.testing.assert_array_equal(load_elevation(str(DEM_TIF)), npy)
    np.savez(tmp_path / "two.npz", first=npy, second=npy[::-1])
    np.testing.assert_array_equal(load_elevation(str(tmp_path / "two.npz")), npy)
    np.testing.assert_array_equal(load_elevation(str(tmp_path / "two.npz") + ":second"), npy[::-1])
    assert not load_elevation(str(DEM_NPY)).flags.writeable  # the cached array cannot be changed


@needs_dem
def test_dem_window_is_bilinear_area_averaged_rescaled_and_varies_with_seed() -> None:
    dem = load_elevation(str(DEM_NPY))
    n = 161
    angles, flips = [], []
    for seed in range(20):
        rng = np.random.default_rng(seed)
        relief = float(rng.uniform(0.3, 0.6))
        heights, win = dem_heights(dem, rng, n, relief)
        assert abs(np.ptp(heights) - relief) < 1e-12 and abs(np.median(heights)) < 1e-12
        src_r, src_c = window_source_points(win, n)
        assert src_r.min() >= 0 and src_c.min() >= 0 and src_r.max() <= dem.shape[0] - 1
        assert src_c.max() <= dem.shape[1] - 1  # the rotated window lies inside the DEM
        # a DEM sample is at least one grid cell wide: bilinear (no averaging needed)
        assert win.side <= n - 1
        # direct computation: scipy's order-1 spline (bilinear) at the grid points mapped by the window's
        # similarity (grid spacing side / (n - 1) DEM samples, rotation, flip), then the span rescaled
        spacing = math.hypot(src_r[0, 1] - src_r[0, 0], src_c[0, 1] - src_c[0, 0])
        assert abs(spacing - win.side / (n - 1)) < 1e-9
        direct = ndimage.map_coordinates(dem, [src_r.ravel(), src_c.ravel()], order=1).reshape(n, n)
        np.testing.assert_allclose(bilinear(dem, src_r, src_c), direct, rtol=0, atol=1e-9)
        # then the mean over one DEM sample's footprint (the odd k x k box nearest it, mirrored at the border)
        k = 2 * int(math.floor((n - 1) / win.side / 2)) + 1
        if k > 1:
            direct = ndimage.uniform_filter(direct, size=k, mode="reflect")
        np.testing.assert_allclose(rescale_relief(direct, relief), heights, atol=1e-6)
        angles.append(win.angle_rad)
        flips.append(win.flip)
    assert len(set(np.round(angles, 6))) == 20 and 0 < sum(flips) < 20
    assert np.ptp(np.cos(angles)) > 1.5 and np.ptp(np.sin(angles)) > 1.5  # all around the circle


@needs_dem
def test_dem_scene_is_the_window_drawn_with_the_relief_drawn() -> None:
    cfg = _cfg("dem")
    for seed in range(5):
        t = generate(cfg, np.random.default_rng(seed), UGV_FOOTPRINT_RADIUS_M)
        replay = np.random.default_rng(seed)
        relief = float(replay.uniform(*cfg.terrain_relief_m))
        heights, _ = dem_heights(load_elevation(cfg.dem_path), replay, t.shape[0], relief, cfg.dem_window_samples)
        if np.array_equal(heights, t.heights_m):  # the first window was feasible
            assert abs(np.ptp(t.heights_m) - relief) < 1e-12
        else:
            assert abs(np.ptp(t.heights_m) - 0.45) <= 0.15 + 1e-12
    # the window's draw does not depend on the grid beyond its size limit
    win = draw_window(np.random.default_rng(0), (359, 367), 161)
    assert 8 <= win.side <= 160
    # dem_window_samples bounds the side (cut to what fits the DEM at any rotation and the grid)
    sides = [draw_window(np.random.default_rng(s), (359, 367), 161, (20.0, 30.0)).side for s in range(30)]
    assert min(sides) >= 20 and max(sides) <= 30 and np.ptp(sides) > 5
    assert draw_window(np.random.default_rng(0), (359, 367), 161, (400.0, 500.0)).side == 160  # the grid's bound
    assert max(draw_window(np.random.default_rng(s), (359, 367), 161, (8.0, 48.0)).side for s in range(30)) <= 48
    with pytest.raises(ValueError, match="^dem_window_samples="):
        StereoPathConfig(dem_window_samples=(4.0, 48.0))


@needs_dem
def test_dem_windows_are_landforms_not_creases() -> None:
    """The bilinear surface's creases along the DEM sample lines are rounded off by the area average,
    and the default windows (8-48 samples) leave most of the arena traversable: measured, not assumed
    (the module doc of envs/terrain_dem.py gives the figures)."""
    from stereopath.vehicle import APPROACH, VehicleCapability, traversable

    dem = load_elevation(str(DEM_NPY))
    cap = VehicleCapability()
    crease_cells = {"bilinear": 0, "averaged": 0}
    for seed in range(6):
        rng = np.random.default_rng(seed)
        heights, win = dem_heights(dem, rng, 161, 0.5, (40.0, 48.0))
        src_r, src_c = window_source_points(win, 161)
        raw = rescale_relief(bilinear(dem, src_r, src_c), 0.5)
        for name, h in (("bilinear", raw), ("averaged", heights)):
            _, reasons = traversable(h, 0.0625, cap)
            crease_cells[name] += int(np.count_nonzero(reasons & APPROACH))
    assert crease_cells["averaged"] < 0.8 * crease_cells["bilinear"], crease_cells
    cfg = _cfg("dem")
    shares = [np.mean(~traversable(generate(cfg, np.random.default_rng(s), UGV_FOOTPRINT_RADIUS_M).heights_m,
                                   0.0625, cap)[0]) for s in range(6)]
    assert max(shares) < 0.15 and np.mean(shares) < 0.05, shares


def test_ramp_and_mound_feet_are_rounded_so_the_slope_limit_decides() -> None:
    """A mound below the climbable slope, with a sharp foot, stops the nose at its foot (the approach
    check, ~11.7 deg at a crease); with the rounded foot of ``filleted_rise`` the UGV climbs it, and a
    mound above the limit stays untraversable on its flank."""
    from stereopath.envs.terrain_natural import filleted_rise, planar_part
    from stereopath.vehicle import APPROACH, SLOPE, VehicleCapability, traversable

    x = np.linspace(-1.0, 2.0, 3001)
    tan_s = math.tan(math.radians(17.0))
    h = filleted_rise(x, tan_s, 0.3)
    dh = np.diff(h) / np.diff(x)
    assert np.max(np.abs(np.diff(dh))) < 1e-3  # C1: no jump in slope
    assert np.all(dh >= -1e-12) and np.max(dh) <= tan_s + 1e-9 and h[0] == 0 and abs(h[-1] - 0.3) < 1e-12
    plane = planar_part(x, tan_s, 0.3)
    np.testing.assert_allclose(h[plane], tan_s * x[plane], atol=1e-12)
    cap = VehicleCapability()
    ax = np.arange(121) * 0.0625 - 3.75
    xs, ys = np.meshgrid(ax, ax)
    r = np.hypot(xs, ys)
    for slope_deg, climbable in ((17.0, True), (26.0, False)):
        t = math.tan(math.radians(slope_deg))
        sharp = np.clip((2.5 - r) * t, 0.0, 0.3)
        round_ = filleted_rise(2.5 - r, t, 0.3)
        flank = planar_part(2.5 - r, t, 0.3)
        _, rs_sharp = traversable(sharp, 0.0625, cap)
        _, rs_round = traversable(round_, 0.0625, cap)
        foot = np.abs(r - 2.5) < 0.1
        # the crease stops the nose (0.90 of the foot cells at 17 deg since the wheels' spheres rest on a slope
        # where they touch it, 2.5 mm higher than before at 17 deg; the bound was 0.9)
        assert np.mean((rs_sharp[foot] & APPROACH) > 0) > 0.85
        if climbable:
            assert np.mean(rs_round[foot | flank] == 0) > 0.97
        else:
            assert np.mean((rs_round[flank] & SLOPE) > 0) > 0.97


# --- user heightmaps: any elevation offset ---------------------------------------------------------------
def _map() -> np.ndarray:
    """A 161 x 161 natural relief of 0.4 m (heights in metres around 0)."""
    return natural_heights(StereoPathConfig(terrain="natural", terrain_relief_m=(0.4, 0.4), n_distractors=0),
                           np.random.default_rng(11))


def test_heightmap_offset_gives_the_same_scene_and_pixels() -> None:
    h = _map()
    runs = []
    for offset, datum in ((0.0, None), (3.0, None), (300.0, None), (300.0, 300.0)):
        env = gym.make("StereoPath-v0", heightmap=h + offset, heightmap_cell_m=0.0625, heightmap_datum_m=datum,
                       **SMALL)
        obs, _ = env.reset(seed=3)
        gt = env.unwrapped.ground_truth()
        runs.append((obs["left"].astype(int), gt))
        env.close()
    left0, gt0 = runs[0]
    assert left0.std() > 5  # a textured view, not a blank one
    for left, gt in runs[1:]:
        np.testing.assert_allclose(gt.heights_m, gt0.heights_m, atol=1e-9)
        np.testing.assert_array_equal(gt.kind, gt0.kind)
        assert gt.start_xy_m == gt0.start_xy_m and gt.goal_xy_m == gt0.goal_xy_m
        assert np.mean(left != left0) < 1e-3 and np.abs(left - left0).mean() < 0.1
    # a map whose top reaches the drone is refused, naming the datum
    with pytest.raises(ValueError, match="^heightmap_datum_m=0.0.*altitude_m"):
        StereoPathConfig(heightmap=h + 300.0, heightmap_cell_m=0.0625, heightmap_datum_m=0.0)


# --- the env, per family -----------------------------------------------------------------------------------
@pytest.mark.parametrize("family", _families())
def test_env_resets_and_steps_on_each_family(family: str) -> None:
    kw = dict(terrain=family, **SMALL)
    if family == "dem":
        kw["dem_path"] = str(DEM_TIF or DEM_NPY)
    env = gym.make("StereoPath-v0", **kw)
    try:
        obs, info = env.reset(seed=1)
        gt = env.unwrapped.ground_truth()
        assert obs["left"].shape == (320, 320, 3) and obs["left"].std() > 5
        pose0 = gt.ugv_pose.copy()
        for _ in range(10):
            obs, _, term, trunc, info = env.step(np.array([0.5, 0.0], np.float32))
            if term or trunc:
                break
        moved = math.dist(env.unwrapped.ground_truth().ugv_pose[:2], pose0[:2])
        assert moved > 0.05
        assert set(info["score"]) >= {"collisions"}
    finally:
        env.close()


# --- CLI --------------------------------------------------------------------------------------------------
class _Stop(Exception):
    pass


@pytest.fixture()
def map_files(tmp_path: Path) -> dict[str, Path]:
    h = _map() + 300.0  # absolute elevations: the CLI's maps are taken relative to their median
    files = {"npy": tmp_path / "m.npy", "npz": tmp_path / "m.npz", "tif": tmp_path / "m.tif"}
    np.save(files["npy"], h)
    np.savez(files["npz"], heights=h)
    cv2.imwrite(str(files["tif"]), h.astype(np.float32))
    png = np.zeros((161, 161), np.uint16)
    png[60:90, 60:90] = 1  # a 1 m plateau (grey levels: metres with --set heightmap_scale_m=1)
    files["png"] = tmp_path / "m.png"
    cv2.imwrite(str(files["png"]), png)
    files["tex"] = tmp_path / "tex.png"
    cv2.imwrite(str(files["tex"]), np.random.default_rng(0).integers(0, 255, (64, 64, 3), dtype=np.uint8))
    return files


@pytest.mark.parametrize("kind", ["npy", "npz", "tif", "png"])
def test_cli_episode_heightmap_each_file_type(kind: str, map_files: dict[str, Path], tmp_path: Path,
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    import stereopath.episode

    seen: dict[str, object] = {}

    def fake(seed: int, planner: str, map_kind: str, difficulty: str, env_kwargs: dict, **_: object) -> None:
        cfg = StereoPathConfig(**env_kwargs)
        seen["cfg"] = cfg
        seen["terrain"] = generate(cfg, np.random.default_rng(seed), UGV_FOOTPRINT_RADIUS_M)
        raise _Stop

    monkeypatch.setattr(stereopath.episode, "run_episode", fake)
    argv = ["episode", "--seed", "0", "--out", str(tmp_path / "out"), "--heightmap", str(map_files[kind]),
            "--heightmap-texture", str(map_files["tex"])] + (["--set", "heightmap_scale_m=1"] if kind == "png" else [])
    with pytest.raises(_Stop):
        main(argv)
    cfg, t = seen["cfg"], seen["terrain"]
    assert cfg.heightmap_path == str(map_files[kind]) and cfg.heightmap_cell_m == pytest.approx(0.0625)
    assert t.texture_rgb.shape == (64, 64, 3)
    if kind == "png":
        # the plateau's cliff is an obstacle; its 1.9 m wide top is ground (ground wherever it lies)
        assert t.heights_m[75, 75] == 1.0 and t.heights_m[10, 10] == 0.0 and t.kind[75, 60] != GROUND
    else:
        h = _map()
        tol = 1e-4 if kind == "tif" else 1e-9  # float32 in the GeoTIFF
        np.testing.assert_allclose(t.heights_m, h - np.median(h), atol=tol)


def test_cli_heightmap_cell_sets_the_arena_and_bad_files_exit_2(map_files: dict[str, Path], tmp_path: Path,
                                                                 capsys: pytest.CaptureFixture[str],
                                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    import stereopath.episode

    seen: dict[str, object] = {}

    def fake(seed: int, planner: str, map_kind: str, difficulty: str, env_kwargs: dict, **_: object) -> None:
        seen.update(env_kwargs)
        raise _Stop

    monkeypatch.setattr(stereopath.episode, "run_episode", fake)
    out = str(tmp_path / "out")
    with pytest.raises(_Stop):
        main(["episode", "--seed", "0", "--out", out, "--heightmap", str(map_files["npy"]), "--heightmap-cell-m",
              "0.05", "--set", "altitude_m=10"])
    assert seen["arena_size_m"] == pytest.approx(8.0) and seen["heightmap_cell_m"] == 0.05
    if DEM_NPY is not None:
        seen.clear()
        with pytest.raises(_Stop):
            main(["episode", "--seed", "0", "--out", out, "--dem", str(DEM_NPY)])
        assert seen["terrain"] == "dem" and seen["dem_path"] == str(DEM_NPY.resolve())
    (tmp_path / "junk.npy").write_text("no")
    cv2.imwrite(str(tmp_path / "rgb.png"), np.zeros((16, 16, 3), np.uint8))
    cases = [(["--heightmap", str(tmp_path / "missing.npy")], "--heightmap="),
             (["--heightmap", str(tmp_path / "junk.npy")], "not a readable .npy"),
             (["--heightmap", str(tmp_path / "rgb.png")], "one channel"),
             (["--heightmap", str(map_files["npz"]) + ":nothing"], "no array 'nothing'"),
             (["--heightmap-cell-m", "0.1"], "needs --heightmap"),
             (["--heightmap", str(map_files["npy"]), "--heightmap-texture", str(tmp_path / "missing.png")],
              "--heightmap-texture="),
             (["--terrain", "dem"], "--terrain dem: needs --dem"),
             (["--dem", str(tmp_path / "junk.npy")], "--dem="),
             (["--terrain", "natural", "--set", "terrain=blobs"], "give it once"),
             (["--set", "terrain=rocky"], "terrain='rocky' must be one of")]
    capsys.readouterr()
    for extra, text in cases:
        rc = main(["episode", "--seed", "0", "--out", out, *extra])
        err = capsys.readouterr().err.strip()
        assert rc == 2 and len(err.splitlines()) == 1 and text in err, (extra, err)
    # --set terrain=... works as the option does
    with pytest.raises(_Stop):
        main(["episode", "--seed", "0", "--out", out, "--set", "terrain=natural"])
    assert seen["terrain"] == "natural"


def test_cli_bench_takes_the_terrain_options(map_files: dict[str, Path], tmp_path: Path) -> None:
    import json

    out = tmp_path / "bench"
    rc = main(["bench", "--episode-fn", "test_bench:fake_episode", "--planners", "astar", "--maps", "stereo",
               "--workers", "0", "--quiet", "--figure-seeds", "0", "--seeds", "0", "--heightmap",
               str(map_files["npy"]), "--out", str(out)])
    assert rc == 0
    spec = json.loads((out / "sweep.json").read_text())
    settings = json.loads(spec["base_settings"]["default"])
    assert settings["heightmap_path"] == str(map_files["npy"]) and "--heightmap" in spec["command"]
    again = StereoPathConfig(**{k: tuple(v) if isinstance(v, list) else v for k, v in settings.items()})
    assert dataclasses.replace(again).heightmap_path == str(map_files["npy"])
