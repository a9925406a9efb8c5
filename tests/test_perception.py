"""Unit tests of perception/ that need no simulator: inputs, geometry, the detectors on synthetic
and real images, and the CLI on a pair that shows no marker and no goal."""

from __future__ import annotations

import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from stereopath.perception import (
    GoalNotFoundError,
    InsufficientDisparityError,
    MarkerNotFoundError,
    PerceptionConfig,
    StereoParams,
    UGVSpec,
    perceive,
)
from stereopath.perception.calibration import PixelWorldTransform, StereoCalibration
from stereopath.perception.corners import eliminate
from stereopath.perception.grid import GridSpec
from stereopath.perception.groundplane import fit_ground_plane
from stereopath.perception.image_map import grid_pixels, occupancy_grid
from stereopath.perception.kernels import components_with_stats
from stereopath.perception.lines import hough_segments, merge_endpoints
from stereopath.perception.marker_refine import _bilinear
from stereopath.perception.markers import detect_markers, make_detector, start_pose
from stereopath.perception.noise import noise_sigma
from stereopath.perception.subpixel import refine_disparity
from stereopath.perception.textureless import _smooth_rows
from stereopath.perception.traversability import traversability

ROOT = Path(__file__).resolve().parents[1]
ARUCO_DIR = ROOT.parent / "shared" / "external" / "aruco"

W = H = 320
FX = 400.0
BASELINE = 0.5
CAM_H = 10.0
D_GROUND = FX * BASELINE / CAM_H  # 20 px


def calib(**over) -> dict:
    cal = {"fx": FX, "fy": FX, "cx": (W - 1) / 2, "cy": (H - 1) / 2, "baseline_m": BASELINE,
           "image_size": (W, H), "camera_height_m": CAM_H}
    cal.update(over)
    return cal


def textured_pair(seed: int = 0, disparity: float = D_GROUND) -> tuple[np.ndarray, np.ndarray]:
    """A random-texture plane seen by a rectified pair with a constant (sub-pixel) disparity."""
    rng = np.random.default_rng(seed)
    base = cv2.resize(rng.integers(0, 256, (H // 4, (W + 64) // 4)).astype(np.float32), (W + 64, H),
                      interpolation=cv2.INTER_CUBIC)
    base = cv2.GaussianBlur(base, (0, 0), 1.0)
    xs = np.arange(W, dtype=np.float32)[None, :].repeat(H, 0)
    ys = np.arange(H, dtype=np.float32)[:, None].repeat(W, 1)
    left = cv2.remap(base, xs + 32, ys, cv2.INTER_LINEAR)
    right = cv2.remap(base, xs + 32 + np.float32(disparity), ys, cv2.INTER_LINEAR)
    to_rgb = lambda a: np.repeat(np.clip(a, 0, 255).astype(np.uint8)[:, :, None], 3, axis=2)  # noqa: E731
    return to_rgb(left), to_rgb(right)


# --- inputs ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("mutate, words", [
    (lambda l, r, c: (l, r[:-1], c), "differ in size"),
    (lambda l, r, c: (l.astype(np.float32), r, c), "dtype"),
    (lambda l, r, c: (np.zeros((0, 0, 3), np.uint8), r, c), "empty"),
    (lambda l, r, c: (l, r, {**c, "fx": 0.0}), "'fx'"),
    (lambda l, r, c: (l, r, {**c, "fx": -3.0}), "'fx'"),
    (lambda l, r, c: (l, r, {**c, "baseline_m": 0.0}), "'baseline_m'"),
    (lambda l, r, c: (l, r, {k: v for k, v in c.items() if k != "baseline_m"}), "baseline_m"),
    (lambda l, r, c: (l, r, {**c, "image_size": (W + 1, H)}), "image_size"),
    (lambda l, r, c: ([[1]], r, c), "numpy array"),
])
def test_bad_inputs_raise_value_error_naming_the_problem(mutate, words) -> None:
    left, right = textured_pair()
    a, b, c = mutate(left, right, calib())
    with pytest.raises(ValueError, match=words):
        perceive(a, b, c)


def test_config_validation_names_the_field() -> None:
    with pytest.raises(ValueError, match="climbable_slope_deg"):
        UGVSpec(climbable_slope_deg=0.0)
    with pytest.raises(ValueError, match="block_size_px"):
        StereoParams(block_size_px=4)
    with pytest.raises(ValueError, match="num_disparities"):
        StereoParams(num_disparities=20)
    with pytest.raises(ValueError, match="arena_size_m"):
        PerceptionConfig(arena_size_m=-1.0)


# --- geometry --------------------------------------------------------------------------------------
def test_transform_round_trip_and_conventions() -> None:
    cal = StereoCalibration.from_dict(calib())
    tr = PixelWorldTransform.from_calibration(cal, CAM_H)
    pts = np.array([[1.0, 2.0, 0.0], [-3.0, -1.5, 0.4], [0.0, 0.0, -0.3]])
    uv = tr.world_to_pixel(pts)
    back = tr.pixel_to_world(uv, tr.depth_of_world(pts))
    assert np.allclose(back, pts, atol=1e-9)
    # image column grows with +x, row with -y; the left camera sits at x = -B/2
    assert uv[0, 0] > cal.cx and uv[0, 1] < cal.cy
    centre = tr.pixel_to_plane(np.array([[cal.cx, cal.cy]]), 0.0)[0]
    assert np.allclose(centre, [-BASELINE / 2, 0.0, 0.0])


def test_grid_follows_conventions() -> None:
    g = GridSpec.covering(-5, 5, -5, 5, 0.0625)
    assert g.shape == (161, 161) and g.origin_m == (-5.0, -5.0)
    rc = g.world_to_cell(np.array([[-5.0, -5.0], [0.0, 0.0], [5.0, -5.0], [0.031, 0.032]]))
    assert rc.tolist() == [[0, 0], [80, 80], [0, 160], [81, 80]]
    assert np.allclose(g.cell_to_world(rc[:3]), [[-5, -5], [0, 0], [5, -5]])


def test_ground_plane_ignores_obstacles() -> None:
    rng = np.random.default_rng(1)
    x, y = rng.uniform(-5, 5, 5000), rng.uniform(-5, 5, 5000)
    z = 0.2 + 0.01 * x - 0.02 * y + rng.normal(0, 0.01, x.size)
    z[:800] += rng.uniform(0.3, 0.7, 800)  # hills and boxes: a minority
    gp = fit_ground_plane(x, y, z)
    assert gp is not None
    assert abs(gp.a - 0.2) < 0.005 and abs(gp.b - 0.01) < 0.002 and abs(gp.c + 0.02) < 0.002


def test_noise_estimate_tracks_added_noise() -> None:
    left, _ = textured_pair()
    gray = cv2.cvtColor(left, cv2.COLOR_RGB2GRAY).astype(np.float64)
    rng = np.random.default_rng(0)
    for sigma in (4.0, 10.0):
        noisy = np.clip(gray + rng.normal(0, sigma, gray.shape), 0, 255).astype(np.uint8)
        assert abs(noise_sigma(noisy) - sigma) < 0.35 * sigma


# --- stereo ------------------------------------------------------------------------------------------
def test_subpixel_step_removes_pixel_locking() -> None:
    left, right = textured_pair(disparity=20.3)
    gl, gr = cv2.cvtColor(left, cv2.COLOR_RGB2GRAY), cv2.cvtColor(right, cv2.COLOR_RGB2GRAY)
    start = np.full(gl.shape, 20.0, np.float32)  # an integer-locked estimate
    out = refine_disparity(gl, gr, start, (11, 11), 1.0, 1, (40, 280, 60, 280))
    d = out.disparity_px[40:280, 60:280]
    assert np.nanmedian(np.abs(d - 20.3)) < 0.03


def test_subpixel_bands_agree_with_one_pass() -> None:
    left, right = textured_pair(disparity=20.3)
    gl, gr = cv2.cvtColor(left, cv2.COLOR_RGB2GRAY), cv2.cvtColor(right, cv2.COLOR_RGB2GRAY)
    start = np.full(gl.shape, 20.0, np.float32)
    start[150:170, 100:140] = np.nan  # a hole across the cut between the bands
    roi = (40, 280, 60, 280)
    one = refine_disparity(gl, gr, start, (11, 11), 1.0, 9, roi)
    for bands in (2, 3):
        split = refine_disparity(gl, gr, start, (11, 11), 1.0, 9, roi, bands=bands)
        a, b = one.disparity_px, split.disparity_px
        assert np.array_equal(np.isfinite(a), np.isfinite(b))
        ok = np.isfinite(a)
        assert np.abs(a[ok] - b[ok]).max() < 1e-4  # only the running sums' last bits differ
        assert split.low_texture_fraction == one.low_texture_fraction
        assert abs(split.median_residual_px - one.median_residual_px) < 0.02  # other rows sampled


def test_flat_textured_pair_gives_flat_map_and_reports_missing_start_and_goal() -> None:
    left, right = textured_pair(disparity=D_GROUND)
    scene = perceive(left, right, calib(), PerceptionConfig(arena_size_m=6.0))
    assert scene.stereo_ok, scene.status
    h = scene.height_m[scene.valid]
    assert np.median(np.abs(h)) < 0.03
    assert scene.start is None and "marker" in (scene.start_error or "")
    assert scene.goal is None and scene.goal_error
    with pytest.raises(MarkerNotFoundError):
        scene.require_start()
    with pytest.raises(GoalNotFoundError):
        scene.require_goal()
    assert scene.status["start"].startswith("not_found") and scene.status["goal"].startswith("not_found")
    assert not scene.obstacles[20:-20, 20:-20].any()
    assert scene.timings_s["total"] > 0 and "sgbm" in scene.timings_s


def test_unmatchable_pair_is_a_status_not_a_crash() -> None:
    left, _ = textured_pair(0)
    right, _ = textured_pair(99)  # unrelated images
    flat = np.full_like(left, 128)
    for a, b in ((left, right), (flat, flat)):
        scene = perceive(a, b, calib(), PerceptionConfig(arena_size_m=6.0))
        if not scene.stereo_ok:
            with pytest.raises(InsufficientDisparityError):
                scene.require_stereo()
            assert "insufficient_disparity" in scene.status["stereo"]
        assert not scene.reliability.reliable
    json.dumps(scene.to_json_dict())


# --- traversability ----------------------------------------------------------------------------------
def test_traversability_marks_hill_pit_and_box_but_not_gentle_ground() -> None:
    cell = 0.0625
    g = GridSpec.covering(-3, 3, -3, 3, cell)
    xs, ys = g.centres_m()
    rng = np.random.default_rng(3)
    h = 0.005 * np.sin(xs) + rng.normal(0, 0.01, xs.shape)
    r1 = np.hypot(xs + 1.5, ys)
    h += 0.5 * np.clip((0.8 - r1) / 0.4, 0, 1)  # hill, 51 deg flanks
    r2 = np.hypot(xs - 1.5, ys - 1.0)
    h -= 0.5 * np.clip((0.7 - r2) / 0.35, 0, 1)  # pit
    box = (np.abs(xs - 1.0) < 0.3) & (np.abs(ys + 1.5) < 0.3)
    h[box] += 0.4
    known = np.ones_like(box)
    tm = traversability(h.astype(np.float32), known, (r1 > 1.0) & (r2 > 0.9) & ~box, known, cell, 15.0, 0.04,
                        3.0, 0.19, 0.03, True, 0.1)
    truth = (r1 < 0.8) | (r2 < 0.7) | box
    recall = (tm.obstacle & truth).sum() / truth.sum()
    precision = (tm.obstacle & truth).sum() / tm.obstacle.sum()
    assert recall > 0.97 and precision > 0.9, (recall, precision)
    # the flat tops of the hill and the floor of the pit are obstacles too (elevation filter)
    assert tm.obstacle[(r1 < 0.3)].all() and tm.obstacle[(r2 < 0.3)].all()


# --- features ------------------------------------------------------------------------------------------
def test_endpoint_merging_and_elimination() -> None:
    segs = np.array([[[0, 0], [10, 0]], [[10.5, 0.4], [10.5, 10]], [[30, 30], [40, 30]]], float)
    merged, nodes, keep = merge_endpoints(segs, 1.0)
    assert keep.all() and len(nodes) == 5
    assert np.allclose(merged[0, 1], merged[1, 0])
    kept = eliminate(np.array([100.0, 130.0, np.nan, 104.0]), [101.0, 160.0], 4.0)
    assert kept.tolist() == [True, False, False, True]


def test_endpoint_clusters_are_single_linkage_chains() -> None:
    # 0-1 and 1-2 are within the radius, 0-2 is not: one chain, one node at the three ends' centroid
    segs = np.array([[[0.0, 0.0], [50.0, 50.0]], [[0.9, 0.0], [80.0, 0.0]], [[1.8, 0.0], [0.0, 90.0]]])
    merged, nodes, keep = merge_endpoints(segs, 1.0)
    assert len(nodes) == 4 and keep.all()
    assert np.allclose(merged[:, 0], [0.9, 0.0])
    # a segment whose two ends fall into one node is dropped
    merged, nodes, keep = merge_endpoints(np.array([[[5.0, 5.0], [5.5, 5.0]], [[20.0, 0.0], [30.0, 0.0]]]), 1.0)
    assert keep.tolist() == [False, True] and len(merged) == 1 and len(nodes) == 3


def test_long_hough_segments_are_split_into_equal_pieces() -> None:
    edges = np.zeros((100, 300), bool)
    edges[50, 20:261] = True  # one 240 px line
    segs = hough_segments(edges, 30, 20.0, 3.0, 100.0, 10)
    assert segs.shape == (3, 2, 2)  # ceil(240 / 100) pieces, end to end
    lengths = np.linalg.norm(segs[:, 1] - segs[:, 0], axis=1)
    assert np.allclose(lengths, lengths[0]) and np.allclose(segs[1:, 0], segs[:-1, 1])
    assert abs(segs[:, :, 0].min() - 20) <= 1 and abs(segs[:, :, 0].max() - 260) <= 1


def test_scanline_smoothing_is_median_then_mean_of_five() -> None:
    v = np.array([10, 10, 10, 30, 10, 10, 12, 12, 12, 12], np.float32)  # one outlier
    out = _smooth_rows(v)
    pad = np.pad(v, 2, mode="edge")
    med = np.array([np.median(pad[i:i + 5]) for i in range(len(v))], np.float32)
    pad2 = np.pad(med, 2, mode="edge")
    ref = np.array([pad2[i:i + 5].mean() for i in range(len(v))], np.float32)
    assert out.dtype == np.float32 and np.allclose(out, ref, rtol=0, atol=1e-6)
    assert out[3] < 11  # the outlier is gone


def test_template_sampler_reproduces_remap_bilinear() -> None:
    rng = np.random.default_rng(5)
    img = rng.random((40, 50, 3)).astype(np.float32)
    xs = rng.uniform(-1.5, 50.5, 2000).astype(np.float32)
    ys = rng.uniform(-1.5, 40.5, 2000).astype(np.float32)
    ref = cv2.remap(img, xs.reshape(1, -1), ys.reshape(1, -1), cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_CONSTANT, borderValue=0).reshape(-1, 3)
    got = np.array([_bilinear(img, float(x), float(y)) for x, y in zip(xs, ys, strict=True)])
    assert np.abs(got - ref).max() < 1e-6


def test_components_with_stats_match_opencv() -> None:
    rng = np.random.default_rng(11)
    masks = [(rng.random((60 + i, 90 - i)) < q).astype(np.uint8) for i, q in enumerate((0.05, 0.3, 0.55, 0.8, 1.0))]
    masks.append(np.zeros((20, 30), np.uint8))
    for m in masks:
        n0, l0, s0, _ = cv2.connectedComponentsWithStats(m, connectivity=8)
        n1, l1, s1 = components_with_stats(m, 8)
        has = s0[:, cv2.CC_STAT_AREA] > 0  # a label without pixels has all-zero stats here
        assert n1 == n0 and np.array_equal(l1, l0) and np.array_equal(s1[has], s0[has]) and not s1[~has].any()


def test_occupancy_grid_of_a_window_matches_the_whole_frame() -> None:
    t = PixelWorldTransform.from_calibration(StereoCalibration.from_dict(calib()), CAM_H)
    grid = GridSpec.covering(-3.0, 3.0, -3.0, 3.0, 0.1)
    mask = np.zeros((H, W), bool)
    mask[100:140, 150:200] = True
    mask[60:70, 60:75] = True
    full = occupancy_grid(mask, t, grid, 0.0)
    v0, v1, u0, u1 = 40, 280, 30, 290
    assert full.any()
    assert np.array_equal(occupancy_grid(mask[v0:v1, u0:u1], t, grid, 0.0, (u0, v0)), full)
    pixels = grid_pixels(t, grid, 0.0)
    assert np.array_equal(occupancy_grid(mask[v0:v1, u0:u1], t, grid, 0.0, (u0, v0), pixels), full)


# --- markers -----------------------------------------------------------------------------------------------
EXPECTED_IDS = {
    "singlemarkersoriginal.jpg": {23, 40, 62, 98, 124, 203},
    "img_00.jpg": set(range(17)), "img_02.jpg": set(range(17)), "choriginal.jpg": set(range(17)),
    "chocclusion_original.jpg": set(range(11)) | {12, 15},
}


@pytest.mark.parametrize("name", sorted(EXPECTED_IDS))
def test_real_photographs_give_exactly_the_documented_ids(name: str) -> None:
    path = ARUCO_DIR / name
    if not path.exists():
        pytest.skip(f"external test data missing: {path}")
    img = cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB)
    found = detect_markers(img, make_detector("DICT_6X6_250", subpixel=True))
    ids = [m.marker_id for m in found]
    assert sorted(ids) == sorted(EXPECTED_IDS[name])  # exactly these, each once


def test_synthetic_marker_pose_and_heading() -> None:
    cal = StereoCalibration.from_dict(calib())
    tr = PixelWorldTransform.from_calibration(cal, CAM_H)
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    marker = cv2.aruco.generateImageMarker(dictionary, 7, 240)
    quad = np.full((284, 284), 255, np.uint8)
    quad[22:262, 22:262] = marker
    img = np.full((H, W), 140, np.uint8)
    for yaw_deg in (0.0, 33.0, -120.0):
        yaw = math.radians(yaw_deg)
        centre = np.array([0.8, -0.6])
        side = 0.9  # a 0.9 m black square 0.2 m above the ground
        half = 0.5 * side * 284 / 240
        fwd, left = np.array([math.cos(yaw), math.sin(yaw)]), np.array([-math.sin(yaw), math.cos(yaw)])
        corners_w = [centre - half * fwd + half * left, centre + half * fwd + half * left,
                     centre + half * fwd - half * left, centre - half * fwd - half * left]
        uv = tr.world_to_pixel(np.array([[*c, 0.2] for c in corners_w])).astype(np.float32)
        src = np.float32([[0, 0], [283, 0], [283, 283], [0, 283]])
        warp = cv2.getPerspectiveTransform(src, uv)
        sim = cv2.warpPerspective(quad, warp, (W, H), dst=img.copy(), borderMode=cv2.BORDER_TRANSPARENT)
        found = detect_markers(sim, make_detector("DICT_4X4_50", True, 36.0))
        assert [m.marker_id for m in found] == [7]
        pose = start_pose(found[0], tr, 0.2, 0.0)
        assert math.hypot(pose.x_m - centre[0], pose.y_m - centre[1]) < 0.02
        assert abs(math.degrees((pose.yaw_rad - yaw + math.pi) % (2 * math.pi) - math.pi)) < 1.0


# --- the CLI on a pair with no marker and no goal ---------------------------------------------------------
def test_cli_on_an_ordinary_pair_writes_everything_and_says_what_is_missing(tmp_path: Path) -> None:
    from stereopath import perceive_cmd

    left, right = textured_pair(5)
    cv2.imwrite(str(tmp_path / "l.png"), cv2.cvtColor(left, cv2.COLOR_RGB2BGR))
    cv2.imwrite(str(tmp_path / "r.png"), cv2.cvtColor(right, cv2.COLOR_RGB2BGR))
    (tmp_path / "calib.json").write_text(json.dumps({"fx": FX, "fy": FX, "cx": (W - 1) / 2, "cy": (H - 1) / 2,
                                                     "baseline_m": BASELINE}))
    import argparse

    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers()
    perceive_cmd.add_parser(sub)
    out = tmp_path / "out"
    args = parser.parse_args(["perceive", str(tmp_path / "l.png"), str(tmp_path / "r.png"), "--calib",
                              str(tmp_path / "calib.json"), "--out", str(out)])
    assert perceive_cmd.run(args) == 0
    disp = np.load(out / "disparity.npy")
    depth = np.load(out / "depth.npy")
    assert disp.dtype == np.float32 and disp.shape == (H, W) and np.isnan(disp).any()
    assert np.nanmedian(np.abs(disp - D_GROUND)) < 0.1
    assert np.nanmedian(np.abs(depth - CAM_H)) < 0.1  # the camera height was estimated from the ground
    scene = json.loads((out / "scene.json").read_text())
    assert scene["start"] is None and scene["goal"] is None
    assert set(scene["not_found"]) == {"start", "goal"}
    assert "camera_height_estimated" in scene["reliability"]["flags"]
    assert cv2.imread(str(out / "overlay.png")).shape == (H, W, 3)
    # a broken calibration is an input error: exit code 2, no traceback
    (tmp_path / "bad.json").write_text(json.dumps({"fx": -1, "fy": FX, "cx": 1, "cy": 1, "baseline_m": 1}))
    bad = parser.parse_args(["perceive", str(tmp_path / "l.png"), str(tmp_path / "r.png"), "--calib",
                             str(tmp_path / "bad.json"), "--out", str(out)])
    assert perceive_cmd.run(bad) == 2


def test_compiled_lk_kernels_match_opencv() -> None:
    """The fused sub-pixel kernels compute what OpenCV's remap / Sobel / boxFilter compute."""
    from stereopath.perception.subpixel import _box_sum, _lk_terms
    rng = np.random.default_rng(3)
    lf = cv2.GaussianBlur(rng.uniform(0, 255, (60, 80)).astype(np.float32), (0, 0), 1.5)
    rf = cv2.GaussianBlur(rng.uniform(0, 255, (60, 100)).astype(np.float32), (0, 0), 1.5)
    d = (15.0 + 3.0 * rng.random((60, 80))).astype(np.float32)
    keep = (rng.random((60, 80)) > 0.1).astype(np.float32)
    s, e, eg, gg = (np.empty((60, 80), np.float32) for _ in range(4))
    _lk_terms(lf, rf, d, 20, keep, True, s, e, eg, gg)
    base = np.broadcast_to(np.arange(20, 100, dtype=np.float32), (60, 80)) - d
    rows = np.ascontiguousarray(np.broadcast_to(np.arange(60, dtype=np.float32)[:, None], (60, 80)))
    rw = cv2.remap(rf, np.ascontiguousarray(base), rows, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    g = cv2.Sobel(rw + lf, cv2.CV_32F, 1, 0, ksize=3, scale=0.0625) * keep
    # the same bilinear warp up to OpenCV's 1/32-px position rounding, then the same products
    slope = np.abs(cv2.Sobel(rw, cv2.CV_32F, 1, 0, ksize=1)) * 0.5
    assert np.mean(np.abs(e - (lf - rw))) <= np.mean(slope) / 32.0
    assert np.median(np.abs(gg - g * g) / np.maximum(g * g, 1.0)) < 0.01
    np.testing.assert_allclose(eg * eg, e * e * gg, rtol=1e-3, atol=1e-2)  # eg = e * g, gg = g * g
    np.testing.assert_allclose(_box_sum(gg, 11, 7, np.empty_like(gg)),
                               cv2.boxFilter(gg, -1, (11, 7), normalize=False), rtol=1e-4, atol=1e-1)


def test_compiled_splat_matches_numpy_reference() -> None:
    """The fused height-map splat puts the same samples in the same cells as the numpy steps."""
    from stereopath.perception.heightmap import _splat, _splat_disparity, pixel_world_points
    cal = {"fx": 400.0, "fy": 400.0, "cx": 200.0, "cy": 150.0, "baseline_m": 0.3, "camera_height_m": 6.0}
    transform = PixelWorldTransform.from_calibration(StereoCalibration.from_dict(cal), 6.0)
    grid = GridSpec.covering(-3.0, 3.0, -2.0, 2.0, 0.0625)
    rng = np.random.default_rng(5)
    disp = (20.0 + rng.random((300, 400))).astype(np.float32)
    disp[rng.random(disp.shape) < 0.2] = np.nan
    drop = rng.random(disp.shape) < 0.1
    roi = (10, 290, 20, 380)
    for k in (1, 2):
        ref_d = np.where(drop, np.float32(np.nan), disp)
        cnt_ref, tot_ref = _splat(grid, *pixel_world_points(transform, ref_d, roi, k))
        v0, v1, u0, u1 = roi
        cnt, tot = _splat_disparity(disp[v0:v1, u0:u1], drop[v0:v1, u0:u1], True, u0, v0, k,
                                    transform.fx * transform.baseline_m, transform.cx, transform.cy, transform.fx,
                                    transform.fy, transform.rotation.astype(float), transform.position_m.astype(float),
                                    float(grid.origin_m[0]), float(grid.origin_m[1]), grid.cell_size_m, *grid.shape)
        assert cnt.sum() == cnt_ref.sum()
        assert np.abs(cnt - cnt_ref).sum() <= 0.001 * cnt.sum()  # cell-boundary rounding only
        both = (cnt == cnt_ref) & (cnt > 0)
        np.testing.assert_allclose(tot[both] / cnt[both], tot_ref[both] / cnt_ref[both], atol=1e-4)
