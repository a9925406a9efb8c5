"""Independent check that a path is collision-free: dense sampling along every segment.

Not used by the planners (they use the exact cell test of ``stereopath.planning.raster``); this is the
plain definition the tests and benchmarks judge them by: every point sampled along each segment,
at most ``step_m`` apart (default a quarter cell), lies in a free cell of the inflated grid.
"""

from __future__ import annotations

import numpy as np

from stereopath.planning.problem import GridMap


def dense_samples(waypoints_m: np.ndarray, step_m: float) -> np.ndarray:
    """Points along the polyline, consecutive points at most ``step_m`` apart, ends included."""
    wp = np.asarray(waypoints_m, dtype=np.float64).reshape(-1, 2)
    if wp.shape[0] < 2:
        return wp.copy()
    out = [wp[:1]]
    for a, b in zip(wp[:-1], wp[1:], strict=True):
        n = max(1, int(np.ceil(np.hypot(*(b - a)) / step_m)))
        t = np.arange(1, n + 1, dtype=np.float64)[:, None] / n
        out.append(a + t * (b - a))
    return np.concatenate(out, axis=0)


def path_is_collision_free(grid: GridMap, blocked: np.ndarray, waypoints_m: np.ndarray,
                           step_m: float | None = None) -> bool:
    """True iff every densely sampled point of the path lies on the grid in a free cell."""
    if step_m is None:
        step_m = grid.cell_size_m / 4.0
    if not step_m > 0.0:
        raise ValueError(f"step_m must be > 0, got {step_m!r}")
    pts = dense_samples(waypoints_m, step_m)
    if pts.shape[0] == 0:
        return False
    rc = grid.world_to_cell(pts)
    rows, cols = blocked.shape
    inside = (rc[:, 0] >= 0) & (rc[:, 0] < rows) & (rc[:, 1] >= 0) & (rc[:, 1] < cols)
    if not np.all(inside):
        return False
    return not bool(np.any(blocked[rc[:, 0], rc[:, 1]]))
