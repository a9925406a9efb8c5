"""Corner way-point candidates read off the inflated grid (default image_based only).

References: S. Suzuki, K. Abe, "Topological structural analysis of digitized binary images by
border following", CVGIP 30(1), 1985 (``cv2.findContours``); D. Douglas, T. Peucker,
"Algorithms for the reduction of the number of points required to represent a digitized line",
Cartographica 10(2), 1973 (``cv2.approxPolyDP``).

The outlines of the inflated obstacles are simplified into polygons (tolerance
``epsilon_cells``).  A polygon vertex is kept when it is convex as seen from free space (less
than half of a small window around it is blocked); it is then pushed out of the obstacle, away
from the centroid of the blocked cells in the window, to the first free cell at 2, 3, 4 or 6
cells.  The centres of these cells are the candidates, so a path through them bends around the
inflated obstacles the way a visibility graph bends around polygon corners.  Used so that
``image_based`` still finds paths when perception's corners are sparse; every edge through
them is still checked against the inflated grid.  OpenCV traces and simplifies the outlines; the
per-vertex test and push run compiled (numba).
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from numba import njit

from stereopath.planning.problem import GridMap


@njit(cache=True)
def _pushed_out_corner_cells(blocked, vertices, w, push_cells):
    """Free cells just outside the convex polygon vertices (col, row) -- see the module docstring.

    Returns (cells (K, 2) int64 (row, col) in vertex order, count).
    """
    rows, cols = blocked.shape
    full = (2 * w + 1) ** 2
    cells = np.empty((vertices.shape[0], 2), np.int64)
    count = 0
    for k in range(vertices.shape[0]):
        col = vertices[k, 0]
        row = vertices[k, 1]
        r0, r1 = max(0, row - w), min(rows, row + w + 1)
        c0, c1 = max(0, col - w), min(cols, col + w + 1)
        n_in = 0
        sum_r = 0
        sum_c = 0
        for i in range(r0, r1):
            for j in range(c0, c1):
                if blocked[i, j]:
                    n_in += 1
                    sum_r += i - r0
                    sum_c += j - c0
        n_blocked = n_in + (full - (r1 - r0) * (c1 - c0))  # cells beyond the grid count as blocked
        if n_blocked * 2 >= full or n_in == 0:
            continue  # concave or straight: not a corner to bend around
        # away from the centroid of the blocked cells of the window
        d_r = row - (sum_r / n_in + r0)
        d_c = col - (sum_c / n_in + c0)
        norm = math.hypot(d_r, d_c)
        if norm < 1e-9:
            continue
        for push in push_cells:
            rr = int(math.floor(row + d_r / norm * push + 0.5))
            cc = int(math.floor(col + d_c / norm * push + 0.5))
            if 0 <= rr < rows and 0 <= cc < cols and not blocked[rr, cc]:
                cells[count, 0] = rr
                cells[count, 1] = cc
                count += 1
                break
    return cells, count


def contour_corner_candidates(
    blocked: np.ndarray,
    grid: GridMap,
    epsilon_cells: float = 1.0,
    window_cells: int = 3,
    push_cells: tuple[float, ...] = (2.0, 3.0, 4.0, 6.0),
    max_corners: int = 400,
) -> np.ndarray:
    """(K, 2) world positions of free cells just outside the convex corners of ``blocked``."""
    if max_corners <= 0:
        return np.zeros((0, 2))
    mask = np.ascontiguousarray(blocked.astype(np.uint8))
    contours, _ = cv2.findContours(mask, cv2.RETR_LIST, cv2.CHAIN_APPROX_SIMPLE)
    polys = [cv2.approxPolyDP(contour, epsilon_cells, True).reshape(-1, 2) for contour in contours]  # (x=col, y=row)
    if not polys:
        return np.zeros((0, 2))
    vertices = np.ascontiguousarray(np.concatenate(polys, axis=0), dtype=np.int64)
    cells, count = _pushed_out_corner_cells(np.ascontiguousarray(blocked), vertices, int(window_cells),
                                            np.asarray(push_cells, dtype=np.float64))
    if count == 0:
        return np.zeros((0, 2))
    uniq = np.unique(cells[:count], axis=0)
    if uniq.shape[0] > max_corners:
        pick = np.linspace(0, uniq.shape[0] - 1, max_corners).round().astype(np.int64)
        uniq = uniq[np.unique(pick)]
    return grid.cell_to_world(uniq.astype(np.float64))
