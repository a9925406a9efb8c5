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

import cv2
import numpy as np


@dataclass(frozen=True)
class RefinedDisparity:
    disparity_px: np.ndarray  # float32 image, NaN invalid
    median_residual_px: float  # median over refined pixels of RMS residual / RMS gradient [px]
    low_texture_fraction: float  # of the ROI's valid SGBM pixels, rejected for lack of texture


def _nan_box_mean(values: np.ndarray, valid: np.ndarray, ksize: tuple[int, int]) -> np.ndarray:
    v = np.where(valid, values, np.float32(0.0))
    m = valid.astype(np.float32)
    s = cv2.boxFilter(v, -1, ksize, normalize=False, borderType=cv2.BORDER_CONSTANT)
    c = cv2.boxFilter(m, -1, ksize, normalize=False, borderType=cv2.BORDER_CONSTANT)
    return cv2.divide(s, np.maximum(c, np.float32(1e-6)))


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
    rows, cols = lf.shape
    d_hi = float(d0.max()) if d0.size else 0.0
    rb0 = max(b0 - int(np.ceil(d_hi + max_step_px)) - 2, 0)
    # remap reads the right image in the window [a0, a1) x [rb0, b1), in that window's coordinates
    base_u = np.ascontiguousarray(np.broadcast_to(np.arange(b0 - rb0, b1 - rb0, dtype=np.float32), (rows, cols)))
    map_v = np.ascontiguousarray(np.broadcast_to(np.arange(0, a1 - a0, dtype=np.float32)[:, None], (rows, cols)))
    rf = np.ascontiguousarray(right[a0:a1, rb0:b1], dtype=np.float32)
    n = float(window_px[0] * window_px[1])
    keep = None
    if exclude_px is not None:
        keep = (~exclude_px[a0:a1, b0:b1]).astype(np.float32)
    d = d0
    sum_eg = sum_gg = e = None
    for _ in range(max(1, iterations)):
        rw = cv2.remap(rf, cv2.subtract(base_u, d), map_v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        # the warped image's own gradient stands in for the warped gradient (d varies slowly)
        g = cv2.Sobel(cv2.add(rw, lf), cv2.CV_32F, 1, 0, ksize=3, scale=0.0625)
        e = cv2.subtract(lf, rw)
        if keep is not None:
            g = cv2.multiply(g, keep)
        sum_eg = cv2.boxFilter(cv2.multiply(e, g), -1, window_px, normalize=False)
        sum_gg = cv2.boxFilter(cv2.multiply(g, g), -1, window_px, normalize=False)
        step = cv2.divide(sum_eg, np.maximum(sum_gg, np.float32(1e-6))) * np.float32(-1.0)
        d = cv2.add(d, np.clip(step, -max_step_px, max_step_px))
    assert sum_gg is not None and sum_eg is not None and e is not None
    low = sum_gg < np.float32(min_texture * n)
    ok = valid & ~low & (np.abs(d - d0) <= max_step_px)
    med_res = float("nan")
    if with_residual and ok.any():
        # residual left after the last update, on every 4th row (a statistic, not a map)
        sl4 = (slice(None, None, 4), slice(None))
        sum_ee = cv2.boxFilter(cv2.multiply(e, e), -1, window_px, normalize=False)[sl4]
        gg, eg = np.maximum(sum_gg[sl4], np.float32(1e-6)), sum_eg[sl4]
        resid = np.sqrt(np.maximum(sum_ee - eg * eg / gg, 0.0) / gg)
        vals = resid[ok[sl4]]
        med_res = float(np.median(vals)) if vals.size else float("nan")
    d_new = np.where(ok, d, np.float32(np.nan))
    if smoothing_px > 1:
        mean = _nan_box_mean(d_new, ok, (smoothing_px, 1))
        use = ok & (np.abs(mean - d_new) <= 0.5)
        d_new = np.where(use, mean, d_new)
    out = disparity_px.copy()
    inner = (slice(v0 - a0, v1 - a0), slice(u0 - b0, u1 - b0))
    out[v0:v1, u0:u1] = d_new[inner]
    n_valid = int(valid[inner].sum())
    low_frac = float((valid & low)[inner].sum()) / n_valid if n_valid else 0.0
    return RefinedDisparity(out, med_res, low_frac)
