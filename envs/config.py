"""The one configuration object of StereoPath-v0.

Every option of the environment lives in :class:`StereoPathConfig`, a frozen dataclass validated in
``__post_init__`` from one table, :data:`FIELD_RULES` (every field has a rule; a test checks it): a
value of the wrong type (a string for a number, ``True`` for a number, a float for an integer), NaN,
inf or out of range raises ``ValueError`` whose message starts with the field's name and gives the
allowed values; a list or array of two for a ``(min, max)`` pair is stored as a tuple, so a config
is always hashable. An unknown keyword raises ``TypeError`` (the dataclass constructor does that).
Cross-field limits follow: the heightfield size PyBullet survives (:data:`MAX_HEIGHTFIELD_SAMPLES`),
a user heightmap's shape, finiteness and span (copied, read-only), start-goal separation against the
arena, rates, and the arena in view of both cameras.

Difficulty presets are functions of a name (:func:`preset`), so ``gym.make("StereoPath-v0",
difficulty="hard", baseline_m=0.8)`` starts from the "hard" preset and overrides one field.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from stereopath.vehicle import RULE_CELL_M, UGV

Range = tuple[float, float]
IntRange = tuple[int, int]

#: Difficulty names accepted by :func:`preset` (the paper-shaped scenes are ``paper_scene1`` .. 4).
DIFFICULTIES = ("easy", "default", "hard", "paper_scene1", "paper_scene2", "paper_scene3", "paper_scene4")


#: PyBullet (3.2.7) crashes with a segmentation fault when a heightfield has more than about 2.1
#: million samples (measured: 1449 x 1449 loads, 1460 x 1460 crashes); the config refuses more than
#: this many (rows x cols) before PyBullet is called.
MAX_HEIGHTFIELD_SAMPLES = 2_000_000
#: circumscribed radius of the UGV's footprint [m] (chassis 0.40 x 0.41 m incl. wheels); here, not in the env
#: module, so that validation can use it (a start must lie outside the goal disc plus this radius)
UGV_FOOTPRINT_RADIUS_M = UGV.footprint_radius_m  # 0.29 m, from the one vehicle spec (stereopath.vehicle.UGV)
#: the terrain families (config field ``terrain``; README "Terrain families")
TERRAIN_FAMILIES = ("blobs", "natural", "dem", "mixed")

#: Ground textures (config field ``ground_texture``; drawn by :mod:`stereopath.envs.textures`).
GROUND_TEXTURES = ("earth", "soil", "gravel", "dry_grass", "green_grass", "sand", "mixed")

Bound = float | Callable[["StereoPathConfig"], float]


@dataclass(frozen=True)
class FieldRule:
    """How one config field is validated (the table :data:`FIELD_RULES`; tests iterate it).

    ``kind``: ``"float"`` (a real number; ``bool`` is not one), ``"int"``, ``"pair"`` / ``"int_pair"``
    (a ``(min, max)`` tuple; a list or array of two is converted to a tuple, so the config stays
    hashable), ``"opt_float"`` (None or a float), ``"bool"``, ``"choice"`` (one of ``choices``),
    ``"array"`` (None or a numpy array, checked by the heightmap rules), ``"path"`` (None or a
    non-empty string naming a file, read and checked after the field rules). ``lo`` / ``hi`` are numbers or
    functions of the config (a bound that depends on another field, validated before this one).
    """

    kind: str
    lo: Bound | None = None
    hi: Bound | None = None
    lo_open: bool = False
    choices: tuple[Any, ...] = ()

    def bounds(self, cfg: StereoPathConfig) -> tuple[float, float]:
        lo = self.lo(cfg) if callable(self.lo) else self.lo
        hi = self.hi(cfg) if callable(self.hi) else self.hi
        return (-math.inf if lo is None else float(lo)), (math.inf if hi is None else float(hi))


def _is_real(v: Any) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))


def _is_int(v: Any) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_))


def _allowed(rule: FieldRule, lo: float, hi: float) -> str:
    left = "(" if rule.lo_open else "["
    what = {"int": "an integer", "int_pair": "a (min, max) pair of integers", "pair": "a (min, max) pair",
            "opt_float": "None or a number"}.get(rule.kind, "a number")
    return f"{what} in {left}{lo:g}, {hi:g}]"


def _check_number(name: str, value: Any, rule: FieldRule, lo: float, hi: float, integer: bool) -> None:
    if not (_is_int(value) if integer else _is_real(value)):
        raise ValueError(f"{name}={value!r} must be {_allowed(rule, lo, hi)} (got {type(value).__name__})")
    ok = (lo < value if rule.lo_open else lo <= value) and value <= hi
    if not (math.isfinite(float(value)) and ok):
        raise ValueError(f"{name}={value!r} is out of range; allowed {_allowed(rule, lo, hi)}")


def _validate_field(cfg: StereoPathConfig, name: str, rule: FieldRule) -> None:
    value = getattr(cfg, name)
    if rule.kind == "choice":
        same_type = _is_int(value) if _is_int(rule.choices[0]) else isinstance(value, type(rule.choices[0]))
        if not (same_type and value in rule.choices):
            raise ValueError(f"{name}={value!r} must be one of {rule.choices}")
        return
    if rule.kind == "bool":
        if not isinstance(value, (bool, np.bool_)):
            raise ValueError(f"{name}={value!r} must be True or False")
        object.__setattr__(cfg, name, bool(value))
        return
    if rule.kind == "path":
        if value is not None and not (isinstance(value, str) and value.strip()):
            raise ValueError(f"{name}={value!r} must be None or a file path (a non-empty string)")
        return
    if rule.kind == "array":
        if value is not None and not isinstance(value, np.ndarray):
            raise ValueError(f"{name} must be None or a numpy array (got {type(value).__name__})")
        return
    lo, hi = rule.bounds(cfg)
    if rule.kind == "opt_float":
        if value is not None:
            _check_number(name, value, rule, lo, hi, integer=False)
        return
    if rule.kind in ("float", "int"):
        _check_number(name, value, rule, lo, hi, integer=rule.kind == "int")
        return
    # pairs
    integer = rule.kind == "int_pair"
    if isinstance(value, (list, np.ndarray)) and len(value) == 2:
        value = tuple(v.item() if isinstance(v, np.generic) else v for v in value)
        object.__setattr__(cfg, name, value)  # a tuple keeps the frozen config hashable
    if not (isinstance(value, tuple) and len(value) == 2):
        raise ValueError(f"{name}={value!r} must be {_allowed(rule, lo, hi)}")
    for v in value:
        if not (_is_int(v) if integer else _is_real(v)):
            raise ValueError(f"{name}={value!r} must be {_allowed(rule, lo, hi)}")
        if not (math.isfinite(float(v)) and lo <= v <= hi):
            raise ValueError(f"{name}={value!r} is out of range; allowed {_allowed(rule, lo, hi)}")
    if value[0] > value[1]:
        raise ValueError(f"{name}={value!r}: min must not exceed max (allowed {_allowed(rule, lo, hi)})")


@dataclass(frozen=True)
class StereoPathConfig:
    """All options of StereoPath-v0 (units in the names).

    UGV capability (documented, used by the truth's vehicle rule, the generator's margins and
    perception's thresholds): the UGV climbs slopes up to ``ugv_climbable_slope_deg`` at any heading
    (21 deg: the tilt of its contact plane PyBullet's UGV holds, README "Vehicle-aware truth"; creases
    steeper than the ~11.7 deg approach angle are the body check's, not this limit) and steps up to
    ``ugv_climbable_step_m``.
    The generator keeps every obstacle flank at least ``obstacle_min_flank_deg`` steep and every
    hill/pit at least ``obstacle_min_relief_m`` high/deep, and keeps the ground's relief below
    ``ground_relief_m`` with slopes far below the climbable slope, so traversable and obstacle are
    never ambiguous.
    """

    # --- scene generation ---------------------------------------------------------------------
    difficulty: str = "default"
    arena_size_m: float = 10.0  # side of the square arena centred on the origin
    terrain_cell_m: float = 0.0625  # heightfield sample spacing
    n_hills: IntRange = (1, 2)
    n_pits: IntRange = (1, 2)
    n_blocks: IntRange = (1, 3)
    n_walls: IntRange = (0, 1)
    n_distractors: int = 2  # discs that look like the goal but are not (other colour or radius)
    relief_radius_m: Range = (0.55, 1.0)  # outer radius of a hill/pit (flank included)
    hill_height_m: Range = (0.35, 0.7)
    pit_depth_m: Range = (0.35, 0.7)
    flank_slope_deg: Range = (45.0, 60.0)
    block_size_m: Range = (0.4, 0.9)
    block_height_m: Range = (0.3, 0.6)
    wall_length_m: Range = (1.5, 2.8)
    wall_thickness_m: float = 0.2
    ground_relief_m: float = 0.01  # amplitude of the gentle ground undulation
    p_relief_on_line: float = 0.8  # chance that a hill/pit is put across the start-goal line
    p_box_on_line: float = 0.5  # chance that a block/wall is put across the start-goal line
    start_goal_separation_m: Range = (6.5, 8.5)
    goal_radius_m: float = 0.35
    texture_px: int = 512  # side of the procedural ground texture
    # --- looks (envs/textures.py, Sim.set_sun): defaults = the paper's premise, one texture under flat light
    ground_texture: str = "earth"  # one of GROUND_TEXTURES ("earth": the original texture)
    sun_elevation_deg: float | None = None  # None: flat light, no shading or shadows; else the sun's elevation
    sun_azimuth_deg: float = 135.0  # compass azimuth of the sun (0 = north = +y, 90 = east = +x) [deg]
    sun_ambient: float = 0.45  # unlit share of the light under the sun (the rest is diffuse) [0..1]
    # user terrain instead of the generator (2-D heights [m] and their cell size [m]; optional RGB texture)
    heightmap: np.ndarray | None = field(default=None, compare=False, repr=False)
    heightmap_cell_m: float | None = None
    heightmap_texture: np.ndarray | None = field(default=None, compare=False, repr=False)
    # terrain families (envs/terrain_natural.py, envs/terrain_dem.py; README "Terrain families")
    # "blobs" (hills/pits/boxes above), "natural" (seeded relief), "dem" (DEM windows), "mixed" (natural relief
    # with the blobs' hills and pits on it)
    terrain: str = "blobs"
    terrain_relief_m: Range = (0.3, 0.6)  # [m] relief span of natural/dem scenes, drawn per episode
    # the natural family's local features (envs/terrain_natural.py), counts drawn per episode; they apply to
    # terrain="natural" and "mixed" only (elsewhere they must stay at these defaults, the family as introduced)
    n_valleys: IntRange = (1, 2)  # valleys carved along random curves
    n_plateaus: IntRange = (1, 2)  # plateaus ending in cliffs, each with a ramp up to its top
    n_mounds: IntRange = (2, 3)  # truncated cones whose flanks lie near the climbable slope
    n_ditches: IntRange = (1, 3)  # straight trenches narrower than the UGV is long
    n_rough_patches: IntRange = (1, 2)  # discs of blocks whose steps lie near the climbable step
    near_limit_band_deg: float = 6.0  # [deg] ramp and mound slopes drawn in ugv_climbable_slope_deg +- this
    ditch_width_m: Range = (0.12, 0.34)
    ditch_depth_m: Range = (0.08, 0.25)
    rough_step_scale: Range = (0.5, 1.5)  # a rough patch's block steps [x ugv_climbable_step_m]
    dem_path: str | None = None  # the DEM file of terrain="dem" (.npy, .npz, GeoTIFF/PNG)
    # side of a dem window [DEM samples], drawn per episode: the arena shows (side - 1) samples, so a narrow
    # window shows broad landforms; above ~50 samples (one per <= 0.2 m, half the UGV) the DEM's
    # sample-to-sample noise becomes V-creases at the UGV's scale (envs/terrain_dem.py)
    dem_window_samples: Range = (8.0, 48.0)
    # user heightmaps: where z = 0 lies in the map's heights [m] (None: the map's median); the drone flies
    # altitude_m above that z = 0
    heightmap_datum_m: float | None = None
    heightmap_path: str | None = None  # a heightmap file instead of the heightmap array (same formats as dem_path)
    heightmap_texture_path: str | None = None  # an image file (read by OpenCV) instead of heightmap_texture
    # metres per unit of a user heightmap's heights (array or file), e.g. per grey level of a 16-bit PNG; integer
    # heights (PNG, integer .npy/array) need it (refused without: grey levels are not metres); None: float = metres
    heightmap_scale_m: float | None = None
    # the value marking missing samples (nodata) in heightmap / heightmap_path / dem_path, in the file's own units;
    # such samples are refused, as are a GeoTIFF's GDAL_NODATA value and -32768, -32767, -9999 (envs.terrain_dem)
    heightmap_nodata: float | None = None

    # --- UGV --------------------------------------------------------------------------------------
    ugv_max_speed_mps: float = 1.0  # [m/s] linear velocity limit (action saturates here)
    ugv_max_yaw_rate_radps: float = 1.0  # [rad/s] angular velocity limit
    ugv_max_accel_mps2: float = 1.0  # [m/s^2] for trajectory smoothing
    ugv_max_jerk_mps3: float = 4.0  # [m/s^3]
    ugv_climbable_slope_deg: float = 21.0  # [deg] the truth rule's pitch and roll limit (measured in PyBullet)
    ugv_climbable_step_m: float = 0.04
    ugv_marker_id: int = 0  # ArUco DICT_4X4_50 id on the UGV's top
    odom_scale_error_std: float = 0.02  # per-episode wheel-radius / slip scale error (fraction)
    odom_speed_noise_mps: float = 0.01  # [m/s] white noise on measured linear speed
    odom_yaw_rate_noise_radps: float = 0.02  # [rad/s] white noise on measured yaw rate

    # --- drone and stereo rig -----------------------------------------------------------------------
    altitude_m: float = 12.0  # camera height above z = 0
    fov_deg: float = 60.0  # vertical field of view
    image_width_px: int = 800
    image_height_px: int = 800
    baseline_m: float = 1.0  # calibrated horizontal baseline along world x
    tracking_hz: float = 2.0  # drone tracking images of the UGV per simulated second (0 = none)
    tracking_roi_px: int = 256  # side of the tracking window cut from the left camera's sensor
    # robustness options (the truth differs from the calibration the agent receives)
    image_noise_std: float = 0.0  # gaussian pixel noise [grey levels]
    baseline_error_m: float = 0.0  # true baseline = baseline_m + baseline_error_m
    camera_jitter_m: float = 0.0  # std of the right camera's position error between the two shots
    camera_jitter_deg: float = 0.0  # std of the right camera's attitude error between the two shots

    # --- simulation and episode -----------------------------------------------------------------
    physics_hz: int = 240
    control_hz: int = 20
    privileged: bool = False  # adds the true pose and goal to the observation (RL only; ground truth!)
    # reward weights
    reward_progress_per_m: float = 1.0
    reward_collision_penalty: float = 5.0
    reward_time_penalty_per_s: float = 0.1
    reward_success_bonus: float = 10.0

    # --- observation and rendering (Gymnasium integration) -------------------------------------------
    # False: the survey pair leaves every step's observation and is handed out once, in reset's
    # info["survey"] = {"left", "right"} (RL, vector envs: ~3.8 MB less per env and step at 800x800)
    survey_in_observation: bool = True
    render_width_px: int = 400  # size of render()'s top view and of the human-mode window
    render_height_px: int = 400

    def __post_init__(self) -> None:
        self._normalise_json_forms()  # the JSON forms EnvSpec.to_json writes (lists) -> arrays
        for name, rule in FIELD_RULES.items():  # in dependency order: a bound's fields come first
            _validate_field(self, name, rule)
        self._validate_terrain_family()
        if self.heightmap is not None or self.heightmap_path is not None:
            self._validate_heightmap()
        else:
            for name in ("heightmap_cell_m", "heightmap_texture", "heightmap_texture_path", "heightmap_datum_m",
                         "heightmap_scale_m") + (() if self.terrain == "dem" else ("heightmap_nodata",)):
                if getattr(self, name) is not None:
                    also = " (or dem_path)" if name == "heightmap_nodata" else ""
                    raise ValueError(f"{name} is given but no heightmap: it needs heightmap (an array) or "
                                     f"heightmap_path (a file){also}")
            n = int(round(self.arena_size_m / self.terrain_cell_m)) + 1
            if n * n > MAX_HEIGHTFIELD_SAMPLES:
                side = (math.isqrt(MAX_HEIGHTFIELD_SAMPLES) - 1) * self.terrain_cell_m
                raise ValueError(
                    f"arena_size_m={self.arena_size_m} at terrain_cell_m={self.terrain_cell_m} needs a {n} x {n} "
                    f"heightfield; at most {MAX_HEIGHTFIELD_SAMPLES} samples are allowed (PyBullet crashes beyond "
                    f"~2.1 million): raise terrain_cell_m or keep arena_size_m <= {side:.2f}")
            sep_hi = _separation_hi(self)
            if self.start_goal_separation_m[1] > sep_hi:
                raise ValueError(
                    f"start_goal_separation_m={self.start_goal_separation_m} does not fit arena_size_m="
                    f"{self.arena_size_m}: its max must be <= {sep_hi:.3f} (0.9 x the arena's diagonal)")
            reach = self.goal_radius_m + UGV_FOOTPRINT_RADIUS_M
            if self.start_goal_separation_m[0] <= reach:  # the UGV would start in the goal and "succeed" at once
                raise ValueError(
                    f"start_goal_separation_m={self.start_goal_separation_m}: its min must exceed goal_radius_m + the "
                    f"UGV's footprint radius ({self.goal_radius_m:g} + {UGV_FOOTPRINT_RADIUS_M} = {reach:.3f} m), or "
                    f"the start lies in the goal disc; allowed min in ({reach:.3f}, {sep_hi:.3f}]")
        if self.sun_elevation_deg is None and (self.sun_azimuth_deg != 135.0 or self.sun_ambient != 0.45):
            raise ValueError(f"sun_azimuth_deg={self.sun_azimuth_deg} / sun_ambient={self.sun_ambient} need "
                             "sun_elevation_deg (None = flat light, no sun); allowed [5, 90] deg")
        if self.heightmap_texture is not None and self.ground_texture != "earth":
            raise ValueError(f"ground_texture={self.ground_texture!r} and heightmap_texture exclude each other: "
                             "the user texture is the ground's look (leave ground_texture='earth')")
        if self.physics_hz % self.control_hz != 0:
            raise ValueError(
                f"physics_hz={self.physics_hz} must be a multiple of control_hz={self.control_hz}"
            )
        half_view = self.altitude_m * math.tan(math.radians(self.fov_deg) / 2.0)
        aspect = self.image_width_px / self.image_height_px
        need = self.arena_size_m / 2.0 + 0.5 * (self.baseline_m + abs(self.baseline_error_m))
        if min(half_view, half_view * aspect) < need * 1.02:
            raise ValueError(
                f"the arena ({self.arena_size_m} m) must lie in view of both cameras: raise altitude_m "
                f"({self.altitude_m}) or fov_deg ({self.fov_deg}), or shrink arena_size_m/baseline_m"
            )

    def _validate_heightmap(self) -> None:
        """Shape, dtype, finiteness, size limit and span of a user heightmap; stores a private copy.

        The copy (read-only) is taken here, so changing the caller's array after ``make`` changes
        nothing. A heightmap scene places start and goal itself (at least half the arena apart) and
        nothing else, so the generator's fields (:data:`HEIGHTMAP_UNUSED`: the feature counts and sizes,
        ``n_distractors``, ``start_goal_separation_m``) must keep their defaults.
        """
        if self.heightmap is not None and self.heightmap_path is not None:
            raise ValueError("heightmap_path: give heightmap (an array) or heightmap_path (a file), not both")
        if self.heightmap_texture is not None and self.heightmap_texture_path is not None:
            raise ValueError("heightmap_texture_path: give heightmap_texture (an array) or heightmap_texture_path "
                             "(a file), not both")
        if self.terrain != "blobs":
            raise ValueError(f"terrain={self.terrain!r}: a user heightmap replaces the generator; leave terrain at "
                             "'blobs' (the default) with heightmap / heightmap_path")
        for name, value, default in self._changed(HEIGHTMAP_UNUSED):
            raise ValueError(f"{name}={value!r} does not apply to a user heightmap (the scene is the map with a "
                             f"start and a goal on it): leave it at its default {default!r}")
        from_file = self.heightmap_path is not None
        if from_file:  # read (cached) here to check it; the array stays in the file, the config keeps the path
            from stereopath.envs.terrain_dem import load_elevation

            hm = load_elevation(self.heightmap_path, "heightmap_path", self.heightmap_nodata,  # type: ignore[arg-type]
                                self.heightmap_scale_m, "heightmap_scale_m")
        else:
            hm = self.heightmap
        name = "heightmap_path" if from_file else "heightmap"
        # one rule for arrays and files: float heights are metres (times heightmap_scale_m if given), integer
        # ones need heightmap_scale_m; nodata samples are refused
        numeric = isinstance(hm, np.ndarray) and (np.issubdtype(hm.dtype, np.floating)
                                                  or np.issubdtype(hm.dtype, np.integer))
        if not numeric or hm.ndim != 2:
            raise ValueError(f"{name} must be a 2-D numpy array of heights (float [m], or integer with "
                             "heightmap_scale_m)")
        given = hm  # the array as given (kept as the config's copy; the scale applies where it is read)
        if not from_file:
            from stereopath.envs.terrain_dem import check_nodata, to_metres

            check_nodata(hm, name, self.heightmap_nodata)
            hm = to_metres(hm, name, self.heightmap_scale_m, "heightmap_scale_m")
        if hm.shape[0] != hm.shape[1] or hm.shape[0] < 8:
            raise ValueError(f"{name} must be square with sides >= 8 (got shape {hm.shape}); pad it with flat "
                             "ground")
        if hm.size > MAX_HEIGHTFIELD_SAMPLES:
            raise ValueError(
                f"{name} has {hm.shape[0]} x {hm.shape[1]} = {hm.size} samples; at most {MAX_HEIGHTFIELD_SAMPLES} "
                "are allowed (PyBullet crashes beyond ~2.1 million): resample it to a coarser heightmap_cell_m")
        if not np.all(np.isfinite(hm)):
            raise ValueError(f"{name} must hold finite heights [m] (no NaN/inf)")
        if self.heightmap_cell_m is None:
            raise ValueError("heightmap_cell_m must be given with heightmap (allowed [0.02, 0.25] m)")
        span = (hm.shape[0] - 1) * self.heightmap_cell_m
        if abs(span - self.arena_size_m) > 1e-6:
            raise ValueError(
                f"{name} spans {span:.3f} m ((side - 1) * heightmap_cell_m) but arena_size_m={self.arena_size_m}:"
                f" set arena_size_m={span:g}")
        k = max(1, math.ceil(self.heightmap_cell_m / RULE_CELL_M - 1e-9))  # the env refines it (terrain.from_heightmap)
        if ((hm.shape[0] - 1) * k + 1) ** 2 > MAX_HEIGHTFIELD_SAMPLES:
            raise ValueError(
                f"heightmap_cell_m={self.heightmap_cell_m}: the env refines a map coarser than {RULE_CELL_M} m to "
                f"{self.heightmap_cell_m / k:.4g} m (the truth's rule cell), {(hm.shape[0] - 1) * k + 1} samples a "
                f"side, more than {MAX_HEIGHTFIELD_SAMPLES} in all: give a smaller map")
        datum = float(np.median(hm)) if self.heightmap_datum_m is None else float(self.heightmap_datum_m)
        top = float(np.max(hm)) - datum
        if top > self.altitude_m - 1.0:
            raise ValueError(
                f"heightmap_datum_m={self.heightmap_datum_m!r}: the heightmap rises {top:.3f} m above its z = 0 "
                f"(datum {datum:.3f} m{' = its median' if self.heightmap_datum_m is None else ''}), within 1 m of "
                f"the drone (altitude_m={self.altitude_m}): set heightmap_datum_m nearer the map's heights or "
                "raise altitude_m")
        reach = self.goal_radius_m + UGV_FOOTPRINT_RADIUS_M
        if 0.5 * span <= reach:  # start and goal are placed at least half the arena apart
            raise ValueError(f"goal_radius_m={self.goal_radius_m}: on a heightmap the start may lie half the arena "
                             f"({0.5 * span:.3f} m) from the goal, inside the goal disc plus the UGV's footprint "
                             f"({reach:.3f} m); allowed goal_radius_m < {0.5 * span - UGV_FOOTPRINT_RADIUS_M:.3f}")
        if not from_file:  # float maps as float64 (as before), integer ones as they are (heightmap_scale_m applies)
            integer = np.issubdtype(given.dtype, np.integer)
            copy = np.array(given, dtype=given.dtype if integer else np.float64, copy=True)
            copy.setflags(write=False)
            object.__setattr__(self, "heightmap", copy)
        if self.heightmap_texture_path is not None:
            from stereopath.envs.terrain_dem import load_texture

            load_texture(self.heightmap_texture_path, "heightmap_texture_path")
        if self.heightmap_texture is not None:
            tex = self.heightmap_texture
            if tex.ndim != 3 or tex.shape[2] != 3 or tex.dtype != np.uint8:
                raise ValueError("heightmap_texture must be an (H, W, 3) uint8 RGB image")
            tex = np.array(tex, copy=True)
            tex.setflags(write=False)
            object.__setattr__(self, "heightmap_texture", tex)

    def _changed(self, names: Sequence[str]) -> list[tuple[str, Any, Any]]:
        """(name, value, default) of each field of ``names`` set away from its dataclass default."""
        defaults = {f.name: f.default for f in dataclasses.fields(self)}
        return [(n, getattr(self, n), defaults[n]) for n in names if getattr(self, n) != defaults[n]]

    def _validate_terrain_family(self) -> None:
        """``dem_path`` goes with ``terrain="dem"`` (and must name a readable DEM), and only with it; a
        family's own fields (:data:`FAMILY_FIELDS`) differ from their defaults only in that family (a
        field the generator would not read is an error, not silently ignored)."""
        foreign = [name for name, families in FAMILY_FIELDS.items() if self.terrain not in families]
        for name, value, default in self._changed(foreign):
            allowed = " or ".join(repr(f) for f in FAMILY_FIELDS[name])
            raise ValueError(f"{name}={value!r} applies to terrain={allowed} only, not terrain={self.terrain!r}: "
                             f"leave it at its default {default!r}")
        if self.terrain == "dem":
            if self.dem_path is None:
                raise ValueError("dem_path=None: terrain='dem' needs dem_path, a DEM file (.npy, .npz, GeoTIFF/PNG)")
            from stereopath.envs.terrain_dem import MIN_DEM_SIDE, load_elevation

            dem = load_elevation(self.dem_path, "dem_path", self.heightmap_nodata)
            if min(dem.shape) < MIN_DEM_SIDE or not np.all(np.isfinite(dem)):
                raise ValueError(f"dem_path={self.dem_path!r}: the DEM must be a 2-D array of finite heights with "
                                 f"sides >= {MIN_DEM_SIDE} (got shape {dem.shape}; fill nodata cells first)")
        elif self.dem_path is not None:
            raise ValueError(f"dem_path={self.dem_path!r} is given but terrain={self.terrain!r}: set terrain='dem' "
                             "or leave dem_path None")

    def _normalise_json_forms(self) -> None:
        """Accept the JSON forms of the array and pair fields (lists), as ``EnvSpec.to_json`` writes them.

        ``heightmap`` / ``heightmap_texture`` given as nested lists become float64 / uint8 arrays and
        (min, max) pairs given as lists become tuples, so a spec read back with ``EnvSpec.from_json``
        builds the same config. Nothing else is converted: out-of-range values are still rejected below.
        """
        if isinstance(self.heightmap, (list, tuple)):
            object.__setattr__(self, "heightmap", np.asarray(self.heightmap, dtype=np.float64))
        if isinstance(self.heightmap_texture, (list, tuple)):
            tex = np.asarray(self.heightmap_texture)
            if tex.size and (not np.issubdtype(tex.dtype, np.integer) or tex.min() < 0 or tex.max() > 255):
                raise ValueError("heightmap_texture given as a list must hold integers in [0, 255]")
            object.__setattr__(self, "heightmap_texture", tex.astype(np.uint8))

    def to_kwargs(self) -> dict[str, Any]:
        """This config as JSON-safe ``gym.make`` keywords (arrays as nested lists, pairs as lists).

        ``StereoPathConfig(**cfg.to_kwargs()) == cfg`` (arrays compare equal element-wise).
        """
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, np.ndarray):
                v = v.tolist()
            elif isinstance(v, tuple):
                v = [x.item() if isinstance(x, np.generic) else x for x in v]
            elif isinstance(v, np.generic):
                v = v.item()
            out[f.name] = v
        return out

    # --- derived quantities (documented capability and margins) ------------------------------------
    @property
    def obstacle_min_flank_deg(self) -> float:
        """Flanks of hills and pits are at least this steep: 2x the climbable slope, >= 35 deg."""
        return max(35.0, 2.0 * self.ugv_climbable_slope_deg)

    @property
    def obstacle_min_relief_m(self) -> float:
        """Hills, pits and boxes rise/sink at least this much: 5x the climbable step."""
        return 5.0 * self.ugv_climbable_step_m

    @property
    def physics_dt_s(self) -> float:
        return 1.0 / self.physics_hz

    @property
    def control_dt_s(self) -> float:
        return 1.0 / self.control_hz

    @property
    def fx_px(self) -> float:
        return (self.image_height_px / 2.0) / math.tan(math.radians(self.fov_deg) / 2.0)



def _separation_hi(cfg: StereoPathConfig) -> float:
    return 0.9 * cfg.arena_size_m * 1.414


#: The validation table of :class:`StereoPathConfig`, in dependency order (a bound that reads another
#: field comes after it). Every dataclass field has an entry (a test checks this, and each rule).
FIELD_RULES: dict[str, FieldRule] = {
    "difficulty": FieldRule("choice", choices=DIFFICULTIES),
    "arena_size_m": FieldRule("float", 3.0, 40.0),
    "terrain_cell_m": FieldRule("float", 0.02, 0.25),
    "n_hills": FieldRule("int_pair", 0, 12),
    "n_pits": FieldRule("int_pair", 0, 12),
    "n_blocks": FieldRule("int_pair", 0, 12),
    "n_walls": FieldRule("int_pair", 0, 12),
    "n_distractors": FieldRule("int", 0, 6),
    "relief_radius_m": FieldRule("pair", 0.3, 3.0),
    "ugv_climbable_slope_deg": FieldRule("float", 5.0, 30.0),
    "ugv_climbable_step_m": FieldRule("float", 0.01, 0.1),
    "hill_height_m": FieldRule("pair", lambda c: c.obstacle_min_relief_m, 2.0),
    "pit_depth_m": FieldRule("pair", lambda c: c.obstacle_min_relief_m, 2.0),
    "flank_slope_deg": FieldRule("pair", lambda c: c.obstacle_min_flank_deg, 80.0),
    "block_size_m": FieldRule("pair", 0.2, 3.0),
    "block_height_m": FieldRule("pair", lambda c: c.obstacle_min_relief_m, 2.0),
    "wall_length_m": FieldRule("pair", 0.5, 6.0),
    "wall_thickness_m": FieldRule("float", 0.1, 1.0),
    "ground_relief_m": FieldRule("float", 0.0, lambda c: 0.5 * c.ugv_climbable_step_m),
    "p_relief_on_line": FieldRule("float", 0.0, 1.0),
    "p_box_on_line": FieldRule("float", 0.0, 1.0),
    # the upper bound against the arena's size is checked after all fields (generated scenes only)
    "start_goal_separation_m": FieldRule("pair", 1.0, 0.9 * 40.0 * 1.414),
    "goal_radius_m": FieldRule("float", 0.1, 1.5),
    "texture_px": FieldRule("choice", choices=(128, 256, 512, 1024, 2048)),
    "ground_texture": FieldRule("choice", choices=GROUND_TEXTURES),
    "sun_elevation_deg": FieldRule("opt_float", 5.0, 90.0),
    "sun_azimuth_deg": FieldRule("float", 0.0, 360.0),
    "sun_ambient": FieldRule("float", 0.0, 1.0),
    "heightmap": FieldRule("array"),
    "heightmap_cell_m": FieldRule("opt_float", 0.02, 0.25),
    "heightmap_texture": FieldRule("array"),
    "terrain": FieldRule("choice", choices=TERRAIN_FAMILIES),
    "terrain_relief_m": FieldRule("pair", 0.01, 5.0),
    "n_valleys": FieldRule("int_pair", 0, 12),
    "n_plateaus": FieldRule("int_pair", 0, 12),
    "n_mounds": FieldRule("int_pair", 0, 12),
    "n_ditches": FieldRule("int_pair", 0, 12),
    "n_rough_patches": FieldRule("int_pair", 0, 12),
    "near_limit_band_deg": FieldRule("float", 0.0, lambda c: c.ugv_climbable_slope_deg - 1.0),
    "ditch_width_m": FieldRule("pair", 0.02, 2.0),
    "ditch_depth_m": FieldRule("pair", 0.005, 2.0),
    "rough_step_scale": FieldRule("pair", 0.05, 10.0),
    "dem_path": FieldRule("path"),
    "dem_window_samples": FieldRule("pair", 8.0, 4096.0),
    "heightmap_datum_m": FieldRule("opt_float", -1e4, 1e4),
    "heightmap_path": FieldRule("path"),
    "heightmap_texture_path": FieldRule("path"),
    "heightmap_scale_m": FieldRule("opt_float", 0.0, 100.0, lo_open=True),
    "heightmap_nodata": FieldRule("opt_float", -1e39, 1e39),
    "ugv_max_speed_mps": FieldRule("float", 0.05, 3.0),
    "ugv_max_yaw_rate_radps": FieldRule("float", 0.1, 6.0),
    "ugv_max_accel_mps2": FieldRule("float", 0.05, 10.0),
    "ugv_max_jerk_mps3": FieldRule("float", 0.1, 100.0),
    "ugv_marker_id": FieldRule("int", 0, 49),
    "odom_scale_error_std": FieldRule("float", 0.0, 0.2),
    "odom_speed_noise_mps": FieldRule("float", 0.0, 0.5),
    "odom_yaw_rate_noise_radps": FieldRule("float", 0.0, 1.0),
    "altitude_m": FieldRule("float", 3.0, 60.0),
    "fov_deg": FieldRule("float", 20.0, 120.0),
    "image_width_px": FieldRule("int", 64, 2048),
    "image_height_px": FieldRule("int", 64, 2048),
    "baseline_m": FieldRule("float", 0.05, 5.0),
    "physics_hz": FieldRule("int", 60, 2000),
    "control_hz": FieldRule("int", 1, 100),
    "tracking_hz": FieldRule("float", 0.0, lambda c: float(c.control_hz)),
    "tracking_roi_px": FieldRule("int", 64, lambda c: min(c.image_width_px, c.image_height_px)),
    "image_noise_std": FieldRule("float", 0.0, 50.0),
    "baseline_error_m": FieldRule("float", lambda c: -0.5 * c.baseline_m, lambda c: 0.5 * c.baseline_m),
    "camera_jitter_m": FieldRule("float", 0.0, 0.5),
    "camera_jitter_deg": FieldRule("float", 0.0, 5.0),
    "privileged": FieldRule("bool"),
    "reward_progress_per_m": FieldRule("float", 0.0, 1e4),
    "reward_collision_penalty": FieldRule("float", 0.0, 1e4),
    "reward_time_penalty_per_s": FieldRule("float", 0.0, 1e4),
    "reward_success_bonus": FieldRule("float", 0.0, 1e4),
    "survey_in_observation": FieldRule("bool"),
    "render_width_px": FieldRule("int", 64, 2048),
    "render_height_px": FieldRule("int", 64, 2048),
}


#: fields that only one terrain family's generator reads: anywhere else they must keep their defaults
#: (``difficulty`` presets drop the blobs fields of their own definition for the other families)
FAMILY_FIELDS: dict[str, tuple[str, ...]] = {
    **{name: ("blobs", "mixed") for name in ("n_hills", "n_pits", "relief_radius_m", "hill_height_m", "pit_depth_m",
                                              "flank_slope_deg")},
    **{name: ("blobs",) for name in ("ground_relief_m", "p_relief_on_line", "p_box_on_line")},
    "terrain_relief_m": ("natural", "dem", "mixed"),
    "dem_window_samples": ("dem",),
    **{name: ("natural", "mixed") for name in ("n_valleys", "n_plateaus", "n_mounds", "n_ditches", "n_rough_patches",
                                               "near_limit_band_deg", "ditch_width_m", "ditch_depth_m",
                                               "rough_step_scale")},
}


#: fields a user heightmap scene does not read (``terrain.from_heightmap`` places the start and the goal on
#: the map and nothing else): with ``heightmap`` / ``heightmap_path`` they must keep their defaults
#: (``difficulty`` presets drop them from their own definition there)
HEIGHTMAP_UNUSED = ("n_hills", "n_pits", "n_blocks", "n_walls", "n_distractors", "relief_radius_m", "hill_height_m",
                    "pit_depth_m", "flank_slope_deg", "block_size_m", "block_height_m", "wall_length_m",
                    "wall_thickness_m", "ground_relief_m", "p_relief_on_line", "p_box_on_line",
                    "start_goal_separation_m")


def preset(difficulty: str = "default", **overrides: Any) -> StereoPathConfig:
    """The config of a difficulty preset, with ``overrides`` applied (unknown keys: ``TypeError``)."""
    if difficulty not in DIFFICULTIES:
        raise ValueError(f"difficulty={difficulty!r} is not one of {DIFFICULTIES}")
    base: dict[str, Any] = {}
    if difficulty == "easy":
        base = dict(n_hills=(1, 1), n_pits=(0, 1), n_blocks=(0, 1), n_walls=(0, 0), n_distractors=0,
                    p_relief_on_line=0.5, p_box_on_line=0.2)
    elif difficulty == "hard":
        base = dict(n_hills=(2, 3), n_pits=(2, 3), n_blocks=(2, 4), n_walls=(1, 2), n_distractors=3,
                    p_relief_on_line=1.0, p_box_on_line=0.8)
    elif difficulty in ("paper_scene1", "paper_scene2", "paper_scene3"):
        # V-REP scenes of the paper: blocks and walls on a floor, with relief; image sizes of Figs. 6-8.
        size = {"paper_scene1": (759, 763), "paper_scene2": (808, 814), "paper_scene3": (808, 814)}[difficulty]
        base = dict(image_width_px=size[0], image_height_px=size[1], n_hills=(1, 2), n_pits=(1, 1),
                    n_blocks=(2, 4), n_walls=(1, 2), p_relief_on_line=0.8, p_box_on_line=0.7)
        if difficulty == "paper_scene3":  # the scene where the UGV's width decides the route
            base.update(n_blocks=(4, 5), block_size_m=(0.5, 0.8))
    elif difficulty == "paper_scene4":
        # the laboratory scene: a 1500x1500 photograph from one camera moved along an axis (jitter)
        base = dict(image_width_px=1500, image_height_px=1500, n_hills=(1, 1), n_pits=(1, 1),
                    n_blocks=(2, 3), n_walls=(0, 1), camera_jitter_m=0.01, camera_jitter_deg=0.1)
    family = overrides.get("terrain", "blobs")
    base = {k: v for k, v in base.items() if family in FAMILY_FIELDS.get(k, (family,))}
    if overrides.get("heightmap") is not None or overrides.get("heightmap_path") is not None:
        base = {k: v for k, v in base.items() if k not in HEIGHTMAP_UNUSED}
    base["difficulty"] = difficulty
    base.update(overrides)
    return StereoPathConfig(**base)


def config_from_kwargs(**kwargs: Any) -> StereoPathConfig:
    """Build a config from ``gym.make`` keywords: ``config=`` or ``difficulty=`` plus overrides."""
    cfg = kwargs.pop("config", None)
    if cfg is not None:
        if not isinstance(cfg, StereoPathConfig):
            raise TypeError(f"config must be a StereoPathConfig, got {type(cfg).__name__}")
        return dataclasses.replace(cfg, **kwargs) if kwargs else cfg
    difficulty = kwargs.pop("difficulty", "default")
    return preset(difficulty, **kwargs)
