"""Line segments: the progressive probabilistic Hough transform, and endpoint merging.

Reference: J. Matas, C. Galambos and J. Kittler, "Robust Detection of Lines Using the Progressive
Probabilistic Hough Transform", CVIU 78(1), 2000 (OpenCV's ``HoughLinesP``), on the Hough
line parametrisation of R. O. Duda and P. E. Hart, "Use of the Hough Transformation to Detect
Lines and Curves in Pictures", CACM 15(1), 1972.

Length limits follow the UGV's dimensions, as in the paper: a segment shorter than the UGV's width
is dropped (an edge shorter than the robot does not shape its route); gaps in an edge shorter than
the UGV's width are bridged (the robot cannot pass through them); segments longer than
``max_length_factor`` UGV lengths are split into equal pieces (so that long walls still give
way-point candidates along them). Endpoints closer than half the UGV's width are merged into their
centroid (single-linkage clusters), the paper's "nodes inside the circular area ... are merged".
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from numba import njit


def hough_segments(edges: np.ndarray, threshold: int, min_length_px: float, max_gap_px: float,
                   max_length_px: float, max_segments: int) -> np.ndarray:
    """(M, 2, 2) segments [[ua, va], [ub, vb]] in pixels (none when a length is not a finite
    non-negative number, e.g. a ground scale that could not be measured)."""
    if not all(math.isfinite(v) and v >= 0 for v in (min_length_px, max_gap_px, max_length_px)):
        return np.zeros((0, 2, 2))
    # any non-zero pixel is an edge pixel to HoughLinesP
    img = np.ascontiguousarray(edges).view(np.uint8) if edges.dtype == np.bool_ else edges.astype(np.uint8)
    found = cv2.HoughLinesP(img, 1.0, math.pi / 180.0, int(threshold),
                            minLineLength=float(min_length_px), maxLineGap=float(max_gap_px))
    if found is None:
        return np.zeros((0, 2, 2))
    segs = found.reshape(-1, 2, 2).astype(np.float64)
    lengths = np.linalg.norm(segs[:, 1] - segs[:, 0], axis=1)
    order = np.argsort(-lengths)[:max_segments]
    segs, lengths = segs[order], lengths[order]
    # a segment longer than max_length_px is split into n equal pieces
    pieces = np.maximum(1, np.ceil(lengths / max_length_px)).astype(np.int64)
    which = np.repeat(np.arange(len(segs)), pieces)
    k = np.arange(len(which)) - np.repeat(np.cumsum(pieces) - pieces, pieces)
    n = pieces[which]
    a, ab = segs[which, 0], segs[which, 1] - segs[which, 0]
    return np.stack([a + ab * (k / n)[:, None], a + ab * ((k + 1) / n)[:, None]], axis=1)


def merge_endpoints(segments: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Merge endpoints within ``radius`` (same units).

    Returns (segments with merged ends, the merged nodes, the mask of input segments kept -- a
    segment whose two ends merged into one node is dropped).
    """
    if len(segments) == 0:
        return segments.copy(), np.zeros((0, 2)), np.zeros(0, bool)
    pts = np.ascontiguousarray(segments.reshape(-1, 2), dtype=np.float64)
    roots = _cluster_roots(pts, float(radius) * float(radius))
    uniq, inv = np.unique(roots, return_inverse=True)
    nodes = np.zeros((len(uniq), 2))
    np.add.at(nodes, inv, pts)
    nodes /= np.bincount(inv, minlength=len(uniq))[:, None]
    merged = nodes[inv].reshape(-1, 2, 2)
    keep = np.linalg.norm(merged[:, 1] - merged[:, 0], axis=1) > 0
    return merged[keep], nodes, keep


@njit(cache=True, nogil=True)
def _find(parent: np.ndarray, i: int) -> int:
    while parent[i] != i:
        parent[i] = parent[parent[i]]  # path halving
        i = parent[i]
    return i


@njit(cache=True, nogil=True)
def _cluster_roots(pts: np.ndarray, radius2: float) -> np.ndarray:
    """Single-linkage clusters of the points (N, 2) within sqrt(radius2): each point's cluster
    root, the smallest index in its cluster (union-find, pairs visited in (i, j > i) order)."""
    n = pts.shape[0]
    parent = np.arange(n)
    for i in range(n):
        for j in range(i + 1, n):
            dx = pts[i, 0] - pts[j, 0]
            dy = pts[i, 1] - pts[j, 1]
            if dx * dx + dy * dy <= radius2:
                ri, rj = _find(parent, i), _find(parent, j)
                if ri != rj:
                    parent[max(ri, rj)] = min(ri, rj)
    roots = np.empty(n, np.int64)
    for i in range(n):
        roots[i] = _find(parent, i)
    return roots

