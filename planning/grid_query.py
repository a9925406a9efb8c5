"""The common first step of every grid planner: pick the map, inflate it, check start and goal.

Not an algorithm of its own: it turns a ``PlanProblem`` into the inflated grid and the start and
goal cells, or into the failed ``PlanResult`` that explains why there is nothing to search.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from stereopath.planning.problem import GridMap, PlanProblem, PlanResult, failure, success


@dataclass(frozen=True)
class GridQuery:
    grid: GridMap
    blocked: np.ndarray  # inflated obstacles, bool [rows, cols]
    start_rc: tuple[int, int]
    goal_rc: tuple[int, int]
    start_rcf: tuple[float, float]  # continuous cell coordinates of the exact start point
    goal_rcf: tuple[float, float]


def _fmt(xy: tuple[float, float]) -> str:
    return f"({xy[0]:.3f}, {xy[1]:.3f}) m"


def endpoint_failure(problem: PlanProblem, grid: GridMap, blocked: np.ndarray) -> str | None:
    """Why the start or goal cannot be used on ``blocked``, or None when both are fine."""
    for label, xy in (("start", problem.start_xy_m), ("goal", problem.goal_xy_m)):
        rc = grid.world_to_cell(xy)
        if not grid.contains_cell(rc):
            return f"{label} {_fmt(xy)} lies outside the map"
        if blocked[int(rc[0]), int(rc[1])]:
            return (
                f"{label} {_fmt(xy)} lies inside an obstacle inflated by the footprint radius "
                f"({problem.footprint_radius_m:.3f} m)" + (" or a cell of the vehicle map"
                                                          if problem.vehicle_map is not None else "")
            )
    s = grid.world_to_cell(problem.start_xy_m)
    g = grid.world_to_cell(problem.goal_xy_m)
    if int(s[0]) == int(g[0]) and int(s[1]) == int(g[1]):
        return "start equals goal (same map cell): nothing to plan"
    return None


def prepare_grid_query(problem: PlanProblem, planner: str, elapsed_s: float) -> GridQuery | PlanResult:
    """The selected map's blocked cells (inflated by the footprint, plus the vehicle map) and start and goal checked."""
    grid = problem.selected_map
    if grid is None:
        return failure(
            planner,
            f"no map for map_kind={problem.map_kind!r}: problem.{problem.selected_map_field} is None",
            elapsed_s,
        )
    blocked = problem.blocked_cells()
    assert blocked is not None  # the selected map exists
    why = endpoint_failure(problem, grid, blocked)
    if why is not None:
        return failure(planner, why, elapsed_s)
    s = grid.world_to_cell(problem.start_xy_m)
    g = grid.world_to_cell(problem.goal_xy_m)
    sf = grid.world_to_cell_float(np.asarray(problem.start_xy_m))
    gf = grid.world_to_cell_float(np.asarray(problem.goal_xy_m))
    return GridQuery(
        grid=grid,
        blocked=blocked,
        start_rc=(int(s[0]), int(s[1])),
        goal_rc=(int(g[0]), int(g[1])),
        start_rcf=(float(sf[0]), float(sf[1])),
        goal_rcf=(float(gf[0]), float(gf[1])),
    )


def cells_to_waypoints(query: GridQuery, path_rc: np.ndarray, problem: PlanProblem) -> np.ndarray:
    """World waypoints: exact start, the cell centres of the path, exact goal.

    The exact start lies in the start cell and the segment to that cell's centre stays inside the
    (convex, free) cell, and likewise at the goal, so the added end pieces are collision-free.
    """
    centres = query.grid.cell_to_world(np.asarray(path_rc, dtype=np.float64))
    pts = [np.asarray(problem.start_xy_m, dtype=np.float64)[None, :], centres,
           np.asarray(problem.goal_xy_m, dtype=np.float64)[None, :]]
    wp = np.concatenate(pts, axis=0)
    keep = np.ones(wp.shape[0], dtype=bool)
    keep[1:] = np.any(wp[1:] != wp[:-1], axis=1)  # drop exact duplicates (start at a cell centre)
    return wp[keep]


def plan_on_grid(name: str, problem: PlanProblem,
                 search: Callable[[GridQuery], tuple[np.ndarray, dict[str, float]]]) -> PlanResult:
    """The frame of a grid planner: prepare the query, run ``search`` (path cells (K, 2) to turn
    into way-points, and the stats), and report "no path" when the path is empty."""
    t0 = time.perf_counter()
    query = prepare_grid_query(problem, name, 0.0)
    if isinstance(query, PlanResult):
        return failure(name, query.reason, time.perf_counter() - t0)
    path, stats = search(query)
    if path.shape[0] == 0:
        return failure(name, "no path: goal not reachable on the inflated map", time.perf_counter() - t0, stats)
    return success(name, cells_to_waypoints(query, path, problem), time.perf_counter() - t0, stats)
