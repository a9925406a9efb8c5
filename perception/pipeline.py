"""perceive(): from a stereo pair and its calibration to a :class:`~stereopath.perception.scene.SceneModel`.

The stages and their modules (each module cites its algorithm):

1. inputs checked (``ValueError`` naming the problem), calibration parsed
   (:mod:`stereopath.perception.calibration`), the arena's grid and its image window set up;
2. image noise (:mod:`stereopath.perception.noise`) and the epipolar check of the pair, with the right image
   re-aligned when its rows drift (:mod:`stereopath.perception.epipolar`);
3. disparity: SGBM (:mod:`stereopath.perception.stereo`), one Lucas-Kanade sub-pixel step
   (:mod:`stereopath.perception.subpixel`), silhouette disparities of untextured segments
   (:mod:`stereopath.perception.textureless`);
4. height map (:mod:`stereopath.perception.heightmap`), ground plane (:mod:`stereopath.perception.groundplane`),
   traversability (:mod:`stereopath.perception.traversability`);
5. monocular, left image only: the start marker (:mod:`stereopath.perception.markers`), the goal circle
   (:mod:`stereopath.perception.goal`), Canny edges (:mod:`stereopath.perception.edges`), image FAST corners
   (:mod:`stereopath.perception.corners`) and the single-image occupancy mask (:mod:`stereopath.perception.image_map`);
6. disparity corners, the paper's elimination, Hough segments and endpoint merging
   (:mod:`stereopath.perception.corners`, :mod:`stereopath.perception.lines`), world coordinates for all features;
7. the UGV's body and the goal disc cleared from both grids; reliability flags.

With ``config.parallel`` (the default) a second thread takes the epipolar check and the segments
(2, 3), the monocular stages (5), the disparity image's corners and edges and the image's Hough
segments and single-image map (6), while this thread runs SGBM, the sub-pixel step, the height map
and the filters. The sub-pixel step runs in two bands of rows, the second offered to the other
thread; whatever that thread has not started by the time this one needs it runs here instead.
SGBM starts on the right image as given and runs again when the check re-aligns it, so both
orders give the same, bit-identical model (``tests/test_perception_exact.py``).

Without a camera height in the calibration (no ``camera_height_m``, no ``left_pose``: a pair that is
not known to look down on an arena, e.g. Middlebury, KITTI, Mars) the height is estimated from
SGBM's median disparity only to size the marker and goal searches (the marker's first look only),
and the maps are not built -- height map, ground plane, traversability, the single-image map and the
paper's features all stand on the camera's height over the ground (``scene.stages`` says so; the
grids are then unknown, i.e. unsafe). ``MapParams(from_estimated_height=True)`` builds them from the
estimate (a nadir pair of unknown height). The disparity, depth and confidence are the same either way.

Things not found are results (``scene.status``, ``scene.start_error`` ...), never exceptions.
"""

from __future__ import annotations

import functools
import math
import os
import time
from collections.abc import Callable, Mapping
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, replace
from typing import Any

import cv2
import numpy as np

from stereopath.perception import corners as corners_mod
from stereopath.perception import epipolar, lines
from stereopath.perception.calibration import PixelWorldTransform, StereoCalibration
from stereopath.perception.config import PerceptionConfig
from stereopath.perception.edges import canny_edges, smoothed
from stereopath.perception.goal import GoalDetection, find_goal, goal_in_world
from stereopath.perception.grid import GridSpec
from stereopath.perception.groundplane import GroundPlane, fit_ground_plane
from stereopath.perception.heightmap import HeightMap, build_height_map
from stereopath.perception.image_map import GridPixels, grid_pixels, occupancy_grid, saturated_mask
from stereopath.perception.kernels import combine_disparity, fill_scanline_gaps
from stereopath.perception.markers import MarkerDetection, StartPose, check_size, find_start, locate_marker, start_pose
from stereopath.perception.noise import noise_sigma
from stereopath.perception.runtime import blas_threads, opencv_threads, retain_freed_memory
from stereopath.perception.scene import Reliability, SceneFeatures, SceneModel
from stereopath.perception.stereo import (
    DisparityRange,
    arena_roi,
    derive_range,
    penalties,
    sgbm_disparity,
    speckle_window,
)
from stereopath.perception.subpixel import merge_bands, refine_band, refine_disparity, row_bands
from stereopath.perception.textureless import segment_disparity, untrusted_band
from stereopath.perception.traversability import TraversabilityMap, traversability
from stereopath.perception.vehicle_map import vehicle_obstacle_map

_EMPTY2 = np.zeros((0, 2))
_POOL: tuple[int, ThreadPoolExecutor] | None = None
_SUBPIXEL_BANDS = 2  # bands of rows of the sub-pixel step (in either order: the same bands, the same result)


def _collect(future: Future[Any] | None, fn: Any, *args: Any, **kwargs: Any) -> Any:
    """The future's result; or, when the second thread has not started it yet, ``fn(*args)`` run
    here instead of waiting (the tasks are pure functions of their arguments: the same result)."""
    if future is None or future.cancel():
        return fn(*args, **kwargs)
    return future.result()


def _executor() -> ThreadPoolExecutor:
    """perceive()'s second thread: one worker, started once per process (not once per call)."""
    global _POOL
    if _POOL is None or _POOL[0] != os.getpid():
        _POOL = (os.getpid(), ThreadPoolExecutor(max_workers=1, thread_name_prefix="perceive"))
    return _POOL[1]


# --- inputs ---------------------------------------------------------------------------------------
def check_image(name: str, img: Any) -> np.ndarray:
    """A contiguous (H, W, 3) uint8 RGB image, or ValueError naming the problem."""
    if not isinstance(img, np.ndarray):
        raise ValueError(f"{name} image must be a numpy array, got {type(img).__name__}")
    if img.size == 0:
        raise ValueError(f"{name} image is empty (shape {img.shape})")
    if img.dtype != np.uint8:
        raise ValueError(f"{name} image must have dtype uint8, got {img.dtype}")
    if img.ndim == 2:
        img = np.repeat(img[:, :, None], 3, axis=2)
    if img.ndim != 3 or img.shape[2] != 3:
        raise ValueError(f"{name} image must be (H, W, 3) RGB or (H, W) grey, got shape {img.shape}")
    if min(img.shape[:2]) < 32:
        raise ValueError(f"{name} image is too small for stereo matching (shape {img.shape}, need >= 32x32)")
    return np.ascontiguousarray(img)


def _check_pair(left: Any, right: Any, calibration: Mapping[str, Any]) -> tuple[np.ndarray, np.ndarray,
                                                                                  StereoCalibration]:
    lft = check_image("left", left)
    rgt = check_image("right", right)
    if lft.shape != rgt.shape:
        raise ValueError(f"left and right images differ in size: {lft.shape} vs {rgt.shape}")
    cal = StereoCalibration.from_dict(calibration)
    if cal.image_size is not None and tuple(cal.image_size) != (lft.shape[1], lft.shape[0]):
        raise ValueError(f"calibration image_size {cal.image_size} (W, H) does not match the images "
                         f"({lft.shape[1]}, {lft.shape[0]})")
    return lft, rgt, cal


# --- geometry set-up ---------------------------------------------------------------------------------
def _arena_grid(config: PerceptionConfig, transform: PixelWorldTransform, shape: tuple[int, int]) -> GridSpec:
    cell = config.maps.cell_size_m
    if config.arena_size_m is not None:
        half = config.arena_size_m / 2.0
        cx, cy = config.arena_center_m
        return GridSpec.covering(cx - half, cx + half, cy - half, cy + half, cell)
    h, w = shape
    corners = np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]], dtype=float)
    ground = transform.pixel_to_plane(corners, 0.0)
    if not np.all(np.isfinite(ground)):
        raise ValueError("arena_size_m=None needs the whole left image to look at the ground plane (this camera "
                         "sees above the horizon): give the arena's side, arena_size_m / --arena-size")
    x0, x1 = ground[:, 0].min(), ground[:, 0].max()
    y0, y1 = ground[:, 1].min(), ground[:, 1].max()
    return GridSpec.covering(math.ceil(x0 / cell) * cell, math.floor(x1 / cell) * cell,
                             math.ceil(y0 / cell) * cell, math.floor(y1 / cell) * cell, cell)


def _arena_bbox_px(grid: GridSpec, transform: PixelWorldTransform, relief_m: float, shape: tuple[int, int]
                   ) -> tuple[float, float, float, float]:
    x0, x1, y0, y1 = grid.extent_m
    pts = np.array([[x, y, z] for x in (x0, x1) for y in (y0, y1) for z in (-relief_m, relief_m)])
    uv = transform.world_to_pixel(pts)
    h, w = shape
    if not np.all(np.isfinite(uv)):
        return (0.0, 0.0, float(w - 1), float(h - 1))
    return (max(float(uv[:, 0].min()), 0.0), max(float(uv[:, 1].min()), 0.0),
            min(float(uv[:, 0].max()), w - 1.0), min(float(uv[:, 1].max()), h - 1.0))


def _arena_pixel_mask(grid: GridSpec, transform: PixelWorldTransform, shape: tuple[int, int], z: float
                      ) -> np.ndarray:
    x0, x1, y0, y1 = grid.extent_m
    quad = transform.world_to_pixel(np.array([[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]]))
    mask = np.zeros(shape, np.uint8)
    if np.all(np.isfinite(quad)):
        cv2.fillConvexPoly(mask, np.rint(quad).astype(np.int32), 1)
    return mask.astype(bool)


def _disparity_range(config: PerceptionConfig, cal: StereoCalibration, transform: PixelWorldTransform,
                     ground_depth_m: float | None) -> DisparityRange:
    sp = config.stereo
    if sp.min_disparity is not None and sp.num_disparities is not None:
        return DisparityRange(sp.min_disparity, sp.num_disparities, "config")
    if cal.min_disparity is not None and cal.num_disparities is not None:
        return DisparityRange(cal.min_disparity, cal.num_disparities, "calibration")
    if ground_depth_m is None or not (math.isfinite(ground_depth_m) and ground_depth_m > 0):
        # no camera height, or an optical axis that never meets the ground (a camera looking at the
        # horizon): search a wide range (and, without a height, estimate the ground from what is found)
        w = cal.image_size[0] if cal.image_size is not None else 800
        return DisparityRange(0, max(16, int(math.ceil(w / 4 / 16)) * 16), "derived")
    rng = derive_range(transform.fx * transform.baseline_m, ground_depth_m, sp.max_relief_m, sp.disparity_margin,
                       transform.doffs_px)
    if sp.num_disparities is not None:
        return DisparityRange(rng.min_disparity, sp.num_disparities, "derived")
    return rng


# --- the monocular half (runs beside SGBM) -----------------------------------------------------
def _mono_marker(left: np.ndarray, gray: np.ndarray, hsv: np.ndarray, transform: PixelWorldTransform,
                 config: PerceptionConfig, roi4: tuple[int, int, int, int], second_look: bool = True
                 ) -> dict[str, Any]:
    t0 = time.perf_counter()
    u = config.ugv
    marker, why = locate_marker(gray, transform, u.marker_id, u.marker_dictionary, u.marker_side_m,
                                u.marker_height_m, u.marker_margin_m, True, roi4, second_look)
    return {"marker": marker, "marker_reason": why, "t_marker": time.perf_counter() - t0}


def _mono_marker_one_look(left: np.ndarray, gray: np.ndarray, hsv: np.ndarray, transform: PixelWorldTransform,
                          config: PerceptionConfig, roi4: tuple[int, int, int, int]) -> dict[str, Any]:
    """The marker search without its second look: for an estimated camera height, which makes the
    marker's size in pixels a guess (the second look enlarges candidates of that size only)."""
    return _mono_marker(left, gray, hsv, transform, config, roi4, False)


def _mono_goal(left: np.ndarray, gray: np.ndarray, hsv: np.ndarray, transform: PixelWorldTransform,
               config: PerceptionConfig, roi4: tuple[int, int, int, int]) -> dict[str, Any]:
    t0 = time.perf_counter()
    g = config.goal
    goal, why = find_goal(left, transform, g.radius_m, g.rgb, 0.0, g.height_m, g.radius_band, g.sensitivity,
                          g.hue_tolerance_deg, g.min_saturation, g.min_fill, g.max_radius_error, roi4, hsv)
    return {"goal": goal, "goal_reason": why, "t_goal": time.perf_counter() - t0}


def _mono_features(left: np.ndarray, gray: np.ndarray, hsv: np.ndarray, transform: PixelWorldTransform,
                   config: PerceptionConfig, roi4: tuple[int, int, int, int]) -> dict[str, Any]:
    t0 = time.perf_counter()
    f = config.features
    v0, v1, u0, u1 = roi4
    edges = np.zeros(gray.shape, bool)
    smooth = smoothed(np.ascontiguousarray(gray[v0:v1, u0:u1]), f.smoothing_sigma_px)
    edges[v0:v1, u0:u1] = canny_edges(smooth, smoothed(np.ascontiguousarray(hsv[v0:v1, u0:u1, 1]),
                                                       f.smoothing_sigma_px), 0.0, f.canny_low, f.canny_high)
    k = 2 * f.corner_edge_distance_px + 1
    near = cv2.dilate(edges[v0:v1, u0:u1].astype(np.uint8), np.ones((k, k), np.uint8)) > 0
    corners_roi = corners_mod.fast_corners(smooth, f.fast_threshold, f.max_corners, near)
    image_corners = corners_roi + np.array([u0, v0], dtype=np.float64) if len(corners_roi) else corners_roi
    return {"edges": edges, "image_corners": image_corners, "t_features_image": time.perf_counter() - t0}


def _mono_image_map(left: np.ndarray, gray: np.ndarray, hsv: np.ndarray, transform: PixelWorldTransform,
                    config: PerceptionConfig, roi4: tuple[int, int, int, int]) -> dict[str, Any]:
    t0 = time.perf_counter()
    im = config.image_map
    v0, v1, u0, u1 = roi4
    # the window roi4 only (nothing outside it is coloured: the HSV image is zero there)
    sat = saturated_mask(hsv[v0:v1, u0:u1], im.min_saturation, im.min_value, im.min_blob_area_px)
    return {"saturated": sat, "t_image_map": time.perf_counter() - t0}


_MONO_PARTS = (_mono_marker, _mono_goal, _mono_features, _mono_image_map)
#: the parts that need the pixel-to-world transform (the marker's and the goal's expected size in
#: pixels); the others read only the pixels, so with no camera height in the calibration they run
#: while SGBM does, not after the height has been estimated from the disparities
_MONO_SIZED = (_mono_marker, _mono_goal)
#: the same with an estimated camera height (the marker's first look only)
_MONO_SIZED_ESTIMATED = (_mono_marker_one_look, _mono_goal)


def _mono_parts(height_source: str) -> tuple[Any, ...]:
    """The monocular parts, in their fixed order, for a camera height from the calibration or estimated."""
    if height_source == "calibration":
        return _MONO_PARTS
    return (_mono_marker_one_look, *_MONO_PARTS[1:])


def _start_from_marker(marker: MarkerDetection | None, marker_reason: str | None, transform: PixelWorldTransform,
                       u: Any, ground: Any, ground_under: Any = None) -> tuple[StartPose | None, str | None]:
    """The start pose of a detected marker standing on ``ground`` (a height or plane coefficients), then
    (twice) on ``ground_under(x, y)`` [m] at the pose found, while that is finite; checked against the
    marker's known size. (None, reason) when there is no marker or the pose is implausible."""
    if marker is None:
        return None, marker_reason
    try:
        start = start_pose(marker, transform, u.marker_height_m, ground)
        for _ in range(2 if ground_under is not None else 0):
            z_here = ground_under(start.x_m, start.y_m)
            if not math.isfinite(z_here):
                break
            start = start_pose(marker, transform, u.marker_height_m, z_here)
    except ValueError as err:
        return None, str(err)
    bad = check_size(start, u.marker_side_m)
    return (None, bad) if bad else (start, None)


def _seg_band(seg: Any, sp: Any, d_ground: float, roi4: tuple[int, int, int, int]) -> np.ndarray:
    """Pixels of the window ``roi4`` not trusted for area matching: the band around matched
    segments, every pixel of a large flat region (its disparity is its neighbours', e.g. a uniform
    background around the arena), and a rim of flat_band_px around such a region, where the
    region's pixel-quantised outline dominates the matching windows. (Segments lie inside the
    window, so the window is all there is to dilate.)"""
    v0, v1, u0, u1 = roi4
    win = (slice(v0, v1), slice(u0, u1))
    hw = max(sp.subpixel_window_px) // 2
    if sp.flat_band_px <= 0:
        return untrusted_band(seg, d_ground, hw)[win]
    flat_band = cv2.dilate((seg.flat[win] & ~np.isfinite(seg.disparity_px[win])).astype(np.uint8),
                           np.ones((2 * sp.flat_band_px + 1, 2 * sp.flat_band_px + 1), np.uint8)) > 0
    return untrusted_band(seg, d_ground, hw)[win] | flat_band


def _segments(left: np.ndarray, right: np.ndarray, drange: DisparityRange, sp: Any, roi4: tuple[int, int, int, int],
              sigma_n: float, d_ground: float | None = None) -> tuple[Any, float, np.ndarray | None]:
    """Untextured segments (and, with ``d_ground`` known, their untrusted band), and the time taken."""
    t0 = time.perf_counter()
    if not sp.textureless_segments:
        return None, 0.0, None
    tol = max(2.0, 1.5 * sigma_n) if sigma_n > 1.5 else 2.0
    seg = segment_disparity(left, right, float(drange.min_disparity), float(drange.max_disparity), tol,
                            sp.min_segment_area_px, roi4, sigma_n)
    band = _seg_band(seg, sp, d_ground, roi4) if d_ground is not None else None
    return seg, time.perf_counter() - t0, band


@dataclass(frozen=True)
class _SideResult:
    """What the second thread computes from the pair before the maps: the epipolar check (and the
    right image it leaves, corrected or not), then the untextured segments on that right image."""

    epi: epipolar.EpipolarCheck | None
    right: np.ndarray
    gray_r: np.ndarray
    t_epipolar: float
    seg: Any = None
    band: np.ndarray | None = None  # the untrusted pixels of the window roi4
    t_segments: float = 0.0
    sigma_n: float = 0.0  # image noise of the left image's window [grey levels]
    t_prep: float = 0.0  # noise estimate and HSV conversion


def _epipolar_only(left: np.ndarray, right: np.ndarray, gray_l: np.ndarray, gray_r: np.ndarray,
                   drange: DisparityRange, sp: Any, roi4: tuple[int, int, int, int], max_error_px: float
                   ) -> _SideResult:
    t0 = time.perf_counter()
    epi = None
    if sp.epipolar_check:
        d_mid = 0.5 * (drange.min_disparity + drange.max_disparity)
        epi = epipolar.measure(gray_l, gray_r, d_mid, roi4, search_px=0.5 * drange.num_disparities)
        if (sp.epipolar_correction and math.isfinite(epi.median_abs_dv_px)
                and epi.median_abs_dv_px > 0.5 * max_error_px):
            right = epipolar.correct_right(right, epi.model)
            gray_r = cv2.cvtColor(right, cv2.COLOR_RGB2GRAY)
            epi = epipolar.EpipolarCheck(epi.tracks, epi.median_abs_dv_px, epi.model, True)
    return _SideResult(epi, right, gray_r, time.perf_counter() - t0)


def _sgbm_right(side: _SideResult | None, given: np.ndarray, max_error_px: float) -> np.ndarray:
    """The right image SGBM matches: the re-aligned one only when the rows were off by more than
    ``max_error_px`` (the reliability flag's threshold). Below that, SGBM's whole-pixel matching
    over a block does not change with the offset (measured: the same coverage and bad pixels on
    the KITTI pair, 0.32 px off), and a second SGBM run would double perceive's time on such pairs;
    the sub-pixel step and the segments, which do feel it, use the re-aligned image always."""
    if side is None or side.epi is None or not side.epi.corrected:
        return given
    return side.gray_r if side.epi.median_abs_dv_px > max_error_px else given


class _SideTask:
    """The second thread's first task: the image noise, the left image in HSV (for the monocular
    stages, which run after it), the epipolar check, then the segments. The check's result is
    published as soon as it is known (SGBM, on the main thread, needs it before the segments)."""

    def __init__(self) -> None:
        self.epipolar: Future[_SideResult] = Future()
        self.hsv: np.ndarray | None = None

    def __call__(self, left: np.ndarray, right: np.ndarray, gray_l: np.ndarray, gray_r: np.ndarray,
                 drange: DisparityRange, sp: Any, roi4: tuple[int, int, int, int],
                 d_ground: float | None, max_error_px: float, sigma_n: float) -> _SideResult:
        try:
            t0 = time.perf_counter()
            v0, v1, u0, u1 = roi4
            # HSV only where the monocular stages look (their window); zero elsewhere
            hsv = np.zeros(left.shape, np.uint8)
            hsv[v0:v1, u0:u1] = cv2.cvtColor(np.ascontiguousarray(left[v0:v1, u0:u1]), cv2.COLOR_RGB2HSV_FULL)
            self.hsv = hsv
            t_prep = time.perf_counter() - t0
            first = replace(_epipolar_only(left, right, gray_l, gray_r, drange, sp, roi4, max_error_px),
                            sigma_n=sigma_n, t_prep=t_prep)
        except BaseException as err:
            self.epipolar.set_exception(err)
            raise
        self.epipolar.set_result(first)
        seg, t_seg, band = _segments(left, first.right, drange, sp, roi4, sigma_n, d_ground)
        return replace(first, seg=seg, band=band, t_segments=t_seg)


def _submission_order(futures: dict[Any, Future[Any]]) -> Any:
    """Sort key: the position at which a part's future was submitted (the dict's insertion order)."""
    pos = {part: i for i, part in enumerate(futures)}
    return pos.__getitem__


def _after_side(part: Any, side: _SideTask, left: np.ndarray, gray: np.ndarray, transform: PixelWorldTransform,
                config: PerceptionConfig, roi4: tuple[int, int, int, int]) -> dict[str, Any]:
    """A monocular part, run after the side task (it reads the HSV image the side task made)."""
    if side.hsv is None:
        raise RuntimeError("the monocular stages ran before the side task converted the image to HSV")
    return part(left, gray, side.hsv, transform, config, roi4)


def _disparity_features(combined: np.ndarray, roi4: tuple[int, int, int, int], d_lo: float, span: float,
                        interior: np.ndarray, f: Any, focal_baseline: float, doffs_px: float = 0.0
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
    """From the final disparity: I(p) (5x5 median), its validity (5x5 median), FAST corners on it
    inside the arena's interior, its Canny edges there (in the window ``roi4`` only), the depth [m]
    (float32, NaN outside the matched window and where invalid); and the time taken. Corners and
    edges lie in the interior, well inside the window, so the window is all that is searched.
    Depth is Z = f B / (d + doffs) (``doffs``: the principal points' offset, Middlebury's; NaN where
    d + doffs <= 0)."""
    t0 = time.perf_counter()
    v0, v1, u0, u1 = roi4
    shape = combined.shape
    win = (slice(v0, v1), slice(u0, u1))
    dvalid = np.isfinite(combined[win])
    dsmooth_w = cv2.medianBlur(corners_mod.disparity_image(combined[win], d_lo, span), 5)
    dsmooth = np.zeros(shape, np.uint8)
    dsmooth[win] = dsmooth_w
    inside = interior[win]
    disp_corners = corners_mod.fast_corners(dsmooth_w, f.fast_threshold_disparity, f.max_corners, inside & dvalid)
    if len(disp_corners):
        disp_corners = disp_corners + np.array([u0, v0], dtype=np.float64)
    dvalid_s = np.zeros(shape, bool)
    dvalid_s[win] = cv2.medianBlur(dvalid.astype(np.uint8) * 255, 5) > 0
    disp_edges_w = canny_edges(dsmooth_w, None, 0.0, f.canny_low, f.canny_high) & inside
    depth = _depth_image(combined, roi4, focal_baseline, doffs_px)
    return dsmooth, dvalid_s, disp_corners, disp_edges_w, depth, time.perf_counter() - t0


def _stereo_flags(valid_fraction: float, med_res: float, epi: Any, cfg: PerceptionConfig) -> list[str]:
    """The reliability flags of the stereo match itself: too few valid disparities, a high matching
    residual, a vertical epipolar misalignment (corrected or not)."""
    flags: list[str] = []
    if valid_fraction < cfg.min_valid_fraction:
        flags.append("low_valid_disparity")
    if math.isfinite(med_res) and med_res > cfg.max_residual_ratio:
        flags.append("high_matching_residual")
    if epi is not None and math.isfinite(epi.median_abs_dv_px) and epi.median_abs_dv_px > cfg.max_epipolar_error_px:
        flags.append("epipolar_misaligned" + ("_corrected" if epi.corrected else ""))
    return flags


def _depth_image(combined: np.ndarray, roi4: tuple[int, int, int, int], focal_baseline: float, doffs_px: float
                 ) -> np.ndarray:
    """Depth [m] Z = f B / (d + doffs), float32, NaN outside the window ``roi4`` and where d + doffs <= 0."""
    v0, v1, u0, u1 = roi4
    win = (slice(v0, v1), slice(u0, u1))
    depth = np.full(combined.shape, np.nan, np.float32)
    d_w = combined[win] + np.float32(doffs_px)
    with np.errstate(divide="ignore", invalid="ignore"):
        depth[win] = np.where(d_w > 0, np.float32(focal_baseline) / d_w, np.float32(np.nan))
    return depth


def _image_side(saturated: np.ndarray, edges: np.ndarray, goal_px: np.ndarray, ugv_px: np.ndarray,
                not_here: np.ndarray, roi4: tuple[int, int, int, int], hough: tuple[Any, ...],
                transform: PixelWorldTransform, grid: GridSpec, pixels: GridPixels | None
                ) -> tuple[np.ndarray, np.ndarray, float, float]:
    """The Hough segments of the image's edges and the single-image occupancy grid (and their times);
    ``saturated`` is the window ``roi4`` of the saturated-pixel mask."""
    t0 = time.perf_counter()
    v0, v1, u0, u1 = roi4
    allowed = ~not_here[v0:v1, u0:u1]
    seg_img = lines.hough_segments(edges[v0:v1, u0:u1] & allowed, *hough) + np.array([u0, v0], dtype=np.float64)
    t1 = time.perf_counter()
    image_occ = occupancy_grid(saturated & ~goal_px[v0:v1, u0:u1] & ~ugv_px[v0:v1, u0:u1], transform, grid, 0.0,
                               (u0, v0), pixels)
    return seg_img, image_occ, t1 - t0, time.perf_counter() - t1


def _traversability_map(hm: HeightMap, plane: GroundPlane | None, xs: np.ndarray, ys: np.ndarray, grid: GridSpec,
                        cfg: PerceptionConfig, ground_px_m: float, rim_reach_m: float
                        ) -> tuple[TraversabilityMap | None, float]:
    """The traversability filters on the height map relative to the ground plane (None without a
    plane), and the time taken."""
    t0 = time.perf_counter()
    if plane is None:
        return None, 0.0
    sp, u = cfg.stereo, cfg.ugv
    rel = hm.height_m - plane.height_at(xs, ys).astype(np.float32)
    inliers = hm.measured & (np.abs(rel) < 4.685 * max(plane.sigma_m, 1e-4))
    min_area = cfg.maps.min_obstacle_area_m2
    if min_area is None:
        win_m = sp.subpixel_window_px[0] * ground_px_m
        min_area = win_m * win_m
    tmap = traversability(rel, hm.known, inliers, hm.measured, grid.cell_size_m, u.climbable_slope_deg,
                          u.climbable_step_m, cfg.maps.noise_k, cfg.maps.roughness_window_m,
                          min_area, cfg.maps.unknown_is_obstacle, rim_reach_m, cfg.maps.elevation_filter,
                          noise_lag_cells=max(1, int(math.ceil(sp.subpixel_window_px[0] * ground_px_m
                                                               / grid.cell_size_m))),
                          footprint_radius_m=u.footprint_radius_m, filled=hm.filled)
    return tmap, time.perf_counter() - t0


def _smooth_cells(cfg: PerceptionConfig, ground_px_m: float, grid: GridSpec) -> float:
    """The vehicle grid's denoising Gaussian [cells]: half a matching window on the ground (the map's
    noise is correlated over about one window)."""
    return 0.5 * cfg.stereo.subpixel_window_px[0] * ground_px_m / grid.cell_size_m


def vehicle_smooth_cells(scene: SceneModel) -> float:
    """:func:`_smooth_cells` of a perceived scene (its ground scale at the ground plane's level)."""
    plane = scene.ground_plane.coefficients[0] if scene.ground_plane is not None else 0.0
    return _smooth_cells(scene.config, scene.transform.ground_scale_m_per_px(plane), scene.grid)


def _vehicle_grid(hm: HeightMap, tmap: TraversabilityMap | None, obstacles: np.ndarray, start: StartPose | None,
                  goal: GoalDetection | None, grid: GridSpec, cfg: PerceptionConfig, ground_px_m: float,
                  clear_r_m: float, rim_reach_m: float) -> np.ndarray | None:
    """The vehicle-aware (C-space) grid (perception/vehicle_map.py); None when off or without a
    traversability map. The UGV's body is left out of the heights, and its disc and the goal's are
    cleared as in the geometric grid."""
    if tmap is None or not cfg.maps.vehicle_map:
        return None
    u = cfg.ugv
    body = grid.disc_mask((start.x_m, start.y_m), u.footprint_radius_m) if start is not None else None
    out = vehicle_obstacle_map(hm.height_m, hm.known, grid.cell_size_m, u.climbable_slope_deg, u.climbable_step_m,
                               tmap.noise_m, _smooth_cells(cfg, ground_px_m, grid), cfg.maps.vehicle_noise_k,
                               cfg.maps.vehicle_min_area_m2, geometric=obstacles, body_mask=body)
    if start is not None:
        out &= ~grid.disc_mask((start.x_m, start.y_m), clear_r_m)
    if goal is not None:
        out &= ~grid.disc_mask((goal.x_m, goal.y_m), goal.radius_m + rim_reach_m)
    return out


def _ugv_disc_px(pose: StartPose | None, transform: PixelWorldTransform, radius_m: float, shape: tuple[int, int]
                 ) -> np.ndarray:
    mask = np.zeros(shape, np.uint8)
    if pose is not None:
        r_px = radius_m * transform.fx / max(float(transform.depth_of_world(
            np.array([[pose.x_m, pose.y_m, pose.ground_z_m]]))[0]), 1e-6)
        cv2.circle(mask, (int(round(pose.centre_px[0])), int(round(pose.centre_px[1]))),
                   int(math.ceil(r_px)), 1, -1)
    return mask.astype(bool)


def _goal_disc_px(goal: GoalDetection | None, shape: tuple[int, int], scale: float) -> np.ndarray:
    mask = np.zeros(shape, np.uint8)
    if goal is not None:
        cv2.circle(mask, (int(round(goal.centre_px[0])), int(round(goal.centre_px[1]))),
                   int(math.ceil(goal.radius_px * scale)), 1, -1)
    return mask.astype(bool)


def _to_world_px(pts_px: np.ndarray, disparity: np.ndarray, transform: PixelWorldTransform,
                 plane: tuple[float, float, float]) -> np.ndarray:
    """World xy of pixels: by the (5x5 median-filtered) disparity where valid, else on the ground plane."""
    if len(pts_px) == 0:
        return _EMPTY2.copy()
    h, w = disparity.shape
    iu = np.clip(np.rint(pts_px[:, 0]).astype(int), 0, w - 1)
    iv = np.clip(np.rint(pts_px[:, 1]).astype(int), 0, h - 1)
    d = disparity[iv, iu].astype(np.float64)
    out = transform.pixel_to_plane(pts_px, plane)[:, :2]
    ok = np.isfinite(d) & (d > 0)
    if ok.any():
        out[ok] = transform.pixel_to_world(pts_px[ok], transform.depth_from_disparity(d[ok]))[:, :2]
    return out


def _relevel_scale(transform: PixelWorldTransform, plane: GroundPlane, shape: tuple[int, int],
                   roi: tuple[int, int, int, int], step: int = 16) -> np.ndarray:
    """Per-pixel factor d(Z=0) / d(fitted plane) along each ray (smooth: computed on a coarse grid)."""
    v0, v1, u0, u1 = roi
    us = np.arange(u0, u1 + step, step, dtype=np.float64)
    vs = np.arange(v0, v1 + step, step, dtype=np.float64)
    gu, gv = np.meshgrid(us, vs)
    uv = np.stack([gu.ravel(), gv.ravel()], axis=1)
    z_ground = transform.depth_of_world(transform.pixel_to_plane(uv, 0.0))
    z_plane = transform.depth_of_world(transform.pixel_to_plane(uv, plane.coefficients))
    ratio = (z_plane / z_ground).reshape(gu.shape)  # d0 / dp = zp / z0
    ratio = np.where(np.isfinite(ratio), ratio, 1.0).astype(np.float32)
    full = np.ones(shape, np.float32)
    full[v0:v1, u0:u1] = cv2.resize(ratio, (len(us) * step, len(vs) * step),
                                    interpolation=cv2.INTER_LINEAR)[: v1 - v0, : u1 - u0]
    return full


def ground_height_near(height_m: np.ndarray, measured: np.ndarray, grid: GridSpec, xy_m: tuple[float, float],
                       body_radius_m: float, ring_m: float = 0.2) -> float:
    """The ground's height [m] under a vehicle at ``xy_m``: the median measured height of the ring
    between ``body_radius_m`` and ``body_radius_m + ring_m`` around it (the body itself stands
    above the ground in the map; on a slope the ring's median is the height at its centre). NaN
    when fewer than 5 ring cells are measured."""
    outer = grid.disc_mask(xy_m, body_radius_m + ring_m)
    ring = outer & ~grid.disc_mask(xy_m, body_radius_m) & measured & np.isfinite(height_m)
    if int(ring.sum()) < 5:
        return float("nan")
    return float(np.median(height_m[ring]))


def _marker_stereo_height(marker: MarkerDetection, disparity: np.ndarray, transform: PixelWorldTransform) -> float:
    """Height [m] of the marker's centre by stereo: the median disparity inside the marker's quad
    (shrunk to 80 % about its centre), triangulated along the centre's ray; NaN without disparities."""
    c = marker.corners_px
    ctr = c.mean(axis=0)
    quad = np.rint(ctr + 0.8 * (c - ctr)).astype(np.int32)
    x0, y0 = np.maximum(quad.min(axis=0), 0)
    x1, y1 = np.minimum(quad.max(axis=0) + 1, [disparity.shape[1], disparity.shape[0]])
    if x1 <= x0 or y1 <= y0:
        return float("nan")
    mask = np.zeros((y1 - y0, x1 - x0), np.uint8)
    cv2.fillConvexPoly(mask, quad - np.array([x0, y0], dtype=np.int32), 1)
    d = disparity[y0:y1, x0:x1][mask.astype(bool)]
    d = d[np.isfinite(d) & (d > 0)]
    if d.size < 5:
        return float("nan")
    z = transform.depth_from_disparity(np.array([float(np.median(d))]))
    return float(transform.pixel_to_world(ctr[None], z)[0, 2])


def _ground_slope_near(marker: MarkerDetection, transform: PixelWorldTransform, plane: GroundPlane, hm: HeightMap,
                       grid: GridSpec, body_radius_m: float, ring_m: float = 0.3) -> tuple[float, float]:
    """(dZ/dx, dZ/dy) of the plane fitted to the measured heights in a ring around the marker's
    UGV (its place from the marker on the ground plane); (0, 0) with fewer than 10 ring cells."""
    xy = transform.pixel_to_plane(marker.corners_px.mean(axis=0)[None], plane.coefficients)[0, :2]
    if not np.all(np.isfinite(xy)):
        return (0.0, 0.0)
    ring = grid.disc_mask((float(xy[0]), float(xy[1])), body_radius_m + ring_m) \
        & ~grid.disc_mask((float(xy[0]), float(xy[1])), body_radius_m) & hm.measured & np.isfinite(hm.height_m)
    if int(ring.sum()) < 10:
        return (0.0, 0.0)
    xs, ys = grid.centres_m()
    fit = fit_ground_plane(xs[ring], ys[ring], hm.height_m[ring])
    return (0.0, 0.0) if fit is None else (fit.b, fit.c)


#: the marker's side measured in the image varies by about this much [px] between scenes (its
#: height from size alone scatters by 3.3 cm at 12 m, ~16 px per side: 12 seeds of StereoPath-v0)
MARKER_SIDE_PRECISION_PX = 0.05


def _baseline_scale(plane: GroundPlane, get_marker: Callable[[], MarkerDetection | None], disparity: np.ndarray,
                    transform: PixelWorldTransform, cfg: PerceptionConfig, cam_h: float, hm: HeightMap,
                    grid: GridSpec) -> float | None:
    """The factor k on every disparity that undoes a baseline (scale) error, or None when there is none.

    A wrong baseline scales every depth about the camera centre: a plane stays a plane of the same
    orientation, so a tilted ground plane is never taken for one (a ramp is a ramp). An offset is
    ambiguous on its own -- ground higher than Z = 0 (relief) looks the same as a longer baseline --
    and the marker tells the two apart: its height from its known size in the image does not depend
    on the baseline (:func:`~stereopath.perception.markers.marker_plane_height`), its height by
    stereo does. When they differ by more than 3 times the size's precision (and the climbable
    step) -- the size read in the plane of the ground's inclination around the UGV, which a scale
    does not change -- and the ground plane's own offset says the same scale (within that
    tolerance: the ground is the flat Z = 0 seen through a wrong baseline), the plane's (more
    precise) factor is used. When they disagree nothing is rescaled: relief under a marker tilted
    off its ring's plane (seen on DEM windows) is likelier than a scale error; a baseline error
    over relief then stays uncorrected (a known limit).
    Without a marker the offset of the ground plane beyond max(step, 3 sigma) is taken as the scale
    error (the flat-world assumption of docs/CONVENTIONS.md).
    """
    from stereopath.perception.markers import marker_plane_height

    u = cfg.ugv
    z_plane = float(plane.height_at(*cfg.arena_center_m))
    depth_c = cam_h - z_plane
    if depth_c <= 0:
        return None
    k_plane = depth_c / cam_h  # the plane's depth at the centre over Z = 0's: d(Z=0) / d(plane)
    if abs(z_plane) <= max(u.climbable_step_m, 3.0 * plane.sigma_m):
        return None  # the ground plane lies at Z = 0: nothing to rescale (nor a marker to wait for)
    marker = get_marker()
    if marker is not None:
        z_size = marker_plane_height(marker, transform, u.marker_side_m,
                                     _ground_slope_near(marker, transform, plane, hm, grid, u.footprint_radius_m))
        z_st = _marker_stereo_height(marker, disparity, transform)
        if math.isfinite(z_size) and math.isfinite(z_st) and cam_h - z_size > 0:
            world = transform.pixel_to_plane(marker.corners_px, z_size)
            side_px = float(np.linalg.norm(np.roll(marker.corners_px, -1, axis=0) - marker.corners_px, axis=1).mean())
            depth_m = float(np.median(transform.depth_of_world(world)))
            tol = max(u.climbable_step_m, 3.0 * MARKER_SIDE_PRECISION_PX / max(side_px, 1e-6) * depth_m)
            if abs(z_st - z_size) <= tol:
                return None
            k_marker = (cam_h - z_st) / (cam_h - z_size)
            # the ground plane at Z = 0 under this scale would read z_plane; does it agree?
            if abs(cam_h * (1.0 - k_marker) - z_plane) <= tol:
                return k_plane
            return None  # the two disagree: relief (and a marker tilted off its ring's plane), not a scale
    return k_plane


# --- perceive ---------------------------------------------------------------------------------------
def perceive(left: np.ndarray, right: np.ndarray, calibration: Mapping[str, Any],
             config: PerceptionConfig | None = None) -> SceneModel:
    """Perceive a scene from a rectified stereo pair (RGB uint8, same size) and its calibration.

    Raises ``ValueError`` for bad inputs; everything perception could not find is reported in the
    returned model (``status``, ``start_error``, ``goal_error``, ``reliability.flags``).
    """
    cfg = config if config is not None else PerceptionConfig()
    if not isinstance(cfg, PerceptionConfig):
        raise ValueError(f"config must be a PerceptionConfig, got {type(cfg).__name__}")
    if cfg.retain_freed_memory:
        retain_freed_memory()
    with opencv_threads(cfg.opencv_threads), blas_threads(cfg.blas_threads):
        return _perceive(left, right, calibration, cfg)


def _perceive(left: np.ndarray, right: np.ndarray, calibration: Mapping[str, Any], cfg: PerceptionConfig
              ) -> SceneModel:
    timings: dict[str, float] = {}
    status: dict[str, str] = {}
    t_all = time.perf_counter()

    def tick(name: str, t0: float) -> float:
        now = time.perf_counter()
        timings[name] = timings.get(name, 0.0) + (now - t0)
        return now

    t = time.perf_counter()
    left, right, cal = _check_pair(left, right, calibration)
    shape = left.shape[:2]
    gray_l = cv2.cvtColor(left, cv2.COLOR_RGB2GRAY)
    gray_r = cv2.cvtColor(right, cv2.COLOR_RGB2GRAY)
    height_source = "calibration"
    cam_h = cal.camera_height_m
    if cam_h is None and cal.left_pose is not None:
        cam_h = float(cal.left_pose[2, 3])
    if cam_h is None:
        height_source = "estimated"
    transform = PixelWorldTransform.from_calibration(cal, cam_h if cam_h is not None else 1.0)
    sp = cfg.stereo
    if cam_h is not None:
        ground_depth = float(transform.depth_of_world(transform.pixel_to_plane(
            np.array([[transform.cx, transform.cy]]), 0.0))[0])
        drange = _disparity_range(cfg, cal, transform, ground_depth)
    else:
        drange = _disparity_range(cfg, cal, transform, None)
    t = tick("setup", t)

    # the arena's window in the image (all of it when the camera height is unknown)
    if cam_h is not None:
        grid = _arena_grid(cfg, transform, shape)
        # the arena's outline lies on the ground: its image at Z = 0 plus the matching windows
        bbox = _arena_bbox_px(grid, transform, 0.0, shape)
    else:
        grid = None
        bbox = None
    pad = max(sp.subpixel_window_px) + sp.block_size_px
    roi5 = arena_roi(bbox, shape, drange, pad)
    roi4 = (roi5[0], roi5[1], roi5[3], roi5[4])
    v0, v1, u0, u1 = roi4
    t = tick("setup", t)

    # the epipolar check, the untextured segments and (with a known camera height) the monocular
    # stages run on a second thread while SGBM and the sub-pixel step run here (OpenCV, numba and
    # numpy release the GIL). SGBM starts on the right image as given: if the check then finds the
    # rows misaligned and corrects the right image, SGBM runs again on the corrected one, so the
    # result is the one of the sequential order (check, correct, match) either way.
    pool = _executor() if cfg.parallel else None
    d_ground_known = float(transform.disparity_from_depth(max(cam_h, 1e-6))) if cam_h is not None else None
    # the image noise first: SGBM's penalties follow it
    sigma_n = noise_sigma(gray_l[v0:v1, u0:u1])
    t = tick("noise", t)
    side_args = (left, right, gray_l, gray_r, drange, sp, roi4, d_ground_known, cfg.max_epipolar_error_px, sigma_n)
    side_task = _SideTask()
    side_future = pool.submit(side_task, *side_args) if pool is not None else None
    # (without a camera height only the parts that do not need the transform: the others wait for the estimate)
    # without a camera height the maps are not built (unless configured): only the marker and goal
    # searches of the monocular parts run (see _scene_without_maps)
    maps = cam_h is not None or cfg.maps.from_estimated_height
    mono_futures = {part: pool.submit(_after_side, part, side_task, left, gray_l, transform, cfg, roi4)
                    for part in _MONO_PARTS if cam_h is not None or (maps and part not in _MONO_SIZED)} \
        if pool is not None else None
    # where the grid's cells fall in the image (for the single-image map), once the second thread is free
    pixels_future = pool.submit(grid_pixels, transform, grid, 0.0) if (pool is not None and grid is not None) \
        else None
    t = tick("setup", t)

    side: _SideResult | None = None
    if side_future is None:
        side = side_task(*side_args)
        t = time.perf_counter()  # its parts are timed as "epipolar" and "segments"

    # disparity ----------------------------------------------------------------------------------------
    # (in parallel, speculatively on the right image as given)
    raw = sgbm_disparity(gray_l, _sgbm_right(side, gray_r, cfg.max_epipolar_error_px), drange, sp, roi5, sigma_n)
    t = tick("sgbm", t)
    if side_future is not None:
        # waited for in order, never run here instead: the monocular parts queued behind it read
        # the HSV image it makes first
        first = side_task.epipolar.result()
        t = tick("wait_epipolar", t)
        if _sgbm_right(first, gray_r, cfg.max_epipolar_error_px) is not gray_r:
            # the check found the rows misaligned by more than SGBM tolerates: match again
            raw = sgbm_disparity(gray_l, first.gray_r, drange, sp, roi5, sigma_n)
            t = tick("sgbm", t)
        right, gray_r, sigma_n = first.right, first.gray_r, first.sigma_n
    else:
        assert side is not None
        right, gray_r, sigma_n = side.right, side.gray_r, side.sigma_n
    if cam_h is None:
        # the camera height from SGBM's median disparity (before the sub-pixel step, so that the marker
        # and goal searches, sized by it, run on the second thread while this one refines)
        vals = raw[np.isfinite(raw) & (raw > 0)]  # zero disparity: infinitely far, no height
        if vals.size < 100:
            cam_h = 1.0
        else:
            cam_h = float(transform.depth_from_disparity(np.median(vals)))
        transform = PixelWorldTransform.from_calibration(cal, cam_h)
        grid = _arena_grid(cfg, transform, shape)
        if pool is not None:  # the monocular stages, now that the transform is known: on the second thread
            assert mono_futures is not None
            mono_futures.update({part: pool.submit(_after_side, part, side_task, left, gray_l, transform, cfg, roi4)
                                 for part in _MONO_SIZED_ESTIMATED})
        t = tick("setup", t)
    min_texture = sp.min_texture + 0.5 * sigma_n * sigma_n
    if sp.subpixel:
        # in two bands of rows: the second goes to the second thread, and comes back here if that
        # thread is still busy when the first is done (the same bands either way)
        sub_args = (gray_l, gray_r, raw, sp.subpixel_window_px, min_texture, sp.subpixel_smoothing_px)
        sub_kw = {"max_step_px": 1.0 if sp.downscale == 1 else 1.5, "iterations": sp.subpixel_iterations,
                  "keep_untextured": sp.keep_untextured}
        if pool is not None:
            first, *rest = row_bands(roi4, _SUBPIXEL_BANDS)
            later = [pool.submit(refine_band, *sub_args, band, **sub_kw) for band in rest]
            parts = [refine_band(*sub_args, first, **sub_kw)]
            parts += [_collect(fut, refine_band, *sub_args, band, **sub_kw)
                      for fut, band in zip(later, rest, strict=True)]
            ref = merge_bands(raw, parts)
        else:
            ref = refine_disparity(*sub_args, roi4, bands=_SUBPIXEL_BANDS, **sub_kw)
        disp, med_res = ref.disparity_px, ref.median_residual_px
    else:
        disp, med_res = raw, float("nan")
    t = tick("subpixel", t)
    filled_px = np.zeros(shape, bool)
    if sp.fill_max_gap_px > 0:
        if disp is raw:
            disp = raw.copy()
        fill_scanline_gaps(disp, sp.fill_max_gap_px, sp.fill_max_diff_px, filled_px)
    t = tick("fill", t)
    if side is None:
        assert side_future is not None
        side = side_future.result()
    epi = side.epi
    timings["epipolar"] = side.t_epipolar
    timings["noise_hsv"] = side.t_prep
    timings["segments"] = side.t_segments
    seg, band_seg = side.seg, side.band
    t = tick("wait_segments", t)

    assert grid is not None
    arena_px = _arena_pixel_mask(grid, transform, shape, 0.0)
    n_arena = max(int(arena_px.sum()), 1)
    band = None
    if seg is not None:
        band = band_seg if band_seg is not None else \
            _seg_band(seg, sp, float(transform.disparity_from_depth(max(cam_h, 1e-6))), roi4)
    # the final disparity: the segments' silhouettes, else SGBM + sub-pixel outside the untrusted
    # band; NaN outside the matched window (the arena's pixels lie inside it)
    win = (slice(v0, v1), slice(u0, u1))
    combined = np.full(shape, np.nan, np.float32)
    if seg is not None and band is not None:
        n_valid = combine_disparity(seg.disparity_px[win], band, disp[win], arena_px[win], combined[win])
    else:
        combined[win] = disp[win]
        n_valid = int(np.count_nonzero(np.isfinite(combined[win]) & arena_px[win]))
    # the contract of disparity.npy / depth.npy: a finite positive disparity or NaN (zero and
    # negative disparities -- points at or beyond infinity -- carry no depth)
    nonpos = combined[win] <= 0
    if nonpos.any():
        combined[win][nonpos] = np.nan
        n_valid = int(np.count_nonzero(np.isfinite(combined[win]) & arena_px[win]))
    valid_fraction = float(n_valid) / n_arena
    if not maps:
        t = tick("combine", t)
        return _scene_without_maps(cfg, cal, shape, grid, transform, combined, roi4, drange, left, gray_l, side_task,
                                   mono_futures, epi, seg, filled_px, sigma_n, med_res, valid_fraction, timings,
                                   status, t, t_all)

    # the disparity image I(p), its FAST corners and Canny edges need only the final disparity: the
    # second thread computes them while this one builds the height map (and again, should the
    # height map re-level the disparities)
    f = cfg.features
    span = sp.display_span_px if sp.display_span_px is not None else float(drange.num_disparities)
    d_lo = float(drange.min_disparity)
    margin = 2 * max(sp.subpixel_window_px)
    # features inside the arena only, away from its outline (the edge of the survey, not an obstacle)
    interior = cv2.erode(arena_px.astype(np.uint8), np.ones((2 * margin + 1, 2 * margin + 1), np.uint8)) > 0
    focal_baseline = transform.fx * transform.baseline_m
    dfeat_args = (combined, roi4, d_lo, span, interior, f, focal_baseline, transform.doffs_px)
    # (with an estimated camera height the second thread has the marker and goal searches still ahead of
    # it: the disparity features then run on this thread, when collected -- measured 0-15 % faster on the
    # real pairs, the same result)
    dfeat_future = pool.submit(_disparity_features, *dfeat_args) \
        if pool is not None and height_source != "estimated" else None
    t = tick("features_corners", t)

    # height map, ground plane, traversability ---------------------------------------------------------
    # only pixels that show the arena count (off it, e.g. a uniform background, matches are noise)
    outside = ~arena_px
    if band is not None:
        outside[win] |= band
    seg_disp = None if seg is None else seg.disparity_px
    seg_top = None if seg is None else seg.top_disparity_px
    hm = build_height_map(grid, transform, disp, seg_disp, seg_top, roi4, cfg.maps.max_fill_radius_m, outside,
                          cfg.maps.decimate_px)
    xs, ys = grid.centres_m()
    plane: GroundPlane | None = None
    if hm.measured.sum() >= 10:
        plane = fit_ground_plane(xs[hm.measured], ys[hm.measured], hm.height_m[hm.measured])
    relevelled: tuple[float, float] | None = None
    marker_part: dict[str, Any] | None = None

    def marker_now() -> MarkerDetection | None:
        """The marker (its monocular part collected now, once: re-levelling asks its size)."""
        nonlocal marker_part
        if marker_part is None:
            if mono_futures is not None:
                marker_part = _collect(mono_futures[_mono_marker], _after_side, _mono_marker, side_task, left,
                                       gray_l, transform, cfg, roi4)
                done_marker: Future[Any] = Future()
                done_marker.set_result(marker_part)
                mono_futures[_mono_marker] = done_marker
            else:
                marker_part = _mono_marker(left, gray_l, side_task.hsv, transform, cfg, roi4)
        return marker_part["marker"]

    scale_k = None
    if plane is not None and height_source == "calibration" and cfg.maps.relevel_ground:
        scale_k = _baseline_scale(plane, marker_now, disp, transform, cfg, cam_h, hm, grid)
    if scale_k is not None:
        # the calibration is not the one of the images (a baseline error; its attitude may be off by
        # a fraction of a degree too): the ground is the flat Z = 0 (the marker agreed), so every
        # disparity is rescaled by (disparity of Z = 0) / (disparity of the fitted plane) along its ray
        scale = _relevel_scale(transform, plane, shape, roi4)
        disp = (disp * scale).astype(np.float32)
        combined = (combined * scale).astype(np.float32)
        if seg is not None:
            seg_disp = (seg.disparity_px * scale).astype(np.float32)
            seg_top = (seg.top_disparity_px * scale).astype(np.float32)
        before = (float(plane.height_at(*cfg.arena_center_m)), plane.tilt_deg)
        hm = build_height_map(grid, transform, disp, seg_disp, seg_top, roi4, cfg.maps.max_fill_radius_m,
                              outside, cfg.maps.decimate_px)
        plane = fit_ground_plane(xs[hm.measured], ys[hm.measured], hm.height_m[hm.measured]) \
            if hm.measured.sum() >= 10 else None
        relevelled = before
        dfeat_args = (combined, *dfeat_args[1:])
        if dfeat_future is not None:  # computed on the disparities before re-levelling: again
            dfeat_future.cancel()  # (if it has started, its result is dropped)
            dfeat_future = pool.submit(_disparity_features, *dfeat_args)
    t = tick("heightmap", t)
    stereo_ok = valid_fraction >= cfg.min_valid_fraction and plane is not None
    status["stereo"] = "ok" if stereo_ok else (
        f"insufficient_disparity: {valid_fraction:.0%} of the arena's pixels have a valid disparity "
        f"(need {cfg.min_valid_fraction:.0%})")
    plane_coef = plane.coefficients if plane is not None else (0.0, 0.0, 0.0)
    ground_px_m = transform.ground_scale_m_per_px(plane_coef[0])
    rim_reach = cfg.maps.rim_reach_windows * sp.subpixel_window_px[0] * ground_px_m
    # the traversability filters: on the second thread, while this one places the start and the goal
    trav_args = (hm, plane, xs, ys, grid, cfg, ground_px_m, rim_reach)
    trav_future = pool.submit(_traversability_map, *trav_args) if pool is not None else None

    # the monocular half -----------------------------------------------------------------------------
    if mono_futures is not None:  # the side task is done: a part not started yet runs here
        # the last submitted first: while the second thread runs the part at the head of its queue,
        # this one takes the parts behind it instead of waiting (the results do not depend on where
        # a part ran, and the dict is assembled in the fixed order)
        done = {part: _collect(mono_futures[part], _after_side, part, side_task, left, gray_l, transform, cfg, roi4)
                for part in sorted(mono_futures, key=_submission_order(mono_futures), reverse=True)}
        mono = {}
        for part in _mono_parts(height_source):
            mono.update(done[part])
    else:
        mono = {}
        for part in _mono_parts(height_source):
            mono.update(marker_part if part is _mono_marker and marker_part is not None else
                        part(left, gray_l, side_task.hsv, transform, cfg, roi4))
    for k in ("marker", "goal", "features_image", "image_map"):
        timings[k] = timings.get(k, 0.0) + mono[f"t_{k}"]
    t = tick("wait_monocular", t)

    u = cfg.ugv
    marker: MarkerDetection | None = mono["marker"]

    def ground_under(x_m: float, y_m: float) -> float:
        """The ground under the UGV as the height map sees it around the body (relief: not the plane)."""
        return ground_height_near(hm.height_m, hm.measured, grid, (x_m, y_m), u.footprint_radius_m)

    start, start_error = _start_from_marker(marker, mono["marker_reason"], transform, u, plane_coef, ground_under)
    status["start"] = "ok" if start is not None else f"not_found: {start_error}"
    goal: GoalDetection | None = mono["goal"]
    goal_error: str | None = None if goal is not None else mono["goal_reason"]
    if goal is not None:
        goal = goal_in_world(goal, transform, plane_coef, cfg.goal.height_m)
        z_goal = ground_height_near(hm.height_m, hm.measured, grid, (goal.x_m, goal.y_m), 0.0, cfg.goal.radius_m)
        if math.isfinite(z_goal):
            goal = goal_in_world(goal, transform, z_goal, cfg.goal.height_m)
    status["goal"] = "ok" if goal is not None else f"not_found: {goal_error}"

    # the single-image map (saturated pixels minus the goal and the UGV, depth-blind onto Z = 0) and
    # the Hough segments of the image's edges: on the second thread, after the traversability filters
    goal_px = _goal_disc_px(goal, shape, 1.2)
    ugv_px = _ugv_disc_px(start, transform, u.footprint_radius_m, shape)
    not_here = goal_px | ugv_px | ~interior
    width_px = u.width_m / ground_px_m
    length_px = u.length_m / ground_px_m
    hough = (f.hough_threshold, width_px, width_px, f.max_segment_length_factor * length_px, f.max_segments)
    pixels = _collect(pixels_future, grid_pixels, transform, grid, 0.0) if pixels_future is not None else None
    img_args = (mono["saturated"], mono["edges"], goal_px, ugv_px, not_here, roi4, hough, transform, grid, pixels)
    img_future = pool.submit(_image_side, *img_args) if pool is not None else None
    t = tick("pose", t)

    tmap, t_trav = _collect(trav_future, _traversability_map, *trav_args)
    timings["traversability"] = t_trav
    obstacles = tmap.obstacle.copy() if tmap is not None else np.ones(grid.shape, bool)  # nothing known: nothing safe
    t = tick("wait_traversability", t)

    # clear the UGV's body and the goal disc: they are not obstacles
    clear_r = u.footprint_radius_m + rim_reach
    if start is not None:
        obstacles &= ~grid.disc_mask((start.x_m, start.y_m), clear_r)
    if goal is not None:
        obstacles &= ~grid.disc_mask((goal.x_m, goal.y_m), goal.radius_m + rim_reach)
    # the vehicle-aware grid is computed on first use (SceneModel.vehicle_obstacles; the agent reads it to plan)
    vehicle_fn = functools.partial(_vehicle_grid, hm, tmap, obstacles.copy(), start, goal, grid, cfg, ground_px_m,
                                   clear_r, rim_reach)
    t = tick("pose", t)

    # features ------------------------------------------------------------------------------------------
    dsmooth, dvalid_s, disp_corners, disp_edges_w, depth, t_dfeat = _collect(
        dfeat_future, _disparity_features, *dfeat_args)
    timings["features_corners"] = timings.get("features_corners", 0.0) + t_dfeat
    t = tick("wait_features", t)
    img_corners = mono["image_corners"]
    refs: list[float] = []
    if start is not None:
        # the start's level is the ground beside the UGV (its own top stands 0.16 m higher)
        ring = _ugv_disc_px(start, transform, u.footprint_radius_m + 3 * grid.cell_size_m, shape) & ~not_here
        vals = dsmooth[ring & dvalid_s]
        if vals.size:
            refs.append(float(np.median(vals)))
    if goal is not None:
        val = corners_mod.values_at(dsmooth, dvalid_s, np.array([goal.centre_px]))[0]
        if math.isfinite(val):
            refs.append(val)
    if not refs:  # neither start nor goal: the ground plane's own level is the reference
        d_gp = float(transform.disparity_from_depth(max(cam_h - plane_coef[0], 1e-6)))
        refs.append(float(np.clip((d_gp - d_lo) * 255.0 / span, 0, 255)))
    step_m = tmap.step_threshold_m if tmap is not None else u.climbable_step_m
    z_ground = max(cam_h - plane_coef[0], 1e-6)
    tol_levels = (transform.fx * transform.baseline_m * step_m / (z_ground * (z_ground - step_m))) * 255.0 / span
    img_vals = corners_mod.values_at(dsmooth, dvalid_s, img_corners)
    dsp_vals = corners_mod.values_at(dsmooth, dvalid_s, disp_corners)
    img_kept = corners_mod.eliminate(img_vals, refs, tol_levels)
    dsp_kept = corners_mod.eliminate(dsp_vals, refs, tol_levels)
    for pts, kept in ((img_corners, img_kept), (disp_corners, dsp_kept)):
        if len(pts):
            iu = np.clip(np.rint(pts[:, 0]).astype(int), 0, shape[1] - 1)
            iv = np.clip(np.rint(pts[:, 1]).astype(int), 0, shape[0] - 1)
            kept &= ~not_here[iv, iu]
    cand_px = np.vstack([img_corners[img_kept], disp_corners[dsp_kept]]) if (len(img_corners) or len(disp_corners)) \
        else _EMPTY2.copy()
    cand_src = ("image",) * int(img_kept.sum()) + ("disparity",) * int(dsp_kept.sum())
    # at their perceived height (their disparity where valid; the ground plane only where not)
    cand_m = _to_world_px(cand_px, combined, transform, plane_coef) if len(cand_px) else _EMPTY2.copy()
    t = tick("features_corners", t)

    origin = np.array([u0, v0], dtype=np.float64)
    allowed = ~not_here[v0:v1, u0:u1]
    seg_dsp = lines.hough_segments(disp_edges_w & allowed, *hough) + origin
    t = tick("features_lines", t)
    seg_img, image_occ, t_lines, t_map = _collect(img_future, _image_side, *img_args)
    timings["features_lines"] = timings.get("features_lines", 0.0) + t_lines
    timings["image_map"] = timings.get("image_map", 0.0) + t_map
    t = tick("wait_features", t)
    all_segs = np.concatenate([seg_img, seg_dsp], axis=0) if len(seg_img) + len(seg_dsp) else np.zeros((0, 2, 2))
    seg_src_all = ("image",) * len(seg_img) + ("disparity",) * len(seg_dsp)
    merged, nodes, keep = lines.merge_endpoints(all_segs, 0.5 * width_px)
    if len(merged):
        ends_m = _to_world_px(merged.reshape(-1, 2), combined, transform, plane_coef).reshape(-1, 2, 2)
        kept_src = tuple(s for s, k in zip(seg_src_all, keep, strict=True) if k)
        nodes_m = _to_world_px(nodes, combined, transform, plane_coef)
    else:
        ends_m = np.zeros((0, 2, 2))
        kept_src = ()
        nodes_m = _EMPTY2.copy()
    features = SceneFeatures(mono["edges"], img_corners, img_kept, disp_corners, dsp_kept, cand_px, cand_m,
                             cand_src, merged, ends_m, kept_src, nodes, nodes_m, tuple(refs), float(tol_levels))
    t = tick("features_lines", t)

    # reliability -------------------------------------------------------------------------------------
    flags = _stereo_flags(valid_fraction, med_res, epi, cfg)
    offset = float(plane.height_at(*cfg.arena_center_m)) if plane is not None else float("nan")
    tilt = plane.tilt_deg if plane is not None else float("nan")
    step_tol = max(u.climbable_step_m, 3.0 * (plane.sigma_m if plane is not None else 0.0))
    if relevelled is not None:
        # the calibration disagreed with the images (flat ground found at Z = relevelled[0]): heights
        # are re-levelled to the ground; positions carry that calibration's scale error
        flags.append("ground_plane_offset_corrected")
    elif plane is not None and height_source == "calibration" and abs(offset) > step_tol:
        flags.append("ground_plane_offset")  # baseline or camera height not as calibrated
    if plane is not None and tilt > 0.5 * u.climbable_slope_deg:
        flags.append("ground_plane_tilted")
    if tmap is not None and math.isfinite(tmap.noise_m) and tmap.noise_m * cfg.maps.noise_k > 2.0 * u.climbable_step_m:
        flags.append("height_noise_above_capability")
    if height_source == "estimated":
        flags.append("camera_height_estimated")
    if not stereo_ok:
        flags.append("stereo_failed")
    if relevelled is not None:
        offset, tilt = relevelled
    reliability = Reliability(valid_fraction, med_res, sigma_n, epi, offset, tilt,
                              tmap.noise_m if tmap is not None else float("nan"), height_source, tuple(flags))
    status["reliability"] = "ok" if not flags else "unreliable: " + ", ".join(flags)
    t = tick("reliability", t)
    stages = _stages(cfg, cal, height_source, epi, seg, int(filled_px.sum()), relevelled, plane, tmap, marker,
                     start, goal, mono, features, sigma_n)
    timings["total"] = time.perf_counter() - t_all

    return SceneModel(grid, hm.height_m, hm.measured, hm.silhouette, hm.filled, obstacles, tmap, image_occ,
                      features, start, start_error, goal, goal_error, plane, transform, combined, depth, drange,
                      reliability, status, timings, cfg, filled_px, stages, vehicle_fn)


#: why the maps are not built without a camera height (scene.stages)
NO_MAPS = ("skipped: no camera height in the calibration (camera_height_m or left_pose): the maps need the "
           "camera's height over the ground (MapParams.from_estimated_height builds them from the estimate)")


def _scene_without_maps(cfg: PerceptionConfig, cal: StereoCalibration, shape: tuple[int, int], grid: GridSpec,
                        transform: PixelWorldTransform, combined: np.ndarray, roi4: tuple[int, int, int, int],
                        drange: DisparityRange, left: np.ndarray, gray_l: np.ndarray, side_task: _SideTask,
                        mono_futures: dict[Any, Future[Any]] | None, epi: Any, seg: Any, filled_px: np.ndarray,
                        sigma_n: float, med_res: float, valid_fraction: float, timings: dict[str, float],
                        status: dict[str, str], t: float, t_all: float) -> SceneModel:
    """The scene of a pair whose calibration has no camera height: the disparity, its depth, the
    marker and the goal (sized and placed by the height estimated from SGBM's median disparity, on
    Z = 0), and no maps -- no height map, ground plane, traversability, single-image map or the
    paper's features, which all stand on the camera's height over the ground. Empty grids are
    unknown: every cell is an obstacle and occupied (nothing known: nothing safe)."""
    if mono_futures is not None:  # the marker and goal searches, submitted once the height was estimated
        done = {part: _collect(mono_futures[part], _after_side, part, side_task, left, gray_l, transform, cfg, roi4)
                for part in sorted(mono_futures, key=_submission_order(mono_futures), reverse=True)}
    else:
        done = {part: part(left, gray_l, side_task.hsv, transform, cfg, roi4) for part in _MONO_SIZED_ESTIMATED}
    mono: dict[str, Any] = {}
    for part in _MONO_SIZED_ESTIMATED:
        mono.update(done[part])
    timings["marker"], timings["goal"] = mono["t_marker"], mono["t_goal"]
    now = time.perf_counter()
    timings["wait_monocular"] = now - t
    u = cfg.ugv
    marker: MarkerDetection | None = mono["marker"]
    start, start_error = _start_from_marker(marker, mono["marker_reason"], transform, u, 0.0)
    status["start"] = "ok" if start is not None else f"not_found: {start_error}"
    goal: GoalDetection | None = mono["goal"]
    goal_error: str | None = None if goal is not None else mono["goal_reason"]
    status["goal"] = "ok" if goal is not None else f"not_found: {goal_error}"
    stereo_ok = valid_fraction >= cfg.min_valid_fraction
    status["stereo"] = "ok" if stereo_ok else (
        f"insufficient_disparity: {valid_fraction:.0%} of the arena's pixels have a valid disparity "
        f"(need {cfg.min_valid_fraction:.0%})")
    depth = _depth_image(combined, roi4, transform.fx * transform.baseline_m, transform.doffs_px)
    flags = _stereo_flags(valid_fraction, med_res, epi, cfg)
    flags.append("camera_height_estimated")
    if not stereo_ok:
        flags.append("stereo_failed")
    nan = float("nan")
    reliability = Reliability(valid_fraction, med_res, sigma_n, epi, nan, nan, nan, "estimated", tuple(flags))
    status["reliability"] = "unreliable: " + ", ".join(flags)
    none2, none_b = np.zeros((0, 2)), np.zeros(0, bool)
    features = SceneFeatures(np.zeros(shape, bool), none2, none_b, none2.copy(), none_b.copy(), none2.copy(),
                             none2.copy(), (), np.zeros((0, 2, 2)), np.zeros((0, 2, 2)), (), none2.copy(),
                             none2.copy(), (), nan)
    stages = _stages(cfg, cal, "estimated", epi, seg, int(filled_px.sum()), None, None, None, marker, start, goal,
                     mono, features, sigma_n, maps=False)
    unknown = np.ones(grid.shape, bool)
    empty = np.zeros(grid.shape, bool)
    timings["total"] = time.perf_counter() - t_all
    return SceneModel(grid, np.full(grid.shape, np.nan, np.float32), empty, empty.copy(), empty.copy(), unknown,
                      None, unknown.copy(), features, start, start_error, goal, goal_error, None, transform, combined,
                      depth, drange, reliability, status, timings, cfg, filled_px, stages)


def _stages(cfg: PerceptionConfig, cal: StereoCalibration, height_source: str, epi: Any, seg: Any, n_filled: int,
            relevelled: tuple[float, float] | None, plane: GroundPlane | None, tmap: TraversabilityMap | None,
            marker: MarkerDetection | None, start: StartPose | None, goal: GoalDetection | None,
            mono: dict[str, Any], features: SceneFeatures, sigma_n: float, maps: bool = True) -> dict[str, str]:
    """Which stages ran (and what they found) and why the others were skipped: ``scene.stages``."""
    sp = cfg.stereo
    off = "skipped: switched off in the configuration"
    out: dict[str, str] = {}
    if not sp.epipolar_check:
        out["epipolar_check"] = off
    elif epi is None:
        out["epipolar_check"] = "skipped: no features to track"
    else:
        out["epipolar_check"] = (f"ran: median |dv| {epi.median_abs_dv_px:.2f} px"
                                 + (", right image re-aligned" if epi.corrected else ""))
    p1, p2 = penalties(sp, sigma_n)
    out["sgbm"] = (f"ran: block {sp.block_size_px}, P1 {p1}, P2 {p2} (image noise {sigma_n:.1f} grey), "
                   + (f"speckle filter {speckle_window(sp, sigma_n)} px / {sp.speckle_range_px} px"
                      if speckle_window(sp, sigma_n) > 0 else
                      f"no speckle filter (noise below {sp.speckle_min_noise_grey:g} grey or switched off)"))
    out["subpixel"] = "ran" + (" (untextured pixels keep SGBM's value)" if sp.keep_untextured else "") \
        if sp.subpixel else off
    out["scanline_fill"] = f"ran: {n_filled} px filled" if sp.fill_max_gap_px > 0 else off
    if not sp.textureless_segments:
        out["untextured_segments"] = off
    else:
        out["untextured_segments"] = f"ran: {len(seg.segments) if seg is not None else 0} segments matched"
    out["camera_height"] = ("from the calibration" if height_source == "calibration" else
                            "estimated from SGBM's median disparity: the calibration has no camera_height_m or "
                            "left_pose")
    out["height_map"] = ("ran" if plane is not None else "ran: too few measured cells for a ground plane") if maps \
        else NO_MAPS
    if height_source != "calibration":
        out["ground_relevel"] = "skipped: no camera height in the calibration (nothing to re-level against)"
    elif not cfg.maps.relevel_ground:
        out["ground_relevel"] = off
    elif plane is None:
        out["ground_relevel"] = "skipped: no ground plane"
    else:
        out["ground_relevel"] = "ran: disparities rescaled onto Z = 0" if relevelled is not None else \
            "ran: the ground plane lies at Z = 0, nothing rescaled"
    out["traversability"] = ("ran" if tmap is not None else "skipped: no ground plane") if maps else NO_MAPS
    out["image_map"] = "ran" if maps else NO_MAPS
    out["marker"] = "ran: found" if marker is not None else f"ran: no marker ({mono['marker_reason']})"
    if height_source != "calibration":
        out["marker"] += "; first look only (no camera height in the calibration to size a second look)"
    if marker is not None and start is None:
        out["start_pose"] = "skipped: the marker's pose failed its checks"
    else:
        out["start_pose"] = "ran" if start is not None else "skipped: no marker"
    out["goal"] = "ran: found" if goal is not None else f"ran: no circle ({mono['goal_reason']})"
    if not maps:
        out["features"] = out["corner_elimination"] = NO_MAPS
        return out
    out["features"] = (f"ran: {len(features.image_corners_px)} image corners, {len(features.disparity_corners_px)} "
                       f"disparity corners, {len(features.segments_px)} segments")
    out["corner_elimination"] = "ran: against " + (" and ".join(
        k for k, v in (("the start", start), ("the goal", goal)) if v is not None) or "the ground plane's level "
        "(no start, no goal)")
    return out


def detect_start(image: np.ndarray, calibration: Mapping[str, Any], config: PerceptionConfig | None = None,
                 ground: tuple[float, float, float] | float | Callable[[float, float], float] = 0.0
                 ) -> StartPose | None:
    """The UGV's pose from one image (e.g. a tracking window whose K is shifted), or None.

    Monocular: the marker plane is taken ``marker_height_m`` above ``ground`` (Z = 0 by default):
    a plane, a constant, or a function (x, y) -> ground height [m] (e.g. the survey's perceived
    height map, ``SceneModel.ground_z_at``): the pose is then placed on the plane Z = 0, the ground
    looked up under it and the pose recomputed on that height, three times (on relief the ray
    meets the marker plane elsewhere for every height: 1 m of relief 5 m off nadir at 12 m is
    about 0.45 m).
    """
    cfg = config if config is not None else PerceptionConfig()
    img = check_image("tracking", image)
    cal = StereoCalibration.from_dict(calibration)
    cam_h = cal.camera_height_m if cal.camera_height_m is not None else (
        float(cal.left_pose[2, 3]) if cal.left_pose is not None else None)
    if cam_h is None:
        raise ValueError("detect_start needs camera_height_m or left_pose in the calibration")
    transform = PixelWorldTransform.from_calibration(cal, cam_h)
    u = cfg.ugv
    pose, _ = find_start(img, transform, u.marker_id, u.marker_dictionary, u.marker_side_m, u.marker_height_m,
                         0.0 if callable(ground) else ground, True, u.marker_margin_m)
    if pose is not None and callable(ground):
        marker = MarkerDetection(pose.marker_id, pose.corners_px)
        for _ in range(3):
            z = float(ground(pose.x_m, pose.y_m))
            if not math.isfinite(z):
                break
            pose = start_pose(marker, transform, u.marker_height_m, z)
        if check_size(pose, u.marker_side_m):
            return None
    return pose


def find_start_or_reason(image: np.ndarray, calibration: Mapping[str, Any], config: PerceptionConfig | None = None
                         ) -> tuple[StartPose | None, str]:
    """Like :func:`detect_start`, with the reason when the marker is not found."""
    cfg = config if config is not None else PerceptionConfig()
    img = check_image("image", image)
    cal = StereoCalibration.from_dict(calibration)
    cam_h = cal.camera_height_m if cal.camera_height_m is not None else (
        float(cal.left_pose[2, 3]) if cal.left_pose is not None else 1.0)
    transform = PixelWorldTransform.from_calibration(cal, cam_h)
    u = cfg.ugv
    return find_start(img, transform, u.marker_id, u.marker_dictionary, u.marker_side_m, u.marker_height_m,
                      0.0, True, u.marker_margin_m)

