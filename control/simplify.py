"""Polyline simplification before smoothing: Ramer-Douglas-Peucker with an optional free-space test.

References: U. Ramer, "An iterative procedure for the polygonal approximation of plane curves",
Computer Graphics and Image Processing 1(3), 1972; D. H. Douglas and T. K. Peucker, "Algorithms
for the reduction of the number of points required to represent a digitized line or its
caricature", The Canadian Cartographer 10(2), 1973.

Why: ``smooth_path`` slows down at every corner it cannot blend on the legs around it, so a dense
grid path (a staircase of 45-degree turns every cell) is driven at a crawl. Keeping only the
vertices that matter restores long legs. A span i..j is replaced by its chord when every vertex in
between lies within ``tolerance_m`` of the chord and (if an occupancy is given) the chord is free,
checked every ``step_m``; otherwise it is split at its farthest vertex. The first and the last
vertex are always kept.
"""

from __future__ import annotations

import math

import numpy as np

from stereopath.control.smoothing import OccupancyFn, grid_occupancy
from stereopath.planning.raster import segment_free


def _chord_distances(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    len2 = float(ab @ ab)
    if len2 < 1e-18:
        return np.linalg.norm(points - a, axis=1)
    t = np.clip((points - a) @ ab / len2, 0.0, 1.0)
    return np.linalg.norm(points - (a + t[:, None] * ab), axis=1)


def simplify_polyline(
    waypoints_m: np.ndarray,
    *,
    tolerance_m: float = 0.05,
    occupancy: OccupancyFn | np.ndarray | None = None,
    cell_size_m: float | None = None,
    origin_m: tuple[float, float] | None = None,
    step_m: float = 0.02,
) -> np.ndarray:
    """Subset (M, 2) of ``waypoints_m`` (K, 2) [m] within ``tolerance_m`` of the input polyline.

    ``occupancy`` as in ``smooth_path`` (callable or bool grid with ``cell_size_m``, ``origin_m``);
    with it, every kept leg is free wherever the input legs were. A grid is tested exactly (every
    cell a new chord touches, ``stereopath.planning.raster.segment_free``, as the planners do); a
    callable is sampled every ``step_m``.
    """
    w = np.asarray(waypoints_m, dtype=float)
    if w.ndim != 2 or w.shape[1] != 2 or w.shape[0] < 2 or not np.all(np.isfinite(w)):
        raise ValueError(f"waypoints_m must be a finite (K, 2) array with K >= 2, got shape {w.shape}")
    if not (isinstance(tolerance_m, (int, float)) and math.isfinite(tolerance_m) and 0.0 <= tolerance_m <= 10.0):
        raise ValueError(f"tolerance_m must be in [0, 10] m, got {tolerance_m!r}")
    if not (isinstance(step_m, (int, float)) and math.isfinite(step_m) and 1e-3 <= step_m <= 1.0):
        raise ValueError(f"step_m must be in [0.001, 1] m, got {step_m!r}")
    blocked: OccupancyFn | None = None
    grid: np.ndarray | None = None
    if callable(occupancy):
        blocked = occupancy
    elif occupancy is not None:
        if cell_size_m is None or origin_m is None:
            raise ValueError("occupancy: a grid needs cell_size_m and origin_m")
        grid_occupancy(np.asarray(occupancy), cell_size_m, origin_m)  # validates the grid and its frame
        grid = np.ascontiguousarray(occupancy, dtype=bool)
        o = np.asarray(origin_m, dtype=float)

    def chord_free(a: np.ndarray, b: np.ndarray) -> bool:
        if grid is not None:
            # the exact cell test of every planner (each cell the chord touches is free; outside the
            # grid is blocked): sampling the chord could step over the corner of a blocked cell
            r0, c0 = (a[1] - o[1]) / cell_size_m, (a[0] - o[0]) / cell_size_m
            r1, c1 = (b[1] - o[1]) / cell_size_m, (b[0] - o[0]) / cell_size_m
            return bool(segment_free(grid, float(r0), float(c0), float(r1), float(c1)))
        if blocked is None:
            return True
        n = int(math.ceil(float(np.linalg.norm(b - a)) / step_m)) + 1
        return not bool(np.any(blocked(a + np.linspace(0.0, 1.0, n)[:, None] * (b - a))))

    keep = np.zeros(w.shape[0], dtype=bool)
    keep[0] = keep[-1] = True
    stack = [(0, w.shape[0] - 1)]
    while stack:
        i, j = stack.pop()
        if j - i < 2:
            continue
        d = _chord_distances(w[i + 1 : j], w[i], w[j])
        k = i + 1 + int(np.argmax(d))
        if float(d[k - i - 1]) > tolerance_m or not chord_free(w[i], w[j]):
            keep[k] = True
            stack.extend([(i, k), (k, j)])
    return w[keep].copy()
