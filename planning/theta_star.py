"""Theta*: any-angle path planning on a grid (compiled with numba).

Reference: A. Nash, K. Daniel, S. Koenig, A. Felner, "Theta*: Any-angle path planning on grids",
AAAI 2007.

Like A* on the 8-connected grid (same moves and corner rule as ``stereopath.planning.astar``), but when a
neighbour s' of the expanded cell s is relaxed, Theta* first tries "path 2": if the parent of s
sees s' (straight line of sight on the inflated grid, ``stereopath.planning.raster.segment_free``), then

    g(s') <- g(parent(s)) + || parent(s) - s' ||,   parent(s') <- parent(s)

otherwise "path 1", the grid move: g(s') <- g(s) + c(s, s').  The heuristic is the straight-line
distance to the goal.  Paths are not guaranteed shortest (Theta* is not optimal in general) but
are usually close to the true any-angle shortest path, and every segment has line of sight.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from stereopath.planning._heap import heap_new, heap_pop, heap_push, walk_parents
from stereopath.planning.astar import MOVES, SQRT2, diagonal_allowed
from stereopath.planning.grid_query import GridQuery, plan_on_grid
from stereopath.planning.problem import PlanProblem, PlanResult
from stereopath.planning.raster import segment_free


@njit(cache=True)
def theta_star_kernel(blocked, sr, sc, gr, gc, allow_corner_cutting):
    """Returns (path cells (K, 2) from start to goal or empty, cost in cells, expansions, los_checks)."""
    rows, cols = blocked.shape
    n = rows * cols
    g = np.full(n, np.inf)
    parent = np.full(n, -1, np.int64)
    closed = np.zeros(n, np.bool_)
    keys, ties, vals = heap_new(4096)
    size = 0
    start = sr * cols + sc
    goal = gr * cols + gc
    g[start] = 0.0
    parent[start] = start
    keys, ties, vals, size = heap_push(keys, ties, vals, size, math.hypot(sr - gr, sc - gc), 0.0, start)
    expansions = 0
    los_checks = 0
    found = False
    while size > 0:
        u, _, size = heap_pop(keys, ties, vals, size)
        if closed[u]:
            continue
        closed[u] = True
        expansions += 1
        if u == goal:
            found = True
            break
        ur = u // cols
        uc = u - ur * cols
        p = parent[u]
        pr = p // cols
        pc = p - pr * cols
        for m in range(8):
            dr = MOVES[m, 0]
            dc = MOVES[m, 1]
            vr = ur + dr
            vc = uc + dc
            if vr < 0 or vr >= rows or vc < 0 or vc >= cols or blocked[vr, vc]:
                continue
            step = 1.0
            if m >= 4:
                if not diagonal_allowed(blocked, ur, uc, dr, dc, allow_corner_cutting):
                    continue
                step = SQRT2
            v = vr * cols + vc
            if closed[v]:
                continue
            best_g = g[v]
            best_parent = -1
            # path 2: straight from the parent of u, only when it could improve g(v)
            if p != u:
                g2 = g[p] + math.hypot(vr - pr, vc - pc)
                if g2 < best_g:
                    los_checks += 1
                    if segment_free(blocked, float(pr), float(pc), float(vr), float(vc)):
                        best_g = g2
                        best_parent = p
            # path 1: the grid move from u
            if best_parent == -1:
                g1 = g[u] + step
                if g1 < best_g:
                    best_g = g1
                    best_parent = u
            if best_parent != -1:
                g[v] = best_g
                parent[v] = best_parent
                h = math.hypot(vr - gr, vc - gc)
                keys, ties, vals, size = heap_push(keys, ties, vals, size, best_g + h, -best_g, v)
    if not found:
        return np.zeros((0, 2), np.int64), np.inf, expansions, los_checks
    ids = walk_parents(parent, start, goal)
    path = np.empty((ids.shape[0], 2), np.int64)
    for k in range(ids.shape[0]):
        path[k, 0] = ids[k] // cols
        path[k, 1] = ids[k] - (ids[k] // cols) * cols
    return path, g[goal], expansions, los_checks


@dataclass(frozen=True)
class ThetaStarPlanner:
    """Any-angle Theta* on the inflated selected map."""

    allow_corner_cutting: bool = False
    name: str = "theta_star"

    def __post_init__(self) -> None:
        if not isinstance(self.allow_corner_cutting, bool):
            raise ValueError(f"allow_corner_cutting must be a bool, got {self.allow_corner_cutting!r}")

    def plan(self, problem: PlanProblem) -> PlanResult:
        def search(query: GridQuery) -> tuple[np.ndarray, dict[str, float]]:
            path, _, expansions, los = theta_star_kernel(
                query.blocked, query.start_rc[0], query.start_rc[1], query.goal_rc[0], query.goal_rc[1],
                self.allow_corner_cutting,
            )
            return path, {"expansions": float(expansions), "los_checks": float(los),
                          "grid_cells": float(query.blocked.size)}

        return plan_on_grid(self.name, problem, search)
