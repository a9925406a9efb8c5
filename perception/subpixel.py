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

import threading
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
def _box_sum(img: np.ndarray, wx: int, wy: int, out: np.ndarray) -> np.ndarray:
    """Unnormalised wx x wy box sum (running sums in float64), BORDER_REFLECT_101, into ``out``."""
    rows, cols = img.shape
    hx, hy = wx // 2, wy // 2
    acc = np.zeros(cols, np.float64)  # the vertical window's sum, column by column
    for k in range(-hy, hy + 1):
        kr = _reflect101(k, rows)
        for c in range(cols):
            acc[c] += img[kr, c]
    ext = np.empty(cols + 2 * hx, np.float64)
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
def _start(d_in: np.ndarray, d0: np.ndarray, valid: np.ndarray) -> float:
    """SGBM's estimate with NaN as 0 (into ``d0``), its validity (``valid``); returns its largest value."""
    rows, cols = d_in.shape
    hi = np.float32(0.0)
    for r in range(rows):
        for c in range(cols):
            v = d_in[r, c]
            ok = np.isfinite(v)
            valid[r, c] = ok
            d0[r, c] = v if ok else np.float32(0.0)
            if ok and v > hi:
                hi = v
    return float(hi)


@njit(cache=True, nogil=True)
def _lk_terms(lf: np.ndarray, rf: np.ndarray, d: np.ndarray, shift: int, keep: np.ndarray, use_keep: bool,
              s: np.ndarray, e: np.ndarray, eg: np.ndarray, gg: np.ndarray) -> None:
    """Per pixel e = L - R_w, g = Sobel_x(L + R_w) / 16 (times ``keep``): fills e*g, g*g and e
    (``s`` is scratch space for L + R_w).

    R_w(r, c) = R(r, c + shift - d(r, c)), linear along the row (positions on 1/32 px). ``lf`` and
    ``rf`` are the grey images (uint8 or float32; the arithmetic is float32 either way).
    """
    rows, cols = lf.shape
    rcols = rf.shape[1]
    for r in range(rows):
        for c in range(cols):
            x = np.float32(c + shift) - d[r, c]
            q = int(np.rint(x * np.float32(32.0)))
            ix = q >> 5
            fx = np.float32(q & 31) * np.float32(1.0 / 32.0)
            i0 = min(max(ix, 0), rcols - 1)
            i1 = min(max(ix + 1, 0), rcols - 1)
            rw = np.float32(rf[r, i0]) * (np.float32(1.0) - fx) + np.float32(rf[r, i1]) * fx
            lv = np.float32(lf[r, c])
            s[r, c] = rw + lv
            e[r, c] = lv - rw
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


@njit(cache=True, nogil=True)
def _lk_update(d: np.ndarray, sum_eg: np.ndarray, sum_gg: np.ndarray, max_step: float, out: np.ndarray
               ) -> np.ndarray:
    """d - clip(sum_eg / sum_gg, +-max_step): one Lucas-Kanade step, into ``out``."""
    rows, cols = d.shape
    lim = np.float32(max_step)
    for r in range(rows):
        for c in range(cols):
            step = sum_eg[r, c] / max(sum_gg[r, c], np.float32(1e-6))
            out[r, c] = d[r, c] - min(max(step, -lim), lim)
    return out


@njit(cache=True, nogil=True)
def _accept(d: np.ndarray, d0: np.ndarray, valid: np.ndarray, sum_gg: np.ndarray, min_energy: float,
            max_step: float, ok: np.ndarray, low: np.ndarray, keep_low: bool) -> None:
    """ok = valid, textured (sum g^2 >= min_energy) and moved by at most max_step; low = untextured.
    With ``keep_low`` an untextured valid pixel keeps SGBM's value (``d`` = ``d0`` there) and is ok."""
    rows, cols = d.shape
    e_min = np.float32(min_energy)
    for r in range(rows):
        for c in range(cols):
            lo = sum_gg[r, c] < e_min
            low[r, c] = lo
            if keep_low and lo and valid[r, c]:
                d[r, c] = d0[r, c]
                ok[r, c] = True
            else:
                ok[r, c] = valid[r, c] and not lo and abs(d[r, c] - d0[r, c]) <= max_step


@njit(cache=True, nogil=True)
def _residuals(e: np.ndarray, sum_eg: np.ndarray, sum_gg: np.ndarray, ok: np.ndarray, wx: int, wy: int,
               every: int) -> np.ndarray:
    """RMS residual / RMS gradient of the ok pixels on every ``every``-th row (after the update).

    The window sums of e^2 follow :func:`_box_sum` exactly, evaluated on those rows only.
    """
    rows, cols = e.shape
    hx, hy = wx // 2, wy // 2
    acc = np.zeros(cols, np.float64)
    for k in range(-hy, hy + 1):
        kr = _reflect101(k, rows)
        for c in range(cols):
            acc[c] += e[kr, c] * e[kr, c]
    ext = np.empty(cols + 2 * hx, np.float64)
    n_out = 0
    for r in range(0, rows, every):
        for c in range(cols):
            if ok[r, c]:
                n_out += 1
    out = np.empty(n_out, np.float32)
    k_out = 0
    for r in range(rows):
        if r > 0:
            add, sub = _reflect101(r + hy, rows), _reflect101(r - hy - 1, rows)
            for c in range(cols):
                ea, es = e[add, c] * e[add, c], e[sub, c] * e[sub, c]
                acc[c] += ea - es
        if r % every != 0:
            continue
        for c in range(cols + 2 * hx):
            ext[c] = acc[_reflect101(c - hx, cols)]
        run = 0.0
        for c in range(wx):
            run += ext[c]
        for c in range(cols):
            if c > 0:
                run += ext[c + wx - 1] - ext[c - 1]
            if ok[r, c]:
                see = np.float32(run)
                gg = max(sum_gg[r, c], np.float32(1e-6))
                eg = sum_eg[r, c]
                out[k_out] = np.sqrt(max(see - eg * eg / gg, np.float32(0.0)) / gg)
                k_out += 1
    return out


@njit(cache=True, nogil=True)
def _smooth_rows(d: np.ndarray, ok: np.ndarray, width: int, max_jump: float, out: np.ndarray) -> np.ndarray:
    """Into ``out``: NaN where not ``ok``; else the mean of the ok values in a centred horizontal
    window of ``width`` (nothing beyond the ends) where it is within ``max_jump`` of the pixel's own
    value."""
    rows, cols = d.shape
    h = width // 2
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


class _Workspace(threading.local):
    """Scratch arrays of :func:`refine_band`, kept per thread between calls.

    The step needs a dozen image-sized temporaries. Allocated afresh on every call, each is a new
    mapping that the kernel faults in page by page (about 3500 page faults, a quarter of the
    step's time on this machine, and more when two threads fault at once); reused, they cost
    nothing after the first call. Nothing carries over between calls but the memory: every array
    is fully written before it is read.
    """

    def __init__(self) -> None:
        self._flat: dict[str, np.ndarray] = {}

    def array(self, name: str, shape: tuple[int, int], dtype: type) -> np.ndarray:
        need = int(shape[0]) * int(shape[1])
        buf = self._flat.get(name)
        if buf is None or buf.size < need or buf.dtype != np.dtype(dtype):
            buf = np.empty(need, dtype)
            self._flat[name] = buf
        return buf[:need].reshape(shape)


_WORKSPACE = _Workspace()


@dataclass(frozen=True)
class RefinedBand:
    """The sub-pixel step on one band of rows of the window (see :func:`refine_band`)."""

    roi: tuple[int, int, int, int]  # (v0, v1, u0, u1) of the band
    disparity_px: np.ndarray  # float32 (v1 - v0, u1 - u0), NaN invalid
    residuals: np.ndarray  # float32 residual ratios of the band's sampled pixels
    n_valid: int  # valid SGBM pixels in the band
    n_low_texture: int  # of those, rejected for lack of texture


def row_bands(roi: tuple[int, int, int, int], n: int) -> list[tuple[int, int, int, int]]:
    """``roi`` cut into ``n`` bands of rows of (nearly) equal height, top to bottom."""
    v0, v1, u0, u1 = roi
    cuts = [v0 + (v1 - v0) * k // n for k in range(n + 1)]
    return [(cuts[k], cuts[k + 1], u0, u1) for k in range(n) if cuts[k + 1] > cuts[k]]


def refine_disparity(left: np.ndarray, right: np.ndarray, disparity_px: np.ndarray, window_px: tuple[int, int],
                     min_texture: float, smoothing_px: int, roi: tuple[int, int, int, int] | None = None,
                     max_step_px: float = 1.0, iterations: int = 1, with_residual: bool = True,
                     exclude_px: np.ndarray | None = None, bands: int = 1, keep_untextured: bool = False
                     ) -> RefinedDisparity:
    """Refine ``disparity_px`` (float32, NaN invalid) of the pair (grey images of one shape).

    ``roi`` = (v0, v1, u0, u1) limits the work to a window (outside stays as given, unrefined).
    A total update larger than ``max_step_px`` means the window straddles a discontinuity or the
    start was wrong: those pixels become invalid. ``smoothing_px`` > 1 averages the result
    horizontally (NaN-aware, not across jumps of more than half a pixel). ``exclude_px`` (bool,
    image shape) marks pixels left out of every window's sums -- untextured regions and their rims,
    whose outline would otherwise pull a window to the outline's (pixel-quantised) disparity.
    ``bands`` > 1 computes the window in that many bands of rows (:func:`refine_band`), each with
    its own margin of image rows; a band's pixels see the same image rows as in one pass, and only
    the last bits of the running window sums (and which rows sample the residual) depend on the
    bands. perceive() runs the bands on its two threads. ``keep_untextured``: a pixel whose window
    lacks texture keeps SGBM's value (unrefined) instead of becoming invalid.
    """
    h, w = left.shape
    full = roi if roi is not None else (0, h, 0, w)
    parts = [refine_band(left, right, disparity_px, window_px, min_texture, smoothing_px, b, max_step_px,
                         iterations, with_residual, exclude_px, keep_untextured)
             for b in row_bands(full, max(int(bands), 1))]
    return merge_bands(disparity_px, parts, with_residual)


def merge_bands(disparity_px: np.ndarray, parts: list[RefinedBand], with_residual: bool = True
                ) -> RefinedDisparity:
    """The refined disparity image from its bands (``disparity_px`` outside them)."""
    out = disparity_px.copy()
    for part in parts:
        v0, v1, u0, u1 = part.roi
        out[v0:v1, u0:u1] = part.disparity_px
    med_res = float("nan")
    if with_residual:
        vals = np.concatenate([p.residuals for p in parts]) if parts else np.zeros(0, np.float32)
        med_res = float(np.median(vals)) if vals.size else float("nan")
    n_valid = sum(p.n_valid for p in parts)
    low_frac = float(sum(p.n_low_texture for p in parts)) / n_valid if n_valid else 0.0
    return RefinedDisparity(out, med_res, low_frac)


def refine_band(left: np.ndarray, right: np.ndarray, disparity_px: np.ndarray, window_px: tuple[int, int],
                min_texture: float, smoothing_px: int, roi: tuple[int, int, int, int], max_step_px: float = 1.0,
                iterations: int = 1, with_residual: bool = True, exclude_px: np.ndarray | None = None,
                keep_untextured: bool = False) -> RefinedBand:
    """The sub-pixel step on the window ``roi`` = (v0, v1, u0, u1) alone (arguments as for
    :func:`refine_disparity`): its sums read the image rows and columns around it too."""
    h, w = left.shape
    v0, v1, u0, u1 = roi
    pad = max(window_px) // 2 + smoothing_px // 2 + 2
    a0, a1 = max(v0 - pad, 0), min(v1 + pad, h)
    b0, b1 = max(u0 - pad, 0), min(u1 + pad, w)
    lf = np.ascontiguousarray(left[a0:a1, b0:b1])
    shape = (a1 - a0, b1 - b0)
    ws = _WORKSPACE
    d0, valid = ws.array("d0", shape, np.float32), ws.array("valid", shape, np.bool_)
    d_hi = _start(np.asarray(disparity_px[a0:a1, b0:b1], dtype=np.float32), d0, valid)  # a view: no copy
    rb0 = max(b0 - int(np.ceil(d_hi + max_step_px)) - 2, 0)
    # the warp reads the right image in the window [a0, a1) x [rb0, b1), in that window's coordinates
    rf = np.ascontiguousarray(right[a0:a1, rb0:b1])
    n = float(window_px[0] * window_px[1])
    use_keep = exclude_px is not None
    keep = (~exclude_px[a0:a1, b0:b1]).astype(np.float32) if exclude_px is not None else np.ones((1, 1), np.float32)
    wx, wy = int(window_px[0]), int(window_px[1])
    s, e, eg, gg = (ws.array(k, shape, np.float32) for k in ("s", "e", "eg", "gg"))
    sum_eg, sum_gg = ws.array("sum_eg", shape, np.float32), ws.array("sum_gg", shape, np.float32)
    d_bufs = (ws.array("d_a", shape, np.float32), ws.array("d_b", shape, np.float32))
    d = d0
    for it in range(max(1, iterations)):
        # the warped image's own gradient stands in for the warped gradient (d varies slowly)
        _lk_terms(lf, rf, d, b0 - rb0, keep, use_keep, s, e, eg, gg)
        _box_sum(eg, wx, wy, sum_eg)
        _box_sum(gg, wx, wy, sum_gg)
        d = _lk_update(d, sum_eg, sum_gg, max_step_px, d_bufs[it % 2])
    ok, low = ws.array("ok", shape, np.bool_), ws.array("low", shape, np.bool_)
    _accept(d, d0, valid, sum_gg, float(np.float32(min_texture * n)), max_step_px, ok, low, keep_untextured)
    # residual left after the last update, on every 4th row (a statistic, not a map)
    vals = _residuals(e, sum_eg, sum_gg, ok, wx, wy, 4) if with_residual else np.zeros(0, np.float32)
    d_new = _smooth_rows(d, ok, smoothing_px if smoothing_px > 1 else 1, 0.5, s)  # s is free again
    inner = (slice(v0 - a0, v1 - a0), slice(u0 - b0, u1 - b0))
    n_valid = int(np.count_nonzero(valid[inner]))
    n_low = int(np.count_nonzero(valid[inner] & low[inner]))
    return RefinedBand(roi, d_new[inner].copy(), vals, n_valid, n_low)
