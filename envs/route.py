"""The shortest route a forward-driving UGV can take on the heading-aware truth (evaluation only).

The score's optimal length (``envs.scoring``) is the shorter of two routes, each of them drivable:

- **heading-aware**: an 8-connected grid search in which a move from a cell to its neighbour in direction
  d (0, 45, ..., 315 deg) is allowed when the truth passes at heading d (the UGV drives forward along its
  route) at both cells and, for a diagonal move, at the two cells beside it, and both cells keep the
  footprint's clearance from boxes and the arena's edge. Turning in place between moves is not checked
  (a turn sweeps the headings between), so this can be slightly optimistic where a route turns on a cell
  that fails at the headings in between; 8-connected, it is up to ~8 % longer than the any-angle length.
- **conservative**: the any-angle (Theta*) and 8-connected A* routes through cells that pass at every
  heading (``Terrain.free_for_ugv``), as before the truth was heading-aware.
"""

from __future__ import annotations

import heapq
import math

import numpy as np
from numba import njit

#: the 8 moves (d_row, d_col) and their heading index among 16 truth headings (row ~ +y, col ~ +x)
MOVES = np.array([[0, 1], [1, 1], [1, 0], [1, -1], [0, -1], [-1, -1], [-1, 0], [-1, 1]], np.int64)


def move_headings(n_headings: int) -> np.ndarray:
    """Index of each move's direction among ``n_headings`` evenly spaced headings (yaw of atan2(dr, dc))."""
    ang = np.arctan2(MOVES[:, 0], MOVES[:, 1])
    return (np.rint(ang / (2 * math.pi / n_headings)).astype(np.int64)) % n_headings


@njit(cache=True)
def _heading_search(ok_bits, clear, sr, sc, gr, gc, move_bits):
    rows, cols = ok_bits.shape
    g = np.full((rows, cols), np.inf)
    done = np.zeros((rows, cols), np.bool_)
    g[sr, sc] = 0.0
    heap = [(0.0, sr, sc)]
    heapq.heapify(heap)
    while len(heap) > 0:
        _, r, c = heapq.heappop(heap)
        if done[r, c]:
            continue
        done[r, c] = True
        if r == gr and c == gc:
            return g[r, c]
        for m in range(8):
            dr, dc = MOVES[m, 0], MOVES[m, 1]
            nr, nc = r + dr, c + dc
            if nr < 0 or nr >= rows or nc < 0 or nc >= cols or done[nr, nc] or not clear[nr, nc]:
                continue
            bit = move_bits[m]
            if (ok_bits[r, c] & bit) == 0 or (ok_bits[nr, nc] & bit) == 0:
                continue
            if dr != 0 and dc != 0 and ((ok_bits[r + dr, c] & bit) == 0 or (ok_bits[r, c + dc] & bit) == 0):
                continue
            step = 1.4142135623730951 if (dr != 0 and dc != 0) else 1.0
            ng = g[r, c] + step
            if ng < g[nr, nc]:
                g[nr, nc] = ng
                ddr, ddc = abs(gr - nr), abs(gc - nc)
                h = max(ddr, ddc) + 0.41421356237309515 * min(ddr, ddc)
                heapq.heappush(heap, (ng + h, nr, nc))
    return np.inf


def heading_route_length_m(heading_ok: np.ndarray, clear: np.ndarray, cell_size_m: float, n_headings: int,
                           start_rc: tuple[int, int], goal_rc: tuple[int, int]) -> float:
    """Length [m] of the shortest heading-aware 8-connected route (module doc); inf if there is none."""
    rows, cols = heading_ok.shape
    for r, c in (start_rc, goal_rc):
        if not (0 <= r < rows and 0 <= c < cols and clear[r, c]):
            return math.inf
    bits = (np.uint32(1) << move_headings(n_headings).astype(np.uint32)).astype(np.uint32)
    cost = _heading_search(np.ascontiguousarray(heading_ok, np.uint32), np.ascontiguousarray(clear, np.bool_),
                           int(start_rc[0]), int(start_rc[1]), int(goal_rc[0]), int(goal_rc[1]), bits)
    return float(cost) * cell_size_m


__all__ = ["MOVES", "heading_route_length_m", "move_headings"]
