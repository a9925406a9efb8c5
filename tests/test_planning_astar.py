"""A*: optimal on the MovingAI benchmarks (Sturtevant 2012), and equal to the plain-Python reference."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from stereopath.planning import GridMap, PlanProblem, make_planner
from stereopath.planning.astar import astar_grid_kernel
from stereopath.planning.astar_reference import astar_grid_reference
from stereopath.planning.problem import polyline_length_m

MOVINGAI = Path(__file__).resolve().parents[1].parent / "shared" / "external" / "movingai"


def load_map(name: str) -> np.ndarray:
    lines = (MOVINGAI / name).read_text().splitlines()
    assert lines[0].startswith("type octile")
    height = int(lines[1].split()[1])
    width = int(lines[2].split()[1])
    assert lines[3].strip() == "map"
    rows = lines[4 : 4 + height]
    grid = np.array([[ch not in ".GS" for ch in row[:width]] for row in rows], dtype=bool)
    assert grid.shape == (height, width)
    return grid


def load_scen(name: str) -> list[tuple[int, int, int, int, float]]:
    out = []
    for line in (MOVINGAI / name).read_text().splitlines()[1:]:
        if not line.strip():
            continue
        f = line.split("\t")
        out.append((int(f[4]), int(f[5]), int(f[6]), int(f[7]), float(f[8])))
    return out


needs_data = pytest.mark.skipif(not MOVINGAI.is_dir(), reason=f"MovingAI data not found at {MOVINGAI}")


def run_scenarios(occ: np.ndarray, scen: list[tuple[int, int, int, int, float]]) -> list[str]:
    """Plan every scenario through the public interface; return the mismatches."""
    grid = GridMap(occ, 1.0, (0.0, 0.0))  # x = column, y = row
    planner = make_planner("astar")
    bad = []
    for sx, sy, gx, gy, optimal in scen:
        problem = PlanProblem(stereo_map=grid, image_map=None, start_xy_m=(sx, sy), goal_xy_m=(gx, gy),
                              footprint_radius_m=0.0, outside_is_obstacle=False)
        result = planner.plan(problem)
        if (sx, sy) == (gx, gy):
            if result.success or optimal != 0.0:
                bad.append(f"{(sx, sy)}: start == goal should fail")
            continue
        if not result.success or abs(result.cost_m - optimal) > 1e-4:
            bad.append(f"{(sx, sy)}->{(gx, gy)}: got {result.cost_m} ({result.reason}), optimal {optimal}")
    return bad


@needs_data
def test_arena_all_160_scenarios_optimal() -> None:
    scen = load_scen("arena.map.scen")
    assert len(scen) == 160
    assert run_scenarios(load_map("arena.map"), scen) == []


@needs_data
def test_maze512_every_20th_scenario_optimal() -> None:
    scen = load_scen("maze512-32-9.map.scen")
    assert len(scen) == 8010
    picked = scen[::20]
    assert len(picked) >= 400
    assert run_scenarios(load_map("maze512-32-9.map"), picked) == []


@needs_data
def test_compiled_equals_reference_on_arena() -> None:
    blocked = load_map("arena.map")
    for sx, sy, gx, gy, optimal in load_scen("arena.map.scen")[::4]:
        _, cost, _ = astar_grid_kernel(blocked, sy, sx, gy, gx, False)
        _, ref_cost, _ = astar_grid_reference(blocked, (sy, sx), (gy, gx))
        assert math.isclose(cost, ref_cost, abs_tol=1e-9)
        assert abs(cost - optimal) < 1e-4


def test_reference_equals_compiled_on_random_maps() -> None:
    rng = np.random.default_rng(7)
    for trial in range(30):
        blocked = rng.random((40, 50)) < rng.uniform(0.1, 0.4)
        free = np.argwhere(~blocked)
        s, g = free[rng.choice(free.shape[0], 2, replace=False)]
        for cut in (False, True):
            _, cost, _ = astar_grid_kernel(blocked, s[0], s[1], g[0], g[1], cut)
            _, ref_cost, _ = astar_grid_reference(blocked, tuple(s), tuple(g), cut)
            assert (math.isinf(cost) and math.isinf(ref_cost)) or math.isclose(cost, ref_cost, abs_tol=1e-9), trial


def test_corner_cutting_rule() -> None:
    # Two blocked cells touching at a corner; the diagonal gap between them.
    occ = np.zeros((3, 3), dtype=bool)
    occ[0, 1] = True
    occ[1, 0] = True
    _, cost_strict, _ = astar_grid_kernel(occ, 0, 0, 1, 1, False)
    assert math.isinf(cost_strict)  # (0,0) is boxed in without corner cutting
    _, cost_cut, _ = astar_grid_kernel(occ, 0, 0, 1, 1, True)
    assert math.isinf(cost_cut)  # squeezing between two blocked cells is never allowed
    occ[1, 0] = False
    _, cost_strict, _ = astar_grid_kernel(occ, 0, 0, 1, 1, False)
    _, cost_cut, _ = astar_grid_kernel(occ, 0, 0, 1, 1, True)
    assert math.isclose(cost_strict, 2.0)
    assert math.isclose(cost_cut, math.sqrt(2.0))


def test_waypoints_are_compressed_and_cost_is_their_length() -> None:
    occ = np.zeros((30, 30), dtype=bool)
    occ[5:25, 15] = True
    grid = GridMap(occ, 0.1, (0.0, 0.0))
    problem = PlanProblem(grid, None, (0.2, 1.5), (2.7, 1.5), 0.0, outside_is_obstacle=False)
    result = make_planner("astar").plan(problem)
    assert result.success
    assert result.waypoints_m.shape[0] < 12  # direction changes only, not every cell
    assert np.allclose(result.waypoints_m[0], (0.2, 1.5)) and np.allclose(result.waypoints_m[-1], (2.7, 1.5))
    assert math.isclose(result.cost_m, polyline_length_m(result.waypoints_m))
    assert result.stats["expansions"] > 0
