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
them is still checked against the inflated grid.
"""

from __future__ import annotations

import cv2
import numpy as np

from planning.problem import GridMap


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
    rows, cols = blocked.shape
    mask = np.ascontiguousarray(blocked.astype(np.uint8))
    contours, _ = cv2.findContours(mask, cv2.RETR_LIST, cv2.CHAIN_APPROX_SIMPLE)
    cells: list[tuple[int, int]] = []
    w = window_cells
    for contour in contours:
        poly = cv2.approxPolyDP(contour, epsilon_cells, True).reshape(-1, 2)  # (x=col, y=row)
        for col, row in poly:
            r0, r1 = max(0, row - w), min(rows, row + w + 1)
            c0, c1 = max(0, col - w), min(cols, col + w + 1)
            win = blocked[r0:r1, c0:c1]
            full = (2 * w + 1) ** 2
            n_blocked = int(win.sum()) + (full - win.size)  # cells beyond the grid count as blocked
            if n_blocked * 2 >= full:
                continue  # concave or straight: not a corner to bend around
            br, bc = np.nonzero(win)
            if br.size == 0:
                continue
            d_r = row - (br.mean() + r0)
            d_c = col - (bc.mean() + c0)
            norm = float(np.hypot(d_r, d_c))
            if norm < 1e-9:
                continue
            for push in push_cells:
                rr = int(np.floor(row + d_r / norm * push + 0.5))
                cc = int(np.floor(col + d_c / norm * push + 0.5))
                if 0 <= rr < rows and 0 <= cc < cols and not blocked[rr, cc]:
                    cells.append((rr, cc))
                    break
    if not cells:
        return np.zeros((0, 2))
    uniq = np.unique(np.asarray(cells, dtype=np.int64), axis=0)
    if uniq.shape[0] > max_corners:
        pick = np.linspace(0, uniq.shape[0] - 1, max_corners).round().astype(np.int64)
        uniq = uniq[np.unique(pick)]
    return grid.cell_to_world(uniq.astype(np.float64))
