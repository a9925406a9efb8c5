"""An outside planner for StereoPath: Dijkstra/A* on the perceived traversal-cost grid.

Run it from this folder (the current directory is importable, as with ``python -m``)::

    stereopath episode --seed 0 --planner cost_planner:CostGridPlanner --out runs/cost
    stereopath bench --planners astar,cost_planner:CostGridPlanner --maps stereo --seeds 0-4 --out runs/bench

The planner protocol (``stereopath.planning.problem.Planner``): a class built from keyword options
with a ``name`` and ``plan(problem: PlanProblem) -> PlanResult``. This one uses only the public API:

- ``problem.selected_map`` (boolean, True = not traversable) inflated by the UGV's footprint with
  ``stereopath.planning.inflate_occupancy``, so the robot's disc keeps clear of obstacles;
- ``problem.terrain.cost`` (perception's traversal cost per metre: 1 on flat ground, up to 5 at
  the traversability limit, inf on obstacles) on the depth-aware map; on the depth-blind map the
  paper's single-image grid has no terrain to weigh, so every free cell costs 1;
- an 8-connected A*: a move of length d between cells of cost c_a and c_b costs
  d * ((c_a + c_b) / 2) ** cost_exponent. The heuristic (straight-line distance) is admissible
  because every cost is >= 1, so the path is the cheapest one on the grid.

``cost_exponent = 0`` makes it a shortest-path planner on the inflated grid (every move costs its
length); the default 1 trades length for flatter ground.
"""

from __future__ import annotations

import heapq
import math
import time

import numpy as np

from stereopath.planning import PlanProblem, PlanResult, inflate_occupancy
from stereopath.planning.problem import failure, success

_MOVES = [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]


class CostGridPlanner:
    """A* on the traversal-cost grid (see the module docstring)."""

    def __init__(self, cost_exponent: float = 1.0, name: str = "cost_planner") -> None:
        if isinstance(cost_exponent, bool) or not isinstance(cost_exponent, (int, float)) \
                or not 0.0 <= cost_exponent <= 4.0:
            raise ValueError(f"cost_exponent must be a number in [0, 4], got {cost_exponent!r}")
        self.cost_exponent = float(cost_exponent)
        self.name = name

    def plan(self, problem: PlanProblem) -> PlanResult:
        t0 = time.perf_counter()
        grid = problem.selected_map
        if grid is None:
            return failure(self.name, f"no_map: {problem.selected_map_field} is missing", time.perf_counter() - t0)
        blocked = inflate_occupancy(grid.occupied, problem.footprint_radius_m, grid.cell_size_m,
                                    outside_occupied=problem.outside_is_obstacle)
        cost = np.ones(grid.shape, np.float64)
        if problem.map_kind == "depth-aware" and problem.terrain is not None:
            if problem.terrain.shape != grid.shape:
                return failure(self.name, f"terrain grid {problem.terrain.shape} is not the map's {grid.shape}",
                               time.perf_counter() - t0)
            cost = np.asarray(problem.terrain.cost, np.float64) ** self.cost_exponent
        cost = np.where(blocked | ~np.isfinite(cost), np.inf, cost)
        start = tuple(int(v) for v in grid.world_to_cell(problem.start_xy_m))
        goal = tuple(int(v) for v in grid.world_to_cell(problem.goal_xy_m))
        for label, cell in (("start", start), ("goal", goal)):
            if not grid.contains_cell(cell):
                return failure(self.name, f"{label}_outside_map", time.perf_counter() - t0)
            if not math.isfinite(cost[cell]):
                return failure(self.name, f"{label}_in_obstacle: the footprint at the {label} overlaps an "
                               "obstacle of the inflated map", time.perf_counter() - t0)
        if start == goal:
            return failure(self.name, "start_equals_goal", time.perf_counter() - t0)
        cells, expansions = self._search(cost, start, goal)
        stats = {"expansions": float(expansions), "grid_cells": float(cost.size)}
        if cells is None:
            return failure(self.name, "no_path: the goal is not reachable on the inflated map",
                           time.perf_counter() - t0, stats)
        xy = grid.cell_to_world(np.array(cells, dtype=np.float64))
        xy[0], xy[-1] = problem.start_xy_m, problem.goal_xy_m
        stats["path_cells"] = float(len(cells))
        return success(self.name, _drop_collinear(xy), time.perf_counter() - t0, stats)

    @staticmethod
    def _search(cost: np.ndarray, start: tuple[int, int],
                goal: tuple[int, int]) -> tuple[list[tuple[int, int]] | None, int]:
        rows, cols = cost.shape
        g = np.full(cost.shape, np.inf)
        parent: dict[tuple[int, int], tuple[int, int]] = {}
        g[start] = 0.0
        heap = [(math.hypot(goal[0] - start[0], goal[1] - start[1]), 0.0, start)]
        expansions = 0
        while heap:
            _, gu, u = heapq.heappop(heap)
            if gu > g[u]:
                continue  # a stale entry
            expansions += 1
            if u == goal:
                path = [u]
                while path[-1] != start:
                    path.append(parent[path[-1]])
                return path[::-1], expansions
            for dr, dc in _MOVES:
                v = (u[0] + dr, u[1] + dc)
                if not (0 <= v[0] < rows and 0 <= v[1] < cols) or not math.isfinite(cost[v]):
                    continue
                if dr and dc and not (math.isfinite(cost[u[0] + dr, u[1]]) and math.isfinite(cost[u[0], u[1] + dc])):
                    continue  # no diagonal squeeze between two blocked cells
                ng = gu + (math.sqrt(2.0) if dr and dc else 1.0) * 0.5 * (cost[u] + cost[v])
                if ng < g[v]:
                    g[v] = ng
                    parent[v] = u
                    heapq.heappush(heap, (ng + math.hypot(goal[0] - v[0], goal[1] - v[1]), ng, v))
        return None, expansions


def _drop_collinear(xy: np.ndarray) -> np.ndarray:
    """Keep the ends and the vertices where the direction changes."""
    if len(xy) <= 2:
        return xy
    d = np.diff(xy, axis=0)
    cross = d[:-1, 0] * d[1:, 1] - d[:-1, 1] * d[1:, 0]
    dot = np.sum(d[:-1] * d[1:], axis=1)
    keep = np.concatenate([[True], (np.abs(cross) > 1e-9) | (dot <= 0), [True]])
    return xy[keep]
