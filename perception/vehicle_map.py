"""The vehicle-aware obstacle grid: the UGV's own rule on the perceived heights (a C-space map).

The env's truth (``Terrain.kind``) marks a cell untraversable when the UGV centred there fails
:func:`stereopath.vehicle.traversable` at one of its headings (slope and roll of the wheel plane,
steps under the wheels, roughness, chassis clearance): a configuration-space map of the UGV's
centre. :func:`vehicle_obstacle_map` applies the same rule -- the robot's own spec, not ground
truth -- to the PERCEIVED height map, so the grid has the truth's semantics:

1. unknown cells and the UGV's own body (its top stands 0.16 m above the ground and would be an
   obstacle the UGV "meets" when centred next to itself) are filled from the nearest known cell;
2. the map is denoised: a 3 x 3 median, then a Gaussian of half a matching window (the map's
   noise is correlated over about one window, see :func:`perception.traversability.height_noise`);
3. the rule runs with the capability's slope and step (read from the config, never fixed here)
   and the URDF's clearance, the step and the clearance raised by ``noise_k`` times the map's
   measured noise (a jump or a rise within the noise is no evidence);
4. failing regions smaller than ``min_area_m2`` are noise (a real obstacle's region reaches as far
   as the body does); the geometric grid's obstacles are added (a cliff or a box the smoothing
   rounds off stays an obstacle), and, as in the truth, traversable patches cut off from the main
   ground belong to the obstacle around them.

Measured (``benchmarks/perception_relief.py``, README "Perception on natural relief"): the rule is
far more sensitive than the map is accurate. Its pitch comes from three contacts 0.15 m apart
(axle to caster) and its body check from a 4 cm clearance 0.2 m ahead of the axle, while the
perceived heights carry ~2 cm of error correlated over ~0.2 m; many truth obstacles of the
natural and dem families lie within a degree or a centimetre of a limit (at the chassis' scale:
steps of rough patches, narrow ditches, the nose's approach check at creases). Without the Gaussian the
rule marks the noise (precision 0.10-0.33); with it, this filter run on the TRUE surface (the
benchmark's ``--oracle``) keeps no more of the truth's obstacle cells than on the perceived one (recall
0.68 natural, 0.42 dem): a map this noisy cannot resolve the rule cell by cell.

The grid is a C-space map, reported beside the geometric grid (``SceneModel.obstacles``, which the
planners inflate by the footprint); the agent hands it to the planners grown by a margin as
``PlanProblem.vehicle_map``, whose cells are avoided as they are (not inflated again).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from stereopath.perception.kernels import components_with_stats, label_lookup
from stereopath.vehicle import UGV, VehicleCapability, traversable


def _fill_nearest(height_m: np.ndarray, known: np.ndarray) -> np.ndarray:
    """``height_m`` with every cell not ``known`` set to the nearest known cell's height."""
    h = np.where(known, height_m, np.float32(0.0)).astype(np.float32)
    if known.all() or not known.any():
        return h
    _, lab = cv2.distanceTransformWithLabels((~known).astype(np.uint8), cv2.DIST_L2, 5,
                                             labelType=cv2.DIST_LABEL_PIXEL)
    lut = np.zeros(int(lab.max()) + 1, np.float32)
    flat = lab.ravel()
    kn = known.ravel()
    lut[flat[kn]] = h.ravel()[kn]
    return lut[lab]


def _main_ground(obstacle: np.ndarray) -> np.ndarray:
    """The largest 4-connected component of the free cells (all free cells if there is none)."""
    free = ~obstacle
    n, lab, stats = components_with_stats(free.astype(np.uint8), 4)
    if n <= 2:
        return free
    keep = np.zeros(n, bool)
    keep[1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))] = True
    return label_lookup(keep, lab)


def vehicle_obstacle_map(height_m: np.ndarray, known: np.ndarray, cell_size_m: float, climbable_slope_deg: float,
                         climbable_step_m: float, noise_m: float, smooth_cells: float, noise_k: float,
                         min_area_m2: float, geometric: np.ndarray | None = None,
                         body_mask: np.ndarray | None = None) -> np.ndarray:
    """C-space obstacle grid (bool, True = the UGV centred here cannot stand or drive at some heading).

    ``height_m``: perceived heights [m] (NaN unknown); ``known``: cells with a height; ``noise_m``:
    the map's noise estimate (NaN = none: the limits stay as given); ``smooth_cells``: the Gaussian's
    sigma [cells]; ``geometric``: the geometric obstacle grid, added; ``body_mask``: cells of the
    UGV's own body (treated as unknown). See the module doc.
    """
    h = np.asarray(height_m, dtype=np.float32)
    ok = np.asarray(known, dtype=bool) & np.isfinite(h)
    if body_mask is not None:
        ok &= ~np.asarray(body_mask, dtype=bool)
    if not ok.any():
        return np.ones(h.shape, bool)
    z = _fill_nearest(h, ok)
    z = cv2.medianBlur(z, 3)
    if smooth_cells > 0:
        z = cv2.GaussianBlur(z, (0, 0), float(smooth_cells))
    n = float(noise_m) if math.isfinite(noise_m) else 0.0
    cap = VehicleCapability(climbable_slope_deg=float(climbable_slope_deg),
                            climbable_step_m=min(float(climbable_step_m) + noise_k * n, 0.5),
                            ground_clearance_m=min(UGV.ground_clearance_m + noise_k * n, 0.5))
    passable, _ = traversable(z, float(cell_size_m), cap)
    bad = ~passable
    min_cells = float(min_area_m2) / (cell_size_m * cell_size_m)
    if min_cells > 1 and bad.any():
        nb, lab, stats = components_with_stats(bad.astype(np.uint8), 8)
        keep = np.zeros(nb, bool)
        keep[1:] = stats[1:, cv2.CC_STAT_AREA] >= min_cells
        bad = label_lookup(keep, lab)
    if geometric is not None:
        bad |= np.asarray(geometric, dtype=bool)
    return ~_main_ground(bad)


__all__ = ["vehicle_obstacle_map"]
