"""Small compiled (numba) kernels shared by perception's stages.

Each replaces a chain of whole-image numpy operations (each a pass over memory and a temporary
array) by one pass, with exactly the numpy result.
"""

from __future__ import annotations

import cv2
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


@njit(cache=True, nogil=True)
def _label_stats(labels: np.ndarray, n: int, stats: np.ndarray) -> None:
    rows, cols = labels.shape
    left = np.full(n, cols, np.int64)
    top = np.full(n, rows, np.int64)
    right = np.full(n, -1, np.int64)  # inclusive
    bottom = np.full(n, -1, np.int64)
    area = np.zeros(n, np.int64)
    # the background (label 0, most pixels) in registers: no chain of stores through memory
    bl, bt, br, bb, ba = cols, rows, -1, -1, 0
    for r in range(rows):
        for c in range(cols):
            k = labels[r, c]
            if k == 0:
                bl = min(bl, c)
                br = max(br, c)
                bt = min(bt, r)
                bb = r
                ba += 1
                continue
            if c < left[k]:
                left[k] = c
            if c > right[k]:
                right[k] = c
            if r < top[k]:
                top[k] = r
            bottom[k] = r
            area[k] += 1
    if n > 0:
        left[0], top[0], right[0], bottom[0], area[0] = bl, bt, br, bb, ba
    for k in range(n):
        if area[k] == 0:  # a label without pixels (the background of a full mask): all zero
            for j in range(5):
                stats[k, j] = 0
        else:
            stats[k, 0] = left[k]
            stats[k, 1] = top[k]
            stats[k, 2] = right[k] - left[k] + 1
            stats[k, 3] = bottom[k] - top[k] + 1
            stats[k, 4] = area[k]


def components_with_stats(mask_u8: np.ndarray, connectivity: int = 8) -> tuple[int, np.ndarray, np.ndarray]:
    """``cv2.connectedComponentsWithStats`` without the centroids: (number of labels, int32
    labels, int32 stats (n, 5) = left, top, width, height, area), the same values except that a
    label without pixels (the background of a mask set everywhere) has all-zero stats. OpenCV
    labels the image; the stats are one compiled pass over the labels (OpenCV's own stats pass
    costs about six times its labelling)."""
    n, labels = cv2.connectedComponents(mask_u8, connectivity=connectivity, ltype=cv2.CV_32S)
    stats = np.empty((int(n), 5), np.int32)
    _label_stats(labels, int(n), stats)
    return int(n), labels, stats


@njit(cache=True, nogil=True)
def fill_scanline_gaps(disp: np.ndarray, max_gap_px: int, max_diff_px: float, filled: np.ndarray) -> int:
    """Fill, in place along each row, runs of NaN no longer than ``max_gap_px`` whose two ends
    (finite) differ by at most ``max_diff_px``: linearly between the ends. A gap between two
    different surfaces (an occlusion shadow: the ends differ by the depth jump) or at the row's
    ends stays NaN. ``filled`` (bool, same shape) is set where a value was filled; returns how many."""
    rows, cols = disp.shape
    n = 0
    for r in range(rows):
        last = -1  # column of the last finite value
        for c in range(cols):
            v = disp[r, c]
            if not np.isfinite(v):
                continue
            gap = c - last - 1
            if last >= 0 and 0 < gap <= max_gap_px:
                a = disp[r, last]
                if abs(v - a) <= max_diff_px:
                    for k in range(1, gap + 1):
                        disp[r, last + k] = a + (v - a) * np.float32(k / (gap + 1))
                        filled[r, last + k] = True
                        n += 1
            last = c
    return n


def fill_enclosed_holes(disp: np.ndarray, max_area_px: int, max_range_px: float, filled: np.ndarray) -> int:
    """Fill, in place, holes (4-connected NaN regions) of at most ``max_area_px`` pixels that lie
    inside one surface: not touching the image border, and every valid pixel around them within
    ``max_range_px`` of the others. Row by row, a hole's pixels are interpolated between the valid
    pixels that bound it on that row (the ring's mean where a row has only one). A hole between
    two surfaces (an occlusion: its ring spans the depth jump) stays NaN. ``filled`` is set where
    a value was filled; returns how many."""
    holes = (~np.isfinite(disp)).astype(np.uint8)
    n, labels, stats = components_with_stats(holes, 4)
    if n <= 1:
        return 0
    small = (stats[:, 4] <= max_area_px) & (stats[:, 4] > 0)
    small[0] = False
    h, w = disp.shape
    x, y, bw, bh = stats[:, 0], stats[:, 1], stats[:, 2], stats[:, 3]
    small &= (x > 0) & (y > 0) & (x + bw < w) & (y + bh < h)
    if not small.any():
        return 0
    return int(_fill_holes(disp, labels, small, np.float32(max_range_px), filled))


@njit(cache=True, nogil=True)
def _fill_holes(disp: np.ndarray, labels: np.ndarray, small: np.ndarray, max_range: np.float32,
                filled: np.ndarray) -> int:
    rows, cols = disp.shape
    n = small.shape[0]
    lo = np.full(n, np.inf, np.float32)
    hi = np.full(n, -np.inf, np.float32)
    acc = np.zeros(n, np.float64)
    cnt = np.zeros(n, np.int64)
    for r in range(rows):
        for c in range(cols):
            v = disp[r, c]
            if not np.isfinite(v):
                continue
            for dr, dc in ((-1, 0), (1, 0), (0, -1), (0, 1)):
                rr, cc = r + dr, c + dc
                if 0 <= rr < rows and 0 <= cc < cols:
                    k = labels[rr, cc]
                    if k > 0 and small[k]:
                        lo[k] = min(lo[k], v)
                        hi[k] = max(hi[k], v)
                        acc[k] += v
                        cnt[k] += 1
    ok = np.zeros(n, np.bool_)
    for k in range(n):
        ok[k] = small[k] and cnt[k] > 0 and hi[k] - lo[k] <= max_range
    total = 0
    for r in range(rows):
        c = 0
        while c < cols:
            k = labels[r, c]
            if k == 0 or not ok[k]:
                c += 1
                continue
            c1 = c
            while c1 < cols and labels[r, c1] == k:
                c1 += 1
            a = disp[r, c - 1] if c > 0 else np.float32(np.nan)
            b = disp[r, c1] if c1 < cols else np.float32(np.nan)
            mean = np.float32(acc[k] / cnt[k])
            for j in range(c, c1):
                if np.isfinite(a) and np.isfinite(b):
                    t = np.float32((j - c + 1) / (c1 - c + 1))
                    disp[r, j] = a + (b - a) * t
                else:
                    disp[r, j] = mean
                filled[r, j] = True
                total += 1
            c = c1
    return total
