"""Evaluation helpers for path tracking: distance of driven positions to a reference polyline.

Reference: point-to-segment distance (orthogonal projection clamped to the segment), e.g.
C. Ericson, "Real-Time Collision Detection", Morgan Kaufmann 2005, sec. 5.1.2.
"""

from __future__ import annotations

import numpy as np


def cross_track_error(path_xy: np.ndarray, positions: np.ndarray, *, chunk: int = 512) -> np.ndarray:
    """Unsigned distance [m] from each of ``positions`` (M, 2) to the polyline ``path_xy`` (N, 2).

    The distance is to the nearest point of any segment (not only the vertices); N = 1 is a point.
    """
    path = np.asarray(path_xy, dtype=float)
    pts = np.asarray(positions, dtype=float)
    if path.ndim != 2 or path.shape[1] != 2 or path.shape[0] < 1 or not np.all(np.isfinite(path)):
        raise ValueError(f"path_xy must be a finite (N, 2) array with N >= 1, got shape {path.shape}")
    if pts.ndim != 2 or pts.shape[1] != 2 or not np.all(np.isfinite(pts)):
        raise ValueError(f"positions must be a finite (M, 2) array, got shape {pts.shape}")
    if not (isinstance(chunk, int) and chunk >= 1):
        raise ValueError(f"chunk must be an int >= 1, got {chunk!r}")
    if path.shape[0] == 1:
        return np.linalg.norm(pts - path[0], axis=1)
    a = path[:-1]  # (S, 2) segment starts
    ab = np.diff(path, axis=0)  # (S, 2)
    len2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-18)
    out = np.empty(pts.shape[0])
    for start in range(0, pts.shape[0], chunk):
        p = pts[start : start + chunk]  # (C, 2)
        ap = p[:, None, :] - a[None, :, :]  # (C, S, 2)
        t = np.clip(np.einsum("csk,sk->cs", ap, ab) / len2, 0.0, 1.0)
        d = ap - t[:, :, None] * ab[None, :, :]
        out[start : start + chunk] = np.sqrt(np.min(np.einsum("csk,csk->cs", d, d), axis=1))
    return out
