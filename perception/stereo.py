"""Dense disparity by semi-global matching.

Reference: H. Hirschmuller, "Stereo Processing by Semiglobal Matching and Mutual Information",
IEEE TPAMI 30(2), 2008 -- as implemented by OpenCV's ``StereoSGBM`` (Birchfield-Tomasi pixel
cost over a block, path-wise smoothness penalties P1/P2 aggregated over 3, 5 or 8 directions,
uniqueness check, and the internal left-right consistency check ``disp12MaxDiff``).

This module only chooses the search range and the region of interest and calls the matcher; the
sub-pixel refinement lives in :mod:`stereopath.perception.subpixel`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from types import MappingProxyType

import cv2
import numpy as np
from numba import njit

from stereopath.perception.config import StereoParams

_MODES = MappingProxyType({"sgbm": cv2.STEREO_SGBM_MODE_SGBM, "sgbm_3way": cv2.STEREO_SGBM_MODE_SGBM_3WAY,
                           "hh": cv2.STEREO_SGBM_MODE_HH, "hh4": cv2.STEREO_SGBM_MODE_HH4})


@dataclass(frozen=True)
class DisparityRange:
    """SGBM search range: disparities min_disparity .. min_disparity + num_disparities - 1 [px]."""

    min_disparity: int
    num_disparities: int
    source: str  # "config", "calibration" or "derived"

    @property
    def max_disparity(self) -> int:
        return self.min_disparity + self.num_disparities - 1


def derive_range(focal_baseline: float, ground_depth_m: float, max_relief_m: float,
                 margin_fraction: float = 0.1, doffs_px: float = 0.0) -> DisparityRange:
    """The range that covers surfaces within +-max_relief_m of a ground at ``ground_depth_m``.

    ``margin_fraction`` widens it by that fraction of the ground disparity on both sides, so a
    baseline or camera-height error of that size still finds the ground (and is then flagged).
    ``doffs_px``: d = f B / z - doffs (see the calibration's ``doffs_px``).
    """
    d_ground = focal_baseline / ground_depth_m
    near = max(ground_depth_m - max_relief_m, 0.05 * ground_depth_m)
    d_lo = focal_baseline / (ground_depth_m + max_relief_m) - margin_fraction * d_ground - doffs_px
    d_hi = focal_baseline / near + margin_fraction * d_ground - doffs_px
    lo = max(int(math.floor(d_lo)), 0)
    num = int(math.ceil((d_hi - lo + 1) / 16.0)) * 16
    return DisparityRange(lo, max(num, 16), "derived")


def arena_roi(bbox_uv: tuple[float, float, float, float] | None, image_shape: tuple[int, int],
              rng: DisparityRange, pad_px: int) -> tuple[int, int, int, int, int]:
    """Crop rows/cols for SGBM: (v0, v1, u0_crop, u0_roi, u1) in pixels.

    ``u0_crop`` extends the crop to the left by the largest disparity, so every ROI column can find
    its match inside the crop.
    """
    h, w = image_shape
    if bbox_uv is None:
        u0, v0, u1, v1 = 0, 0, w, h
    else:
        u0 = max(int(math.floor(bbox_uv[0])) - pad_px, 0)
        v0 = max(int(math.floor(bbox_uv[1])) - pad_px, 0)
        u1 = min(int(math.ceil(bbox_uv[2])) + pad_px + 1, w)
        v1 = min(int(math.ceil(bbox_uv[3])) + pad_px + 1, h)
    u0_crop = max(u0 - (rng.min_disparity + rng.num_disparities), 0)
    return v0, v1, u0_crop, u0, u1


def penalties(params: StereoParams, noise_grey: float = 0.0) -> tuple[int, int]:
    """SGBM's smoothness penalties (P1, P2) for the block size and the measured image noise.

    Per pixel of the block, P1 is ``p1_per_px`` or ``penalty_per_noise_grey`` x the noise,
    whichever is larger, up to ``max_penalty_factor`` x ``p1_per_px``, and P2 keeps the configured
    ratio to it: the matching cost of a window
    fluctuates in proportion to the noise, and a penalty below that fluctuation lets noise pick
    disparity jumps (measured: on the Middlebury Teddy and KITTI pairs, noise 3.2 and 2.0 grey
    levels, the noise-free renders' P1 = 4 per px doubled the bad pixels). The renders (about
    0.5 grey) keep the configured values; the cap keeps a very noisy image's relief (stronger
    smoothing lowered the height noise that the traversability thresholds follow, and with it
    their precision, on the render with 8 grey levels of noise).
    """
    bs2 = params.block_size_px * params.block_size_px
    p1 = min(max(float(params.p1_per_px), params.penalty_per_noise_grey * max(float(noise_grey), 0.0)),
             params.max_penalty_factor * params.p1_per_px)
    p2 = p1 * params.p2_per_px / max(params.p1_per_px, 1)
    return int(round(p1 * bs2)), int(round(p2 * bs2))


def speckle_window(params: StereoParams, noise_grey: float = 0.0) -> int:
    """SGBM's speckle window [px] for the measured image noise: 0 (off) below
    ``speckle_min_noise_grey``. Speckles are blobs of mismatches that noise makes; on the
    noise-free renders (0.6-0.8 grey, quantisation) the filter removed none of the valid pixels
    (measured over the test scenes), so it is not run there (4 ms of the 800x800 frame)."""
    return int(params.speckle_window_px) if noise_grey >= params.speckle_min_noise_grey else 0


def sgbm_disparity(left_gray: np.ndarray, right_gray: np.ndarray, rng: DisparityRange, params: StereoParams,
                   roi: tuple[int, int, int, int, int] | None = None, noise_grey: float = 0.0) -> np.ndarray:
    """Float32 disparity [px] of the left image, NaN where SGBM found none (full image size).

    ``roi`` = (v0, v1, u0_crop, u0, u1) from :func:`arena_roi`: only that window is matched; pixels
    outside it are NaN. ``noise_grey``: the image noise, for :func:`penalties` and
    :func:`speckle_window` (SGBM's own speckle filter, range ``params.speckle_range_px``). With ``params.downscale``
    = 2 the pair is matched at half resolution
    (area-averaged) and the disparity brought back to full resolution (values doubled), for the
    sub-pixel step to finish at full resolution.
    """
    if params.downscale > 1:
        return _sgbm_downscaled(left_gray, right_gray, rng, params, roi, noise_grey)
    h, w = left_gray.shape
    if roi is None:
        roi = (0, h, 0, 0, w)
    v0, v1, uc, u0, u1 = roi
    if v1 - v0 < params.block_size_px or u1 - uc < rng.num_disparities + params.block_size_px:
        return np.full((h, w), np.nan, np.float32)
    bs = params.block_size_px
    p1, p2 = penalties(params, noise_grey)
    matcher = cv2.StereoSGBM_create(
        minDisparity=rng.min_disparity, numDisparities=rng.num_disparities, blockSize=bs,
        P1=p1, P2=p2, disp12MaxDiff=params.disp12_max_diff_px, uniquenessRatio=params.uniqueness_ratio,
        speckleWindowSize=speckle_window(params, noise_grey), speckleRange=params.speckle_range_px, preFilterCap=63,
        mode=_MODES[params.mode],
    )
    lc = np.ascontiguousarray(left_gray[v0:v1, uc:u1])
    rc = np.ascontiguousarray(right_gray[v0:v1, uc:u1])
    raw = matcher.compute(lc, rc)
    out = np.empty((h, w), np.float32)
    _fixed_to_disparity(raw, u0 - uc, v0, u0, rng.min_disparity * 16, out)
    return out


@njit(cache=True, nogil=True)
def _fixed_to_disparity(raw: np.ndarray, col0: int, v0: int, u0: int, min_fixed: int, out: np.ndarray) -> None:
    """``out`` = SGBM's 1/16-px fixed-point values ``raw[:, col0:]`` in pixels at rows v0.., columns
    u0.. (NaN below ``min_fixed``, SGBM's "no match"), NaN everywhere else."""
    h, w = out.shape
    rows, cols = raw.shape[0], raw.shape[1] - col0
    nan = np.float32(np.nan)
    for r in range(h):
        i = r - v0
        if i < 0 or i >= rows:
            for c in range(w):
                out[r, c] = nan
            continue
        for c in range(w):
            j = c - u0
            if j < 0 or j >= cols:
                out[r, c] = nan
            else:
                q = raw[i, col0 + j]
                out[r, c] = np.float32(q) * np.float32(0.0625) if q >= min_fixed else nan


def _sgbm_downscaled(left_gray: np.ndarray, right_gray: np.ndarray, rng: DisparityRange, params: StereoParams,
                     roi: tuple[int, int, int, int, int] | None, noise_grey: float = 0.0) -> np.ndarray:
    h, w = left_gray.shape
    f = int(params.downscale)
    if roi is None:
        roi = (0, h, 0, 0, w)
    v0, v1, uc, u0, u1 = roi
    # crop on multiples of f so the coarse grid lines up with the fine one
    v0, uc = (v0 // f) * f, (uc // f) * f
    v1 = v0 + ((v1 - v0) // f) * f
    u1c = uc + ((u1 - uc) // f) * f
    lc = cv2.resize(left_gray[v0:v1, uc:u1c], None, fx=1.0 / f, fy=1.0 / f, interpolation=cv2.INTER_AREA)
    rc = cv2.resize(right_gray[v0:v1, uc:u1c], None, fx=1.0 / f, fy=1.0 / f, interpolation=cv2.INTER_AREA)
    lo = int(math.floor(rng.min_disparity / f))
    num = max(16, int(math.ceil((rng.max_disparity / f - lo + 1) / 16.0)) * 16)
    coarse = DisparityRange(lo, num, rng.source)
    small = sgbm_disparity(lc, rc, coarse, _full_res(params), None, noise_grey)
    # back to full resolution: a coarse pixel i covers fine pixels f*i .. f*i + f-1 (centre f*i + (f-1)/2)
    big = cv2.resize(np.nan_to_num(small, nan=-1.0), (u1c - uc, v1 - v0), interpolation=cv2.INTER_LINEAR)
    near = cv2.resize(np.isfinite(small).astype(np.uint8), (u1c - uc, v1 - v0), interpolation=cv2.INTER_NEAREST)
    big = np.where((near > 0) & (big > 0), big * f, np.nan).astype(np.float32)
    # a bilinear blend across an invalid neighbour is invalid too
    bad = cv2.resize((~np.isfinite(small)).astype(np.float32), (u1c - uc, v1 - v0), interpolation=cv2.INTER_LINEAR)
    big[bad > 0] = np.nan
    out = np.full((h, w), np.nan, np.float32)
    a = max(u0, uc)
    out[v0:v1, a:u1c] = big[:, a - uc:]
    return out


def _full_res(params: StereoParams) -> StereoParams:
    return replace(params, downscale=1)
