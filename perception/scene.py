"""The scene model: everything perception extracted, in world metres, plus how sure it is.

Grids follow docs/CONVENTIONS.md (row ~ y, col ~ x, ``grid.origin_m`` = centre of cell [0, 0]).
Image quantities are in left-image pixels (u right, v down). The model holds no ground truth.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from stereopath.perception.calibration import PixelWorldTransform
from stereopath.perception.confidence import disparity_confidence
from stereopath.perception.config import PerceptionConfig
from stereopath.perception.epipolar import EpipolarCheck
from stereopath.perception.errors import GoalNotFoundError, InsufficientDisparityError, MarkerNotFoundError
from stereopath.perception.goal import GoalDetection
from stereopath.perception.grid import GridSpec
from stereopath.perception.groundplane import GroundPlane
from stereopath.perception.markers import StartPose
from stereopath.perception.stereo import DisparityRange
from stereopath.perception.traversability import TraversabilityMap


@dataclass(frozen=True)
class SceneFeatures:
    """The paper's features: Canny edges, FAST corners (image, disparity), Hough segments.

    ``candidates_m`` are the way-point candidates the planner takes: the corners that survived the
    elimination by pixel value against the start and goal, in world metres, tagged by
    ``candidate_source`` ("image" / "disparity"). ``segments_m`` are obstacle-edge segments (their
    endpoints merged within half the UGV's width), ``segment_source`` "image" / "disparity".
    """

    edges: np.ndarray  # bool, image shape
    image_corners_px: np.ndarray  # (N, 2) all image corners near edges
    image_corners_kept: np.ndarray  # (N,) bool
    disparity_corners_px: np.ndarray  # (M, 2)
    disparity_corners_kept: np.ndarray  # (M,) bool
    candidates_px: np.ndarray  # (K, 2)
    candidates_m: np.ndarray  # (K, 2)
    candidate_source: tuple[str, ...]
    segments_px: np.ndarray  # (S, 2, 2)
    segments_m: np.ndarray  # (S, 2, 2)
    segment_source: tuple[str, ...]
    segment_endpoints_px: np.ndarray  # (P, 2) merged nodes
    segment_endpoints_m: np.ndarray  # (P, 2)
    reference_values: tuple[float, ...]  # I(p) of the start and goal used by the elimination
    value_tolerance: float  # I(p) levels

    def to_dict(self) -> dict[str, Any]:
        return {
            "image_corners_px": self.image_corners_px.tolist(),
            "image_corners_kept": self.image_corners_kept.tolist(),
            "disparity_corners_px": self.disparity_corners_px.tolist(),
            "disparity_corners_kept": self.disparity_corners_kept.tolist(),
            "candidates_m": self.candidates_m.tolist(), "candidate_source": list(self.candidate_source),
            "segments_px": self.segments_px.tolist(), "segments_m": self.segments_m.tolist(),
            "segment_source": list(self.segment_source),
            "segment_endpoints_px": self.segment_endpoints_px.tolist(),
            "segment_endpoints_m": self.segment_endpoints_m.tolist(),
            "reference_values": list(self.reference_values), "value_tolerance": self.value_tolerance,
            "edge_pixels": int(self.edges.sum()),
        }


@dataclass(frozen=True)
class Reliability:
    """How far to trust the stereo output; ``flags`` name each problem found (empty = reliable).

    Flags: ``low_valid_disparity`` (fewer valid arena pixels than ``min_valid_fraction``),
    ``stereo_failed``, ``high_matching_residual`` (median residual after the sub-pixel step above
    ``max_residual_ratio`` px: noise, blur or a pair that does not match well),
    ``epipolar_misaligned`` / ``epipolar_misaligned_corrected`` (tracked matches off their rows by
    more than ``max_epipolar_error_px``; corrected = the right image was re-aligned),
    ``ground_plane_offset`` / ``ground_plane_offset_corrected`` (the ground lies away from Z = 0:
    baseline, camera height or attitude not as calibrated; corrected = disparities re-levelled onto
    Z = 0), ``ground_plane_tilted``, ``height_noise_above_capability`` (the map's noise hides steps
    the UGV cannot climb), ``camera_height_estimated`` (no camera height in the calibration).
    """

    valid_fraction: float  # arena pixels with a valid disparity
    median_residual_px: float  # matching residual after the sub-pixel step, in pixels of misalignment
    image_noise_grey: float  # estimated std of the image noise
    epipolar: EpipolarCheck | None
    ground_offset_m: float  # fitted ground plane height at the arena centre (flat ground is at 0)
    ground_tilt_deg: float
    height_noise_m: float  # robust std of the smoothed ground heights
    camera_height_source: str  # "calibration" or "estimated"
    flags: tuple[str, ...]

    @property
    def reliable(self) -> bool:
        return not self.flags

    def to_dict(self) -> dict[str, Any]:
        return {"reliable": self.reliable, "flags": list(self.flags), "valid_fraction": self.valid_fraction,
                "median_residual_px": self.median_residual_px, "image_noise_grey": self.image_noise_grey,
                "epipolar": None if self.epipolar is None else self.epipolar.to_dict(),
                "ground_offset_m": self.ground_offset_m, "ground_tilt_deg": self.ground_tilt_deg,
                "height_noise_m": self.height_noise_m, "camera_height_source": self.camera_height_source}


@dataclass(frozen=True)
class SceneModel:
    """Perception's result (see :func:`stereopath.perception.perceive`).

    Height map: ``height_m`` (float32 grid, world Z, NaN unknown) with ``measured`` (textured
    stereo), ``silhouette`` (untextured segments), ``filled`` (holes filled from the background)
    flags; ``valid`` = measured | silhouette. ``obstacles``: the traversability grid (True = not
    traversable, not inflated); ``image_occupancy``: the paper's single-image grid. ``start`` /
    ``goal`` are None when not found, with ``start_error`` / ``goal_error`` saying why.
    ``status`` maps each stage to "ok" or its failure reason; ``stages`` says which stages ran
    and why the others were skipped; ``confidence`` is the disparity's per-pixel confidence;
    ``timings_s`` each stage's time [s] (stages
    on the second thread overlap the others; ``wait_*`` is time this thread spent waiting for it).
    """

    grid: GridSpec
    height_m: np.ndarray
    measured: np.ndarray
    silhouette: np.ndarray
    filled: np.ndarray
    obstacles: np.ndarray
    traversability: TraversabilityMap | None
    image_occupancy: np.ndarray
    features: SceneFeatures
    start: StartPose | None
    start_error: str | None
    goal: GoalDetection | None
    goal_error: str | None
    ground_plane: GroundPlane | None
    transform: PixelWorldTransform
    disparity_px: np.ndarray  # float32 image, NaN invalid (sub-pixel + silhouette disparities)
    depth_m: np.ndarray  # float32 image, optical-axis depth, NaN invalid
    disparity_range: DisparityRange
    reliability: Reliability
    status: dict[str, str]
    timings_s: dict[str, float]
    config: PerceptionConfig = field(repr=False)
    # pixels whose disparity was interpolated across a scanline gap (StereoParams.fill_max_gap_px)
    scanline_filled: np.ndarray | None = field(default=None, repr=False)
    # each stage: "ran: ..." or "skipped: why" (no camera height, no marker, no circle, switched off)
    stages: dict[str, str] = field(default_factory=dict)
    # computes the vehicle-aware grid (see ``vehicle_obstacles``); None = none
    vehicle_grid_fn: Callable[[], np.ndarray | None] | None = field(default=None, repr=False, compare=False)

    # --- convenience ---------------------------------------------------------------------------
    @functools.cached_property
    def confidence(self) -> np.ndarray:
        """Per-pixel confidence of ``disparity_px`` in [0, 1], 0 where it is NaN
        (:func:`stereopath.perception.confidence.disparity_confidence`; computed on first use, so
        perceive() does not pay for it)."""
        return disparity_confidence(self.disparity_px, self.scanline_filled)

    @functools.cached_property
    def vehicle_obstacles(self) -> np.ndarray | None:
        """The vehicle-aware obstacle grid: a C-space map of the UGV's centre, the UGV's own rule
        (:func:`stereopath.vehicle.traversable`) on the perceived heights (perception/vehicle_map.py);
        True = the UGV centred here cannot stand or drive at some heading. Reported beside ``obstacles``
        (what the planners inflate); the agent plans around it (``PlanProblem.vehicle_map``). Computed on
        first use (median 30 ms on this host), so perceive() does not pay for it. None when
        ``MapParams.vehicle_map`` is off or there is no height map."""
        return self.vehicle_grid_fn() if self.vehicle_grid_fn is not None else None

    @property
    def valid(self) -> np.ndarray:
        return self.measured | self.silhouette

    @property
    def stereo_ok(self) -> bool:
        return self.status.get("stereo") == "ok"

    def require_start(self) -> StartPose:
        if self.start is None:
            raise MarkerNotFoundError(self.start_error or "start not detected")
        return self.start

    def require_goal(self) -> GoalDetection:
        if self.goal is None:
            raise GoalNotFoundError(self.goal_error or "goal not detected")
        return self.goal

    def require_stereo(self) -> None:
        if not self.stereo_ok:
            raise InsufficientDisparityError(self.status.get("stereo", "stereo failed"))

    def pixel_to_world(self, uv_px: np.ndarray, z_m: float | None = None) -> np.ndarray:
        """World (N, 3) of left-image pixels on the ground plane (or the horizontal plane Z = z_m)."""
        plane: Any = z_m if z_m is not None else (self.ground_plane.coefficients if self.ground_plane else 0.0)
        return self.transform.pixel_to_plane(np.asarray(uv_px, dtype=float), plane)

    def world_to_pixel(self, xyz_m: np.ndarray) -> np.ndarray:
        return self.transform.world_to_pixel(np.asarray(xyz_m, dtype=float))

    def height_at(self, xy_m: np.ndarray) -> np.ndarray:
        """Perceived surface height [m] of the map cell under each world point (N, 2) (nearest cell);
        where the map has no height (unknown, outside), the ground plane's, else 0."""
        pts = np.asarray(xy_m, dtype=float).reshape(-1, 2)
        g = self.grid
        col = np.rint((pts[:, 0] - g.origin_m[0]) / g.cell_size_m).astype(np.int64)
        row = np.rint((pts[:, 1] - g.origin_m[1]) / g.cell_size_m).astype(np.int64)
        rows, cols = self.height_m.shape
        inside = (row >= 0) & (row < rows) & (col >= 0) & (col < cols) & np.all(np.isfinite(pts), axis=1)
        out = np.full(len(pts), np.nan)
        out[inside] = self.height_m[row[inside], col[inside]]
        bad = ~np.isfinite(out)
        if bad.any():
            out[bad] = self.ground_plane.height_at(pts[bad, 0], pts[bad, 1]) if self.ground_plane is not None else 0.0
        return np.where(np.isfinite(out), out, 0.0)

    def ground_z_at(self, xy_m: np.ndarray, body_radius_m: float = 0.0, ring_m: float = 0.2) -> np.ndarray:
        """Perceived ground height [m] at world points (N, 2): the median measured height of the ring
        between ``body_radius_m`` and ``body_radius_m + ring_m`` around each (a vehicle standing
        there covers its centre; 0 = the disc of radius ``ring_m``), else the ground plane's height
        there, else 0. What the features, the start, the tracking fixes and the overlay stand on."""
        from stereopath.perception.pipeline import ground_height_near

        pts = np.asarray(xy_m, dtype=float).reshape(-1, 2)
        out = np.zeros(len(pts))
        for i, (x, y) in enumerate(pts):
            z = ground_height_near(self.height_m, self.measured, self.grid, (float(x), float(y)), body_radius_m,
                                   ring_m) if np.isfinite(x) and np.isfinite(y) else float("nan")
            if not np.isfinite(z) and self.ground_plane is not None:
                z = float(self.ground_plane.height_at(x, y))
            out[i] = z if np.isfinite(z) else 0.0
        return out

    def to_json_dict(self) -> dict[str, Any]:
        """Everything but the image-sized arrays and grids, JSON-ready (NaN -> None)."""
        def clean(v: Any) -> Any:
            if isinstance(v, float):
                return v if math.isfinite(v) else None
            if isinstance(v, dict):
                return {k: clean(x) for k, x in v.items()}
            if isinstance(v, (list, tuple)):
                return [clean(x) for x in v]
            if isinstance(v, np.generic):
                return clean(v.item())
            return v

        tm = self.traversability
        out = {
            "status": dict(self.status),
            "stages": dict(self.stages),
            "start": None if self.start is None else self.start.to_dict(),
            "start_error": self.start_error,
            "goal": None if self.goal is None else self.goal.to_dict(),
            "goal_error": self.goal_error,
            "grid": self.grid.to_dict(),
            "height_map": {"valid_fraction": float(self.valid.mean()), "measured_fraction": float(self.measured.mean()),
                           "silhouette_fraction": float(self.silhouette.mean()),
                           "filled_fraction": float(self.filled.mean()),
                           "unknown_fraction": float((~np.isfinite(self.height_m)).mean())},
            "traversability": None if tm is None else {
                "obstacle_fraction": float(self.obstacles.mean()), "noise_m": tm.noise_m,
                "step_threshold_m": tm.step_threshold_m, "slope_threshold_deg": tm.slope_threshold_deg},
            "image_occupancy_fraction": float(self.image_occupancy.mean()),
            "ground_plane": None if self.ground_plane is None else self.ground_plane.to_dict(),
            "disparity_range": {"min_disparity": self.disparity_range.min_disparity,
                                "num_disparities": self.disparity_range.num_disparities,
                                "source": self.disparity_range.source},
            "reliability": self.reliability.to_dict(),
            "features": self.features.to_dict(),
            "transform": self.transform.to_dict(),
            "timings_s": dict(self.timings_s),
        }
        return clean(out)
