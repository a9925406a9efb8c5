"""Every planner on random maps: collision-free paths at the footprint radius, honest failures."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from stereopath.planning import Features, GridMap, PlanProblem, available_planners, make_planner, ompl_available
from stereopath.planning.inflate import inflate_occupancy
from stereopath.planning.path_check import path_is_collision_free
from stereopath.planning.problem import polyline_length_m

CORE = ("astar", "theta_star", "prm", "image_based")


def random_map(seed: int, n_rects: int, n_discs: int, rows: int, cols: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    occ = np.zeros((rows, cols), dtype=bool)
    for _ in range(n_rects):
        r, c = rng.integers(0, rows), rng.integers(0, cols)
        h, w = rng.integers(1, max(2, rows // 3)), rng.integers(1, max(2, cols // 3))
        occ[r : r + h, c : c + w] = True
    ii, jj = np.mgrid[0:rows, 0:cols]
    for _ in range(n_discs):
        ci, cj, rad = rng.uniform(0, rows), rng.uniform(0, cols), rng.uniform(1.0, rows / 5)
        occ |= (ii - ci) ** 2 + (jj - cj) ** 2 <= rad**2
    return occ


def rect_features(occ: np.ndarray, grid: GridMap) -> Features:
    """Corners and edges of the occupied cells' bounding boxes of connected rows (a crude perception)."""
    rows = np.flatnonzero(occ.any(axis=1))
    if rows.size == 0:
        return Features(np.zeros((0, 2)), np.zeros((0, 2, 2)))
    cols = np.flatnonzero(occ.any(axis=0))
    box = np.array([[rows[0] - 0.5, cols[0] - 0.5], [rows[0] - 0.5, cols[-1] + 0.5],
                    [rows[-1] + 0.5, cols[-1] + 0.5], [rows[-1] + 0.5, cols[0] - 0.5]])
    pts = grid.cell_to_world(box)
    segs = np.stack([pts, np.roll(pts, -1, axis=0)], axis=1)
    return Features(pts, segs)


def check_result(problem: PlanProblem, result, name: str) -> None:
    grid = problem.selected_map
    assert result.planner == name
    assert result.compute_s >= 0.0
    if not result.success:
        assert result.waypoints_m.shape == (0, 2)
        assert math.isinf(result.cost_m)
        assert result.reason and result.reason != "ok"
        return
    wp = result.waypoints_m
    assert wp.shape[0] >= 2 and wp.shape[1] == 2
    assert np.allclose(wp[0], problem.start_xy_m, atol=1e-12)
    assert np.allclose(wp[-1], problem.goal_xy_m, atol=1e-12)
    assert math.isclose(result.cost_m, polyline_length_m(wp), rel_tol=1e-12)
    straight = math.dist(problem.start_xy_m, problem.goal_xy_m)
    assert result.cost_m >= straight - 1e-9
    blocked = inflate_occupancy(grid.occupied, problem.footprint_radius_m, grid.cell_size_m,
                                problem.outside_is_obstacle)
    assert path_is_collision_free(grid, blocked, wp, grid.cell_size_m / 4.0), f"{name} path collides"


map_params = st.fixed_dictionaries({
    "seed": st.integers(0, 2**31 - 1),
    "n_rects": st.integers(0, 6),
    "n_discs": st.integers(0, 4),
    "rows": st.integers(12, 48),
    "cols": st.integers(12, 48),
    "cell": st.sampled_from([0.05, 0.1, 0.25]),
    "radius_cells": st.sampled_from([0.0, 0.4, 1.0, 1.7, 3.0]),
    "outside": st.booleans(),
    "ends": st.tuples(st.floats(0, 1), st.floats(0, 1), st.floats(0, 1), st.floats(0, 1)),
    "with_features": st.booleans(),
    "snap_to_free": st.sampled_from([True, True, True, False]),
})


def build_problem(p: dict) -> PlanProblem:
    occ = random_map(p["seed"], p["n_rects"], p["n_discs"], p["rows"], p["cols"])
    grid = GridMap(occ, p["cell"], (-1.0, 2.0))
    x_min, x_max, y_min, y_max = grid.extent_m
    u = p["ends"]
    start = (x_min + u[0] * (x_max - x_min), y_min + u[1] * (y_max - y_min))
    goal = (x_min + u[2] * (x_max - x_min), y_min + u[3] * (y_max - y_min))
    start = (min(start[0], x_max - 1e-6), min(start[1], y_max - 1e-6))
    goal = (min(goal[0], x_max - 1e-6), min(goal[1], y_max - 1e-6))
    radius = p["radius_cells"] * p["cell"]
    free = np.argwhere(~inflate_occupancy(occ, radius, p["cell"], p["outside"]))
    if p.get("snap_to_free") and free.shape[0] >= 2:
        # start and goal in free cells (most examples), anywhere inside those cells
        i_s = min(int(u[0] * free.shape[0]), free.shape[0] - 1)
        i_g = min(int(u[2] * free.shape[0]), free.shape[0] - 1)
        off = (np.array([u[1], u[3]]) - 0.5) * 0.98
        start = tuple(grid.cell_to_world(free[i_s]) + off[0] * p["cell"])
        goal = tuple(grid.cell_to_world(free[i_g]) + off[1] * p["cell"])
    feats = rect_features(occ, grid) if p["with_features"] else None
    return PlanProblem(stereo_map=grid, image_map=None, start_xy_m=start, goal_xy_m=goal,
                       footprint_radius_m=radius, features=feats,
                       outside_is_obstacle=p["outside"])


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(map_params)
def test_every_core_planner_is_collision_free_and_consistent(p: dict) -> None:
    problem = build_problem(p)
    results = {}
    for name in CORE:
        opts = {"seed": p["seed"] % 1000, "n_samples": 300, "k": 8} if name == "prm" else {}
        results[name] = make_planner(name, **opts).plan(problem)
        check_result(problem, results[name], name)
    # A* is complete on the 8-connected grid: any planner's grid-free path implies an A* path,
    # and Theta* searches the same cells.
    if any(r.success for r in results.values()):
        assert results["astar"].success, {k: r.reason for k, r in results.items()}
    assert results["theta_star"].success == results["astar"].success
    if results["astar"].success:
        # A* is optimal among 8-connected cell paths; Theta* and the visibility graph may be shorter
        assert results["astar"].stats["grid_cost_m"] <= results["astar"].cost_m + 2 * p["cell"]
    else:
        failures = {r.reason for r in results.values()}
        assert all(r.reason for r in results.values()), failures


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(map_params)
def test_image_based_paper_on_exact_features_keeps_clearance(p: dict) -> None:
    """Paper-faithful: edges never cross a feature segment and keep the footprint radius from it."""
    from stereopath.planning.visibility import segment_distance

    problem = build_problem({**p, "with_features": True})
    result = make_planner("image_based_paper").plan(problem)
    check = result.success
    if not check:
        assert result.reason
        return
    segs = problem.features.segments_m
    wp = result.waypoints_m
    for a, b in zip(wp[:-1], wp[1:], strict=True):
        if segs.shape[0]:
            d = segment_distance(a[None, :], b[None, :], segs[:, 0], segs[:, 1])
            assert np.all(d >= problem.footprint_radius_m - 1e-9)


@pytest.mark.skipif(not ompl_available(), reason="optional extra 'ompl' not installed (pip install ompl)")
@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(map_params)
def test_ompl_planners_are_collision_free(p: dict) -> None:
    problem = build_problem(p)
    for name in ("ompl_prm", "ompl_rrtconnect"):
        result = make_planner(name, seed=1, time_limit_s=0.2).plan(problem)
        check_result(problem, result, name)


def wall_problem(**kw) -> PlanProblem:
    occ = np.zeros((40, 40), dtype=bool)
    occ[:, 20] = True  # a wall from border to border: no path
    grid = GridMap(occ, 0.1, (0.0, 0.0))
    base = dict(stereo_map=grid, image_map=None, start_xy_m=(0.5, 2.0), goal_xy_m=(3.5, 2.0),
                footprint_radius_m=0.1)
    base.update(kw)
    return PlanProblem(**base)


def all_planners() -> list[str]:
    return list(available_planners())


def build(name: str):
    opts = {"seed": 0} if ("prm" in name or name.startswith("ompl")) else {}
    if name.startswith("ompl"):
        opts["time_limit_s"] = 0.2
    return make_planner(name, **opts)


@pytest.mark.parametrize("name", all_planners())
def test_no_path_is_a_failure_not_a_fake_path(name: str) -> None:
    problem = wall_problem(features=Features(np.array([[2.0, 4.5], [2.0, -0.5]]),
                                             np.array([[[2.0, -0.05], [2.0, 3.95]]])))
    result = build(name).plan(problem)
    assert not result.success
    assert "no path" in result.reason
    assert result.waypoints_m.shape == (0, 2)


@pytest.mark.parametrize("name", all_planners())
def test_start_or_goal_in_obstacle_or_outside_or_equal(name: str) -> None:
    planner = build(name)
    feats = Features(np.zeros((0, 2)), np.zeros((0, 2, 2)))
    r = planner.plan(wall_problem(start_xy_m=(2.0, 2.0), features=feats))
    assert not r.success and "start" in r.reason and "inside an obstacle" in r.reason
    r = planner.plan(wall_problem(goal_xy_m=(2.05, 1.0), features=feats))
    assert not r.success and "goal" in r.reason and "inside an obstacle" in r.reason
    r = planner.plan(wall_problem(goal_xy_m=(9.0, 1.0), features=feats))
    assert not r.success and "outside the map" in r.reason
    r = planner.plan(wall_problem(goal_xy_m=(0.51, 2.01), features=feats))
    assert not r.success and "start equals goal" in r.reason


@pytest.mark.parametrize("name", all_planners())
def test_empty_map_gives_a_path_and_full_map_fails(name: str) -> None:
    planner = build(name)
    free = GridMap(np.zeros((30, 30), dtype=bool), 0.1, (0.0, 0.0))
    feats = Features(np.zeros((0, 2)), np.zeros((0, 2, 2)))
    problem = PlanProblem(free, None, (0.5, 0.5), (2.4, 2.0), 0.1, features=feats)
    r = planner.plan(problem)
    assert r.success, r.reason
    check_result(problem, r, name)
    if name in ("theta_star", "image_based", "image_based_paper"):  # straight line of sight
        assert r.cost_m == pytest.approx(math.dist((0.5, 0.5), (2.4, 2.0)), rel=1e-9)
    full = GridMap(np.ones((30, 30), dtype=bool), 0.1, (0.0, 0.0))
    r = planner.plan(PlanProblem(full, None, (0.5, 0.5), (2.4, 2.0), 0.1, features=feats))
    assert not r.success and "inside an obstacle" in r.reason


@pytest.mark.parametrize("name", ["astar", "theta_star", "prm", "image_based"])
def test_missing_selected_map_is_a_clear_failure(name: str) -> None:
    grid = GridMap(np.zeros((10, 10), dtype=bool), 0.1)
    r = build(name).plan(PlanProblem(grid, None, (0.1, 0.1), (0.8, 0.8), 0.0, map_kind="depth-blind"))
    assert not r.success and "image_map is None" in r.reason


def test_map_kind_selects_the_map() -> None:
    stereo = np.zeros((30, 30), dtype=bool)
    stereo[:, 15] = True  # a pit only stereo sees: blocks everything
    image = np.zeros((30, 30), dtype=bool)
    kw = dict(stereo_map=GridMap(stereo, 0.1), image_map=GridMap(image, 0.1), start_xy_m=(0.2, 1.5),
              goal_xy_m=(2.7, 1.5), footprint_radius_m=0.0)
    planner = make_planner("astar")
    assert not planner.plan(PlanProblem(**kw, map_kind="depth-aware")).success
    assert planner.plan(PlanProblem(**kw, map_kind="depth-blind")).success


def test_same_seed_same_path_bit_for_bit() -> None:
    problem = build_problem({"seed": 11, "n_rects": 4, "n_discs": 3, "rows": 48, "cols": 48, "cell": 0.1,
                             "radius_cells": 1.0, "outside": True, "ends": (0.05, 0.05, 0.95, 0.95),
                             "with_features": True, "snap_to_free": False})
    for name in ("prm", "astar", "theta_star", "image_based", "image_based_paper"):
        if name == "prm":
            a = make_planner(name, rng=np.random.default_rng(5)).plan(problem)
            b = make_planner(name, rng=np.random.default_rng(5)).plan(problem)
            c = make_planner(name, seed=5).plan(problem)
            assert a.waypoints_m.tobytes() == c.waypoints_m.tobytes()
        else:
            a = make_planner(name).plan(problem)
            b = make_planner(name).plan(problem)
        assert a.success == b.success and a.reason == b.reason
        assert a.waypoints_m.tobytes() == b.waypoints_m.tobytes(), name
        assert a.stats == b.stats or name == "prm" and a.stats == b.stats


def test_prm_seeds_differ_and_prm_counts_samples() -> None:
    free = GridMap(np.zeros((60, 60), dtype=bool), 0.1)
    occ = np.zeros((60, 60), dtype=bool)
    occ[10:50, 30] = True
    grid = GridMap(occ, 0.1)
    problem = PlanProblem(grid, None, (0.5, 3.0), (5.5, 3.0), 0.1)
    paths = {make_planner("prm", seed=s, n_samples=200, k=6).plan(problem).waypoints_m.tobytes()
             for s in range(5)}
    assert len(paths) > 1  # the generator really drives the roadmap
    r = make_planner("prm", seed=0, n_samples=150, k=5).plan(PlanProblem(free, None, (0.5, 3.0), (5.5, 3.0), 0.0))
    assert r.stats["samples"] == 150 and r.stats["graph_nodes"] == 152
    assert 0 < r.stats["graph_edges"] <= r.stats["edges_checked"] <= 152 * 5


# --- the vehicle (C-space) map: blocked as given, not inflated again ------------------------------------------
def _band_problem(gap: bool, **kw) -> PlanProblem:
    """A C-space band across the map (column 20) with a 3-cell gap (0.3 m) in it when ``gap``: inflated
    by the 0.2 m footprint as an ordinary obstacle, the gap would close."""
    band = np.zeros((40, 40), dtype=bool)
    band[:, 20] = True
    if gap:
        band[18:21, 20] = False
    free = np.zeros((40, 40), dtype=bool)
    base = dict(stereo_map=GridMap(free, 0.1), image_map=GridMap(free, 0.1),
                start_xy_m=(0.5, 1.9), goal_xy_m=(3.5, 1.9), footprint_radius_m=0.2,
                features=Features(np.array([[2.0, 1.95], [1.5, 1.95], [2.5, 1.95]]), np.zeros((0, 2, 2))),
                vehicle_map=GridMap(band, 0.1))
    base.update(kw)
    return PlanProblem(**base)


@pytest.mark.parametrize("name", [n for n in all_planners() if n != "image_based_paper"])
def test_vehicle_map_cells_are_avoided_but_not_inflated(name: str) -> None:
    planner = build(name)
    problem = _band_problem(gap=True)
    blocked = problem.blocked_cells()
    assert blocked is not None and blocked[:, 20].sum() == 37  # the band as given, its gap open
    np.testing.assert_array_equal(
        blocked, inflate_occupancy(problem.stereo_map.occupied, 0.2, 0.1, True) | problem.vehicle_map.occupied)
    r = planner.plan(problem)
    assert r.success, r.reason
    grid = problem.stereo_map
    assert path_is_collision_free(grid, blocked, r.waypoints_m, grid.cell_size_m / 4.0)
    # the same band as a stereo obstacle is inflated: the gap closes and there is no path
    as_obstacle = _band_problem(gap=True, stereo_map=problem.vehicle_map, vehicle_map=None)
    assert not planner.plan(as_obstacle).success
    # a closed band: no path; the depth-blind map has no heights and ignores the vehicle map
    assert not planner.plan(_band_problem(gap=False)).success
    assert planner.plan(_band_problem(gap=False, map_kind="depth-blind")).success


def test_vehicle_map_must_lie_on_the_stereo_maps_cells() -> None:
    with pytest.raises(ValueError, match="^vehicle_map must lie on stereo_map's cells"):
        _band_problem(gap=True, vehicle_map=GridMap(np.zeros((40, 40), bool), 0.05))
    with pytest.raises(ValueError, match="^vehicle_map must lie on stereo_map's cells.*no stereo_map"):
        _band_problem(gap=True, stereo_map=None)
    with pytest.raises(ValueError, match="^vehicle_map must be a GridMap"):
        _band_problem(gap=True, vehicle_map=np.zeros((40, 40), bool))
