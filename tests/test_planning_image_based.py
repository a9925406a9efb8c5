"""The paper's lambda test, clearance, corner lifting and the visibility-graph planner."""

from __future__ import annotations

import heapq
import math

import numpy as np
import pytest

from stereopath.planning import Features, GridMap, PlanProblem, make_planner
from stereopath.planning.inflate import inflate_occupancy
from stereopath.planning.path_check import dense_samples, path_is_collision_free
from stereopath.planning.visibility import (
    edges_clear_of_segments,
    lambda_parameters,
    lift_corners,
    segment_distance,
    segments_intersect,
)


def orient(a, b, c):
    ab, ac = b - a, c - a
    return np.sign(ab[..., 0] * ac[..., 1] - ab[..., 1] * ac[..., 0])


def test_lambda_values_on_a_known_crossing() -> None:
    p1, q1 = np.array([0.0, 0.0]), np.array([2.0, 2.0])
    p2, q2 = np.array([0.0, 2.0]), np.array([2.0, 0.0])
    lam1, lam2, _ = lambda_parameters(p1, q1, p2, q2)
    assert lam1 == pytest.approx(0.5) and lam2 == pytest.approx(0.5)
    assert segments_intersect(p1, q1, p2, q2)
    # moved apart: the lines still meet but outside [0, 1] for lambda2
    lam1, lam2, _ = lambda_parameters(p1, q1, p2 + 3.0, q2 + 3.0)
    assert not (0 <= lam2 <= 1) or not (0 <= lam1 <= 1)
    assert not segments_intersect(p1, q1, p2 + 3.0, q2 + 3.0)


def test_lambda_test_matches_orientation_test_on_random_segments() -> None:
    rng = np.random.default_rng(3)
    p1, q1, p2, q2 = (rng.uniform(-1, 1, (5000, 2)) for _ in range(4))
    expected = (orient(p1, q1, p2) != orient(p1, q1, q2)) & (orient(p2, q2, p1) != orient(p2, q2, q1))
    assert np.array_equal(segments_intersect(p1, q1, p2, q2), expected)


def test_touching_and_parallel_cases() -> None:
    a, b = np.array([0.0, 0.0]), np.array([1.0, 0.0])
    assert segments_intersect(a, b, np.array([1.0, 0.0]), np.array([1.0, 1.0]))  # lambda = 1 is included
    assert segments_intersect(a, b, np.array([0.5, 0.0]), np.array([2.0, 0.0]))  # collinear overlap
    assert not segments_intersect(a, b, np.array([0.0, 0.1]), np.array([1.0, 0.1]))  # parallel apart
    assert not segments_intersect(a, b, np.array([1.5, 0.0]), np.array([2.0, 0.0]))  # collinear apart


def test_segment_distance_matches_dense_sampling() -> None:
    rng = np.random.default_rng(4)
    for _ in range(200):
        p1, q1, p2, q2 = rng.uniform(-1, 1, (4, 2))
        s1 = dense_samples(np.array([p1, q1]), 0.002)
        s2 = dense_samples(np.array([p2, q2]), 0.002)
        brute = np.min(np.hypot(s1[:, None, 0] - s2[None, :, 0], s1[:, None, 1] - s2[None, :, 1]))
        d = float(segment_distance(p1, q1, p2, q2))
        assert d <= brute + 1e-12 and brute - d < 0.003


def test_clearance_fattens_the_segments() -> None:
    seg = np.array([[[0.0, 0.0], [1.0, 0.0]]])
    start, end = np.array([[0.5, 0.2]]), np.array([[0.5, 1.0]])  # passes 0.2 m above the segment
    assert not edges_clear_of_segments(start, end, seg, 0.29)[0]
    assert edges_clear_of_segments(start, end, seg, 0.1)[0]
    assert not edges_clear_of_segments(np.array([[0.5, -1.0]]), end, seg, 0.0)[0]  # crosses


def test_lift_corners_moves_box_corners_out_along_the_bisector() -> None:
    box = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    segs = np.stack([box, np.roll(box, -1, axis=0)], axis=1)
    lifted, ok = lift_corners(box, segs, 0.3)
    assert ok.all()
    d = np.min(np.stack([segment_distance(lifted[:, None], lifted[:, None], segs[None, :, 0], segs[None, :, 1])]),
               axis=(0, 2))
    assert np.all(d >= 0.3 * (1 - 1e-6))
    centre = np.array([0.5, 0.5])
    assert np.all(np.hypot(*(lifted - centre).T) > np.hypot(*(box - centre).T))  # outward
    assert np.allclose(np.abs(lifted[0] - box[0]), np.abs(lifted[0] - box[0])[0])  # along the diagonal


def box_scene(radius: float, with_box_in_map: bool = True):
    occ = np.zeros((60, 60), dtype=bool)
    if with_box_in_map:
        occ[20:40, 25:35] = True
    grid = GridMap(occ, 0.1, (0.0, 0.0))
    corners = grid.cell_to_world(np.array([[19.5, 24.5], [19.5, 34.5], [39.5, 34.5], [39.5, 24.5]]))
    segs = np.stack([corners, np.roll(corners, -1, axis=0)], axis=1)
    return grid, Features(corners, segs)


def test_paper_planner_goes_around_the_box_with_clearance() -> None:
    grid, feats = box_scene(0.29)
    problem = PlanProblem(grid, grid, (0.5, 3.0), (5.5, 3.0), 0.29, features=feats, map_kind="depth-blind")
    r = make_planner("image_based_paper").plan(problem)
    assert r.success, r.reason
    assert r.waypoints_m.shape[0] == 4  # start, two lifted corners, goal
    segs = feats.segments_m
    for a, b in zip(r.waypoints_m[:-1], r.waypoints_m[1:], strict=True):
        assert np.all(segment_distance(a, b, segs[:, 0], segs[:, 1]) >= 0.29)
    blocked = inflate_occupancy(grid.occupied, 0.29, 0.1)
    assert path_is_collision_free(grid, blocked, r.waypoints_m)


def test_paper_config_trusts_features_default_config_checks_the_map() -> None:
    """An obstacle perception gave no edges for: the paper's planner drives through it, ours not."""
    occ = np.zeros((60, 60), dtype=bool)
    occ[20:40, 25:35] = True
    grid = GridMap(occ, 0.1, (0.0, 0.0))
    no_edges = Features(np.array([[3.0, 0.6]]), np.zeros((0, 2, 2)))
    problem = PlanProblem(grid, None, (0.5, 3.0), (5.5, 3.0), 0.29, features=no_edges)
    blocked = inflate_occupancy(grid.occupied, 0.29, 0.1)
    paper = make_planner("image_based_paper").plan(problem)
    assert paper.success and paper.waypoints_m.shape[0] == 2
    assert not path_is_collision_free(grid, blocked, paper.waypoints_m)
    default = make_planner("image_based").plan(problem)
    assert default.success, default.reason
    assert path_is_collision_free(grid, blocked, default.waypoints_m)
    assert default.stats["grid_corners"] > 0


def full_graph_dijkstra(nodes: np.ndarray, segs: np.ndarray, radius: float) -> float:
    n = nodes.shape[0]
    ii, jj = np.triu_indices(n, 1)
    ok = edges_clear_of_segments(nodes[ii], nodes[jj], segs, radius)
    adj: list[list[tuple[int, float]]] = [[] for _ in range(n)]
    for i, j in zip(ii[ok], jj[ok], strict=True):
        w = float(np.hypot(*(nodes[i] - nodes[j])))
        adj[i].append((j, w))
        adj[j].append((i, w))
    dist = [math.inf] * n
    dist[0] = 0.0
    heap = [(0.0, 0)]
    while heap:
        d, u = heapq.heappop(heap)
        if d > dist[u]:
            continue
        for v, w in adj[u]:
            if d + w < dist[v]:
                dist[v] = d + w
                heapq.heappush(heap, (d + w, v))
    return dist[1]


def test_lazy_search_equals_full_visibility_graph_shortest_path() -> None:
    rng = np.random.default_rng(12)
    for trial in range(15):
        starts = rng.uniform(0.5, 9.5, (12, 2))
        angles = rng.uniform(0, np.pi, 12)
        half = rng.uniform(0.3, 1.5, 12)[:, None] * np.column_stack([np.cos(angles), np.sin(angles)])
        segs = np.stack([starts - half, starts + half], axis=1)
        corners = rng.uniform(0.0, 10.0, (60, 2))
        start, goal = np.array([0.2, 0.2]), np.array([9.8, 9.8])
        radius = float(rng.choice([0.0, 0.1, 0.25]))
        problem = PlanProblem(None, None, start, goal, radius, features=Features(corners, segs))
        r = make_planner("image_based_paper", lift=False).plan(problem)
        nodes = np.concatenate([start[None], goal[None], np.unique(corners, axis=0)])
        best = full_graph_dijkstra(nodes, segs, radius)
        if math.isinf(best):
            assert not r.success
        else:
            assert r.success and r.cost_m == pytest.approx(best, rel=1e-12), trial


def test_image_based_needs_candidates() -> None:
    r = make_planner("image_based_paper").plan(PlanProblem(None, None, (0, 0), (1, 1), 0.1))
    assert not r.success and "features is None" in r.reason
    r = make_planner("image_based").plan(PlanProblem(None, None, (0, 0), (1, 1), 0.1,
                                                     features=Features(np.zeros((0, 2)), np.zeros((0, 2, 2)))))
    assert not r.success and "stereo_map is None" in r.reason
    with pytest.raises(ValueError, match="max_grid_corners"):
        make_planner("image_based", max_grid_corners=-1)
    with pytest.raises(ValueError, match="paper_faithful"):
        make_planner("image_based_paper", paper_faithful=False)


def test_compiled_edge_test_equals_numpy_lambda_test() -> None:
    from stereopath.planning.visibility_search import edge_clear

    rng = np.random.default_rng(21)
    segs = rng.uniform(0, 10, (40, 2, 2))
    segs[:5, 1] = segs[:5, 0] + np.array([1.0, 0.0])  # some axis-parallel ones
    p = rng.uniform(0, 10, (400, 2))
    q = rng.uniform(0, 10, (400, 2))
    q[:20, 1] = p[:20, 1]  # horizontal edges, parallel to some segments
    for clearance in (0.0, 0.05, 0.3):
        ref = edges_clear_of_segments(p, q, segs, clearance)
        got = np.array([edge_clear(a[0], a[1], b[0], b[1], segs, clearance) for a, b in zip(p, q, strict=True)])
        assert np.array_equal(got, ref), clearance
        assert 0 < ref.sum() < ref.size  # both outcomes occur


def test_compiled_lift_equals_numpy_lift_bit_for_bit() -> None:
    from stereopath.planning.corner_lift import lift_corners_compiled

    rng = np.random.default_rng(31)
    box = np.array([[1.0, 1.0], [2.0, 1.0], [2.0, 2.0], [1.0, 2.0]])
    moved = failed = 0
    for trial in range(120):
        segs = rng.uniform(0, 10, (int(rng.integers(0, 60)), 2, 2))
        if segs.shape[0] > 6:
            segs[:2, 1] = segs[:2, 0]  # zero-length segments
            segs[-4:] = np.stack([box, np.roll(box, -1, axis=0)], axis=1)
        corners = rng.uniform(0, 10, (int(rng.integers(0, 150)), 2))
        if segs.shape[0] > 6 and corners.shape[0] > 12:
            corners[:4] = box  # on segment ends: the box corners
            corners[4:8] = segs[rng.integers(0, segs.shape[0], 4)].mean(axis=1)  # on segments
        clearance = float(rng.choice([0.0, 0.05, 0.31, 1.0]))
        ref_pts, ref_ok = lift_corners(corners, segs, clearance)
        got_pts, got_ok = lift_corners_compiled(corners, segs, clearance)
        assert got_pts.tobytes() == ref_pts.tobytes(), trial
        assert np.array_equal(got_ok, ref_ok), trial
        moved += int(np.sum(np.any(ref_pts != corners, axis=1)))
        failed += int(np.sum(~ref_ok))
    assert moved > 100 and failed > 0  # the cases exercise the moves and the clearance check


def test_compiled_pipeline_plans_exactly_like_the_reference_pipeline(monkeypatch: pytest.MonkeyPatch) -> None:
    """The compiled inflation and lift change no plan: same waypoints, reasons and stats, bit for bit."""
    import stereopath.planning.image_based as ib
    from stereopath.planning.inflate import inflate_occupancy_rectangles

    rng = np.random.default_rng(5)
    problems = []
    for trial in range(30):
        occ = np.zeros((50, 60), dtype=bool)
        for _ in range(int(rng.integers(1, 5))):
            r, c = rng.integers(0, 45), rng.integers(0, 55)
            occ[r : r + rng.integers(2, 15), c : c + rng.integers(2, 15)] = True
        grid = GridMap(occ, 0.1, (0.0, 0.0))
        rows = np.flatnonzero(occ.any(axis=1))
        cols = np.flatnonzero(occ.any(axis=0))
        box = grid.cell_to_world(np.array([[rows[0] - 0.5, cols[0] - 0.5], [rows[0] - 0.5, cols[-1] + 0.5],
                                           [rows[-1] + 0.5, cols[-1] + 0.5], [rows[-1] + 0.5, cols[0] - 0.5]]))
        feats = Features(np.concatenate([box, rng.uniform(0, 5, (20, 2))]),
                         np.stack([box, np.roll(box, -1, axis=0)], axis=1))
        free = np.argwhere(~inflate_occupancy(occ, 0.2, 0.1))
        s, g = free[rng.integers(0, free.shape[0], 2)]
        problems.append(PlanProblem(grid, grid, tuple(grid.cell_to_world(s)), tuple(grid.cell_to_world(g)),
                                    float(rng.choice([0.0, 0.1, 0.2])), features=feats,
                                    outside_is_obstacle=bool(trial % 2)))

    def plans() -> list[tuple]:
        out = []
        for problem in problems:
            for name in ("image_based", "image_based_paper"):
                r = make_planner(name).plan(problem)
                out.append((r.success, r.reason, r.waypoints_m.tobytes(), r.stats))
        return out

    fast = plans()
    import stereopath.planning.inflate as inflate_mod

    monkeypatch.setattr(inflate_mod, "inflate_occupancy", inflate_occupancy_rectangles)  # PlanProblem.blocked_cells
    monkeypatch.setattr(ib, "lift_corners_compiled", lift_corners)
    assert plans() == fast
    assert sum(p[0] for p in fast) > 10


def test_grid_corner_candidates_sit_diagonally_outside_the_corners_of_a_box() -> None:
    from stereopath.planning.grid_corners import contour_corner_candidates

    occ = np.zeros((40, 50), dtype=bool)
    occ[10:25, 20:32] = True
    grid = GridMap(occ, 0.1, (0.0, 0.0))
    cells = grid.world_to_cell(contour_corner_candidates(occ, grid))
    assert cells.tolist() == [[9, 19], [9, 32], [25, 19], [25, 32]]  # one per corner, outwards, free
    assert contour_corner_candidates(occ, grid, max_corners=2).shape == (2, 2)
    assert contour_corner_candidates(occ, grid, max_corners=0).shape == (0, 2)
    assert contour_corner_candidates(np.zeros((40, 50), dtype=bool), grid).shape == (0, 2)


def test_default_config_ignores_segments_the_map_does_not_corroborate() -> None:
    """A Hough segment on bare ground (nothing occupied under it) walls off the paper-faithful planner
    but not the default one; a segment along a real obstacle's edge still counts."""
    occ = np.zeros((81, 81), dtype=bool)
    occ[10:20, 60:70] = True  # a box far from the route
    grid = GridMap(occ, 0.05, (0.0, 0.0))
    wall = np.array([[[2.0, 0.5], [2.0, 3.5]]])  # a texture "edge" across the whole route, no obstacle
    box_edge = np.array([[[3.0, 0.5], [3.5, 0.5]]])  # the box's bottom edge (y = 0.5, x 3.0..3.5)
    corners = np.array([[2.0, 3.8], [2.0, 0.2]])
    feats = Features(corners, np.concatenate([wall, box_edge]))
    problem = PlanProblem(grid, None, (1.0, 2.0), (3.0, 2.0), 0.2, features=feats)
    from stereopath.planning.image_based import corroborated_segments

    keep = corroborated_segments(feats.segments_m, grid, 0.15, True)
    assert keep.tolist() == [False, True]
    default = make_planner("image_based").plan(problem)
    assert default.success and default.cost_m == pytest.approx(2.0, abs=1e-9)
    paper = make_planner("image_based_paper").plan(problem)
    assert not paper.success or paper.cost_m > 2.0 + 1e-6


def test_segment_ends_give_a_way_around_an_edge_longer_than_the_map_shows() -> None:
    """A wall the map shows from y = 1 to 3 m, its Hough edge from 0.6 to 3.4 m: the map's corners sit
    inside the edge's reach, so only candidates around the edge's ends lead past it."""
    from stereopath.planning.visibility import segment_end_candidates

    occ = np.zeros((81, 81), dtype=bool)
    occ[20:61, 40] = True  # x = 2.0 m, y = 1.0 .. 3.0 m
    grid = GridMap(occ, 0.05, (0.0, 0.0))
    edge = np.array([[[2.0, 0.6], [2.0, 3.4]]])
    feats = Features(np.array([[0.5, 3.8]]), edge)
    problem = PlanProblem(grid, None, (1.0, 2.0), (3.0, 2.0), 0.2, features=feats)
    ends = segment_end_candidates(edge, 0.22)
    assert np.allclose(np.sort(ends, axis=0), np.sort(np.array([[1.78, 0.38], [2.22, 0.38], [1.78, 3.62],
                                                                [2.22, 3.62]]), axis=0))
    without = make_planner("image_based", segment_end_corners=False).plan(problem)
    assert not without.success and "not connected" in without.reason
    result = make_planner("image_based").plan(problem)
    assert result.success and result.stats["segment_end_corners"] == 4
    # around an end, keeping the clearance from the edge and off the inflated map
    wp = result.waypoints_m
    assert wp[:, 1].min() < 0.6 - 0.2 or wp[:, 1].max() > 3.4 + 0.2
    assert edges_clear_of_segments(wp[:-1], wp[1:], edge, 0.2).all()
    assert path_is_collision_free(grid, inflate_occupancy(occ, 0.2, 0.05), wp)
    assert segment_end_candidates(np.zeros((0, 2, 2)), 0.2).shape == (0, 2)
    assert segment_end_candidates(np.array([[[1.0, 1.0], [1.0, 1.0]]]), 0.2).shape == (0, 2)
