"""An outside planner for StereoPath: Dijkstra/A* on the perceived traversal-cost grid.

Run it from this folder (the current directory is importable, as with ``python -m``)::

    stereopath episode --seed 0 --planner cost_planner:CostGridPlanner --out runs/cost
    stereopath bench --planners astar,cost_planner:CostGridPlanner --maps stereo --seeds 0-4 --out runs/bench

The planner protocol (``stereopath.planning.problem.Planner``): a class built from keyword options
with a ``name`` and ``plan(problem: PlanProblem) -> PlanResult``. This one uses only the public API:

- ``problem.blocked_cells()``: ``problem.selected_map`` (boolean, True = not traversable) inflated by
  the UGV's footprint, so the robot's disc keeps clear of obstacles, plus on the depth-aware map
  perception's C-space ``problem.vehicle_map`` (cells the UGV's centre must avoid, not inflated again);
- ``problem.terrain.cost`` (perception's traversal cost per metre: 1 on flat ground, up to 5 at
  the traversability limit, inf on obstacles) on the depth-aware map; on the depth-blind map the
  paper's single-image grid has no terrain to weigh, so every free cell costs 1;
- an 8-connected A*: a move of length d between cells of cost c_a and c_b costs
  d * (c_a ** e + c_b ** e) / 2 with e = ``cost_exponent``. The heuristic (straight-line distance)
  is admissible because every cost is >= 1, so the path is the cheapest one on the grid;
- then string pulling: the staircase of grid moves becomes a few straight legs, each through free
  cells and at most ``shortcut_tolerance`` (10 %) dearer than the grid path it replaces (measured on
  the default scenes: 0.02 left twice as many way-points on seed 2, and the drive took 31 s instead
  of 12 s; smoothing slows down at every corner).

``cost_exponent = 0`` makes it a shortest-path planner on the inflated grid (every move costs its
length); the default 1 trades length for flatter ground.
"""

from __future__ import annotations

import heapq
import math
import time

import numpy as np

from stereopath.planning import PlanProblem, PlanResult
from stereopath.planning.problem import failure, success

_MOVES = [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]


class CostGridPlanner:
    """A* on the traversal-cost grid (see the module docstring)."""

    def __init__(self, cost_exponent: float = 1.0, shortcut_tolerance: float = 0.1,
                 name: str = "cost_planner") -> None:
        for label, value, high in (("cost_exponent", cost_exponent, 4.0), ("shortcut_tolerance", shortcut_tolerance,
                                                                              1.0)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0.0 <= value <= high:
                raise ValueError(f"{label} must be a number in [0, {high}], got {value!r}")
        self.cost_exponent = float(cost_exponent)
        self.shortcut_tolerance = float(shortcut_tolerance)
        self.name = name

    def plan(self, problem: PlanProblem) -> PlanResult:
        t0 = time.perf_counter()
        grid = problem.selected_map
        if grid is None:
            return failure(self.name, f"no_map: {problem.selected_map_field} is missing", time.perf_counter() - t0)
        # the map inflated by the footprint, plus (depth-aware) perception's C-space vehicle map as it is
        blocked = problem.blocked_cells()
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
        stats["path_cells"] = float(len(cells))
        keep = _pull_string(cost, cells, self.shortcut_tolerance)
        xy = grid.cell_to_world(np.array([cells[k] for k in keep], dtype=np.float64))
        xy[0], xy[-1] = problem.start_xy_m, problem.goal_xy_m
        stats["waypoints"] = float(len(keep))
        return success(self.name, xy, time.perf_counter() - t0, stats)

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


def _segment_cost(cost: np.ndarray, a: tuple[int, int], b: tuple[int, int]) -> float:
    """Cost of the straight segment between two cell centres (in cells x cost), sampled every 1/4
    cell; inf when it crosses a blocked cell."""
    n = max(1, int(math.ceil(4.0 * math.hypot(b[0] - a[0], b[1] - a[1]))))
    f = np.arange(n + 1) / n
    r = np.floor(a[0] + f * (b[0] - a[0]) + 0.5).astype(int)
    c = np.floor(a[1] + f * (b[1] - a[1]) + 0.5).astype(int)
    values = cost[r, c]
    if not np.all(np.isfinite(values)):
        return math.inf
    length = math.hypot(b[0] - a[0], b[1] - a[1])
    return float(length * np.mean(0.5 * (values[1:] + values[:-1])))


def _pull_string(cost: np.ndarray, cells: list[tuple[int, int]], tolerance: float) -> list[int]:
    """Indices of the grid path's cells to keep as way-points: from each kept cell, the farthest
    later cell that a straight segment reaches through free cells at no more than (1 + tolerance)
    times the grid path's own cost between them. Grid paths are staircases of many short moves;
    the tracker drives far better along a few long legs, and the cost stays (nearly) the same."""
    along = [0.0]
    for u, v in zip(cells[:-1], cells[1:], strict=True):
        along.append(along[-1] + math.hypot(v[0] - u[0], v[1] - u[1]) * 0.5 * (cost[u] + cost[v]))
    keep = [0]
    while keep[-1] < len(cells) - 1:
        i = keep[-1]
        best = i + 1
        for j in range(len(cells) - 1, i + 1, -1):
            if _segment_cost(cost, cells[i], cells[j]) <= (1.0 + tolerance) * (along[j] - along[i]) + 1e-9:
                best = j
                break
        keep.append(best)
    return keep
