"""Grid A*: 8-connected, octile heuristic, optimal (compiled with numba).

Reference: P. E. Hart, N. J. Nilsson, B. Raphael, "A formal basis for the heuristic
determination of minimum cost paths", IEEE Trans. SSC 4(2), 1968.

Moves go to the 8 neighbours of a cell; a straight move costs 1 cell, a diagonal move sqrt(2).
The octile distance to the goal,

    h(n) = max(dx, dy) + (sqrt(2) - 1) * min(dx, dy),     dx = |col - col_goal|, dy = |row - row_goal|

is the exact cost on an empty grid, hence admissible and consistent: a cell is final once it is
popped, and the first time the goal is popped its g is optimal.  Ties on f = g + h pop the entry
with the larger g first (fewer expansions, same optimal cost).

Corner cutting: by default a diagonal move needs both orthogonal side cells free (the rule of
the MovingAI benchmarks).  With ``allow_corner_cutting=True`` one free side cell suffices; the
diagonal between two blocked cells is never allowed.  The footprint is handled by inflating
the obstacles by the UGV radius (``planning.inflate``) before the search.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
from numba import njit

from planning.grid_query import GridQuery, cells_to_waypoints, prepare_grid_query
from planning.problem import PlanProblem, PlanResult, failure, success

SQRT2 = math.sqrt(2.0)
# The 8 moves (d_row, d_col); the first four are straight.
MOVES = np.array([[0, 1], [1, 0], [0, -1], [-1, 0], [1, 1], [1, -1], [-1, 1], [-1, -1]], dtype=np.int64)


@njit(cache=True, inline="always")
def octile(r: int, c: int, gr: int, gc: int) -> float:
    dy = abs(r - gr)
    dx = abs(c - gc)
    if dx > dy:
        return dx + (SQRT2 - 1.0) * dy
    return dy + (SQRT2 - 1.0) * dx


@njit(cache=True, inline="always")
def diagonal_allowed(blocked: np.ndarray, r: int, c: int, dr: int, dc: int, allow_corner_cutting: bool) -> bool:
    side_a = blocked[r + dr, c]
    side_b = blocked[r, c + dc]
    if allow_corner_cutting:
        return not (side_a and side_b)
    return not (side_a or side_b)


@njit(cache=True)
def astar_grid_kernel(blocked, sr, sc, gr, gc, allow_corner_cutting):
    """Returns (path (K, 2) int64 rows/cols from start to goal or empty, cost in cells, expansions).

    The open list is a 4-ary heap (Johnson 1975) on three parallel arrays (key f, tie -g, cell),
    written out inline because this loop is the hot spot; stale entries (closed cells) are skipped.
    """
    rows, cols = blocked.shape
    n = rows * cols
    g = np.full(n, np.inf)
    parent = np.full(n, -1, np.int64)
    closed = np.zeros(n, np.bool_)
    hk = np.empty(4096)
    ht = np.empty(4096)
    hv = np.empty(4096, np.int64)
    start = sr * cols + sc
    goal = gr * cols + gc
    g[start] = 0.0
    hk[0] = octile(sr, sc, gr, gc)
    ht[0] = 0.0
    hv[0] = start
    size = 1
    expansions = 0
    found = False
    while size > 0:
        # pop the smallest (f, -g)
        u = hv[0]
        size -= 1
        if size > 0:
            k = hk[size]
            t = ht[size]
            x = hv[size]
            i = 0
            while True:
                c = 4 * i + 1
                if c >= size:
                    break
                for q in range(c + 1, min(c + 4, size)):
                    if hk[q] < hk[c] or (hk[q] == hk[c] and ht[q] < ht[c]):
                        c = q
                if hk[c] < k or (hk[c] == k and ht[c] < t):
                    hk[i] = hk[c]
                    ht[i] = ht[c]
                    hv[i] = hv[c]
                    i = c
                else:
                    break
            hk[i] = k
            ht[i] = t
            hv[i] = x
        if closed[u]:
            continue
        closed[u] = True
        expansions += 1
        if u == goal:
            found = True
            break
        ur = u // cols
        uc = u - ur * cols
        gu = g[u]
        for m in range(8):
            dr = MOVES[m, 0]
            dc = MOVES[m, 1]
            vr = ur + dr
            vc = uc + dc
            if vr < 0 or vr >= rows or vc < 0 or vc >= cols:
                continue
            if blocked[vr, vc]:
                continue
            step = 1.0
            if m >= 4:
                if not diagonal_allowed(blocked, ur, uc, dr, dc, allow_corner_cutting):
                    continue
                step = SQRT2
            v = vr * cols + vc
            if closed[v]:
                continue
            ng = gu + step
            if ng < g[v]:
                g[v] = ng
                parent[v] = u
                key = ng + octile(vr, vc, gr, gc)
                tie = -ng
                if size == hk.shape[0]:
                    nk = np.empty(2 * size)
                    nt = np.empty(2 * size)
                    nv = np.empty(2 * size, np.int64)
                    nk[:size] = hk
                    nt[:size] = ht
                    nv[:size] = hv
                    hk, ht, hv = nk, nt, nv
                i = size
                size += 1
                while i > 0:
                    p = (i - 1) >> 2
                    if hk[p] < key or (hk[p] == key and ht[p] <= tie):
                        break
                    hk[i] = hk[p]
                    ht[i] = ht[p]
                    hv[i] = hv[p]
                    i = p
                hk[i] = key
                ht[i] = tie
                hv[i] = v
    if not found:
        return np.zeros((0, 2), np.int64), np.inf, expansions
    count = 1
    v = goal
    while v != start:
        v = parent[v]
        count += 1
    path = np.empty((count, 2), np.int64)
    v = goal
    for k in range(count - 1, -1, -1):
        path[k, 0] = v // cols
        path[k, 1] = v - (v // cols) * cols
        v = parent[v]
    return path, g[goal], expansions


def compress_path(path_rc: np.ndarray) -> np.ndarray:
    """Keep the first and last cell and every cell where the move direction changes."""
    p = np.asarray(path_rc)
    if p.shape[0] <= 2:
        return p.copy()
    d = np.diff(p, axis=0)
    turn = np.any(d[1:] != d[:-1], axis=1)
    keep = np.concatenate([[True], turn, [True]])
    return p[keep]


@dataclass(frozen=True)
class AStarPlanner:
    """8-connected grid A* on the inflated selected map."""

    allow_corner_cutting: bool = False
    name: str = "astar"

    def __post_init__(self) -> None:
        if not isinstance(self.allow_corner_cutting, bool):
            raise ValueError(f"allow_corner_cutting must be a bool, got {self.allow_corner_cutting!r}")

    def plan(self, problem: PlanProblem) -> PlanResult:
        t0 = time.perf_counter()
        query = prepare_grid_query(problem, self.name, 0.0)
        if isinstance(query, PlanResult):
            return failure(self.name, query.reason, time.perf_counter() - t0)
        path, cost_cells, expansions = self.search(query)
        stats = {"expansions": float(expansions), "grid_cells": float(query.blocked.size)}
        if path.shape[0] == 0:
            return failure(self.name, "no path: goal not reachable on the inflated map", time.perf_counter() - t0,
                           stats)
        stats["path_cells"] = float(path.shape[0])
        stats["grid_cost_m"] = float(cost_cells) * query.grid.cell_size_m
        waypoints = cells_to_waypoints(query, compress_path(path), problem)
        return success(self.name, waypoints, time.perf_counter() - t0, stats)

    def search(self, query: GridQuery) -> tuple[np.ndarray, float, int]:
        """Raw search on a prepared query: (path cells (K, 2), cost in cells, expansions)."""
        path, cost, expansions = astar_grid_kernel(
            query.blocked, query.start_rc[0], query.start_rc[1], query.goal_rc[0], query.goal_rc[1],
            self.allow_corner_cutting,
        )
        return path, float(cost), int(expansions)
