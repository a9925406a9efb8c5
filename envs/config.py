"""The one configuration object of StereoPath-v0.

Every option of the environment lives in :class:`StereoPathConfig`, a frozen dataclass validated in
``__post_init__``: a value out of range raises ``ValueError`` naming the field and its allowed range,
an unknown keyword raises ``TypeError`` (the dataclass constructor does that for us).

Difficulty presets are functions of a name (:func:`preset`), so ``gym.make("StereoPath-v0",
difficulty="hard", baseline_m=0.8)`` starts from the "hard" preset and overrides one field.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

Range = tuple[float, float]
IntRange = tuple[int, int]

#: Difficulty names accepted by :func:`preset` (the paper-shaped scenes are ``paper_scene1`` .. 4).
DIFFICULTIES = ("easy", "default", "hard", "paper_scene1", "paper_scene2", "paper_scene3", "paper_scene4")


def _check_range(name: str, value: float, lo: float, hi: float, *, lo_open: bool = False) -> None:
    ok = (lo < value if lo_open else lo <= value) and value <= hi
    if not (isinstance(value, (int, float, np.integer, np.floating)) and math.isfinite(value) and ok):
        left = "(" if lo_open else "["
        raise ValueError(f"{name}={value!r} is out of range; allowed {left}{lo}, {hi}]")


def _check_pair(name: str, pair: Any, lo: float, hi: float, *, integer: bool = False) -> None:
    if not (isinstance(pair, (tuple, list)) and len(pair) == 2):
        raise ValueError(f"{name}={pair!r} must be a (min, max) pair within [{lo}, {hi}]")
    a, b = pair
    for v in (a, b):
        if integer and not isinstance(v, (int, np.integer)):
            raise ValueError(f"{name}={pair!r} must hold integers within [{lo}, {hi}]")
        _check_range(name, v, lo, hi)
    if a > b:
        raise ValueError(f"{name}={pair!r}: min must not exceed max (allowed [{lo}, {hi}])")


@dataclass(frozen=True)
class StereoPathConfig:
    """All options of StereoPath-v0 (units in the names).

    UGV capability (documented, used by the generator's margins and by perception's thresholds):
    the UGV climbs slopes up to ``ugv_climbable_slope_deg`` and steps up to ``ugv_climbable_step_m``.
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
    # user terrain instead of the generator (2-D heights [m] and their cell size [m]; optional RGB texture)
    heightmap: np.ndarray | None = field(default=None, compare=False, repr=False)
    heightmap_cell_m: float | None = None
    heightmap_texture: np.ndarray | None = field(default=None, compare=False, repr=False)

    # --- UGV --------------------------------------------------------------------------------------
    ugv_max_speed_mps: float = 1.0  # [m/s] linear velocity limit (action saturates here)
    ugv_max_yaw_rate_radps: float = 1.0  # [rad/s] angular velocity limit
    ugv_max_accel_mps2: float = 1.0  # [m/s^2] for trajectory smoothing
    ugv_max_jerk_mps3: float = 4.0  # [m/s^3]
    ugv_climbable_slope_deg: float = 15.0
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
        self._normalise_json_forms()
        if self.difficulty not in DIFFICULTIES:
            raise ValueError(f"difficulty={self.difficulty!r} is not one of {DIFFICULTIES}")
        _check_range("arena_size_m", self.arena_size_m, 3.0, 40.0)
        _check_range("terrain_cell_m", self.terrain_cell_m, 0.02, 0.25)
        for name in ("n_hills", "n_pits", "n_blocks", "n_walls"):
            _check_pair(name, getattr(self, name), 0, 12, integer=True)
        if not isinstance(self.n_distractors, (int, np.integer)):
            raise ValueError(f"n_distractors={self.n_distractors!r} must be an integer in [0, 6]")
        _check_range("n_distractors", self.n_distractors, 0, 6)
        _check_pair("relief_radius_m", self.relief_radius_m, 0.3, 3.0)
        min_relief = self.obstacle_min_relief_m
        _check_pair("hill_height_m", self.hill_height_m, min_relief, 2.0)
        _check_pair("pit_depth_m", self.pit_depth_m, min_relief, 2.0)
        _check_pair("flank_slope_deg", self.flank_slope_deg, self.obstacle_min_flank_deg, 80.0)
        _check_pair("block_size_m", self.block_size_m, 0.2, 3.0)
        _check_pair("block_height_m", self.block_height_m, min_relief, 2.0)
        _check_pair("wall_length_m", self.wall_length_m, 0.5, 6.0)
        _check_range("wall_thickness_m", self.wall_thickness_m, 0.1, 1.0)
        _check_range("ground_relief_m", self.ground_relief_m, 0.0, 0.5 * self.ugv_climbable_step_m)
        _check_range("p_relief_on_line", self.p_relief_on_line, 0.0, 1.0)
        _check_range("p_box_on_line", self.p_box_on_line, 0.0, 1.0)
        _check_pair("start_goal_separation_m", self.start_goal_separation_m, 1.0, 0.9 * self.arena_size_m * 1.414)
        _check_range("goal_radius_m", self.goal_radius_m, 0.1, 1.5)
        if self.texture_px not in (128, 256, 512, 1024, 2048):
            raise ValueError(f"texture_px={self.texture_px!r} must be one of 128, 256, 512, 1024, 2048")
        if self.heightmap is not None:
            hm = np.asarray(self.heightmap)
            if hm.ndim != 2 or min(hm.shape) < 8 or not np.issubdtype(hm.dtype, np.floating):
                raise ValueError("heightmap must be a 2-D float array of heights [m] with both sides >= 8")
            if not np.all(np.isfinite(hm)):
                raise ValueError("heightmap must hold finite heights [m] (no NaN/inf)")
            if self.heightmap_cell_m is None:
                raise ValueError("heightmap_cell_m must be given with heightmap (allowed [0.02, 0.25] m)")
            _check_range("heightmap_cell_m", self.heightmap_cell_m, 0.02, 0.25)
            if self.heightmap_texture is not None:
                tex = np.asarray(self.heightmap_texture)
                if tex.ndim != 3 or tex.shape[2] != 3 or tex.dtype != np.uint8:
                    raise ValueError("heightmap_texture must be an (H, W, 3) uint8 RGB image")
        elif self.heightmap_cell_m is not None or self.heightmap_texture is not None:
            raise ValueError("heightmap_cell_m / heightmap_texture need heightmap to be given")

        _check_range("ugv_max_speed_mps", self.ugv_max_speed_mps, 0.05, 3.0)
        _check_range("ugv_max_yaw_rate_radps", self.ugv_max_yaw_rate_radps, 0.1, 6.0)
        _check_range("ugv_max_accel_mps2", self.ugv_max_accel_mps2, 0.05, 10.0)
        _check_range("ugv_max_jerk_mps3", self.ugv_max_jerk_mps3, 0.1, 100.0)
        _check_range("ugv_climbable_slope_deg", self.ugv_climbable_slope_deg, 5.0, 30.0)
        _check_range("ugv_climbable_step_m", self.ugv_climbable_step_m, 0.01, 0.1)
        if not isinstance(self.ugv_marker_id, (int, np.integer)):
            raise ValueError(f"ugv_marker_id={self.ugv_marker_id!r} must be an integer in [0, 49]")
        _check_range("ugv_marker_id", self.ugv_marker_id, 0, 49)
        _check_range("odom_scale_error_std", self.odom_scale_error_std, 0.0, 0.2)
        _check_range("odom_speed_noise_mps", self.odom_speed_noise_mps, 0.0, 0.5)
        _check_range("odom_yaw_rate_noise_radps", self.odom_yaw_rate_noise_radps, 0.0, 1.0)

        _check_range("altitude_m", self.altitude_m, 3.0, 60.0)
        _check_range("fov_deg", self.fov_deg, 20.0, 120.0)
        for name in ("image_width_px", "image_height_px"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)):
                raise ValueError(f"{name}={v!r} must be an integer in [64, 2048]")
            _check_range(name, v, 64, 2048)
        _check_range("baseline_m", self.baseline_m, 0.05, 5.0)
        _check_range("tracking_hz", self.tracking_hz, 0.0, float(self.control_hz))
        if not isinstance(self.tracking_roi_px, (int, np.integer)):
            raise ValueError(f"tracking_roi_px={self.tracking_roi_px!r} must be an integer")
        _check_range("tracking_roi_px", self.tracking_roi_px, 64, min(self.image_width_px, self.image_height_px))
        _check_range("image_noise_std", self.image_noise_std, 0.0, 50.0)
        _check_range("baseline_error_m", self.baseline_error_m, -0.5 * self.baseline_m, 0.5 * self.baseline_m)
        _check_range("camera_jitter_m", self.camera_jitter_m, 0.0, 0.5)
        _check_range("camera_jitter_deg", self.camera_jitter_deg, 0.0, 5.0)

        for name in ("physics_hz", "control_hz"):
            if not isinstance(getattr(self, name), (int, np.integer)):
                raise ValueError(f"{name}={getattr(self, name)!r} must be an integer")
        _check_range("physics_hz", self.physics_hz, 60, 2000)
        _check_range("control_hz", self.control_hz, 1, 100)
        if self.physics_hz % self.control_hz != 0:
            raise ValueError(
                f"physics_hz={self.physics_hz} must be a multiple of control_hz={self.control_hz}"
            )
        if not isinstance(self.privileged, bool):
            raise ValueError(f"privileged={self.privileged!r} must be a bool")
        for name in ("reward_progress_per_m", "reward_collision_penalty", "reward_time_penalty_per_s",
                     "reward_success_bonus"):
            _check_range(name, getattr(self, name), 0.0, 1e4)
        if not isinstance(self.survey_in_observation, bool):
            raise ValueError(f"survey_in_observation={self.survey_in_observation!r} must be True or False")
        for name in ("render_width_px", "render_height_px"):
            v = getattr(self, name)
            if not isinstance(v, (int, np.integer)) or isinstance(v, bool):
                raise ValueError(f"{name}={v!r} must be an integer in [64, 2048]")
            _check_range(name, v, 64, 2048)
        half_view = self.altitude_m * math.tan(math.radians(self.fov_deg) / 2.0)
        aspect = self.image_width_px / self.image_height_px
        need = self.arena_size_m / 2.0 + 0.5 * (self.baseline_m + abs(self.baseline_error_m))
        if min(half_view, half_view * aspect) < need * 1.02:
            raise ValueError(
                f"the arena ({self.arena_size_m} m) must lie in view of both cameras: raise altitude_m "
                f"({self.altitude_m}) or fov_deg ({self.fov_deg}), or shrink arena_size_m/baseline_m"
            )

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
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, list) and len(v) == 2 and f.name not in ("heightmap", "heightmap_texture"):
                object.__setattr__(self, f.name, tuple(v))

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
