"""Image noise level, for thresholds that must stay above the sensor's noise.

Reference: J. Immerkaer, "Fast Noise Variance Estimation", Computer Vision and Image
Understanding 64(2), 1996: the image is convolved with the difference of two Laplacians, which
cancels locally smooth structure, and sigma = sqrt(pi/2) / (6 (W-2)(H-2)) * sum |I * N|.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

_KERNEL = np.array([[1.0, -2.0, 1.0], [-2.0, 4.0, -2.0], [1.0, -2.0, 1.0]], np.float32)
_KERNEL.setflags(write=False)


def noise_sigma(gray: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Standard deviation [grey levels] of additive white noise in a grey image.

    Immerkaer's mean-absolute estimator, optionally restricted to ``mask`` (bool, same shape; e.g.
    the arena, so that saturated background does not clip the noise). Texture raises the estimate
    slightly: a noise-free render of the arena reads about 0.5 grey levels.
    """
    g = np.asarray(gray, dtype=np.float32)
    resp = np.abs(cv2.filter2D(g, cv2.CV_32F, _KERNEL, borderType=cv2.BORDER_REPLICATE))[1:-1, 1:-1]
    if mask is not None:
        m = np.asarray(mask, dtype=bool)[1:-1, 1:-1]
        if not m.any():
            return 0.0
        mean_abs = float(resp[m].mean())
    else:
        mean_abs = float(resp.mean()) if resp.size else 0.0
    return math.sqrt(math.pi / 2.0) / 6.0 * mean_abs
