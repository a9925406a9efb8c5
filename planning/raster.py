"""Exact, conservative collision test of a straight segment against a blocked-cell grid.

Reference: the "supercover" of a segment on a grid -- every cell whose square the segment
touches (Cohen-Or & Kaufman, "Fundamentals of surface voxelization", 1995; the traversal idea
of Amanatides & Woo, "A fast voxel traversal algorithm for ray tracing", Eurographics 1987).

Coordinates are continuous cell coordinates (row, col): cell [i, j] is the closed square
[i - 1/2, i + 1/2] x [j - 1/2, j + 1/2].  The segment is cut into column strips
[j - 1/2, j + 1/2]; in strip j it spans rows y in [y_min, y_max] and touches rows

    i = ceil(y_min - 1/2), ..., floor(y_max + 1/2).

Cells are closed and a small tolerance widens every interval, so a segment that passes exactly
through a cell corner or along a cell edge counts every cell it touches.  A segment is free iff
every touched cell lies on the grid and is not blocked; hence every point of a free segment,
rounded to its cell by any tie rule, lands in a free cell.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_EPS = 1e-9


@njit(cache=True)
def segment_free(blocked: np.ndarray, r0: float, c0: float, r1: float, c1: float) -> bool:
    """True iff the segment (r0, c0) -> (r1, c1) touches only free cells of ``blocked``."""
    rows, cols = blocked.shape
    if c1 < c0:
        r0, c0, r1, c1 = r1, c1, r0, c0
    j_lo = int(math.ceil(c0 - 0.5 - _EPS))
    j_hi = int(math.floor(c1 + 0.5 + _EPS))
    dc = c1 - c0
    slope = 0.0
    vertical = dc <= _EPS
    if not vertical:
        slope = (r1 - r0) / dc
    for j in range(j_lo, j_hi + 1):
        if j < 0 or j >= cols:
            return False
        if vertical:
            ya, yb = r0, r1
        else:
            xa = max(c0, j - 0.5)
            xb = min(c1, j + 0.5)
            ya = r0 + (xa - c0) * slope
            yb = r0 + (xb - c0) * slope
        y_min = min(ya, yb)
        y_max = max(ya, yb)
        i_lo = int(math.ceil(y_min - 0.5 - _EPS))
        i_hi = int(math.floor(y_max + 0.5 + _EPS))
        if i_lo < 0 or i_hi >= rows:
            return False
        for i in range(i_lo, i_hi + 1):
            if blocked[i, j]:
                return False
    return True


@njit(cache=True)
def segments_free(blocked: np.ndarray, seg_rc: np.ndarray) -> np.ndarray:
    """Vector form: ``seg_rc`` (E, 4) rows (r0, c0, r1, c1) -> bool (E,)."""
    n = seg_rc.shape[0]
    out = np.empty(n, dtype=np.bool_)
    for e in range(n):
        out[e] = segment_free(blocked, seg_rc[e, 0], seg_rc[e, 1], seg_rc[e, 2], seg_rc[e, 3])
    return out


def polyline_free(blocked: np.ndarray, path_rc: np.ndarray) -> bool:
    """True iff every segment of a (K, 2) polyline in cell coordinates is free."""
    pts = np.asarray(path_rc, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] == 0:
        return False
    if pts.shape[0] == 1:
        return bool(segment_free(blocked, pts[0, 0], pts[0, 1], pts[0, 0], pts[0, 1]))
    seg = np.concatenate([pts[:-1], pts[1:]], axis=1)
    return bool(np.all(segments_free(blocked, np.ascontiguousarray(seg))))
