"""The paper's single-image occupancy grid: colour thresholding of the left image alone.

Reference: the occupancy grid as "the binary representation of the original terrain image" on
which the paper's A* and PRM baselines run (Iz & Unel, Sec. I and III); the binarisation is a fixed
threshold on the HSV saturation and value channels (A. R. Smith, "Color Gamut Transform Pairs",
SIGGRAPH 1978, for the HSV model): the ground, hills and pits share one low-saturation earth tone,
boxes are saturated. No disparity, depth or height is used -- by construction this map cannot see
hills or pits, which is the point of the comparison.

Pixels are mapped to the world grid through the calibration alone: each cell centre is projected
onto the image at the world's ground level Z = 0 (depth-blind, so a box's top is placed where its
image falls on the ground). Blobs smaller than ``min_blob_area_px`` are dropped; the start (the
UGV) and the goal are masked out by their detections.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from stereopath.perception.calibration import PixelWorldTransform
from stereopath.perception.grid import GridSpec
from stereopath.perception.kernels import components_with_stats, label_lookup


def saturated_mask(hsv_full: np.ndarray, min_saturation: int, min_value: int, min_blob_area_px: int,
                   exclude_px: np.ndarray | None = None) -> np.ndarray:
    """Boolean pixel mask of strongly coloured pixels, small blobs and ``exclude_px`` removed."""
    mask = (hsv_full[:, :, 1] >= min_saturation) & (hsv_full[:, :, 2] >= min_value)
    if exclude_px is not None:
        mask &= ~exclude_px
    if min_blob_area_px > 1 and mask.any():
        n, lab, stats = components_with_stats(mask.astype(np.uint8), 8)
        keep = np.zeros(n, bool)
        keep[1:] = stats[1:, cv2.CC_STAT_AREA] >= min_blob_area_px
        mask = label_lookup(keep, lab)
    return mask


@dataclass(frozen=True)
class GridPixels:
    """Where a grid's cell centres fall in the image at one height (rounded pixels, NaN where they
    do not), and the radius [px] of half a cell there: what :func:`occupancy_grid` looks up."""

    u: np.ndarray  # (rows * cols,) float
    v: np.ndarray
    half_cell_px: int


def grid_pixels(transform: PixelWorldTransform, grid: GridSpec, ground_z_m: float = 0.0) -> GridPixels:
    """The image pixels of the grid's cell centres at Z = ``ground_z_m``."""
    xs, ys = grid.centres_m()
    pts = np.stack([xs.ravel(), ys.ravel(), np.full(xs.size, ground_z_m)], axis=1)
    uv = transform.world_to_pixel(pts)
    half_cell_px = 0.5 * grid.cell_size_m / transform.ground_scale_m_per_px(ground_z_m)
    return GridPixels(np.rint(uv[:, 0]), np.rint(uv[:, 1]), max(0, int(np.floor(half_cell_px))))


def occupancy_grid(mask_px: np.ndarray, transform: PixelWorldTransform, grid: GridSpec, ground_z_m: float = 0.0,
                   origin_px: tuple[int, int] = (0, 0), pixels: GridPixels | None = None) -> np.ndarray:
    """Cells whose centre, projected at Z = ``ground_z_m``, falls on (within half a cell of) a masked pixel.

    ``mask_px`` may be a window of the image whose top-left pixel is ``origin_px`` = (u0, v0);
    cells that project outside the window are free. ``pixels`` (from :func:`grid_pixels` with the
    same transform, grid and height) saves projecting the grid again.
    """
    px = pixels if pixels is not None else grid_pixels(transform, grid, ground_z_m)
    r = px.half_cell_px
    m = mask_px.astype(np.uint8)
    if r > 0:
        m = cv2.dilate(m, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1)))
    h, w = m.shape
    u = px.u - origin_px[0]
    v = px.v - origin_px[1]
    inside = np.isfinite(u) & np.isfinite(v) & (u >= 0) & (u < w) & (v >= 0) & (v < h)
    occ = np.zeros(u.size, bool)
    occ[inside] = m[v[inside].astype(int), u[inside].astype(int)] > 0
    return occ.reshape(grid.shape)
