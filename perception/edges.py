"""Edges: Canny after Gaussian smoothing, on brightness and on colour saturation.

Reference: J. Canny, "A Computational Approach to Edge Detection", IEEE TPAMI 8(6), 1986
(Gaussian smoothing, gradient, non-maximum suppression, hysteresis between two thresholds).

The paper applies Canny first "due to its smoothing property", so that the ground's texture does
not flood the corner and line detectors; here the smoothing is an explicit Gaussian of
``smoothing_sigma_px``. Flat-lit blue boxes differ from the earth-toned ground in colour more than
in brightness, so the detector runs on the grey image and on the HSV saturation channel and keeps
the union.
"""

from __future__ import annotations

import cv2
import numpy as np


def smoothed(channel: np.ndarray, sigma_px: float) -> np.ndarray:
    return cv2.GaussianBlur(channel, (0, 0), sigma_px) if sigma_px > 0 else channel


def canny_edges(gray: np.ndarray, saturation: np.ndarray | None, sigma_px: float, low: int, high: int
                ) -> np.ndarray:
    """Boolean edge map of the image (union over grey and saturation, when given)."""
    edges = cv2.Canny(smoothed(gray, sigma_px), low, high, L2gradient=True)
    if saturation is not None:
        edges |= cv2.Canny(smoothed(saturation, sigma_px), low, high, L2gradient=True)
    return edges > 0
