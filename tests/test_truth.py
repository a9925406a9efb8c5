"""The vehicle-aware truth: the UGV's geometry against its URDF, the rule's limits on analytic terrain,
the kind map and scoring built on it, and a CI-sized run of the PyBullet validation
(``benchmarks/truth_vs_physics.py``, same code)."""

from __future__ import annotations

import importlib.util
import math
import sys
import xml.etree.ElementTree as ET
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from stereopath.envs.terrain import BOX, GROUND, HILL, PIT, Terrain, classify_heightmap
from stereopath.vehicle import (
    APPROACH,
    BELLY,
    DEPARTURE,
    SLOPE,
    STEP,
    UGV,
    VehicleCapability,
    approach_angle_deg,
    traversable,
)

CELL = 0.0625
ROOT = Path(__file__).resolve().parents[1]


def _bench():
    spec = importlib.util.spec_from_file_location("truth_vs_physics", ROOT / "benchmarks" / "truth_vs_physics.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules["truth_vs_physics"] = mod
    spec.loader.exec_module(mod)
    return mod


def _grid(n_x: int = 81, n_y: int = 41) -> tuple[np.ndarray, np.ndarray]:
    xs = (np.arange(n_x) - n_x // 2) * CELL
    ys = (np.arange(n_y) - n_y // 2) * CELL
    return np.meshgrid(xs, ys)


def test_geometry_matches_the_urdf() -> None:
    urdf = resources.files("stereopath.assets").joinpath("ugv.urdf").read_text()
    root = ET.fromstring(urdf)

    def floats(s: str) -> list[float]:
        return [float(v) for v in s.split()]

    base = root.find("link[@name='base_link']/collision/geometry/box")
    lx, ly, lz = floats(base.get("size"))
    assert (lx, ly, lz) == (UGV.chassis_length_m, UGV.chassis_width_m, UGV.chassis_height_m)
    joints = {j.get("name"): floats(j.find("origin").get("xyz")) for j in root.findall("joint")}
    r_wheel = float(root.find("link[@name='left_wheel']/collision/geometry/sphere").get("radius"))
    r_caster = float(root.find("link[@name='caster']/collision/geometry/sphere").get("radius"))
    assert r_wheel == UGV.wheel_radius_m and r_caster == UGV.caster_radius_m
    assert joints["left_wheel_joint"] == [0.0, UGV.wheel_y_m, UGV.wheel_z_m]
    assert joints["right_wheel_joint"] == [0.0, -UGV.wheel_y_m, UGV.wheel_z_m]
    assert joints["caster_joint"] == [UGV.caster_x_m, 0.0, UGV.caster_z_m]
    # wheels and caster touch flat ground when base_link is base_height_m up: one contact plane
    assert math.isclose(UGV.base_height_m + UGV.wheel_z_m - r_wheel, 0.0, abs_tol=1e-12)
    assert math.isclose(UGV.base_height_m + UGV.caster_z_m - r_caster, 0.0, abs_tol=1e-12)
    assert math.isclose(UGV.ground_clearance_m, 0.04, abs_tol=1e-12)
    assert 11.0 < approach_angle_deg() < 12.5


@pytest.mark.parametrize("delta_deg, expect_ok", [(-1.0, True), (1.0, False)])
def test_plane_at_the_slope_limit(delta_deg: float, expect_ok: bool) -> None:
    cap = VehicleCapability()
    X, Y = _grid()
    for heading in (0.0, 0.7, 2.0):  # the plane's downhill direction: the rule is heading-free on a plane
        a = math.radians(cap.climbable_slope_deg + delta_deg)
        h = math.tan(a) * (math.cos(heading) * X + math.sin(heading) * Y)
        ok, reasons = traversable(h, CELL)
        inner = ok[8:-8, 8:-8]
        assert inner.all() if expect_ok else not inner.any(), (delta_deg, heading)
        if not expect_ok:
            assert np.all(reasons[8:-8, 8:-8] & SLOPE)


@pytest.mark.parametrize("delta_m, expect_ok", [(-0.01, True), (0.01, False)])
def test_step_at_the_step_limit(delta_m: float, expect_ok: bool) -> None:
    cap = VehicleCapability()
    X, _ = _grid()
    h = np.where(X >= 0.0, cap.climbable_step_m + delta_m, 0.0)
    ok, reasons = traversable(h, CELL)
    row = 20
    if expect_ok:
        assert ok.all()
    else:
        assert not ok[row, 40] and reasons[row, 40] & STEP
        # far from the step (more than the UGV's reach) it stands
        assert ok[row, :40 - 6].all() and ok[row, 40 + 6:].all()


def test_ridge_high_centres_the_belly() -> None:
    X, _ = _grid()
    # a sharp ridge (45 deg sides): the wheels' spheres cannot rest on its crest, the underside meets it
    h = np.clip(0.10 - np.abs(X) * math.tan(math.radians(45.0)), 0.0, None)
    ok, reasons = traversable(h, CELL, headings_rad=[0.0])
    assert not ok[20, 40 + 1]  # straddling the crest, wheels on one side, caster on the other
    assert np.any(reasons[20, 38:44] & BELLY)


def test_low_ridge_passes_and_nose_meets_a_crease_ramp() -> None:
    X, _ = _grid()
    # 1.5 cm: lower than clearance - caster lift (driving along a ridge with the caster on it dips the nose)
    low = np.clip(0.015 - np.abs(X) * math.tan(math.radians(30.0)), 0.0, None)
    assert traversable(low, CELL)[0].all()
    a = approach_angle_deg()
    for angle, expect in ((a - 2.0, True), (a + 2.5, False)):
        ramp = np.clip((X + 0.5) * math.tan(math.radians(angle)), 0.0, 0.2)
        ok, reasons = traversable(ramp, CELL, headings_rad=[0.0, math.pi])
        assert ok[20].all() == expect, angle
        if not expect:
            assert np.any(reasons[20] & (APPROACH | DEPARTURE))


def test_ditch_narrower_than_the_ugv() -> None:
    X, _ = _grid()
    deep = np.where(np.abs(X) <= 0.125, -0.10, 0.0)  # 0.25 m wide: shorter than the chassis, wheels drop in
    ok, reasons = traversable(deep, CELL)
    assert not ok[20, 36:45].any() and np.any(reasons[20, 36:45] & STEP)
    shallow = np.where(np.abs(X) <= 0.125, -0.02, 0.0)
    assert traversable(shallow, CELL)[0].all()


def test_bad_input_names_the_field() -> None:
    with pytest.raises(ValueError, match="heights_m"):
        traversable(np.full((5, 5), np.nan), CELL)
    with pytest.raises(ValueError, match="cell_size_m"):
        traversable(np.zeros((5, 5)), -1.0)
    with pytest.raises(ValueError, match="climbable_slope_deg"):
        VehicleCapability(climbable_slope_deg=90.0)


def test_classify_heightmap_keeps_its_signature_and_labels() -> None:
    X, Y = _grid(161, 161)
    r = np.hypot(X, Y)
    h = np.clip((2.0 - r) / 0.3, 0.0, 1.0) * 0.4 - np.clip((0.8 - np.hypot(X - 3.5, Y)) / 0.2, 0, 1) * 0.3
    kind = classify_heightmap(h, CELL, 15.0, 0.04)
    shape = classify_heightmap(h, CELL, 15.0, 0.04, vehicle=False)
    # flanks are hill and pit; the plateau's top and the pit's floor are flat ground, ground wherever it lies
    # (no connectivity labelling: the heading-aware truth)
    assert kind[80, 80 + 30] == HILL and kind[80, 80 + 56 - 12] == PIT and kind[5, 5] == GROUND
    assert kind[80, 80] == GROUND and kind[80, 80 + 56] == GROUND
    # the vehicle map holds the geometric rule's own cells (slope or step over the limit; the geometric map
    # also labels the cut-off plateau top and pit floor) and reaches further out (the body meets the flank)
    gy, gx = np.gradient(h, CELL)
    steep = np.degrees(np.arctan(np.hypot(gx, gy))) > 15.0
    assert np.all(kind[steep] != GROUND)
    ring = (r > 2.05) & (r < 2.15)
    assert np.mean(kind[ring] == HILL) > 0.9 and np.mean(shape[ring] == GROUND) > 0.9


def _terrain_with(kind: np.ndarray) -> Terrain:
    n = kind.shape[0]
    return Terrain(np.zeros(kind.shape), kind, 0.1, (-(n - 1) * 0.05, -(n - 1) * 0.05), (-2.0, 0.0), 0.0,
                   (2.0, 0.0), 0.3, np.zeros((1, 1, 3), np.uint8), free_for_ugv=kind == GROUND)


def test_collision_is_counted_once_per_entry_of_the_centre() -> None:
    from stereopath.envs.scoring import Scorer

    kind = np.zeros((51, 51), np.uint8)
    kind[20:31, 24:27] = HILL  # x in [-0.1, 0.1], y in [-0.5, 0.5]
    kind[40:45, 40:45] = PIT
    sc = Scorer(_terrain_with(kind), 1.0, 0.29)
    sc.start(-1.0, 0.0)
    assert sc.update(-0.2, 0.0, 0.0, 0.05, set())["hill"] == 0  # the footprint overlaps, the centre does not
    assert sc.update(0.0, 0.0, 0.0, 0.05, set())["hill"] == 1
    assert sc.update(0.05, 0.0, 0.0, 0.05, set())["hill"] == 0  # still inside: the same entry
    assert sc.update(0.3, 0.0, 0.0, 0.05, set())["hill"] == 0
    assert sc.update(0.0, 0.2, 0.0, 0.05, set())["hill"] == 1  # a second entry
    assert sc.update(1.7, 1.7, 0.0, 0.05, {"box_0"}) == {"pit": 1, "hill": 0, "box": 1}
    assert sc.update(1.7, 1.7, 0.0, 0.05, {"box_0"})["box"] == 0
    assert sc.score.collisions == {"pit": 1, "hill": 2, "box": 1}


def test_generated_scene_truth_is_vehicle_aware_and_keeps_the_shape_map() -> None:
    from stereopath.envs.config import StereoPathConfig
    from stereopath.envs.terrain import generate

    t = generate(StereoPathConfig(), np.random.default_rng(3), 0.29)
    assert t.kind_shape is not None and t.kind_shape.shape == t.kind.shape
    relief = np.isin(t.kind_shape, (HILL, PIT))
    gy, gx = np.gradient(t.heights_m, t.cell_size_m)
    flank = relief & (np.degrees(np.arctan(np.hypot(gx, gy))) > 35.0)  # the features' flanks (>= 42 deg)
    assert flank.sum() > 0 and np.all(np.isin(t.kind[flank], (HILL, PIT)))  # every heading fails on a flank
    assert np.array_equal(t.kind == BOX, t.kind_shape == BOX)
    grown = (t.kind != GROUND) & (t.kind_shape == GROUND)
    assert grown.sum() > 0.2 * relief.sum()  # the body's reach around the flanks
    assert not np.any(t.free_for_ugv & (t.kind != GROUND))


def test_truth_agrees_with_pybullet_drive_by_drive_on_a_small_patch_set() -> None:
    """A CI-sized run of the validation benchmark (same code): clear-cut patches (no parameter within
    2 deg / 5 mm of where physics switches), the real UGV in PyBullet at 0.3 m/s at the fixed headings of
    each patch's symmetry class on its centre line (the benchmark's random lanes graze edges, where it
    records its disagreements; their lanes are checked below); every drive's rule verdict
    (at its own heading, on its own cells) equals its physics verdict, a failure within 0.3 m of a cell the
    rule fails. (A crease ramp, a sharp ridge and a steep mound are left out: driven along their contours the
    chassis touches where the rule passes, rides the crest where it fails, or tips far from the cell that
    fails -- disagreement classes the committed run lists.)"""
    tvp = _bench()
    X, Y = tvp.grid()
    cap = tvp.env_capability()
    assert cap.climbable_slope_deg == tvp.CFG.ugv_climbable_slope_deg  # the env's one capability
    cases = [
        ("flat", np.zeros_like(X), "d4", True),
        ("step", np.where(X >= 0, 0.015, 0.0), "x1d", True),
        ("step", np.where(X >= 0, 0.06, 0.0), "x1d", False),
        ("cross_slope", Y * math.tan(math.radians(cap.worst_slope_deg - 3.0)), "plane_y", True),
        ("cross_slope", Y * math.tan(math.radians(max(tvp.SLOPE_ENVELOPE_DEG) + 3.0)), "plane_y", False),
    ]
    patches = [tvp.Patch("synthetic", k, h, symmetry=sym) for k, h, sym, _ in cases]
    rows = tvp.run(patches, n_random=0, seed=0)
    for i, (k, _, sym, expect) in enumerate(cases):
        mine = [r for r in rows if r["patch"] == i]
        assert len(mine) == len(tvp.FIXED[sym])
        if expect:  # clear-cut: every drive passes in physics
            assert all(r["physics"] for r in mine), (k, [r["physics_fail"] for r in mine])
        for r in mine:
            assert r["verdict"] in ("pass", "fail"), (k, r["heading_deg"], r["lane_m"], r["verdict"],
                                                      r["rule_reasons"], r["physics_fail"])
    # the benchmark's random drives (drawn without the rule) keep their lanes inside the patch
    drives = tvp.drives_of(patches[0], np.random.default_rng(1), 200)
    assert sum(d[2] == "random" for d in drives) == 200
    assert all(tvp.lane_inside(patches[0], h, o) for h, o, _ in drives)
    assert max(abs(o) for _, o, _ in drives) > 0.3  # they do reach off the centre line


def test_a_pit_is_judged_against_its_own_rim() -> None:
    """``trapped_in_pit`` compares the base with its resting height on the pit's rim: each pit region's
    rim level is the median height of the ground beside it, whatever height the UGV started at."""
    from stereopath.envs.scoring import pit_rim_heights
    from stereopath.envs.truth import GROUND, PIT

    kind = np.full((40, 40), GROUND, np.uint8)
    heights = np.tile(np.linspace(0.0, 0.78, 40), (40, 1))  # a slope along the columns
    kind[10:14, 5:9] = PIT  # low on the slope
    kind[25:29, 30:34] = PIT  # high on it
    heights[10:14, 5:9] -= 0.3
    heights[25:29, 30:34] -= 0.3
    rim = pit_rim_heights(kind, heights)
    assert np.isnan(rim[kind == GROUND]).all()
    low, high = rim[11, 6], rim[26, 31]
    assert np.all(rim[10:14, 5:9] == low) and np.all(rim[25:29, 30:34] == high)
    assert abs(low - np.median(heights[8:16, 3:11][kind[8:16, 3:11] == GROUND])) < 1e-12
    assert 0.05 < low < 0.20 and 0.55 < high < 0.70  # each at its own place on the slope
    lone = np.full((5, 5), PIT, np.uint8)  # no ground beside it: its own highest cell
    assert pit_rim_heights(lone, np.arange(25.0).reshape(5, 5))[2, 2] == 24.0
