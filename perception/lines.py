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


def hough_segments(edges: np.ndarray, threshold: int, min_length_px: float, max_gap_px: float,
                   max_length_px: float, max_segments: int) -> np.ndarray:
    """(M, 2, 2) segments [[ua, va], [ub, vb]] in pixels."""
    found = cv2.HoughLinesP(edges.astype(np.uint8) * 255, 1.0, math.pi / 180.0, int(threshold),
                            minLineLength=float(min_length_px), maxLineGap=float(max_gap_px))
    if found is None:
        return np.zeros((0, 2, 2))
    segs = found.reshape(-1, 2, 2).astype(np.float64)
    lengths = np.linalg.norm(segs[:, 1] - segs[:, 0], axis=1)
    segs = segs[np.argsort(-lengths)][:max_segments]
    out = []
    for a, b in segs:
        n = max(1, int(math.ceil(np.linalg.norm(b - a) / max_length_px)))
        for k in range(n):
            out.append([a + (b - a) * (k / n), a + (b - a) * ((k + 1) / n)])
    return np.array(out, dtype=np.float64).reshape(-1, 2, 2)


def merge_endpoints(segments: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Merge endpoints within ``radius`` (same units).

    Returns (segments with merged ends, the merged nodes, the mask of input segments kept -- a
    segment whose two ends merged into one node is dropped).
    """
    if len(segments) == 0:
        return segments.copy(), np.zeros((0, 2)), np.zeros(0, bool)
    pts = segments.reshape(-1, 2)
    n = len(pts)
    parent = np.arange(n)

    def find(i: int) -> int:
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = int(parent[i])
        return i

    d2 = ((pts[:, None, :] - pts[None, :, :]) ** 2).sum(-1)
    ii, jj = np.nonzero(np.triu(d2 <= radius * radius, k=1))
    for i, j in zip(ii.tolist(), jj.tolist(), strict=True):
        ri, rj = find(i), find(j)
        if ri != rj:
            parent[max(ri, rj)] = min(ri, rj)
    roots = np.array([find(i) for i in range(n)])
    uniq, inv = np.unique(roots, return_inverse=True)
    nodes = np.zeros((len(uniq), 2))
    np.add.at(nodes, inv, pts)
    nodes /= np.bincount(inv, minlength=len(uniq))[:, None]
    merged = nodes[inv].reshape(-1, 2, 2)
    keep = np.linalg.norm(merged[:, 1] - merged[:, 0], axis=1) > 0
    return merged[keep], nodes, keep
