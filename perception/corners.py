"""Corners: FAST on the smoothed image and on the disparity map, and the paper's elimination.

Reference: E. Rosten and T. Drummond, "Machine learning for high-speed corner detection", ECCV
2006 (a pixel is a corner when a contiguous arc of the 16-pixel Bresenham circle around it is
brighter or darker than it by more than a threshold; non-maximum suppression on the score).

Image corners are kept only near Canny edges (object outlines, not ground texture). Disparity
corners are FAST on I(p), the disparity mapped to 8 bits over the display span omega (the paper's
colour bar). The paper's elimination then keeps a corner as a way-point candidate only when its
pixel value I(p) matches that of the start or of the goal within a tolerance -- the same hue is the
same height, so candidates on hills, in pits or on boxes are dropped. The tolerance is the
disparity step that the climbable step (or the map's noise floor, whichever is larger) produces at
the ground's depth, in I(p) levels.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numba import njit


@dataclass(frozen=True)
class CornerSet:
    points_px: np.ndarray  # (N, 2) float (u, v)
    values: np.ndarray  # (N,) I(p) at the corners (5x5 median image), NaN where the disparity is invalid
    kept: np.ndarray  # (N,) bool: survived the elimination


@njit(cache=True, nogil=True)
def _disparity_image(d: np.ndarray, lo: np.float32, k: np.float32, out: np.ndarray) -> None:
    rows, cols = d.shape
    for r in range(rows):
        for c in range(cols):
            v = d[r, c]
            x = (v - lo) * k if np.isfinite(v) else np.float32(0.0)
            out[r, c] = np.uint8(min(max(x, np.float32(0.0)), np.float32(255.0)))


def disparity_image(disparity_px: np.ndarray, d_lo: float, span_px: float) -> np.ndarray:
    """I(p) = 255 (d - d_lo) / span, clipped, uint8 (float32 arithmetic, truncated); invalid pixels 0."""
    d = np.asarray(disparity_px)
    if d.dtype != np.float32 or d.ndim != 2:
        d = np.where(np.isfinite(d), d, d_lo)
        return np.clip((d - d_lo) * (255.0 / span_px), 0, 255).astype(np.uint8)
    out = np.empty(d.shape, np.uint8)
    _disparity_image(d, np.float32(d_lo), np.float32(255.0 / span_px), out)
    return out


def fast_corners(image_u8: np.ndarray, threshold: int, max_corners: int, mask: np.ndarray | None = None
                 ) -> np.ndarray:
    """(N, 2) FAST corners (strongest first, at most ``max_corners``), optionally inside ``mask``."""
    det = cv2.FastFeatureDetector_create(threshold=int(threshold), nonmaxSuppression=True,
                                         type=cv2.FAST_FEATURE_DETECTOR_TYPE_9_16)
    m = None if mask is None else mask.astype(np.uint8) * 255
    kps = det.detect(image_u8, m)
    if not kps:
        return np.zeros((0, 2))
    kps = sorted(kps, key=lambda k: -k.response)[:max_corners]
    return np.array([k.pt for k in kps], dtype=np.float64)


def values_at(values_u8: np.ndarray, valid: np.ndarray, pts_px: np.ndarray) -> np.ndarray:
    """I(p) at each point from a (median-filtered) value image; NaN where the disparity is invalid."""
    if len(pts_px) == 0:
        return np.zeros(0)
    h, w = values_u8.shape
    iu = np.clip(np.rint(pts_px[:, 0]).astype(int), 0, w - 1)
    iv = np.clip(np.rint(pts_px[:, 1]).astype(int), 0, h - 1)
    out = values_u8[iv, iu].astype(np.float64)
    out[~valid[iv, iu]] = np.nan
    return out


def eliminate(values: np.ndarray, references: list[float], tolerance: float) -> np.ndarray:
    """The paper's rule: keep corners whose value matches one of the references (start, goal)."""
    if not references:
        return np.zeros(len(values), bool)
    ref = np.asarray(references, dtype=float)[None, :]
    v = values[:, None]
    return np.isfinite(values) & np.any(np.abs(v - ref) <= tolerance, axis=1)
