"""Configuration of perception: one frozen, validated dataclass per stage, joined in PerceptionConfig.

Every threshold that expresses what the UGV can or cannot do is *derived* from :class:`UGVSpec`
(the documented capability: climbable slope and step, footprint, body size, marker geometry), not
typed in as a magic number. The remaining parameters are the detectors' own hyperparameters
(window sizes, Canny/FAST/Hough thresholds), each with its unit in the name.

A value out of range raises ``ValueError`` naming the field and the allowed range.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from types import MappingProxyType
from typing import Any

from stereopath.vehicle import ENVELOPE_NOMINAL_DEG, UGV, VehicleCapability

_SGBM_MODES = ("sgbm", "sgbm_3way", "hh", "hh4")
_ARUCO_DICTS = ("DICT_4X4_50", "DICT_4X4_100", "DICT_4X4_250", "DICT_5X5_50", "DICT_5X5_100",
                "DICT_6X6_50", "DICT_6X6_250", "DICT_7X7_50", "DICT_ARUCO_ORIGINAL")


def _num(name: str, value: Any, lo: float, hi: float, *, lo_open: bool = False, integer: bool = False) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or (integer and not isinstance(value, int)):
        kind = "an integer" if integer else "a number"
        raise ValueError(f"{name}={value!r} must be {kind} in {'(' if lo_open else '['}{lo}, {hi}]")
    ok = (lo < value if lo_open else lo <= value) and value <= hi and math.isfinite(value)
    if not ok:
        raise ValueError(f"{name}={value!r} is out of range; allowed {'(' if lo_open else '['}{lo}, {hi}]")


@dataclass(frozen=True)
class UGVSpec:
    """What the UGV is and can do (the defaults are docs/CONVENTIONS.md "UGV capability")."""

    footprint_radius_m: float = UGV.footprint_radius_m  # the one vehicle spec (stereopath.vehicle.UGV)
    length_m: float = UGV.footprint_length_m
    width_m: float = UGV.footprint_width_m  # across the wheels (0.41 m)
    climbable_slope_deg: float = ENVELOPE_NOMINAL_DEG  # the env's ugv_climbable_slope_deg: scales the envelope
    climbable_step_m: float = VehicleCapability().climbable_step_m
    marker_id: int = 0
    marker_dictionary: str = "DICT_4X4_50"
    marker_side_m: float = 0.27  # black square of the ArUco marker
    marker_height_m: float = 0.162  # marker plane above the ground under the UGV
    marker_margin_m: float = 0.025  # white margin around the black square (0.32 m quad)

    def __post_init__(self) -> None:
        _num("footprint_radius_m", self.footprint_radius_m, 0.05, 3.0)
        _num("length_m", self.length_m, 0.05, 5.0)
        _num("width_m", self.width_m, 0.05, 5.0)
        _num("climbable_slope_deg", self.climbable_slope_deg, 1.0, 60.0)
        _num("climbable_step_m", self.climbable_step_m, 0.001, 1.0)
        _num("marker_id", self.marker_id, 0, 1023, integer=True)
        if self.marker_dictionary not in _ARUCO_DICTS:
            raise ValueError(f"marker_dictionary={self.marker_dictionary!r} is not one of {_ARUCO_DICTS}")
        _num("marker_side_m", self.marker_side_m, 0.01, 5.0)
        _num("marker_height_m", self.marker_height_m, 0.0, 5.0)
        _num("marker_margin_m", self.marker_margin_m, 0.0, 5.0)


@dataclass(frozen=True)
class StereoParams:
    """Disparity estimation (SGBM) and its sub-pixel refinement.

    ``min_disparity``/``num_disparities`` = None: derived from the calibration (ground disparity at
    the camera height) and ``max_relief_m`` (the search covers heights within +-max_relief_m of the
    ground). ``display_span_px`` is the paper's omega: the disparity span mapped onto the 8-bit
    "pixel value" image I(p) that FAST runs on and that the corner elimination compares
    (None = the whole search range).
    """

    block_size_px: int = 3
    p1_per_px: int = 4  # P1 = p1_per_px * block_size^2
    p2_per_px: int = 16  # P2 = p2_per_px * block_size^2
    uniqueness_ratio: int = 15
    disp12_max_diff_px: int = 1  # SGBM's internal left-right consistency check
    mode: str = "sgbm_3way"
    downscale: int = 1  # 2: SGBM at half resolution, the sub-pixel step at full resolution
    min_disparity: int | None = None
    num_disparities: int | None = None
    max_relief_m: float = 1.5
    disparity_margin: float = 0.0  # widen the derived range by this fraction of the ground disparity
    display_span_px: float | None = None
    subpixel: bool = True  # Lucas-Kanade refinement of SGBM's disparities
    subpixel_window_px: tuple[int, int] = (11, 11)  # (width, height)
    subpixel_iterations: int = 1
    subpixel_smoothing_px: int = 9  # horizontal NaN-aware averaging of the refined disparity (1 = off)
    min_texture: float = 4.0  # mean squared x-gradient [grey^2] a window needs (scaled by the noise)
    textureless_segments: bool = True  # silhouette stereo on untextured regions (boxes, discs)
    min_segment_area_px: int = 242  # two sub-pixel windows (11 x 11): smaller regions are bridged by area matching
    flat_band_px: int = 0  # > 0: unmatched untextured regions and a rim this wide are left out (0: kept)
    penalty_per_noise_grey: float = 6.0  # P1 per px at least this x the image noise [grey] (P2 in proportion)
    max_penalty_factor: float = 3.0  # ... and at most this x p1_per_px
    # SGBM's speckle filter: blobs up to this many px ... (0: off). 50, not plain SGBM's 100: on 3x3 blocks a
    # blob of one surface's matches is smaller than on 5x5 (100 x (3/5)^2 = 36 would be the same block area);
    # measured on the real pairs (README 'Real data'): 100 left 4 Spirit pairs 5-10 points short of plain
    # SGBM's coverage, 36 put KITTI's bad-3 above plain's, 50 keeps every pair level
    speckle_window_px: int = 50
    speckle_range_px: int = 2  # ... differing from their surroundings by more than this are removed
    speckle_min_noise_grey: float = 1.0  # ... in images noisier than this (below: quantisation only, no speckles)
    keep_untextured: bool = True  # too little texture for the sub-pixel step: SGBM's value kept, not refined
    fill_max_gap_px: int = 8  # row gaps up to this long between agreeing ends are interpolated (0: off)
    fill_max_diff_px: float = 2.0  # ... when their ends differ by at most this much (as the speckle range: one surface)
    epipolar_check: bool = True  # sparse vertical-offset check between the views
    epipolar_correction: bool = True  # warp the right image to remove a measured vertical offset

    def __post_init__(self) -> None:
        _num("block_size_px", self.block_size_px, 1, 31, integer=True)
        if self.block_size_px % 2 == 0:
            raise ValueError(f"block_size_px={self.block_size_px} must be odd (OpenCV SGBM), allowed 1..31")
        _num("p1_per_px", self.p1_per_px, 0, 1000, integer=True)
        _num("p2_per_px", self.p2_per_px, 0, 4000, integer=True)
        if self.p2_per_px <= self.p1_per_px:
            raise ValueError(f"p2_per_px={self.p2_per_px} must exceed p1_per_px={self.p1_per_px}")
        _num("uniqueness_ratio", self.uniqueness_ratio, 0, 100, integer=True)
        _num("disp12_max_diff_px", self.disp12_max_diff_px, -1, 100, integer=True)
        if self.downscale not in (1, 2):
            raise ValueError(f"downscale={self.downscale!r} must be 1 or 2")
        _num("subpixel_iterations", self.subpixel_iterations, 1, 10, integer=True)
        if self.mode not in _SGBM_MODES:
            raise ValueError(f"mode={self.mode!r} is not one of {_SGBM_MODES}")
        if self.min_disparity is not None:
            _num("min_disparity", self.min_disparity, -4096, 4096, integer=True)
        if self.num_disparities is not None:
            _num("num_disparities", self.num_disparities, 16, 4096, integer=True)
            if self.num_disparities % 16:
                raise ValueError(f"num_disparities={self.num_disparities} must be a multiple of 16")
        _num("max_relief_m", self.max_relief_m, 0.01, 1000.0)
        _num("disparity_margin", self.disparity_margin, 0.0, 1.0)
        if self.display_span_px is not None:
            _num("display_span_px", self.display_span_px, 1.0, 4096.0)
        w = self.subpixel_window_px
        if not (isinstance(w, tuple) and len(w) == 2):
            raise ValueError(f"subpixel_window_px={w!r} must be a (width, height) pair of odd integers 3..63")
        for v in w:
            _num("subpixel_window_px", v, 3, 63, integer=True)
        _num("subpixel_smoothing_px", self.subpixel_smoothing_px, 1, 63, integer=True)
        _num("min_texture", self.min_texture, 0.0, 1e6)
        _num("min_segment_area_px", self.min_segment_area_px, 4, 10**7, integer=True)
        _num("flat_band_px", self.flat_band_px, 0, 100, integer=True)
        _num("penalty_per_noise_grey", self.penalty_per_noise_grey, 0.0, 1000.0)
        _num("max_penalty_factor", self.max_penalty_factor, 1.0, 1000.0)
        _num("speckle_window_px", self.speckle_window_px, 0, 10**6, integer=True)
        _num("speckle_range_px", self.speckle_range_px, 0, 1000, integer=True)
        _num("speckle_min_noise_grey", self.speckle_min_noise_grey, 0.0, 1000.0)
        _num("fill_max_gap_px", self.fill_max_gap_px, 0, 1000, integer=True)
        _num("fill_max_diff_px", self.fill_max_diff_px, 0.0, 100.0)


@dataclass(frozen=True)
class MapParams:
    """Height map and traversability.

    ``noise_k``: a height difference counts as real only above ``noise_k`` times the height map's
    own measured noise (robust sigma of the ground residual) -- or above the climbable step,
    whichever is larger: the capability sets the threshold wherever the sensor can resolve it.
    ``max_fill_radius_m``: holes up to this radius are filled (and flagged); larger ones stay
    unknown. ``unknown_is_obstacle``: unknown cells inside the arena count as obstacles.
    """

    cell_size_m: float = 0.0625
    decimate_px: int = 2  # disparity averaged over k x k pixel blocks before it is put on the grid
    noise_k: float = 3.0
    max_fill_radius_m: float = 0.5
    unknown_is_obstacle: bool = True
    # connected obstacle cores smaller than this are stereo speckle; None = one matching window's
    # footprint on the ground (the smallest thing the stereo resolves)
    min_obstacle_area_m2: float | None = None
    roughness_window_m: float = 0.19  # side of the window of the roughness filter (~3 cells)
    rim_reach_windows: float = 0.5  # an obstacle's edge is extended at most this many matching windows
    elevation_filter: bool = True  # heights far from the ground plane are obstacles (flat worlds)
    relevel_ground: bool = True  # a ground plane away from Z = 0 rescales the disparities onto it
    # without a camera height in the calibration the maps (height map, ground plane, traversability,
    # single-image map, the paper's features) are not built; True builds them from the height estimated
    # from the median disparity (a nadir pair of unknown height)
    from_estimated_height: bool = False
    # the vehicle-aware (C-space) grid, SceneModel.vehicle_obstacles (perception/vehicle_map.py): the UGV's
    # rule on the denoised heights, its step and clearance raised by vehicle_noise_k x the map's noise;
    # failing regions below vehicle_min_area_m2 are noise
    vehicle_map: bool = True
    vehicle_noise_k: float = 1.0
    vehicle_min_area_m2: float = 0.05

    def __post_init__(self) -> None:
        _num("cell_size_m", self.cell_size_m, 0.005, 5.0)
        _num("decimate_px", self.decimate_px, 1, 8, integer=True)
        _num("noise_k", self.noise_k, 0.5, 10.0)
        _num("max_fill_radius_m", self.max_fill_radius_m, 0.0, 100.0)
        if self.min_obstacle_area_m2 is not None:
            _num("min_obstacle_area_m2", self.min_obstacle_area_m2, 0.0, 100.0)
        _num("roughness_window_m", self.roughness_window_m, 0.01, 10.0)
        _num("rim_reach_windows", self.rim_reach_windows, 0.0, 10.0)
        for name in ("unknown_is_obstacle", "elevation_filter", "relevel_ground", "from_estimated_height",
                     "vehicle_map"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name}={getattr(self, name)!r} must be True or False")
        _num("vehicle_noise_k", self.vehicle_noise_k, 0.0, 10.0)
        _num("vehicle_min_area_m2", self.vehicle_min_area_m2, 0.0, 100.0)


@dataclass(frozen=True)
class ImageMapParams:
    """The paper's single-image occupancy grid: strongly coloured pixels of the left image.

    A pixel is occupied when its HSV saturation exceeds ``min_saturation`` and its value exceeds
    ``min_value`` (the ground is an earth tone of low saturation). The start (UGV) and the goal
    are masked out by their detections.
    """

    min_saturation: int = 110
    min_value: int = 60
    min_blob_area_px: int = 20

    def __post_init__(self) -> None:
        _num("min_saturation", self.min_saturation, 0, 255, integer=True)
        _num("min_value", self.min_value, 0, 255, integer=True)
        _num("min_blob_area_px", self.min_blob_area_px, 0, 10**7, integer=True)


@dataclass(frozen=True)
class FeatureParams:
    """Canny, FAST, HoughLinesP and endpoint merging (the paper's Section II-A a-c).

    Segment lengths and the merge radius derive from the UGV's dimensions (see
    :mod:`stereopath.perception.lines`); ``max_segment_length_factor`` is how many UGV lengths a segment may
    span before it is split.
    """

    smoothing_sigma_px: float = 2.0
    canny_low: int = 40
    canny_high: int = 100
    fast_threshold: int = 30
    fast_threshold_disparity: int = 20
    corner_edge_distance_px: int = 2  # image corners are kept only within this distance of a Canny edge
    max_corners: int = 400
    hough_threshold: int = 20
    max_segment_length_factor: float = 5.0
    max_segments: int = 300

    def __post_init__(self) -> None:
        _num("smoothing_sigma_px", self.smoothing_sigma_px, 0.0, 20.0)
        _num("canny_low", self.canny_low, 0, 1000, integer=True)
        _num("canny_high", self.canny_high, 1, 2000, integer=True)
        if self.canny_high < self.canny_low:
            raise ValueError(f"canny_high={self.canny_high} must be >= canny_low={self.canny_low}")
        _num("fast_threshold", self.fast_threshold, 1, 255, integer=True)
        _num("fast_threshold_disparity", self.fast_threshold_disparity, 1, 255, integer=True)
        _num("corner_edge_distance_px", self.corner_edge_distance_px, 0, 100, integer=True)
        _num("max_corners", self.max_corners, 1, 100000, integer=True)
        _num("hough_threshold", self.hough_threshold, 1, 10000, integer=True)
        _num("max_segment_length_factor", self.max_segment_length_factor, 1.0, 1000.0)
        _num("max_segments", self.max_segments, 1, 100000, integer=True)


@dataclass(frozen=True)
class GoalParams:
    """The goal circle: world radius, colour, and the paper's Hough-circle hyperparameters.

    The pixel radius band is ``radius_band`` times the expected pixel radius (0.5..2 at the default
    rig gives the paper's Rmin = 10 px, Rmax = 40 px); ``sensitivity`` is the paper's 0.9 (used as
    HOUGH_GRADIENT_ALT's circle-perfectness threshold). A candidate must match the goal's hue within
    ``hue_tolerance_deg`` and cover the circle with at least ``min_fill`` of goal-coloured pixels.
    """

    radius_m: float = 0.35
    rgb: tuple[int, int, int] = (255, 215, 0)
    height_m: float = 0.0  # disc surface above the ground
    radius_band: tuple[float, float] = (0.5, 2.0)
    sensitivity: float = 0.9
    hue_tolerance_deg: float = 20.0
    min_saturation: int = 100
    min_fill: float = 0.7
    max_radius_error: float = 0.25  # |r_found / r_expected - 1| allowed for the chosen circle

    def __post_init__(self) -> None:
        _num("radius_m", self.radius_m, 0.01, 10.0)
        if not (isinstance(self.rgb, tuple) and len(self.rgb) == 3):
            raise ValueError(f"rgb={self.rgb!r} must be an (R, G, B) tuple of integers 0..255")
        for c in self.rgb:
            _num("rgb", c, 0, 255, integer=True)
        _num("height_m", self.height_m, -10.0, 10.0)
        lo, hi = self.radius_band
        _num("radius_band", lo, 0.05, 1.0)
        _num("radius_band", hi, 1.0, 20.0)
        _num("sensitivity", self.sensitivity, 0.05, 1.0)
        _num("hue_tolerance_deg", self.hue_tolerance_deg, 1.0, 90.0)
        _num("min_saturation", self.min_saturation, 0, 255, integer=True)
        _num("min_fill", self.min_fill, 0.05, 1.0)
        _num("max_radius_error", self.max_radius_error, 0.01, 10.0)


#: the process-wide speed settings of perception/runtime.py, switched on: ``PerceptionConfig(**PROCESS_TUNING)``
#: or ``PerceptionConfig.from_ugv_info(ugv, **PROCESS_TUNING)``. For processes that run perception as
#: their main job (the episode runner's agent, the CLI, the benchmarks); a library call leaves them off.
PROCESS_TUNING: Mapping[str, Any] = MappingProxyType(
    {"retain_freed_memory": True, "opencv_threads": 1, "blas_threads": 1})


@dataclass(frozen=True)
class PerceptionConfig:
    """All of perception's options.

    ``arena_size_m``/``arena_center_m``: the square area the world grids cover (perception never
    reads it from the ground truth). ``arena_size_m=None`` covers the left camera's footprint on the
    ground plane instead (for pairs from outside the env). ``min_valid_fraction``: below this
    fraction of arena pixels with a valid disparity, stereo is reported as failed.
    ``parallel``: the epipolar check, the untextured segments and the monocular stages run on a
    second thread beside SGBM and the sub-pixel step (the results are identical either way).
    ``retain_freed_memory``: on the first call, ask glibc to keep freed memory mapped for the next
    call (process-wide, for the rest of the process). ``opencv_threads`` / ``blas_threads``: OpenCV's
    and the BLAS libraries' thread counts while ``perceive`` runs (restored after; None leaves them
    alone). All three are off by default -- a library does not change its caller's process -- and
    :data:`PROCESS_TUNING` (``PerceptionConfig(**PROCESS_TUNING)``) opts in to all three, as the
    closed-loop agent does. :mod:`stereopath.perception.runtime` says why and what they cost.
    """

    arena_size_m: float | None = 10.0
    arena_center_m: tuple[float, float] = (0.0, 0.0)
    ugv: UGVSpec = field(default_factory=UGVSpec)
    stereo: StereoParams = field(default_factory=StereoParams)
    maps: MapParams = field(default_factory=MapParams)
    image_map: ImageMapParams = field(default_factory=ImageMapParams)
    features: FeatureParams = field(default_factory=FeatureParams)
    goal: GoalParams = field(default_factory=GoalParams)
    min_valid_fraction: float = 0.5
    max_epipolar_error_px: float = 0.5  # median |vertical offset| above which stereo is flagged
    max_residual_ratio: float = 0.6  # photometric residual / texture above which stereo is flagged
    parallel: bool = True  # run the epipolar check, the segments and the monocular stages on a second thread
    # process-wide settings, off by default (opt in with PROCESS_TUNING; perception/runtime.py)
    retain_freed_memory: bool = False  # glibc mallopt on first use: freed memory stays mapped for the next call
    opencv_threads: int | None = None  # OpenCV's threads while perceive runs (None: OpenCV's own setting)
    blas_threads: int | None = None  # the BLAS libraries' threads while perceive runs (None: left alone)

    def __post_init__(self) -> None:
        if self.arena_size_m is not None:
            _num("arena_size_m", self.arena_size_m, 0.1, 10000.0)
        c = self.arena_center_m
        if not (isinstance(c, tuple) and len(c) == 2):
            raise ValueError(f"arena_center_m={c!r} must be an (x, y) pair of finite numbers [m]")
        for v in c:
            _num("arena_center_m", v, -1e6, 1e6)
        for name, typ in (("ugv", UGVSpec), ("stereo", StereoParams), ("maps", MapParams),
                          ("image_map", ImageMapParams), ("features", FeatureParams), ("goal", GoalParams)):
            if not isinstance(getattr(self, name), typ):
                raise ValueError(f"{name} must be a {typ.__name__}, got {type(getattr(self, name)).__name__}")
        _num("min_valid_fraction", self.min_valid_fraction, 0.0, 1.0)
        _num("max_epipolar_error_px", self.max_epipolar_error_px, 0.01, 100.0)
        _num("max_residual_ratio", self.max_residual_ratio, 0.01, 100.0)
        for name in ("parallel", "retain_freed_memory"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name}={getattr(self, name)!r} must be True or False")
        for name in ("opencv_threads", "blas_threads"):
            if getattr(self, name) is not None:
                _num(name, getattr(self, name), 1, 256, integer=True)

    @classmethod
    def from_ugv_info(cls, ugv: Mapping[str, Any], **overrides: Any) -> PerceptionConfig:
        """The config for a UGV's spec sheet as the env hands it out (``info["ugv"]``).

        Reads the documented capability (footprint, size, climbable slope and step), the marker
        (id, side, height) and the scene sizes (arena, goal radius): a spec sheet, not the ground
        truth of a scene. ``overrides`` replace top-level fields.
        """
        spec = UGVSpec(footprint_radius_m=float(ugv["footprint_radius_m"]), length_m=float(ugv["length_m"]),
                       width_m=float(ugv["width_m"]), climbable_slope_deg=float(ugv["climbable_slope_deg"]),
                       climbable_step_m=float(ugv["climbable_step_m"]), marker_id=int(ugv["marker_id"]),
                       marker_side_m=float(ugv["marker_side_m"]), marker_height_m=float(ugv["marker_height_m"]))
        kw: dict[str, Any] = {"arena_size_m": float(ugv["arena_size_m"]), "ugv": spec,
                              "goal": GoalParams(radius_m=float(ugv["goal_radius_m"]))}
        kw.update(overrides)
        return cls(**kw)


def stereo_preset(name: str = "default") -> StereoParams:
    """Named SGBM settings.

    ``"default"``: block 3, P1/P2 = 4/16 per pixel, Lucas-Kanade sub-pixel refinement.
    ``"paper"``: the paper's hyperparameters omega = 50 and window size 10 -- block 11 (OpenCV needs
    an odd block; 10 rounds up), omega = 50 px as the display span of I(p); the search range still
    follows the calibration, because the paper's range started at 0 for its own rig.
    """
    if name == "default":
        return StereoParams()
    if name == "paper":
        return StereoParams(block_size_px=11, display_span_px=50.0)
    raise ValueError(f"stereo preset {name!r} is not one of ('default', 'paper')")


def with_stereo(config: PerceptionConfig, **changes: Any) -> PerceptionConfig:
    """A copy of ``config`` whose stereo parameters have ``changes`` applied."""
    return replace(config, stereo=replace(config.stereo, **changes))
