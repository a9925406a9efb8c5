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
the obstacles by the UGV radius (``stereopath.planning.inflate``) before the search.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from stereopath.planning._heap import walk_parents
from stereopath.planning.grid_query import GridQuery, plan_on_grid
from stereopath.planning.problem import PlanProblem, PlanResult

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

    Layout, chosen for speed (the loop is the hot spot; the search itself is plain A*):
    - the grid gets a border of blocked cells and is flattened, so a neighbour is ``u + offset``
      with no bounds test, and one byte per cell holds both "blocked" (bit 0) and "closed" (bit 1);
    - the open list is a 4-ary heap (Johnson 1975), written out inline, on one (capacity, 3)
      array of rows (f, -g, cell): an entry and its siblings share cache lines.  Entries are
      ordered by f, then by -g (larger g first); stale entries (closed cells) are skipped.
    Neighbours are visited in the order of ``MOVES``.
    """
    rows, cols = blocked.shape
    width = cols + 2
    state = np.ones((rows + 2) * width, np.uint8)  # bit 0: blocked (the border too), bit 1: closed
    for i in range(rows):
        base = (i + 1) * width + 1
        for j in range(cols):
            state[base + j] = 1 if blocked[i, j] else 0
    offset = np.empty(8, np.int64)  # flat offset of each move
    side_a = np.empty(8, np.int64)  # flat offset of the side cell (r + dr, c) of a diagonal move
    side_b = np.empty(8, np.int64)  # flat offset of the side cell (r, c + dc)
    for m in range(8):
        offset[m] = MOVES[m, 0] * width + MOVES[m, 1]
        side_a[m] = MOVES[m, 0] * width
        side_b[m] = MOVES[m, 1]
    n = state.shape[0]
    g = np.full(n, np.inf)
    parent = np.full(n, -1, np.int64)
    heap = np.empty((4096, 3))
    start = (sr + 1) * width + (sc + 1)
    goal = (gr + 1) * width + (gc + 1)
    g[start] = 0.0
    heap[0, 0] = octile(sr, sc, gr, gc)
    heap[0, 1] = 0.0
    heap[0, 2] = start
    size = 1
    expansions = 0
    found = False
    while size > 0:
        # pop the smallest (f, -g)
        u = int(heap[0, 2])
        size -= 1
        if size > 0:
            k = heap[size, 0]
            t = heap[size, 1]
            x = heap[size, 2]
            i = 0
            while True:
                c = 4 * i + 1
                if c >= size:
                    break
                kc = heap[c, 0]
                tc = heap[c, 1]
                for q in range(c + 1, min(c + 4, size)):
                    kq = heap[q, 0]
                    tq = heap[q, 1]
                    if kq < kc or (kq == kc and tq < tc):
                        c = q
                        kc = kq
                        tc = tq
                if kc < k or (kc == k and tc < t):
                    heap[i, 0] = kc
                    heap[i, 1] = tc
                    heap[i, 2] = heap[c, 2]
                    i = c
                else:
                    break
            heap[i, 0] = k
            heap[i, 1] = t
            heap[i, 2] = x
        if state[u] & 2:
            continue
        state[u] |= 2
        expansions += 1
        if u == goal:
            found = True
            break
        ur = u // width - 1
        uc = u - (ur + 1) * width - 1
        gu = g[u]
        for m in range(8):
            v = u + offset[m]
            if state[v] != 0:  # blocked, off the grid or closed
                continue
            step = 1.0
            if m >= 4:
                blocked_a = (state[u + side_a[m]] & 1) != 0
                blocked_b = (state[u + side_b[m]] & 1) != 0
                if allow_corner_cutting:
                    if blocked_a and blocked_b:
                        continue
                elif blocked_a or blocked_b:
                    continue
                step = SQRT2
            ng = gu + step
            if ng < g[v]:
                g[v] = ng
                parent[v] = u
                key = ng + octile(ur + MOVES[m, 0], uc + MOVES[m, 1], gr, gc)
                tie = -ng
                if size == heap.shape[0]:
                    grown = np.empty((2 * size, 3))
                    grown[:size] = heap
                    heap = grown
                i = size
                size += 1
                while i > 0:
                    p = (i - 1) >> 2
                    if heap[p, 0] < key or (heap[p, 0] == key and heap[p, 1] <= tie):
                        break
                    heap[i, 0] = heap[p, 0]
                    heap[i, 1] = heap[p, 1]
                    heap[i, 2] = heap[p, 2]
                    i = p
                heap[i, 0] = key
                heap[i, 1] = tie
                heap[i, 2] = v
    if not found:
        return np.zeros((0, 2), np.int64), np.inf, expansions
    ids = walk_parents(parent, start, goal)
    path = np.empty((ids.shape[0], 2), np.int64)
    for k in range(ids.shape[0]):  # padded grid ids -> (row, col) of the map
        path[k, 0] = ids[k] // width - 1
        path[k, 1] = ids[k] - (ids[k] // width) * width - 1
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
        def search(query: GridQuery) -> tuple[np.ndarray, dict[str, float]]:
            path, cost_cells, expansions = self.search(query)
            stats = {"expansions": float(expansions), "grid_cells": float(query.blocked.size)}
            if path.shape[0] == 0:
                return path, stats
            stats["path_cells"] = float(path.shape[0])
            stats["grid_cost_m"] = float(cost_cells) * query.grid.cell_size_m
            return compress_path(path), stats

        return plan_on_grid(self.name, problem, search)

    def search(self, query: GridQuery) -> tuple[np.ndarray, float, int]:
        """Raw search on a prepared query: (path cells (K, 2), cost in cells, expansions)."""
        path, cost, expansions = astar_grid_kernel(
            query.blocked, query.start_rc[0], query.start_rc[1], query.goal_rc[0], query.goal_rc[1],
            self.allow_corner_cutting,
        )
        return path, float(cost), int(expansions)
