"""Per-pixel confidence of a disparity image (``SceneModel.confidence``, ``confidence.npy``)."""

from __future__ import annotations

import cv2
import numpy as np

CONFIDENCE_WINDOW_PX = 15  # side of the neighbourhood of disparity_confidence


def disparity_confidence(disparity_px: np.ndarray, filled: np.ndarray | None = None,
                         window_px: int = CONFIDENCE_WINDOW_PX) -> np.ndarray:
    """Per-pixel confidence in [0, 1] of a disparity image (float32; 0 where it is NaN).

    c = f / (1 + s): f = the share of valid disparities in the window around the pixel, s = their
    standard deviation [px]. Wrong disparities come in the places this measures: beside holes
    (occlusions, rejected matches: f low) and where the disparity scatters (mismatches, object
    borders: s high); a surface matched throughout reads f = 1 and s small. Values filled across a
    scanline gap count half. Measured on the real pairs with ground truth: the more confident half
    of the covered pixels holds well under half the overall share of bad pixels
    (tests/test_perception_real.py, benchmarks/perception_real.py).
    """
    valid = np.isfinite(disparity_px)
    x = np.where(valid, disparity_px, np.float32(0.0)).astype(np.float32)
    vf = valid.astype(np.float32)
    k = (int(window_px), int(window_px))
    n = cv2.boxFilter(vf, -1, k, normalize=False, borderType=cv2.BORDER_CONSTANT)
    s1 = cv2.boxFilter(x, -1, k, normalize=False, borderType=cv2.BORDER_CONSTANT)
    s2 = cv2.boxFilter(x * x, -1, k, normalize=False, borderType=cv2.BORDER_CONSTANT)
    nn = np.maximum(n, 1.0)
    mean = s1 / nn
    std = np.sqrt(np.maximum(s2 / nn - mean * mean, 0.0))
    conf = (n / float(k[0] * k[1])) / (1.0 + std)
    if filled is not None:
        conf = np.where(filled, 0.5 * conf, conf)
    return np.where(valid, conf, 0.0).astype(np.float32)
