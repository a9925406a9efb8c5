"""Height map: disparities back-projected into a world-aligned elevation grid.

The grid is a 2.5-D elevation map in the sense of I.-S. Kweon and T. Kanade, "High-Resolution
Terrain Map from Multiple Sensor Data", IEEE TPAMI 14(2), 1992: every valid left pixel is
triangulated (z = f B / d along its ray) and its height is accumulated into the cell under its
world (x, y); a cell's height is the mean of its samples. Three kinds of samples are kept apart:

* ``measured`` -- textured pixels with a sub-pixel disparity;
* ``silhouette`` -- pixels of untextured segments (:mod:`stereopath.perception.textureless`), placed by their
  scanline-interpolated disparity and given the segment's top height;
* ``filled`` -- cells without samples within ``max_fill_radius_m`` of data, filled with the
  *background* level around them (the lower neighbours: an occluded surface lies behind its
  occluder, so an occlusion shadow takes the ground's height, not the box's), and flagged.

Cells farther than that from any data stay NaN (unknown).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from numba import njit

from stereopath.perception.calibration import PixelWorldTransform
from stereopath.perception.grid import GridSpec


@dataclass(frozen=True)
class HeightMap:
    grid: GridSpec
    height_m: np.ndarray  # float32 (rows, cols), NaN unknown
    measured: np.ndarray  # bool: textured stereo samples
    silhouette: np.ndarray  # bool: height from an untextured segment's outline
    filled: np.ndarray  # bool: hole filled from the background level around it
    samples: np.ndarray  # int32 number of pixel samples per cell

    @property
    def valid(self) -> np.ndarray:
        """Cells with a height from the images (measured or silhouette), not filled."""
        return self.measured | self.silhouette

    @property
    def known(self) -> np.ndarray:
        return np.isfinite(self.height_m)


def pixel_world_points(transform: PixelWorldTransform, disparity_px: np.ndarray,
                       roi: tuple[int, int, int, int], decimate: int = 1
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """World (x, y, z) float32 arrays of the ROI's pixels and their validity (finite positive d).

    ``decimate`` = k averages the disparity over k x k blocks first (NaN-aware) and returns one
    point per block, at the block's centre: a cell of the map spans several pixels anyway.
    """
    v0, v1, u0, u1 = roi
    d = disparity_px[v0:v1, u0:u1]
    us = np.arange(u0, u1, dtype=np.float32)
    vs = np.arange(v0, v1, dtype=np.float32)
    if decimate > 1:
        k = decimate
        rows, cols = (d.shape[0] // k) * k, (d.shape[1] // k) * k
        d = d[:rows, :cols]
        good = np.isfinite(d)
        num = cv2.resize(np.where(good, d, np.float32(0.0)), (cols // k, rows // k), interpolation=cv2.INTER_AREA)
        den = cv2.resize(good.astype(np.float32), (cols // k, rows // k), interpolation=cv2.INTER_AREA)
        with np.errstate(divide="ignore", invalid="ignore"):
            d = np.where(den > 0.49, num / den, np.float32(np.nan)).astype(np.float32)
        us = us[:cols].reshape(-1, k).mean(axis=1)
        vs = vs[:rows].reshape(-1, k).mean(axis=1)
    if transform.doffs_px != 0.0:  # z = f B / (d + doffs)
        d = d + np.float32(transform.doffs_px)
    ok = np.isfinite(d) & (d > 0)
    z = np.where(ok, np.float32(transform.fx * transform.baseline_m) / np.where(ok, d, np.float32(1.0)),
                 np.float32(0.0)).astype(np.float32)
    xn = ((us - transform.cx) / transform.fx)[None, :]
    yn = ((vs - transform.cy) / transform.fy)[:, None]
    r = transform.rotation.astype(np.float32)
    c = transform.position_m.astype(np.float32)

    def axis(i: int) -> np.ndarray:
        # r_i0 xn + r_i1 yn + r_i2, skipping zero terms (the nadir rig's rotation is a signed permutation)
        term = np.float32(r[i, 2])
        if r[i, 0] != 0.0:
            term = term + np.float32(r[i, 0]) * xn
        if r[i, 1] != 0.0:
            term = term + np.float32(r[i, 1]) * yn
        return np.float32(c[i]) + z * term

    return axis(0), axis(1), axis(2), ok


def _splat(grid: GridSpec, xw: np.ndarray, yw: np.ndarray, zw: np.ndarray, ok: np.ndarray
           ) -> tuple[np.ndarray, np.ndarray]:
    rows, cols = grid.shape
    h = grid.cell_size_m
    col = np.floor((xw - grid.origin_m[0]) / h + 0.5)
    row = np.floor((yw - grid.origin_m[1]) / h + 0.5)
    inside = ok & (col >= 0) & (col < cols) & (row >= 0) & (row < rows)
    idx = (row[inside] * cols + col[inside]).astype(np.int64)
    cnt = np.bincount(idx, minlength=rows * cols)
    tot = np.bincount(idx, weights=zw[inside].astype(np.float64), minlength=rows * cols)
    return cnt.reshape(rows, cols), tot.reshape(rows, cols)


@njit(cache=True, nogil=True)
def _splat_disparity(d: np.ndarray, drop: np.ndarray, use_drop: bool, u0: int, v0: int, k: int,
                     fb: float, cx: float, cy: float, fx: float, fy: float, rot: np.ndarray, pos: np.ndarray,
                     gx0: float, gy0: float, cell: float, rows: int, cols: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`pixel_world_points` + :func:`_splat` in one pass over the ROI's k x k blocks.

    ``d`` is the ROI's disparity; pixels where ``drop`` is set count as invalid. A block's
    disparity is the mean of its valid pixels when they are at least about half of it.
    """
    cnt = np.zeros(rows * cols, np.int64)
    tot = np.zeros(rows * cols, np.float64)
    nb_r, nb_c = d.shape[0] // k, d.shape[1] // k
    inv_k2 = np.float32(1.0 / (k * k))
    half = np.float32(0.5 * (k - 1))
    for br in range(nb_r):
        vs = np.float32(v0 + br * k) + half
        yn = np.float32((vs - cy) / fy)
        for bc in range(nb_c):
            num = np.float32(0.0)
            den = np.float32(0.0)
            for i in range(br * k, br * k + k):
                for j in range(bc * k, bc * k + k):
                    dv = d[i, j]
                    if np.isfinite(dv) and not (use_drop and drop[i, j]):
                        num += dv
                        den += np.float32(1.0)
            if k > 1:
                num *= inv_k2
                den *= inv_k2
                if not den > np.float32(0.49):
                    continue
                dd = np.float32(num / den)
            else:
                if den == 0.0:
                    continue
                dd = num
            if not dd > 0.0:
                continue
            z = np.float32(fb) / dd
            us = np.float32(u0 + bc * k) + half
            xn = np.float32((us - cx) / fx)
            xw = np.float32(pos[0]) + z * (np.float32(rot[0, 2]) + np.float32(rot[0, 0]) * xn
                                           + np.float32(rot[0, 1]) * yn)
            yw = np.float32(pos[1]) + z * (np.float32(rot[1, 2]) + np.float32(rot[1, 0]) * xn
                                           + np.float32(rot[1, 1]) * yn)
            zw = np.float32(pos[2]) + z * (np.float32(rot[2, 2]) + np.float32(rot[2, 0]) * xn
                                           + np.float32(rot[2, 1]) * yn)
            col = np.floor((xw - gx0) / cell + 0.5)
            row = np.floor((yw - gy0) / cell + 0.5)
            if col >= 0 and col < cols and row >= 0 and row < rows:
                idx = int(row) * cols + int(col)
                cnt[idx] += 1
                tot[idx] += zw
    return cnt.reshape(rows, cols), tot.reshape(rows, cols)


def _fill_background(height: np.ndarray, source: np.ndarray, known: np.ndarray, max_cells: int
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Fill unknown cells within ``max_cells`` of ``source`` cells with the lowest nearby source level.

    Only textured (measured) cells are sources: a hole next to a box is its occlusion shadow, the
    ground behind it, so the box's own (silhouette) cells must not leak into it.
    """
    if max_cells <= 0 or known.all() or not source.any():
        return height, np.zeros_like(known)
    big = np.float32(1e6)
    # a 3x3 median of the sources keeps one noisy low sample from leaking into the hole
    med = cv2.medianBlur(np.where(source, height, 0.0).astype(np.float32), 3)
    cur = np.where(source, med, big).astype(np.float32)
    have = source.copy()
    target = ~known
    kernel = np.ones((3, 3), np.uint8)
    for _ in range(max_cells):
        grown = cv2.erode(cur, kernel, borderType=cv2.BORDER_CONSTANT, borderValue=float(big))
        new = target & ~have & (grown < big)
        if not new.any():
            break
        cur = np.where(new, grown, cur)
        have |= new
    filled = have & target
    out = np.where(filled, cur, height).astype(np.float32)
    return out, filled


def build_height_map(grid: GridSpec, transform: PixelWorldTransform, disparity_px: np.ndarray,
                     segment_disparity_px: np.ndarray | None, segment_top_px: np.ndarray | None,
                     roi: tuple[int, int, int, int], max_fill_radius_m: float,
                     exclude_px: np.ndarray | None = None, decimate: int = 1) -> HeightMap:
    """Elevation grid from the refined disparity (and the silhouette disparities, if any).

    ``exclude_px`` (bool, image shape) marks textured pixels not to trust, e.g. the band around an
    untextured segment where the matching windows straddle its outline or the ground is visible
    in one view only. Only pixels inside ``roi`` = (v0, v1, u0, u1) are used, textured or not.
    """
    v0, v1, u0, u1 = roi
    win = (slice(v0, v1), slice(u0, u1))
    seg_here = None  # silhouette pixels inside the ROI
    if segment_disparity_px is not None and segment_top_px is not None:
        seg_here = np.isfinite(segment_disparity_px[win])
    ex = exclude_px[win] if exclude_px is not None else None
    # an untextured pixel's own SGBM value, and the band around it, are not trusted
    drop = ex if seg_here is None else (seg_here if ex is None else (seg_here | ex))
    no_drop = np.zeros((1, 1), bool)
    r, c = transform.rotation.astype(np.float64), transform.position_m.astype(np.float64)
    d_win = disparity_px[win] if transform.doffs_px == 0.0 else disparity_px[win] + np.float32(transform.doffs_px)
    cnt, tot = _splat_disparity(d_win, drop if drop is not None else no_drop,
                                drop is not None, u0, v0, max(int(decimate), 1), transform.fx * transform.baseline_m,
                                transform.cx, transform.cy, transform.fx, transform.fy, r, c,
                                float(grid.origin_m[0]), float(grid.origin_m[1]), grid.cell_size_m, *grid.shape)
    height = np.full(grid.shape, np.nan, np.float32)
    measured = cnt > 0
    height[measured] = (tot[measured] / cnt[measured]).astype(np.float32)
    silhouette = np.zeros(grid.shape, bool)
    samples = cnt.astype(np.int32)
    if seg_here is not None and seg_here.any():
        # the silhouette samples, pixel by pixel (few): position from the interpolated disparity,
        # height from the segment's top disparity along the same ray
        vv, uu = np.nonzero(seg_here)
        vv, uu = vv + v0, uu + u0
        uv = np.stack([uu, vv], axis=1).astype(np.float64)
        rays = transform.rays(uv)  # pixel_to_world's rays, once for both depths
        pos = rays * transform.depth_from_disparity(segment_disparity_px[vv, uu])[:, None] + transform.position_m
        top = rays * transform.depth_from_disparity(segment_top_px[vv, uu])[:, None] + transform.position_m
        sok = np.isfinite(pos[:, 0]) & np.isfinite(top[:, 2])
        scnt, stot = _splat(grid, pos[:, 0], pos[:, 1], top[:, 2], sok)
        # the silhouette wins where it has the majority of (full-resolution) samples
        use = scnt >= np.maximum(cnt * decimate * decimate, 1)
        height[use] = (stot[use] / scnt[use]).astype(np.float32)
        silhouette = use
        measured = measured & ~use
        samples = np.where(use, scnt, cnt).astype(np.int32)
    known = measured | silhouette
    max_cells = int(round(max_fill_radius_m / grid.cell_size_m))
    height, filled = _fill_background(height, measured, known, max_cells)
    return HeightMap(grid, height, measured, silhouette, filled, samples)
