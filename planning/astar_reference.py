"""Plain-Python grid A* with ``heapq``: the readable reference for the compiled kernel.

Reference: Hart, Nilsson & Raphael 1968 (see ``stereopath.planning.astar``).  Same moves, costs, heuristic
and corner rule as ``stereopath.planning.astar.astar_grid_kernel``; no numba.  Used by the tests (equal path
costs) and by ``benchmarks/planning_speed.py`` (speed ratio).
"""

from __future__ import annotations

import heapq
import math

import numpy as np

_STRAIGHT = ((0, 1), (1, 0), (0, -1), (-1, 0))
_DIAGONAL = ((1, 1), (1, -1), (-1, 1), (-1, -1))


def octile_cells(r: int, c: int, gr: int, gc: int) -> float:
    dx, dy = abs(c - gc), abs(r - gr)
    return max(dx, dy) + (math.sqrt(2.0) - 1.0) * min(dx, dy)


def astar_grid_reference(
    blocked: np.ndarray, start_rc: tuple[int, int], goal_rc: tuple[int, int], allow_corner_cutting: bool = False
) -> tuple[list[tuple[int, int]], float, int]:
    """Returns (path cells from start to goal, cost in cells, expansions); ([], inf, n) if none."""
    grid = np.asarray(blocked, dtype=bool).tolist()  # list lookups are faster than numpy indexing
    rows, cols = len(grid), len(grid[0])
    sr, sc = start_rc
    gr, gc = goal_rc
    g: dict[tuple[int, int], float] = {(sr, sc): 0.0}
    parent: dict[tuple[int, int], tuple[int, int]] = {}
    closed: set[tuple[int, int]] = set()
    heap: list[tuple[float, float, tuple[int, int]]] = [(octile_cells(sr, sc, gr, gc), 0.0, (sr, sc))]
    sqrt2 = math.sqrt(2.0)
    expansions = 0
    while heap:
        _, neg_g, u = heapq.heappop(heap)
        if u in closed:
            continue
        closed.add(u)
        expansions += 1
        if u == (gr, gc):
            path = [u]
            while path[-1] != (sr, sc):
                path.append(parent[path[-1]])
            path.reverse()
            return path, g[u], expansions
        ur, uc = u
        gu = g[u]
        for moves, step in ((_STRAIGHT, 1.0), (_DIAGONAL, sqrt2)):
            for dr, dc in moves:
                vr, vc = ur + dr, uc + dc
                if not (0 <= vr < rows and 0 <= vc < cols) or grid[vr][vc]:
                    continue
                if step != 1.0:
                    side_a, side_b = grid[ur + dr][uc], grid[ur][uc + dc]
                    if (side_a and side_b) if allow_corner_cutting else (side_a or side_b):
                        continue
                v = (vr, vc)
                if v in closed:
                    continue
                ng = gu + step
                if ng < g.get(v, math.inf):
                    g[v] = ng
                    parent[v] = u
                    heapq.heappush(heap, (ng + octile_cells(vr, vc, gr, gc), -ng, v))
    return [], math.inf, expansions
