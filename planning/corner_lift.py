"""Compiled corner lifting (numba): ``stereopath.planning.visibility.lift_corners`` one corner at a time.

The numpy reference moves all corners together, iteration by iteration, over (corners x
segments) arrays.  Each corner's moves depend on that corner alone, so here every corner runs
its own loop over the segments: the same formulas in the same order (the tests check the two
agree bit for bit), without the (N, M, 2) temporaries, and a corner stops as soon as it keeps
the clearance.  About 30 times faster at 500 corners and 70 segments.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from stereopath.planning.visibility import extend_segments


@njit(cache=True)
def _lift_kernel(pts, a, b, clearance, iterations):
    """Lift ``pts`` (N, 2) in place off the segments a[m] -> b[m]; returns ok (N,)."""
    n = pts.shape[0]
    m_count = a.shape[0]
    abx = np.empty(m_count)
    aby = np.empty(m_count)
    len2 = np.empty(m_count)  # clamped, for the moves
    for m in range(m_count):
        abx[m] = b[m, 0] - a[m, 0]
        aby[m] = b[m, 1] - a[m, 1]
        len2[m] = max(abx[m] * abx[m] + aby[m] * aby[m], 1e-300)
    # Squared-distance pre-tests: a pair whose squared distance exceeds the squared threshold by
    # a relative 1e-9 (far above rounding) cannot pass the exact hypot comparison; skip it.
    # (Not for absurdly small clearances, where the squares could underflow.)
    threshold = clearance * (1.0 - 1e-6)
    far_near = clearance * clearance * (1.0 + 1e-9) if clearance > 1e-100 else np.inf
    far_ok = threshold * threshold * (1.0 + 1e-9) if clearance > 1e-100 else np.inf
    ok = np.empty(n, np.bool_)
    for k in range(n):
        px = pts[k, 0]
        py = pts[k, 1]
        for _ in range(iterations):
            any_near = False
            dir_x = 0.0
            dir_y = 0.0
            missing = 0.0
            for m in range(m_count):
                ax = a[m, 0]
                ay = a[m, 1]
                t = ((px - ax) * abx[m] + (py - ay) * aby[m]) / len2[m]
                t = min(max(t, 0.0), 1.0)
                away_x = px - (ax + t * abx[m])
                away_y = py - (ay + t * aby[m])
                if away_x * away_x + away_y * away_y > far_near:
                    continue
                dist = math.hypot(away_x, away_y)
                if not dist < clearance:
                    continue
                any_near = True
                if dist <= 1e-9:  # on the segment: push away from its far end
                    bx = b[m, 0]
                    by = b[m, 1]
                    if (px - ax) ** 2 + (py - ay) ** 2 > (px - bx) ** 2 + (py - by) ** 2:
                        far_x, far_y = ax, ay
                    else:
                        far_x, far_y = bx, by
                    to_far_x = far_x - px
                    to_far_y = far_y - py
                    to_far_n = max(math.hypot(to_far_x, to_far_y), 1e-300)
                    dir_x += -to_far_x / to_far_n
                    dir_y += -to_far_y / to_far_n
                else:
                    d = max(dist, 1e-300)
                    dir_x += away_x / d
                    dir_y += away_y / d
                missing = max(missing, clearance - dist)
            if not any_near:
                break
            norm = math.hypot(dir_x, dir_y)
            if not (norm > 1e-9 and missing > 0.0):
                break
            px += dir_x / norm * missing
            py += dir_y / norm * missing
        pts[k, 0] = px
        pts[k, 1] = py
        # ok: min distance to the extended segments >= threshold (point_segment_distance of the
        # reference, unclamped length), i.e. no segment closer than the threshold
        ok[k] = True
        for m in range(m_count):
            ax = a[m, 0]
            ay = a[m, 1]
            l2 = abx[m] * abx[m] + aby[m] * aby[m]
            t = 0.0
            if l2 > 0.0:
                t = ((px - ax) * abx[m] + (py - ay) * aby[m]) / l2
            t = min(max(t, 0.0), 1.0)
            gap_x = px - (ax + t * abx[m])
            gap_y = py - (ay + t * aby[m])
            if gap_x * gap_x + gap_y * gap_y > far_ok:
                continue
            if not math.hypot(gap_x, gap_y) >= threshold:
                ok[k] = False
                break
    return ok


def lift_corners_compiled(
    corners_m: np.ndarray, segments_m: np.ndarray, clearance_m: float, iterations: int = 12
) -> tuple[np.ndarray, np.ndarray]:
    """Same contract and result as ``stereopath.planning.visibility.lift_corners``."""
    pts = np.array(corners_m, dtype=np.float64).reshape(-1, 2)
    seg = np.asarray(segments_m, dtype=np.float64).reshape(-1, 2, 2)
    if seg.shape[0] == 0 or pts.shape[0] == 0 or clearance_m <= 0.0:
        return pts, np.ones(pts.shape[0], dtype=bool)
    a, b = extend_segments(seg, clearance_m)
    pts = np.ascontiguousarray(pts)
    ok = _lift_kernel(pts, np.ascontiguousarray(a), np.ascontiguousarray(b), float(clearance_m), int(iterations))
    return pts, ok
