"""The ground truth's kind map from heights: the vehicle-aware rule and today's slope/step rule.

:func:`vehicle_kind_map` is the truth of every family (``terrain.classify_heightmap`` calls it): a cell
is an obstacle when :func:`stereopath.vehicle.traversable` says the UGV centred there cannot stand or
drive at its worst heading (slope, step, roughness, chassis clearance / high-centring, approach and
departure), so the map is a configuration-space map of the UGV's centre: a collision is the centre's
entry into an obstacle cell (``envs.scoring``). :func:`shape_kind_map` is the former rule (slope or
4-neighbour step above the limit), kept as ``Terrain.kind_shape`` to compare perception against both.

In both, traversable patches cut off from the main ground by obstacle cells (a plateau's top, a pit's
floor) belong to that hill or pit. An obstacle cell is a *hill* when the terrain within the UGV's
reach (0.26 m: the chassis' half-diagonal) rises above the ground level more than it sinks below it,
else a *pit* (the ring around a pit whose edge the body cannot clear is pit, around a hill hill).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from stereopath.vehicle import UGV, VehicleCapability, step_map, traversable

GROUND, HILL, PIT = 0, 1, 2
REACH_M = math.hypot(UGV.chassis_length_m / 2, UGV.chassis_width_m / 2)


def _main_ground(obstacle: np.ndarray) -> np.ndarray:
    n_labels, labels = cv2.connectedComponents((~obstacle).astype(np.uint8), connectivity=4)
    if n_labels <= 1:
        return ~obstacle
    sizes = np.bincount(labels[~obstacle].ravel(), minlength=n_labels)
    return labels == int(np.argmax(sizes[1:]) + 1)


def _label(h: np.ndarray, ground: np.ndarray, cell_size_m: float, by_reach: bool) -> np.ndarray:
    level = float(np.median(h[ground])) if np.any(ground) else float(np.median(h))
    kind = np.zeros(h.shape, np.uint8)
    if by_reach:
        r = max(int(round(REACH_M / cell_size_m)), 1)
        disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
        h32 = (h - level).astype(np.float32)
        up, down = cv2.dilate(h32, disc), -cv2.erode(h32, disc)
        hill = up >= down
    else:
        hill = h >= level
    kind[~ground & hill] = HILL
    kind[~ground & ~hill] = PIT
    return kind


def vehicle_kind_map(heights_m: np.ndarray, cell_size_m: float, capability: VehicleCapability | None = None
                     ) -> tuple[np.ndarray, np.ndarray]:
    """(kind, reasons): the vehicle-aware kind map (0 ground, 1 hill, 2 pit) and the rule's reason bits."""
    h = np.asarray(heights_m, dtype=float)
    ok, reasons = traversable(h, cell_size_m, capability)
    return _label(h, _main_ground(~ok), cell_size_m, by_reach=True), reasons


def shape_kind_map(heights_m: np.ndarray, cell_size_m: float, climbable_slope_deg: float,
                   climbable_step_m: float) -> np.ndarray:
    """The former rule: obstacles where the gradient's slope or a 4-neighbour step exceeds the limit."""
    h = np.asarray(heights_m, dtype=float)
    gy, gx = np.gradient(h, cell_size_m)
    slope = np.degrees(np.arctan(np.hypot(gx, gy)))
    obstacle = (slope > climbable_slope_deg) | (step_map(h) > climbable_step_m)
    return _label(h, _main_ground(obstacle), cell_size_m, by_reach=False)
