"""Sub-pixel disparity by one Lucas-Kanade step on SGBM's integer-locked estimate.

SGBM's parabola fit over three matching costs is biased towards integer disparities ("pixel
locking", Shimizu & Okutomi, "Sub-pixel estimation error cancellation on area-based matching",
IJCV 63(3), 2005); at the default rig 0.2 px of that bias is 4 cm of height. The remedy here is
the differential (gradient-based) alignment of B. D. Lucas and T. Kanade, "An Iterative Image
Registration Technique with an Application to Stereo Vision", IJCAI 1981, restricted to the
horizontal (epipolar) direction: with the right image warped by the current disparity,
R_w(u) = R(u - d), the window-wise least-squares update is

    delta = - sum_w (L - R_w) g / sum_w g^2,      g = (dR_w/du + dL/du) / 2

(the symmetric gradient of the efficient second-order variant, Benhimane & Malis 2004). The
window sums also give, per pixel, the texture energy sum g^2 (windows without texture are
invalidated) and the residual left after the update, in pixels of misalignment -- the matching
quality that perception reports.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit


@dataclass(frozen=True)
class RefinedDisparity:
    disparity_px: np.ndarray  # float32 image, NaN invalid
    median_residual_px: float  # median over refined pixels of RMS residual / RMS gradient [px]
    low_texture_fraction: float  # of the ROI's valid SGBM pixels, rejected for lack of texture


# --- compiled kernels (numba): the same formulas as OpenCV's remap / Sobel / boxFilter, fused -------
# Borders follow OpenCV's defaults: remap BORDER_REPLICATE, Sobel and boxFilter BORDER_REFLECT_101;
# remap's bilinear weights use its 1/32-pixel fixed-point positions (INTER_TAB_SIZE = 32).

@njit(cache=True, inline="always")
def _reflect101(i: int, n: int) -> int:
    if n == 1:
        return 0
    while i < 0 or i >= n:
        i = -i if i < 0 else 2 * n - 2 - i
    return i


@njit(cache=True, nogil=True)
def _box_sum(img: np.ndarray, wx: int, wy: int) -> np.ndarray:
    """Unnormalised wx x wy box sum (running sums in float64), BORDER_REFLECT_101."""
    rows, cols = img.shape
    hx, hy = wx // 2, wy // 2
    acc = np.zeros(cols, np.float64)  # the vertical window's sum, column by column
    for k in range(-hy, hy + 1):
        kr = _reflect101(k, rows)
        for c in range(cols):
            acc[c] += img[kr, c]
    ext = np.empty(cols + 2 * hx, np.float64)
    out = np.empty((rows, cols), np.float32)
    for r in range(rows):
        if r > 0:
            add, sub = _reflect101(r + hy, rows), _reflect101(r - hy - 1, rows)
            for c in range(cols):
                acc[c] += img[add, c] - img[sub, c]
        for c in range(cols + 2 * hx):
            ext[c] = acc[_reflect101(c - hx, cols)]
        run = 0.0
        for c in range(wx):
            run += ext[c]
        out[r, 0] = run
        for c in range(1, cols):
            run += ext[c + wx - 1] - ext[c - 1]
            out[r, c] = run
    return out


@njit(cache=True, nogil=True)
def _lk_terms(lf: np.ndarray, rf: np.ndarray, d: np.ndarray, shift: int, keep: np.ndarray, use_keep: bool
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per pixel e = L - R_w, g = Sobel_x(L + R_w) / 16 (times ``keep``): returns e*g, g*g and e.

    R_w(r, c) = R(r, c + shift - d(r, c)), linear along the row (positions on 1/32 px).
    """
    rows, cols = lf.shape
    rcols = rf.shape[1]
    s = np.empty((rows, cols), np.float32)
    e = np.empty((rows, cols), np.float32)
    for r in range(rows):
        for c in range(cols):
            x = np.float32(c + shift) - d[r, c]
            q = int(np.rint(x * np.float32(32.0)))
            ix = q >> 5
            fx = np.float32(q & 31) * np.float32(1.0 / 32.0)
            i0 = min(max(ix, 0), rcols - 1)
            i1 = min(max(ix + 1, 0), rcols - 1)
            rw = rf[r, i0] * (np.float32(1.0) - fx) + rf[r, i1] * fx
            s[r, c] = rw + lf[r, c]
            e[r, c] = lf[r, c] - rw
    eg = np.empty((rows, cols), np.float32)
    gg = np.empty((rows, cols), np.float32)
    for r in range(rows):
        ra, rb = _reflect101(r - 1, rows), _reflect101(r + 1, rows)
        for c in range(cols):
            ca = c - 1 if c > 0 else _reflect101(c - 1, cols)
            cb = c + 1 if c < cols - 1 else _reflect101(c + 1, cols)
            dx = ((s[ra, cb] - s[ra, ca]) + np.float32(2.0) * (s[r, cb] - s[r, ca]) + (s[rb, cb] - s[rb, ca]))
            g = dx * np.float32(0.0625)
            if use_keep:
                g = g * keep[r, c]
            eg[r, c] = e[r, c] * g
            gg[r, c] = g * g
    return eg, gg, e


@njit(cache=True, nogil=True)
def _lk_update(d: np.ndarray, sum_eg: np.ndarray, sum_gg: np.ndarray, max_step: float) -> np.ndarray:
    """d - clip(sum_eg / sum_gg, +-max_step): one Lucas-Kanade step."""
    rows, cols = d.shape
    out = np.empty((rows, cols), np.float32)
    lim = np.float32(max_step)
    for r in range(rows):
        for c in range(cols):
            step = sum_eg[r, c] / max(sum_gg[r, c], np.float32(1e-6))
            out[r, c] = d[r, c] - min(max(step, -lim), lim)
    return out


@njit(cache=True, nogil=True)
def _smooth_rows(d: np.ndarray, ok: np.ndarray, width: int, max_jump: float) -> np.ndarray:
    """NaN where not ``ok``; else the mean of the ok values in a centred horizontal window of
    ``width`` (nothing beyond the ends) where it is within ``max_jump`` of the pixel's own value."""
    rows, cols = d.shape
    h = width // 2
    out = np.empty((rows, cols), np.float32)
    for r in range(rows):
        acc = 0.0
        cnt = 0
        for k in range(min(h, cols)):
            if ok[r, k]:
                acc += d[r, k]
                cnt += 1
        for c in range(cols):
            add, sub = c + h, c - h - 1
            if add < cols and ok[r, add]:
                acc += d[r, add]
                cnt += 1
            if sub >= 0 and ok[r, sub]:
                acc -= d[r, sub]
                cnt -= 1
            if not ok[r, c]:
                out[r, c] = np.nan
            else:
                mean = np.float32(acc / cnt)
                out[r, c] = mean if abs(mean - d[r, c]) <= max_jump else d[r, c]
    return out


def refine_disparity(left: np.ndarray, right: np.ndarray, disparity_px: np.ndarray, window_px: tuple[int, int],
                     min_texture: float, smoothing_px: int, roi: tuple[int, int, int, int] | None = None,
                     max_step_px: float = 1.0, iterations: int = 1, with_residual: bool = True,
                     exclude_px: np.ndarray | None = None) -> RefinedDisparity:
    """Refine ``disparity_px`` (float32, NaN invalid) of the pair (grey images of one shape).

    ``roi`` = (v0, v1, u0, u1) limits the work to a window (outside stays as given, unrefined).
    A total update larger than ``max_step_px`` means the window straddles a discontinuity or the
    start was wrong: those pixels become invalid. ``smoothing_px`` > 1 averages the result
    horizontally (NaN-aware, not across jumps of more than half a pixel). ``exclude_px`` (bool,
    image shape) marks pixels left out of every window's sums -- untextured regions and their rims,
    whose outline would otherwise pull a window to the outline's (pixel-quantised) disparity.
    """
    h, w = left.shape
    v0, v1, u0, u1 = roi if roi is not None else (0, h, 0, w)
    pad = max(window_px) // 2 + smoothing_px // 2 + 2
    a0, a1 = max(v0 - pad, 0), min(v1 + pad, h)
    b0, b1 = max(u0 - pad, 0), min(u1 + pad, w)
    lf = np.ascontiguousarray(left[a0:a1, b0:b1], dtype=np.float32)
    d_in = disparity_px[a0:a1, b0:b1]
    valid = np.isfinite(d_in)
    d0 = np.where(valid, d_in, np.float32(0.0)).astype(np.float32)
    d_hi = float(d0.max()) if d0.size else 0.0
    rb0 = max(b0 - int(np.ceil(d_hi + max_step_px)) - 2, 0)
    # the warp reads the right image in the window [a0, a1) x [rb0, b1), in that window's coordinates
    rf = np.ascontiguousarray(right[a0:a1, rb0:b1], dtype=np.float32)
    n = float(window_px[0] * window_px[1])
    use_keep = exclude_px is not None
    keep = (~exclude_px[a0:a1, b0:b1]).astype(np.float32) if exclude_px is not None else np.ones((1, 1), np.float32)
    wx, wy = int(window_px[0]), int(window_px[1])
    d = d0
    sum_eg = sum_gg = e = None
    for _ in range(max(1, iterations)):
        # the warped image's own gradient stands in for the warped gradient (d varies slowly)
        eg, gg, e = _lk_terms(lf, rf, d, b0 - rb0, keep, use_keep)
        sum_eg = _box_sum(eg, wx, wy)
        sum_gg = _box_sum(gg, wx, wy)
        d = _lk_update(d, sum_eg, sum_gg, max_step_px)
    assert sum_gg is not None and sum_eg is not None and e is not None
    low = sum_gg < np.float32(min_texture * n)
    ok = valid & ~low & (np.abs(d - d0) <= max_step_px)
    med_res = float("nan")
    if with_residual and ok.any():
        # residual left after the last update, on every 4th row (a statistic, not a map)
        sl4 = (slice(None, None, 4), slice(None))
        sum_ee = _box_sum(e * e, wx, wy)[sl4]
        gg, eg = np.maximum(sum_gg[sl4], np.float32(1e-6)), sum_eg[sl4]
        resid = np.sqrt(np.maximum(sum_ee - eg * eg / gg, 0.0) / gg)
        vals = resid[ok[sl4]]
        med_res = float(np.median(vals)) if vals.size else float("nan")
    d_new = _smooth_rows(d, ok, smoothing_px if smoothing_px > 1 else 1, 0.5)
    out = disparity_px.copy()
    inner = (slice(v0 - a0, v1 - a0), slice(u0 - b0, u1 - b0))
    out[v0:v1, u0:u1] = d_new[inner]
    n_valid = int(valid[inner].sum())
    low_frac = float((valid & low)[inner].sum()) / n_valid if n_valid else 0.0
    return RefinedDisparity(out, med_res, low_frac)
