"""Marker corners by aligning the known marker image to the photograph (Lucas-Kanade alignment).

:func:`refine_point_sampled` (used by :mod:`stereopath.perception.markers`) predicts every image pixel from
the template at the pixel's own centre, as a renderer or a small-fill-factor sensor samples it.

At ~16 px per marker side a corner window holds a handful of pixels, and in an aliased render the
marker's outline is a staircase: corner refinement and edge-line fits are biased by up to several
tenths of a pixel -- degrees of heading. The marker's *whole* pattern (its 16 bits, border and
white margin: hundreds of pixels, edges at every phase of the pixel grid) pins its pose far more
tightly. The detected corners start a forward-additive Lucas-Kanade alignment (S. Baker and
I. Matthews, "Lucas-Kanade 20 Years On: A Unifying Framework", IJCV 56(3), 2004) of the marker's
template to the image: a similarity (or, optionally, affine) warp of the marker plane into the
image -- a camera looking straight down at a level marker sees a similarity -- plus a gain and an
offset of the intensities, fitted by Gauss-Newton on the squared intensity difference. The refined
corners are the warped corners of the template.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from numba import njit

_TEMPLATE_CELL_PX = 24


def marker_template(dictionary: cv2.aruco.Dictionary, marker_id: int, margin_cells: float) -> tuple[np.ndarray, float]:
    """Float template (black 0, white 1) of a marker with a white margin, and its pixels per marker side.

    ``margin_cells`` is the white margin around the black square, in marker cells.
    """
    bits = int(dictionary.markerSize) + 2  # data bits plus the black border
    side = bits * _TEMPLATE_CELL_PX
    marker = cv2.aruco.generateImageMarker(dictionary, marker_id, side)
    pad = int(round(margin_cells * _TEMPLATE_CELL_PX))
    img = np.full((side + 2 * pad, side + 2 * pad), 255, np.uint8)
    img[pad:pad + side, pad:pad + side] = marker
    return img.astype(np.float32) / 255.0, float(side)


def refine_point_sampled(gray: np.ndarray, corners_px: np.ndarray, dictionary: cv2.aruco.Dictionary,
                         marker_id: int, margin_ratio: float, sigma_px: float = 0.3, iterations: int = 20
                         ) -> tuple[np.ndarray, float]:
    """Refined (4, 2) corners and the final RMS residual; the input corners on failure.

    ``margin_ratio`` = white margin / marker side on each side (e.g. (0.32 - 0.27) / 2 / 0.27); only
    the template up to 80 % of that margin is used, since beyond it lies whatever the marker is on.
    The model is compared at the image's own pixel centres: a renderer (or a sensor with a small
    fill factor) point-samples the marker, pixel x shows the template at the warped-back position
    p = W^-1(x). Predicting every pixel of the marker window
    that way -- the template only slightly smoothed, the image not at all -- keeps the sub-pixel
    phase of every staircase step as evidence instead of blurring it away. Warp: a similarity
    x = t + s R(theta) p; refined by Gauss-Newton with a gain and an offset.
    """
    c0 = np.asarray(corners_px, dtype=np.float64).reshape(4, 2)
    side_px = float(np.mean(np.linalg.norm(np.roll(c0, -1, axis=0) - c0, axis=1)))
    if side_px < 6.0:
        return c0, float("nan")
    bits = int(dictionary.markerSize) + 2
    tmpl, tside = marker_template(dictionary, marker_id, margin_ratio * bits)
    scale_t = tside / side_px
    tb = cv2.GaussianBlur(tmpl, (0, 0), max(sigma_px * scale_t, 0.5))
    tgx = cv2.Sobel(tb, cv2.CV_32F, 1, 0, ksize=3, scale=0.125) * np.float32(tside)
    tgy = cv2.Sobel(tb, cv2.CV_32F, 0, 1, ksize=3, scale=0.125) * np.float32(tside)
    tmpl3 = np.ascontiguousarray(np.dstack([tb, tgx, tgy]), dtype=np.float32)
    tc = (tmpl.shape[1] - 1) / 2.0
    ext = 0.5 + 0.8 * margin_ratio
    model = np.array([[-0.5, -0.5], [0.5, -0.5], [0.5, 0.5], [-0.5, 0.5]])
    sol, *_ = np.linalg.lstsq(np.hstack([model, np.ones((4, 1))]), c0, rcond=None)
    a0 = sol[:2].T
    u_, sv, vt = np.linalg.svd(a0)
    rot0 = u_ @ vt
    if np.linalg.det(rot0) < 0:
        return c0, float("nan")
    theta = float(np.arctan2(rot0[1, 0], rot0[0, 0]))
    scale = float(sv.mean())
    t = sol[2].copy()
    h, w = gray.shape
    lo = np.maximum(np.floor(c0.min(axis=0) - side_px).astype(int), 0)
    hi = np.minimum(np.ceil(c0.max(axis=0) + side_px).astype(int), [w - 1, h - 1])
    if np.any(hi - lo < 8):
        return c0, float("nan")
    win = np.asarray(gray[lo[1]:hi[1] + 1, lo[0]:hi[0] + 1], dtype=np.float64) / 255.0
    gain, bias = 1.0, 0.0
    rms = float("nan")
    jtj = np.empty((6, 6))
    jtr = np.empty(6)
    for _ in range(iterations):
        n_use, sum_r2 = _gauss_newton_terms(win, float(lo[0]), float(lo[1]), float(t[0]), float(t[1]), scale, theta,
                                            ext, tc, tside, tmpl3, gain, bias, jtj, jtr)
        if n_use < 0.5 * (side_px ** 2):
            return c0, float("nan")
        rms = math.sqrt(sum_r2 / n_use)
        try:
            step = np.linalg.solve(jtj + 1e-9 * np.eye(6), jtr)
        except np.linalg.LinAlgError:
            return c0, float("nan")
        theta += float(step[0])
        scale *= float(np.exp(step[1]))
        t += step[2:4]
        gain += float(step[4])
        bias += float(step[5])
        if abs(step[0]) < 1e-5 and np.max(np.abs(step[2:4])) < 1e-3:
            break
    a = scale * np.array([[np.cos(theta), -np.sin(theta)], [np.sin(theta), np.cos(theta)]])
    out = model @ a.T + t
    if not np.all(np.isfinite(out)) or np.max(np.linalg.norm(out - c0, axis=1)) > 0.25 * side_px or gain < 0.3:
        return c0, float("nan")
    return out, rms


@njit(cache=True, nogil=True)
def _bilinear(img: np.ndarray, x: float, y: float) -> tuple[float, float, float]:
    """``img`` (rows, cols, 3) at (x, y), bilinear in float32 (as cv2.remap's INTER_LINEAR samples a
    float32 image at float32 positions), zero outside the image."""
    x32, y32 = np.float32(x), np.float32(y)
    fx0, fy0 = np.floor(x32), np.floor(y32)
    ix, iy = int(fx0), int(fy0)
    fx, fy = x32 - fx0, y32 - fy0
    wx = (np.float32(1.0) - fx, fx)
    wy = (np.float32(1.0) - fy, fy)
    rows, cols = img.shape[0], img.shape[1]
    out0 = np.float32(0.0)
    out1 = np.float32(0.0)
    out2 = np.float32(0.0)
    for j in range(2):
        r = iy + j
        if r < 0 or r >= rows:
            continue
        for i in range(2):
            c = ix + i
            if c < 0 or c >= cols:
                continue
            w = wy[j] * wx[i]
            out0 += img[r, c, 0] * w
            out1 += img[r, c, 1] * w
            out2 += img[r, c, 2] * w
    return float(out0), float(out1), float(out2)


@njit(cache=True, nogil=True)
def _gauss_newton_terms(win: np.ndarray, x0: float, y0: float, tx: float, ty: float, scale: float, theta: float,
                        ext: float, tc: float, tside: float, tmpl3: np.ndarray, gain: float, bias: float,
                        jtj: np.ndarray, jtr: np.ndarray) -> tuple[int, float]:
    """One Gauss-Newton step's normal equations (``jtj``, ``jtr`` = J^T J, -J^T r) over the window's
    pixels whose warped-back position p lies within ``ext`` of the marker's centre; returns their
    number and the sum of squared residuals. ``tmpl3`` holds the smoothed template and its x and y
    gradients as three channels."""
    ct, st = math.cos(theta), math.sin(theta)
    jtj[:, :] = 0.0
    jtr[:] = 0.0
    jac = np.empty(6)
    n = 0
    sum_r2 = 0.0
    rows, cols = win.shape
    for r in range(rows):
        for c in range(cols):
            qx = (x0 + c - tx) / scale
            qy = (y0 + r - ty) / scale
            px = ct * qx + st * qy
            py = -st * qx + ct * qy
            if abs(px) > ext or abs(py) > ext:
                continue
            tv, gx, gy = _bilinear(tmpl3, tc + px * tside, tc + py * tside)
            res = win[r, c] - (gain * tv + bias)
            sum_r2 += res * res
            n += 1
            # dp/dtheta = (p_y, -p_x); dp/dlog s = -p; dp/dt = -R^T / s
            jac[0] = -gain * (gx * py - gy * px)
            jac[1] = gain * (gx * px + gy * py)
            jac[2] = gain * (gx * ct - gy * st) / scale
            jac[3] = gain * (gx * st + gy * ct) / scale
            jac[4] = -tv
            jac[5] = -1.0
            for i in range(6):
                jtr[i] -= jac[i] * res
                for k in range(i, 6):
                    jtj[i, k] += jac[i] * jac[k]
    for i in range(6):
        for k in range(i):
            jtj[i, k] = jtj[k, i]
    return n, sum_r2
