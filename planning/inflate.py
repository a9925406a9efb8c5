"""Obstacle inflation by the UGV footprint (morphological dilation with a disk).

Reference: configuration-space obstacles for a disc robot (Lozano-Perez, "Spatial planning: a
configuration space approach", IEEE Trans. Computers, 1983): a disc of radius R collides with
an obstacle iff its centre lies in the obstacle grown by R (the Minkowski sum with the disc).
On a grid this is a dilation with a disk-shaped structuring element.

Rule used here (one rule for all grid planners).  With ``r = radius_m / cell_size_m``, a cell is
blocked when the footprint disc centred on the cell's centre overlaps the interior of an
occupied cell.  The distance from a centre to the square of the cell at offset (di, dj) is

    d(di, dj) = sqrt( max(|di| - 1/2, 0)^2 + max(|dj| - 1/2, 0)^2 )      [cells]

so the structuring element is {(0, 0)} U {(di, dj) : d(di, dj) < r}.  A disk is a staircase of
centred rectangles: with w(a) the half-width of row offset a, the element is the union over the
distinct widths w_k of rectangles (2 D_k + 1) x (2 w_k + 1), D_k = max{a : w(a) >= w_k}.  Each
rectangle dilation is separable and cheap in OpenCV (``inflate_occupancy_rectangles``, kept as
the reference the tests compare with).

Compiled form used by the planners (``inflate_occupancy``, same element, same blocked set).  The
half-widths w(a) do not grow with |a|, so for a cell (i, j) and a column q the nearest occupied
cell of column q, at row distance v, decides: some occupied cell of column q lies in the element
around (i, j) iff v <= A and |q - j| <= w(v).  Hence, with ``reach(i, q) = w(v(i, q))`` (or none
when v > A), (i, j) is blocked iff some column q covers j with the interval [q - reach, q + reach].
v comes from one downward and one upward sweep (a running distance per column); the interval
cover of a row from one left-to-right sweep (blocked iff max_{q <= j} (q + reach) >= j) and one
right-to-left sweep (min_{q >= j} (q - reach) <= j).  Four linear passes, independent of the
radius: about 2 ms on 800 x 800 cells (the rectangle union: about 6 ms at a 23-cell radius).

``outside_occupied=True`` treats everything beyond the grid as occupied, so the footprint does
not leave the mapped area.
"""

from __future__ import annotations

import functools
import math

import cv2
import numpy as np
from numba import njit


def disk_half_widths(radius_cells: float) -> list[int]:
    """Half-width w(a) of the structuring element for row offsets a = 0, 1, ..., A."""
    if not math.isfinite(radius_cells) or radius_cells < 0.0:
        raise ValueError(f"radius_cells must be finite and >= 0, got {radius_cells!r}")
    return list(_disk_half_widths(float(radius_cells)))


@functools.lru_cache(maxsize=64)
def _disk_half_widths(radius_cells: float) -> tuple[int, ...]:
    # memoised: the same footprint is inflated again and again; the loops cost ~0.2 ms at 23 cells
    r2 = radius_cells * radius_cells
    widths: list[int] = []
    a = 0
    while True:
        da = max(a - 0.5, 0.0)
        if a > 0 and da * da >= r2:
            break
        w = 0
        while True:
            dj = max(w + 1 - 0.5, 0.0)
            if da * da + dj * dj < r2:
                w += 1
            else:
                break
        widths.append(w)
        a += 1
    return tuple(widths)


def disk_element(radius_cells: float) -> np.ndarray:
    """The structuring element as a bool array of shape (2A+1, 2W+1), centre at the middle."""
    widths = disk_half_widths(radius_cells)
    a_max = len(widths) - 1
    w_max = widths[0]
    element = np.zeros((2 * a_max + 1, 2 * w_max + 1), dtype=np.bool_)
    for a, w in enumerate(widths):
        element[a_max + a, w_max - w : w_max + w + 1] = True
        element[a_max - a, w_max - w : w_max + w + 1] = True
    return element


def _check_inflation_args(occupied: np.ndarray, radius_m: float, cell_size_m: float) -> np.ndarray:
    occ = np.asarray(occupied)
    if occ.dtype != np.bool_ or occ.ndim != 2:
        raise ValueError(f"occupied must be a 2-D bool array, got dtype {occ.dtype} shape {occ.shape}")
    if not math.isfinite(radius_m) or radius_m < 0.0:
        raise ValueError(f"radius_m must be finite and >= 0, got {radius_m!r}")
    if not math.isfinite(cell_size_m) or cell_size_m <= 0.0:
        raise ValueError(f"cell_size_m must be finite and > 0, got {cell_size_m!r}")
    return occ


@njit(cache=True)
def _dilate_by_staircase(occ, widths, outside_occupied):
    """Blocked cells for the element {(a, b): |a| <= A, |b| <= widths[|a|]} (see the module docstring)."""
    rows, cols = occ.shape
    a_max = widths.shape[0] - 1
    w_max = widths[0]
    none = a_max + 1  # row distance beyond the element: no reach
    # v[i, j]: row distance from (i, j) to the nearest occupied cell of column j, capped at `none`;
    # the rows beyond the grid count as occupied when outside_occupied.
    v = np.empty((rows, cols), np.int32)
    run = np.full(cols, 0 if outside_occupied else none, np.int32)
    for i in range(rows):
        for j in range(cols):
            run[j] = 0 if occ[i, j] else min(run[j] + 1, none)
            v[i, j] = run[j]
    run[:] = 0 if outside_occupied else none
    blocked = np.empty((rows, cols), np.bool_)
    reach = np.empty(cols, np.int32)
    for i in range(rows - 1, -1, -1):
        for j in range(cols):
            run[j] = 0 if occ[i, j] else min(run[j] + 1, none)
            d = min(v[i, j], run[j])
            reach[j] = widths[d] if d <= a_max else -1
        # Interval cover, branch-free: a reach of -1 gives q - 1 / q + 1, which covers no j.
        # Columns beyond the grid have row distance 0 (reach w_max) when outside_occupied.
        right = w_max - 1 if outside_occupied else -1  # max over q <= j of q + reach(q)
        for j in range(cols):
            right = max(right, j + reach[j])
            blocked[i, j] = right >= j
        left = cols - w_max if outside_occupied else cols  # min over q >= j of q - reach(q)
        for j in range(cols - 1, -1, -1):
            left = min(left, j - reach[j])
            blocked[i, j] = blocked[i, j] | (left <= j)
    return blocked


def inflate_occupancy(
    occupied: np.ndarray, radius_m: float, cell_size_m: float, outside_occupied: bool = True
) -> np.ndarray:
    """Blocked cells for a disc footprint of ``radius_m`` on a bool occupancy grid.

    Returns a new C-contiguous bool array of the same shape (compiled sweeps; the same set as
    ``inflate_occupancy_rectangles``).
    """
    occ = _check_inflation_args(occupied, radius_m, cell_size_m)
    widths = disk_half_widths(radius_m / cell_size_m)
    if len(widths) == 1 and widths[0] == 0:
        return np.ascontiguousarray(occ.copy())
    return _dilate_by_staircase(np.ascontiguousarray(occ), np.asarray(widths, dtype=np.int32),
                                bool(outside_occupied))


def inflate_occupancy_rectangles(
    occupied: np.ndarray, radius_m: float, cell_size_m: float, outside_occupied: bool = True
) -> np.ndarray:
    """Reference form of ``inflate_occupancy``: the union of OpenCV rectangle dilations."""
    occ = _check_inflation_args(occupied, radius_m, cell_size_m)
    widths = disk_half_widths(radius_m / cell_size_m)
    a_max, w_max = len(widths) - 1, widths[0]
    if a_max == 0 and w_max == 0:
        return np.ascontiguousarray(occ.copy())
    pad_r, pad_c = a_max + 1, w_max + 1
    src = np.pad(occ, ((pad_r, pad_r), (pad_c, pad_c)), constant_values=bool(outside_occupied))
    src8 = src.view(np.uint8) if src.flags.c_contiguous else np.ascontiguousarray(src).view(np.uint8)
    out = np.zeros_like(src8)
    # Distinct widths, widest first; D_k is the deepest row offset still at least that wide.
    for w in sorted(set(widths), reverse=True):
        depth = max(a for a, wa in enumerate(widths) if wa >= w)
        kernel = np.ones((2 * depth + 1, 2 * w + 1), dtype=np.uint8)
        np.bitwise_or(out, cv2.dilate(src8, kernel), out=out)
    blocked = out[pad_r:-pad_r, pad_c:-pad_c].astype(np.bool_)
    return np.ascontiguousarray(blocked)
