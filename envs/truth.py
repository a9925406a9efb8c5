"""The ground truth from heights: the heading-aware vehicle rule, and the former slope/step rule.

:func:`vehicle_truth` is the truth of every family (``terrain.classify_heightmap`` calls it): per cell
and per heading (16, 22.5 deg apart) :func:`stereopath.vehicle.traversable_by_heading` says whether
the UGV centred there, heading that way, can stand and drive (slope against the measured envelope,
step, roughness, chassis clearance / high-centring, approach and departure). The kind map summarises
it for pictures and heading-free users: GROUND where every heading passes, HILL or PIT where every
heading fails, CONDITIONAL where some do. A collision is the centre's entry into a cell that fails at
the UGV's actual heading (``envs.scoring``). :func:`shape_kind_map` is the former rule (slope or
4-neighbour step above the limit), kept as ``Terrain.kind_shape`` to compare perception against both.

Traversable ground is ground wherever it lies: no connectivity labelling turns a patch cut off by
obstacle cells into hill or pit (feasibility still asks for connectivity, ``envs.terrain``). A failing
cell (at every or at some headings) is on the *hill* side when the terrain within the UGV's reach
(0.26 m: the chassis' half-diagonal) rises above the ground level more than it sinks below it, else
on the *pit* side; the collision it makes is counted under that name.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from stereopath.vehicle import UGV, VehicleCapability, step_map, traversable_by_heading

GROUND, HILL, PIT, CONDITIONAL = 0, 1, 2, 4
REACH_M = math.hypot(UGV.chassis_length_m / 2, UGV.chassis_width_m / 2)


def reachable_ground(kind: np.ndarray) -> np.ndarray:
    """The ground cells of ``kind`` in its largest 4-connected component of ground: the ground a planner
    can reach from the arena's main ground. For evaluation against a grid that, like perception's vehicle
    grid, marks ground cut off by obstacles as obstacle (the truth itself keeps such ground as ground)."""
    return _main_ground(np.asarray(kind) != GROUND)


def _main_ground(obstacle: np.ndarray) -> np.ndarray:
    n_labels, labels = cv2.connectedComponents((~obstacle).astype(np.uint8), connectivity=4)
    if n_labels <= 1:
        return ~obstacle
    sizes = np.bincount(labels[~obstacle].ravel(), minlength=n_labels)
    return labels == int(np.argmax(sizes[1:]) + 1)


def hill_side(h: np.ndarray, ground: np.ndarray, cell_size_m: float) -> np.ndarray:
    """Per cell: does the terrain within the UGV's reach rise above the ground level more than it sinks
    below it? (the ground level: the median height of ``ground``, or of every cell when there is none)."""
    level = float(np.median(h[ground])) if np.any(ground) else float(np.median(h))
    r = max(int(round(REACH_M / cell_size_m)), 1)
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    h32 = (h - level).astype(np.float32)
    return cv2.dilate(h32, disc) >= -cv2.erode(h32, disc)


def _label(h: np.ndarray, ground: np.ndarray, cell_size_m: float, by_reach: bool) -> np.ndarray:
    kind = np.zeros(h.shape, np.uint8)
    if by_reach:
        hill = hill_side(h, ground, cell_size_m)
    else:
        level = float(np.median(h[ground])) if np.any(ground) else float(np.median(h))
        hill = h >= level
    kind[~ground & hill] = HILL
    kind[~ground & ~hill] = PIT
    return kind


@dataclass(frozen=True)
class VehicleTruth:
    """The heading-aware truth of a height grid (see the module doc)."""

    kind: np.ndarray  # (rows, cols) uint8: GROUND, HILL, PIT or CONDITIONAL
    heading_ok: np.ndarray  # (rows, cols) uint32: bit k set where heading k * 2 pi / n_headings passes
    reasons: np.ndarray  # (rows, cols) uint8: the rule's failed checks OR-ed over headings
    hill: np.ndarray  # (rows, cols) bool: a failing cell counts as a hill (else a pit) collision
    n_headings: int


def vehicle_truth(heights_m: np.ndarray, cell_size_m: float, capability: VehicleCapability | None = None
                  ) -> VehicleTruth:
    """The heading-aware truth: per-heading verdicts, their kind map and the hill/pit side of every cell."""
    cap = capability if capability is not None else VehicleCapability()
    h = np.asarray(heights_m, dtype=float)
    ok_bits, reasons = traversable_by_heading(h, cell_size_m, cap)
    all_ok = np.uint32((1 << cap.n_headings) - 1)
    ground = ok_bits == all_ok
    hill = hill_side(h, ground, cell_size_m)
    kind = np.zeros(h.shape, np.uint8)
    kind[(ok_bits == 0) & hill] = HILL
    kind[(ok_bits == 0) & ~hill] = PIT
    kind[(ok_bits != 0) & ~ground] = CONDITIONAL
    return VehicleTruth(kind, ok_bits, reasons, hill, cap.n_headings)


def vehicle_kind_map(heights_m: np.ndarray, cell_size_m: float, capability: VehicleCapability | None = None
                     ) -> tuple[np.ndarray, np.ndarray]:
    """(kind, reasons) of :func:`vehicle_truth`."""
    t = vehicle_truth(heights_m, cell_size_m, capability)
    return t.kind, t.reasons


def shape_kind_map(heights_m: np.ndarray, cell_size_m: float, climbable_slope_deg: float,
                   climbable_step_m: float) -> np.ndarray:
    """The former rule: obstacles where the gradient's slope or a 4-neighbour step exceeds the limit."""
    h = np.asarray(heights_m, dtype=float)
    gy, gx = np.gradient(h, cell_size_m)
    slope = np.degrees(np.arctan(np.hypot(gx, gy)))
    obstacle = (slope > climbable_slope_deg) | (step_map(h) > climbable_step_m)
    return _label(h, _main_ground(obstacle), cell_size_m, by_reach=False)
