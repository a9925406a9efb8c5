"""Small compiled (numba) kernels shared by perception's stages.

Each replaces a chain of whole-image numpy operations (each a pass over memory and a temporary
array) by one pass, with exactly the numpy result.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def _lookup(table: np.ndarray, labels: np.ndarray, out: np.ndarray) -> None:
    rows, cols = labels.shape
    n = table.shape[0]
    for r in range(rows):
        for c in range(cols):
            k = labels[r, c]
            if k < 0 or k >= n:
                raise ValueError("label_lookup: a label lies outside the table")
            out[r, c] = table[k]


def label_lookup(table: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """``table[labels]`` for a 1-D bool table and a 2-D int32 label image (e.g. from
    ``cv2.connectedComponents``); ValueError if a label lies outside the table."""
    lab = np.ascontiguousarray(labels, dtype=np.int32)
    out = np.empty(lab.shape, np.bool_)
    _lookup(np.ascontiguousarray(table, dtype=np.bool_), lab, out)
    return out


@njit(cache=True, nogil=True)
def _combine(seg: np.ndarray, band: np.ndarray, disp: np.ndarray, arena: np.ndarray, out: np.ndarray) -> int:
    rows, cols = seg.shape
    count = 0
    for r in range(rows):
        for c in range(cols):
            s = seg[r, c]
            if np.isfinite(s):
                v = s
            elif band[r, c]:
                v = np.float32(np.nan)
            else:
                v = disp[r, c]
            out[r, c] = v
            if np.isfinite(v) and arena[r, c]:
                count += 1
    return count


def combine_disparity(segment_px: np.ndarray, band: np.ndarray, disparity_px: np.ndarray, arena: np.ndarray,
                      out: np.ndarray) -> int:
    """``out`` = the segment's disparity where it has one, else NaN in ``band``, else
    ``disparity_px`` (all float32 windows of one shape, ``out`` may be a view); returns the number
    of finite values of ``out`` inside ``arena``."""
    return int(_combine(segment_px, band, disparity_px, arena, out))
