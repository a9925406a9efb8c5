"""The heading-aware truth (issue "the ruler"): per-heading verdicts on analytic terrain, resolution
independence (plain ramps and a real DEM window at any sampling), the kind map's summary classes, the
scoring at the UGV's actual heading, the heading-aware optimal route, and the one vehicle spec."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest

from stereopath.envs.config import StereoPathConfig
from stereopath.envs.route import heading_route_length_m
from stereopath.envs.terrain import (
    GROUND,
    HILL,
    PIT,
    Terrain,
    classify_truth,
    generate,
)
from stereopath.envs.truth import CONDITIONAL
from stereopath.vehicle import (
    SLOPE,
    SLOPE_ENVELOPE_DEG,
    UGV,
    VehicleCapability,
    heading_index,
    resample_to_rule_cell,
    traversable_by_heading,
)

ROOT = Path(__file__).resolve().parents[1]
CAP = VehicleCapability()
WORST, BEST = min(SLOPE_ENVELOPE_DEG), max(SLOPE_ENVELOPE_DEG)


def _ramp(cell_m: float, slope_deg: float, side_m: float = 4.0, diagonal: bool = False) -> np.ndarray:
    n = int(round(side_m / cell_m)) + 1
    xs = (np.arange(n) - n // 2) * cell_m
    X, Y = np.meshgrid(xs, xs)
    u = (X + Y) / math.sqrt(2) if diagonal else X
    return u * math.tan(math.radians(slope_deg))


def _inner(a: np.ndarray, cell_m: float, keep_m: float = 0.6) -> np.ndarray:
    k = int(math.ceil(keep_m / cell_m))
    return a[k:-k, k:-k]


def test_per_heading_verdicts_follow_the_measured_envelope() -> None:
    """On a plane ramp rising along +x, heading k (k * 22.5 deg) passes exactly where the ramp's slope is
    below the envelope at that direction of travel (0 = uphill, 180 = downhill)."""
    for slope in (20.0, 21.5, 23.0, 25.0, 27.0, 30.0, 33.0):
        ok, reasons = traversable_by_heading(_ramp(0.0625, slope), 0.0625)
        c = ok.shape[0] // 2
        for k in range(16):
            phi = abs(math.remainder(k * 22.5, 360.0))
            limit = CAP.slope_limit_deg(phi)
            if abs(slope - limit) < 0.3:
                continue  # within the interpolation's noise of the limit
            assert bool(ok[c, c] >> k & 1) == (slope < limit), (slope, k, limit)
        if slope > WORST + 0.3:
            assert reasons[c, c] & SLOPE


def test_forward_and_reverse_differ() -> None:
    """The caster sits behind the axle: a 22 deg ramp is climbable straight up, not straight down."""
    ok, _ = traversable_by_heading(_ramp(0.0625, 22.0), 0.0625)
    c = ok.shape[0] // 2
    assert ok[c, c] & 1 and not ok[c, c] >> 8 & 1


@pytest.mark.parametrize("cell_m", [0.02, 0.04, 0.0625, 0.1, 0.125, 0.2, 0.25])
@pytest.mark.parametrize("diagonal", [False, True])
def test_plain_ramps_classify_the_same_at_any_cell(cell_m: float, diagonal: bool) -> None:
    """Below the envelope's minimum - 1 deg a ramp is ground everywhere (away from the edge), above it + 1
    deg it is ground nowhere (it fails downhill), above the envelope's maximum + 1 deg every heading fails;
    at 0.02 to 0.25 m cells alike (a coarse grid's slope is not read as a step)."""
    for slope, expect in ((WORST - 1.0, "ground"), (WORST + 1.0, "conditional"), (BEST + 1.0, "obstacle")):
        kind = _inner(classify_truth(_ramp(cell_m, slope, diagonal=diagonal), cell_m, 21.0, 0.04).kind, cell_m)
        if expect == "ground":
            assert np.all(kind == GROUND), (cell_m, slope)
        elif expect == "conditional":
            assert np.all(kind == CONDITIONAL), (cell_m, slope)
        else:
            assert np.all(np.isin(kind, (HILL, PIT))), (cell_m, slope)


def test_a_coarse_user_heightmap_is_free_and_refined() -> None:
    """A 10 deg ramp at 0.25 m and a 19 deg ramp at 0.125 m (refused as "no free ground" before the rule was
    resolution-independent): free away from the edge, the env's grid refined to the rule's cell."""
    for cell, slope in ((0.25, 10.0), (0.125, 19.0)):
        n = int(round(8.0 / cell)) + 1
        xs = np.arange(n) * cell
        h = np.meshgrid(xs, xs)[0] * math.tan(math.radians(slope))
        cfg = StereoPathConfig(heightmap=h - np.median(h), heightmap_cell_m=cell, arena_size_m=8.0)
        t = generate(cfg, np.random.default_rng(0), UGV.footprint_radius_m)
        assert t.cell_size_m == pytest.approx(0.0625) and t.heights_m.shape == (129, 129)
        assert np.all(_inner(t.kind, t.cell_size_m) == GROUND), (cell, slope)
        # the refined grid keeps the user's samples at its nodes
        k = round(cell / t.cell_size_m)
        np.testing.assert_allclose(t.heights_m[::k, ::k], h - np.median(h), atol=1e-12)


def _dem() -> Path | None:
    env = os.environ.get("STEREOPATH_EXTERNAL")
    cands = ([Path(env) / "dem/hydrosheds_dem.npy"] if env else []) + [
        d / "shared/external/dem/hydrosheds_dem.npy" for d in (ROOT.parent, ROOT.parent.parent)]
    return next((c for c in cands if c.exists()), None)


@pytest.mark.skipif(_dem() is None, reason="external DEM missing: ../shared/external/dem/hydrosheds_dem.npy")
def test_a_dem_window_classifies_the_same_resampled() -> None:
    """Windows of the real DEM (33 x 33 samples at 0.2 m, 0.5 m of relief) given at their own cell and
    resampled bilinearly 2x and 4x: the kind map at the window's nodes differs on at most 2 % of them."""
    dem = np.load(_dem()).astype(float)
    rng = np.random.default_rng(7)
    for _ in range(3):
        r0, c0 = rng.integers(0, dem.shape[0] - 33, size=2)
        w = dem[r0:r0 + 33, c0:c0 + 33]
        w = (w - np.median(w)) / np.ptp(w) * 0.5
        base = classify_truth(w, 0.2, 21.0, 0.04).kind
        for f in (2, 4):
            fine, cell, k = resample_to_rule_cell(w, 0.2 / 0.0625 * 0.0625)  # the rule's own refinement
            assert k == 4 and cell == pytest.approx(0.05)
            n = 32 * f + 1
            t = np.arange(n) / f
            i0 = np.minimum(t.astype(int), 31)
            a = (t - i0)
            rows = (1 - a)[:, None] * w[i0] + a[:, None] * w[i0 + 1]
            given = (1 - a)[None, :] * rows[:, i0] + a[None, :] * rows[:, i0 + 1]  # the user's 2x / 4x resampling
            kind = classify_truth(given, 0.2 / f, 21.0, 0.04).kind[::f, ::f]
            assert np.mean(kind != base) <= 0.02, f


def test_kind_summarises_the_headings_and_ground_is_ground_wherever_it_lies() -> None:
    """GROUND where every heading passes, HILL / PIT where none does, CONDITIONAL between; a flat floor
    inside a ring of cliffs (cut off from the rest) stays GROUND: no connectivity labelling."""
    n = 81
    xs = (np.arange(n) - n // 2) * 0.0625
    X, Y = np.meshgrid(xs, xs)
    r = np.hypot(X, Y)
    h = np.where((r > 0.9) & (r < 1.05), 0.4, 0.0)  # a 0.4 m high, 0.15 m thin wall ring around a flat floor
    t = classify_truth(h, 0.0625, 21.0, 0.04)
    assert t.kind[n // 2, n // 2] == GROUND  # the enclosed floor
    assert t.kind[n // 2, n // 2 + 15] in (HILL, PIT)  # on the wall: every heading fails
    full = np.uint32((1 << 16) - 1)
    assert np.array_equal(t.kind == GROUND, t.heading_ok == full)
    assert np.array_equal(np.isin(t.kind, (HILL, PIT)), t.heading_ok == 0)
    assert np.array_equal(t.kind == CONDITIONAL, (t.heading_ok != 0) & (t.heading_ok != full))


def test_collision_is_the_entry_into_a_cell_failing_at_the_actual_heading() -> None:
    """On a 23 deg ramp rising along +x (fails downhill, passes uphill and across): driving up or across
    counts nothing; turning to face downhill on the same cell is one entry, counted once while it lasts."""
    from stereopath.envs.scoring import Scorer

    h = _ramp(0.0625, 23.0, side_m=6.0)
    t = classify_truth(h, 0.0625, 21.0, 0.04)
    n = h.shape[0]
    half = (n - 1) * 0.0625 / 2
    terrain = Terrain(h, t.kind, 0.0625, (-half, -half), (-1.0, 0.0), 0.0, (1.0, 0.0), 0.3,
                      np.zeros((1, 1, 3), np.uint8), free_for_ugv=t.kind == GROUND)
    terrain.set_truth(t)
    sc = Scorer(terrain, 1.0, UGV.footprint_radius_m)
    sc.start(-1.0, 0.0)
    assert sc.update(-0.5, 0.0, 0.0, 0.05, set()) == {"pit": 0, "hill": 0, "box": 0}  # uphill
    assert sum(sc.update(-0.5, 0.0, math.pi / 2, 0.05, set()).values()) == 0  # across
    assert sum(sc.update(-0.5, 0.0, math.pi, 0.05, set()).values()) == 1  # facing downhill: an entry
    assert sum(sc.update(-0.4, 0.0, math.pi, 0.05, set()).values()) == 0  # the same entry
    assert sum(sc.update(-0.4, 0.0, 0.0, 0.05, set()).values()) == 0  # uphill again: out
    assert sum(sc.update(-0.3, 0.0, math.pi + 0.1, 0.05, set()).values()) == 1  # a second entry
    assert heading_index(math.pi + 0.1) == 8 and heading_index(-0.2) == 15


def test_the_heading_aware_route_uses_conditional_cells_one_way() -> None:
    """A smooth 23 deg ramp band across the arena (passes uphill, fails downhill): from its foot to its top
    the heading-aware route crosses it straight; from the top down it must go diagonally (straight down
    fails; 45 deg off the fall line passes, the envelope there is 28 deg), so it is longer; the conservative
    free space (every heading) has no route either way."""
    import cv2

    n = 97
    xs = (np.arange(n) - n // 2) * 0.0625
    X, _ = np.meshgrid(xs, xs)
    h = np.clip((X + 0.6) * math.tan(math.radians(23.0)), 0.0, 0.5)
    h = cv2.GaussianBlur(h, (0, 0), sigmaX=0.15 / 0.0625, borderType=cv2.BORDER_REPLICATE)
    gy, gx = np.gradient(h, 0.0625)
    h *= math.tan(math.radians(23.0)) / float(np.max(np.hypot(gx, gy)))  # steepest: 23 deg
    t = classify_truth(h, 0.0625, 21.0, 0.04)
    clear = np.ones(h.shape, bool)
    clear[[0, -1], :] = clear[:, [0, -1]] = False
    foot, top = (n // 2, 20), (n // 2, n - 21)
    up = heading_route_length_m(t.heading_ok, clear, 0.0625, 16, foot, top)
    down = heading_route_length_m(t.heading_ok, clear, 0.0625, 16, top, foot)
    assert math.isfinite(up) and up == pytest.approx((top[1] - foot[1]) * 0.0625, rel=0.05)
    assert math.isfinite(down) and down > up + 0.2
    row = t.heading_ok[n // 2, 30:60]
    assert np.any((row >> 8 & 1) == 0) and np.all(row & 1)  # the band fails straight down, passes straight up
    assert np.all(t.kind[:, 40:50] == CONDITIONAL)  # its steep middle: no conservative route across


def test_one_vehicle_spec_everywhere() -> None:
    """The env's footprint, its info["ugv"], the scoring's footprint points and perception's UGVSpec come from
    stereopath.vehicle.UGV; the config's slope field moves pitch (up and down) and roll alike in the truth and
    in perception's vehicle map."""
    import gymnasium as gym

    import stereopath  # noqa: F401
    from stereopath.envs.scoring import footprint_points_body
    from stereopath.envs.stereo_path_env import UGV_FOOTPRINT_RADIUS_M
    from stereopath.perception.config import PerceptionConfig, UGVSpec
    from stereopath.perception.vehicle_map import vehicle_obstacle_map

    assert UGV_FOOTPRINT_RADIUS_M == UGV.footprint_radius_m == 0.29
    assert (UGV.footprint_length_m, UGV.footprint_width_m) == (0.40, 0.41)
    pts = footprint_points_body()
    assert np.ptp(pts[:, 0]) == UGV.footprint_length_m and np.ptp(pts[:, 1]) == pytest.approx(UGV.footprint_width_m)
    spec = UGVSpec()
    assert (spec.footprint_radius_m, spec.length_m, spec.width_m) == (
        UGV.footprint_radius_m, UGV.footprint_length_m, UGV.footprint_width_m)
    env = gym.make("StereoPath-v0", ugv_climbable_slope_deg=15.0, image_width_px=256, image_height_px=256)
    try:
        _, info = env.reset(seed=0)
    finally:
        env.close()
    pc = PerceptionConfig.from_ugv_info(info["ugv"])
    assert pc.ugv.climbable_slope_deg == 15.0 and pc.ugv.footprint_radius_m == UGV.footprint_radius_m
    cap = VehicleCapability(climbable_slope_deg=15.0)
    scale = math.tan(math.radians(15.0)) / math.tan(math.radians(21.0))
    for phi in (0.0, 90.0, 180.0):  # pitch up, roll, pitch down: each scaled alike
        assert math.tan(math.radians(cap.slope_limit_deg(phi))) == pytest.approx(
            scale * math.tan(math.radians(VehicleCapability().slope_limit_deg(phi))))
    # a cross slope just above the scaled roll limit: the truth and perception's vehicle map both reject it,
    # just below both accept it (perception on the same heights, no noise)
    for d, expect_free in ((-1.0, True), (1.0, False)):
        n = 65
        xs = (np.arange(n) - n // 2) * 0.0625
        X, Y = np.meshgrid(xs, xs)
        h = Y * math.tan(math.radians(cap.climbable_roll_deg + d))
        truth = classify_truth(h, 0.0625, 15.0, 0.04)
        c = n // 2
        across = truth.heading_ok[c, c] & 1  # heading 0 runs across a slope rising along y
        assert bool(across) == expect_free
        blocked = vehicle_obstacle_map(h, np.ones(h.shape, bool), 0.0625, 15.0, 0.04, noise_m=0.0, smooth_cells=0.0,
                                       noise_k=0.0, min_area_m2=0.0)
        # perception's map is heading-free (every heading): it rejects what fails at any heading
        assert bool(blocked[c, c]) == bool(truth.heading_ok[c, c] != (1 << 16) - 1)
