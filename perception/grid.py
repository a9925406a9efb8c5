"""World-aligned grids (docs/CONVENTIONS.md "Grids").

A grid is indexed ``[row, col]``; ``col`` grows with world x and ``row`` with world y;
``origin_m`` is the world position of the *centre* of cell [0, 0]. World (x, y) -> col =
floor((x - x0) / h + 1/2), row = floor((y - y0) / h + 1/2) (halves go up, as in planning/).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class GridSpec:
    origin_m: tuple[float, float]
    cell_size_m: float
    shape: tuple[int, int]  # (rows, cols)

    @classmethod
    def covering(cls, x_min: float, x_max: float, y_min: float, y_max: float, cell_size_m: float) -> GridSpec:
        """The grid whose cell centres span [x_min, x_max] x [y_min, y_max] (ends included)."""
        cols = int(math.floor((x_max - x_min) / cell_size_m + 1e-9)) + 1
        rows = int(math.floor((y_max - y_min) / cell_size_m + 1e-9)) + 1
        return cls((float(x_min), float(y_min)), float(cell_size_m), (rows, cols))

    @property
    def extent_m(self) -> tuple[float, float, float, float]:
        """(x_min, x_max, y_min, y_max) of the cell edges."""
        h = self.cell_size_m
        x0, y0 = self.origin_m
        rows, cols = self.shape
        return (x0 - h / 2, x0 + (cols - 0.5) * h, y0 - h / 2, y0 + (rows - 0.5) * h)

    def world_to_cell(self, xy_m: np.ndarray) -> np.ndarray:
        """Integer (N, 2) (row, col) of world points (N, 2); may lie outside the grid."""
        xy = np.atleast_2d(np.asarray(xy_m, dtype=np.float64))
        col = np.floor((xy[:, 0] - self.origin_m[0]) / self.cell_size_m + 0.5)
        row = np.floor((xy[:, 1] - self.origin_m[1]) / self.cell_size_m + 0.5)
        return np.stack([row, col], axis=1).astype(np.int64)

    def cell_to_world(self, rc: np.ndarray) -> np.ndarray:
        """World (N, 2) (x, y) of cell centres (N, 2) (row, col)."""
        a = np.atleast_2d(np.asarray(rc, dtype=np.float64))
        return np.stack([self.origin_m[0] + a[:, 1] * self.cell_size_m,
                         self.origin_m[1] + a[:, 0] * self.cell_size_m], axis=1)

    def contains(self, rc: np.ndarray) -> np.ndarray:
        a = np.atleast_2d(np.asarray(rc))
        return (a[:, 0] >= 0) & (a[:, 0] < self.shape[0]) & (a[:, 1] >= 0) & (a[:, 1] < self.shape[1])

    def axes_m(self) -> tuple[np.ndarray, np.ndarray]:
        """(xs (cols,), ys (rows,)): the world x of each column's and y of each row's cell centres."""
        rows, cols = self.shape
        return (self.origin_m[0] + self.cell_size_m * np.arange(cols),
                self.origin_m[1] + self.cell_size_m * np.arange(rows))

    def centres_m(self) -> tuple[np.ndarray, np.ndarray]:
        """(xs, ys) arrays of the grid's shape with the world coordinates of each cell centre."""
        return np.meshgrid(*self.axes_m())

    def disc_mask(self, centre_xy_m: tuple[float, float], radius_m: float) -> np.ndarray:
        """Cells whose centre lies within ``radius_m`` of a world point."""
        xs, ys = self.axes_m()
        return np.hypot(xs[None, :] - centre_xy_m[0], ys[:, None] - centre_xy_m[1]) <= radius_m

    def to_dict(self) -> dict:
        return {"origin_m": list(self.origin_m), "cell_size_m": self.cell_size_m, "shape": list(self.shape)}
