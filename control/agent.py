"""The closed-loop agent: perceive, plan, smooth at reset; localise and track at every step.

``Agent.reset(obs, info)`` runs perception on the stereo survey pair (pixels + calibration only),
builds a planning problem on the stereo (depth-aware) or single-image (depth-blind) map, plans,
and smooths the waypoints with ruckig. ``Agent.act(obs)`` predicts the pose with the wheel
odometry, corrects it with the ArUco fix of each new tracking image (EKF, gated), and returns the
controller's command (regulated pure pursuit by default). The planner and the controller are
plug-ins found by spec (``AgentConfig.planner`` / ``.controller``: a built-in name, an entry point,
or ``"module:Class"``); the agent uses them only through their protocols
(:class:`stereopath.planning.problem.Planner`, :mod:`stereopath.control.protocol`). Failures of
perception or planning are an ``AgentStatus`` with a reason; ``act`` then returns a stop command.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from stereopath.control.limits import MotionLimits
from stereopath.control.localization import LocalizationConfig, PoseEKF
from stereopath.control.protocol import Controller, TrajectoryProgress, as_command
from stereopath.control.pure_pursuit import PurePursuitConfig
from stereopath.control.registry import DEFAULT_CONTROLLER, controller_accepts_seed, make_controller
from stereopath.control.simplify import simplify_polyline
from stereopath.control.smoothing import Trajectory, smooth_path
from stereopath.planning.inflate import inflate_occupancy
from stereopath.planning.path_check import path_is_collision_free
from stereopath.planning.problem import Features, GridMap, PlanProblem, PlanResult, TerrainMaps
from stereopath.planning.registry import make_planner, planner_accepts_seed

MAP_KINDS = ("depth-aware", "depth-blind")


@dataclass(frozen=True)
class AgentConfig:
    """Which planner on which map, which controller, and the agent's own seed (for sampling planners).

    ``planner`` / ``controller``: specs (a built-in name, an entry point, or ``"module:Class"``).
    ``controller_options`` go to the controller's constructor; for the default ``pure_pursuit``
    without options, ``pure_pursuit`` (a PurePursuitConfig) is its configuration.
    """

    planner: str = "image_based"
    map_kind: str = "depth-aware"
    seed: int = 0
    planner_options: tuple[tuple[str, Any], ...] = ()
    controller: str = DEFAULT_CONTROLLER
    controller_options: tuple[tuple[str, Any], ...] = ()
    use_tracking_fixes: bool = True
    # depth-aware maps: also plan around perception's vehicle (C-space) grid, SceneModel.vehicle_obstacles
    # (PlanProblem.vehicle_map); False = the geometric grid alone, as before this field existed
    plan_on_vehicle_map: bool = True
    # the vehicle grid's cells grown by this before planning [m]: its C-space edge is only as sharp as the
    # smoothed perceived heights (chosen on natural seeds 0-19 among 0-0.25 m, README "Closed loop on
    # natural relief and DEM windows")
    vehicle_map_margin_m: float = 0.19
    # progress checker (as Nav2's): give up when the remaining path shrank less than this in that time
    progress_min_m: float = 0.10
    progress_timeout_s: float = 8.0
    pure_pursuit: PurePursuitConfig = field(default_factory=PurePursuitConfig)
    localization: LocalizationConfig = field(default_factory=LocalizationConfig)

    def __post_init__(self) -> None:
        if self.map_kind not in MAP_KINDS:
            raise ValueError(f"map_kind={self.map_kind!r} must be one of {MAP_KINDS}")
        if not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise ValueError(f"seed={self.seed!r} must be an integer >= 0")
        if not (0.0 < self.progress_min_m <= 10.0):
            raise ValueError(f"progress_min_m={self.progress_min_m!r} must be in (0, 10] m")
        if not (0.5 <= self.progress_timeout_s <= 600.0):
            raise ValueError(f"progress_timeout_s={self.progress_timeout_s!r} must be in [0.5, 600] s")
        if not isinstance(self.plan_on_vehicle_map, bool):
            raise ValueError(f"plan_on_vehicle_map={self.plan_on_vehicle_map!r} must be True or False")
        m = self.vehicle_map_margin_m
        if isinstance(m, bool) or not isinstance(m, (int, float)) or not (0.0 <= m <= 1.0):
            raise ValueError(f"vehicle_map_margin_m={m!r} must be a number in [0, 1] m")


@dataclass
class AgentStatus:
    """The outcome of ``Agent.reset``: ``ok`` or a ``reason`` the episode ends on."""

    ok: bool
    reason: str | None = None
    perception_s: float = math.nan  # [s] each stage's wall time less numba's compile time in it
    planning_s: float = math.nan
    smoothing_s: float = math.nan
    compile_s: float = 0.0  # [s] numba's JIT compiles and cache loads during reset (stereopath.provenance)
    # how the plan used perception's vehicle grid: "margin M m" (grown by M), "off" (the geometric grid alone)
    vehicle_map: str = "off"


def grow(mask: np.ndarray, margin_m: float, cell_size_m: float) -> np.ndarray:
    """``mask`` dilated by a disc of radius ``margin_m`` (no change at 0)."""
    r = int(round(margin_m / cell_size_m))
    if r <= 0:
        return mask
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    return cv2.dilate(mask.astype(np.uint8), disc).astype(bool)


class Agent:
    """Perception -> planner -> ruckig -> EKF + regulated pure pursuit (see the module docstring)."""

    def __init__(self, config: AgentConfig, ugv: dict[str, Any]) -> None:
        self.config = config
        self.ugv = dict(ugv)
        self.limits = MotionLimits(
            max_speed_mps=float(ugv["max_speed_mps"]), max_accel_mps2=float(ugv["max_accel_mps2"]),
            max_jerk_mps3=float(ugv["max_jerk_mps3"]), max_yaw_rate_radps=float(ugv["max_yaw_rate_radps"]),
        )
        self.scene: Any = None
        self.plan: PlanResult | None = None
        self.trajectory: Trajectory | None = None
        self.start_pose: np.ndarray | None = None
        self.goal_xy: np.ndarray | None = None
        self.status: AgentStatus | None = None
        self._clock: Any = None  # the CompileClock of a reset in progress (stereopath.provenance)
        self._ekf: PoseEKF | None = None
        self._controller: Controller | None = None
        self._progress: TrajectoryProgress | None = None  # for controllers that report no remaining_m
        self._calibration: dict | None = None
        self._last_time_s = 0.0
        self._last_fix_time_s = -1.0
        self.fixes_accepted = 0
        self.fixes_rejected = 0
        self.gave_up: str | None = None  # why the agent stopped trying (e.g. no progress), or None
        self._progress_ref: tuple[float, float] | None = None  # (time [s], remaining path [m])
        self._waypoints: np.ndarray | None = None  # the smoothed trajectory's waypoints [m]
        self._inflated: tuple[np.ndarray, GridMap] | None = None  # the footprint-inflated map they avoid
        self._reinits_seen = 0  # EKF re-initialisations the tracking has rejoined the path after
        self.rejoins = 0  # trajectories rebuilt from a re-initialised pose

    # --- reset: perceive, plan, smooth --------------------------------------------------------------
    def reset(self, obs: dict[str, np.ndarray], info: dict[str, Any]) -> AgentStatus:
        """Perceive, plan and smooth; the status says how it went and what each stage took (numba's
        compile time, the first call's in a process, apart: ``compile_s``)."""
        from stereopath.provenance import CompileClock

        with CompileClock() as clock:
            self._clock = clock
            try:
                return self._reset(obs, info)
            finally:
                if self.status is not None:
                    self.status.compile_s = clock.seconds
                self._clock = None

    def _own_s(self, t0: float, c0: float) -> float:
        """Wall time since ``t0`` less numba's compile time since the clock read ``c0`` [s]."""
        compiled = self._clock.seconds - c0 if self._clock is not None else 0.0
        return time.perf_counter() - t0 - compiled

    def _compiled_s(self) -> float:
        return self._clock.seconds if self._clock is not None else 0.0

    def _reset(self, obs: dict[str, np.ndarray], info: dict[str, Any]) -> AgentStatus:
        from stereopath.perception import MarkerNotFoundError, PerceptionError, perceive

        self._calibration = info["calibration"]
        cfg = self.config
        status = AgentStatus(ok=False)
        self.status = status
        t0, c0 = time.perf_counter(), self._compiled_s()
        # the survey pair is in the observation, or (survey_in_observation=False) in reset's info
        survey = obs if "left" in obs else info["survey"]
        try:
            scene = perceive(survey["left"], survey["right"], self._calibration, self._perception_config())
        except PerceptionError as err:
            status.perception_s = self._own_s(t0, c0)
            status.reason = f"perception_failed: {err}"
            return status
        self.scene = scene
        uses_vehicle = self._uses_vehicle_map()  # computes perception's vehicle grid (first use): perception's time
        status.perception_s = self._own_s(t0, c0)
        if scene.start is None:
            status.reason = f"perception_failed: {scene.start_error or MarkerNotFoundError.__name__}"
            return status
        if scene.goal is None:
            status.reason = f"perception_failed: {scene.goal_error or 'goal not found'}"
            return status
        self.start_pose = np.array([scene.start.x_m, scene.start.y_m, scene.start.yaw_rad])
        self.goal_xy = np.array([scene.goal.x_m, scene.goal.y_m])
        t1, c1 = time.perf_counter(), self._compiled_s()
        planner = make_planner(cfg.planner, **self._planner_options())
        # on the vehicle map grown by its margin; where that leaves no path, without the margin, then on
        # the geometric grid alone (a false C-space obstacle must not end the run; each try is reported)
        margins: list[float | None] = [cfg.vehicle_map_margin_m, 0.0, None] if uses_vehicle else [None]
        for margin in dict.fromkeys(margins):
            problem = self._problem(scene, margin)
            plan = planner.plan(problem)
            status.vehicle_map = "off" if margin is None else f"margin {margin:.2f} m"
            if plan.success:
                break
        status.planning_s = self._own_s(t1, c1)
        self.plan = plan
        if not plan.success:
            status.reason = f"planning_failed: {plan.reason}"
            return status
        grid = problem.selected_map
        assert grid is not None
        inflated = problem.blocked_cells()  # the cells the planner avoided: the footprint inflation (+ vehicle map)
        assert inflated is not None
        if problem.vehicle_map is not None and not path_is_collision_free(grid, inflated, plan.waypoints_m,
                                                                          grid.cell_size_m / 4.0):
            # a planner that ignores PlanProblem.vehicle_map (an outside planner): smooth on its own map
            inflated = inflate_occupancy(grid.occupied, problem.footprint_radius_m, grid.cell_size_m,
                                         outside_occupied=problem.outside_is_obstacle)
            status.vehicle_map += " (ignored by the planner)"
        t2, c2 = time.perf_counter(), self._compiled_s()
        try:
            # grid planners return staircases: drop the vertices a straight chord on free cells can skip
            waypoints = simplify_polyline(plan.waypoints_m, tolerance_m=0.05, occupancy=inflated,
                                          cell_size_m=grid.cell_size_m, origin_m=grid.origin_m)
            self.trajectory = smooth_path(waypoints, self.limits, occupancy=inflated,
                                          cell_size_m=grid.cell_size_m, origin_m=grid.origin_m)
            self._waypoints, self._inflated = np.asarray(waypoints, dtype=float), (inflated, grid)
        except ValueError as err:
            status.smoothing_s = self._own_s(t2, c2)
            status.reason = f"smoothing_failed: {err}"
            return status
        status.smoothing_s = self._own_s(t2, c2)
        self._controller = make_controller(cfg.controller, self.trajectory, self.limits, **self._controller_options())
        self._progress = None
        self._ekf = PoseEKF(*self.start_pose, config=cfg.localization)
        self._last_time_s = float(obs["time_s"][0])
        self._last_fix_time_s = float(obs["tracking_time_s"][0])
        status.ok = True
        return status

    def _perception_config(self) -> Any:
        from stereopath.perception.config import PROCESS_TUNING, PerceptionConfig

        # the agent runs perception as its process's main job: it opts in to the process-wide speed settings
        return PerceptionConfig.from_ugv_info(self.ugv, **PROCESS_TUNING)

    def _planner_options(self) -> dict[str, Any]:
        """The planner's options; ``seed`` added when its constructor takes one (and no rng is given)."""
        opts = dict(self.config.planner_options)
        if "seed" not in opts and "rng" not in opts and planner_accepts_seed(self.config.planner):
            opts["seed"] = int(self.config.seed)
        return opts

    def _controller_options(self) -> dict[str, Any]:
        cfg = self.config
        opts = dict(cfg.controller_options)
        if cfg.controller == DEFAULT_CONTROLLER and not opts:
            opts["config"] = cfg.pure_pursuit
        if "seed" not in opts and "rng" not in opts and controller_accepts_seed(cfg.controller):
            opts["seed"] = int(cfg.seed)
        return opts

    def _uses_vehicle_map(self) -> bool:
        return (self.config.plan_on_vehicle_map and self.config.map_kind == "depth-aware"
                and self.scene is not None and self.scene.vehicle_obstacles is not None)

    def _problem(self, scene: Any, vehicle_margin_m: float | None = None) -> PlanProblem:
        """The planning query; ``vehicle_margin_m`` (None: none) adds the vehicle grid grown by it."""
        stereo = GridMap(np.asarray(scene.obstacles, dtype=bool), scene.grid.cell_size_m, scene.grid.origin_m)
        image = GridMap(np.asarray(scene.image_occupancy, dtype=bool), scene.grid.cell_size_m, scene.grid.origin_m)
        feats = Features(scene.features.candidates_m, scene.features.segments_m,
                         scene.features.candidate_source)
        vehicle = None
        if vehicle_margin_m is not None and scene.vehicle_obstacles is not None:
            vehicle = GridMap(grow(np.asarray(scene.vehicle_obstacles, dtype=bool), vehicle_margin_m,
                                   scene.grid.cell_size_m), scene.grid.cell_size_m, scene.grid.origin_m)
        return PlanProblem(stereo_map=stereo, image_map=image, start_xy_m=tuple(self.start_pose[:2]),
                           vehicle_map=vehicle,
                           goal_xy_m=tuple(self.goal_xy), footprint_radius_m=float(self.ugv["footprint_radius_m"]),
                           start_yaw_rad=float(self.start_pose[2]), features=feats, map_kind=self.config.map_kind,
                           terrain=TerrainMaps.from_scene(scene))

    # --- act: localise and track ------------------------------------------------------------------
    def act(self, obs: dict[str, np.ndarray], pose_override: tuple[float, float, float] | None = None) -> np.ndarray:
        """The action for this step. ``pose_override`` (evaluation harnesses only) makes the
        controller track from that pose instead of the EKF's estimate — e.g. the true pose, to measure
        the controller alone; the EKF still runs so its error can be measured."""
        if self._ekf is None or self._controller is None or self.gave_up is not None:
            return np.zeros(2, np.float32)
        t = float(obs["time_s"][0])
        dt = t - self._last_time_s
        if dt > 0:
            v, w = (float(x) for x in obs["odometry"])
            self._ekf.predict(v, w, dt)
        self._last_time_s = t
        t_fix = float(obs["tracking_time_s"][0])
        # progress is judged at poses a fix has just anchored (with fixes): between fixes a UGV stuck with
        # its wheels spinning drives the odometry's estimate on, which is not progress
        anchored = not self.config.use_tracking_fixes
        if self.config.use_tracking_fixes and t_fix > self._last_fix_time_s:
            self._last_fix_time_s = t_fix
            fix = self._marker_fix(obs["tracking"], obs["tracking_origin_px"])
            if fix is not None:
                if self._ekf.update_fix(*fix):
                    self.fixes_accepted += 1
                    anchored = True
                else:
                    self.fixes_rejected += 1
            if self._ekf.n_reinitialisations > self._reinits_seen:
                self._reinits_seen = self._ekf.n_reinitialisations
                self._rejoin(*self._ekf.pose[:2])
        x, y, yaw = self._ekf.pose if pose_override is None else pose_override
        cfg = self.config
        cmd, remaining = as_command(self._controller.step((x, y, yaw), dt if dt > 0 else 0.05), cfg.controller)
        if remaining is None:
            if self._progress is None:
                assert self.trajectory is not None
                self._progress = TrajectoryProgress(self.trajectory.pos_m)
            remaining = self._progress.remaining_m((x, y))
        if self._progress_ref is None or (anchored and self._progress_ref[1] - remaining >= cfg.progress_min_m):
            self._progress_ref = (t, remaining)
        elif t - self._progress_ref[0] > cfg.progress_timeout_s:
            # done and still running: the env did not see the goal reached (the estimate ended the path)
            self.gave_up = ("stopped: the path was tracked to its end but the goal was not reached" if cmd.done else
                            f"stuck: the remaining path shrank less than {cfg.progress_min_m} m "
                            f"in {cfg.progress_timeout_s} s")
            return np.zeros(2, np.float32)
        return np.array([cmd.v_mps, cmd.omega_radps], np.float32)

    def _rejoin(self, x_m: float, y_m: float) -> None:
        """After the EKF re-initialised (the estimate jumped to the fixes), track the plan again from there.

        The controller's progress along the path never moves back, and may have run ahead (or to the
        end) while it followed the wrong estimate; so a new trajectory is smoothed from the pose through
        the waypoints after the closest segment, on the same inflated map. If that fails (the pose lies
        on an inflated cell), the old trajectory is kept.
        """
        if self._waypoints is None or self._inflated is None or len(self._waypoints) < 2:
            return
        wps, p = self._waypoints, np.array([x_m, y_m])
        a, b = wps[:-1], wps[1:]
        ab = b - a
        t = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12), 0.0, 1.0)
        j = int(np.argmin(np.linalg.norm(a + t[:, None] * ab - p, axis=1)))
        new = np.vstack([p, wps[j + 1:]])
        if np.linalg.norm(new[1] - new[0]) < 0.05:  # on a waypoint: start there
            new = new[1:] if len(new) > 2 else new
            new[0] = p
        inflated, grid = self._inflated
        try:
            traj = smooth_path(new, self.limits, occupancy=inflated, cell_size_m=grid.cell_size_m,
                               origin_m=grid.origin_m)
        except ValueError:
            return
        self.trajectory = traj
        self._controller = make_controller(self.config.controller, traj, self.limits, **self._controller_options())
        self._progress = None
        # the progress checker keeps its clock: a rejoin is not progress (a UGV stuck in a pit that keeps
        # re-initialising must still give up), only driving the new path down is
        if self._progress_ref is not None:
            self._progress_ref = (self._progress_ref[0], traj.path_length_m)
        self.rejoins += 1

    def _marker_fix(self, image: np.ndarray, origin_px: np.ndarray) -> tuple[float, float, float] | None:
        from stereopath.perception import detect_start

        assert self._calibration is not None
        cal = dict(self._calibration)
        u0, v0 = (float(o) for o in origin_px)
        k = np.array(cal["K"], dtype=float)
        k[0, 2] -= u0
        k[1, 2] -= v0
        cal.update(K=k, cx=float(k[0, 2]), cy=float(k[1, 2]), image_size=(image.shape[1], image.shape[0]))
        scene = self.scene
        body_r = float(self.ugv["footprint_radius_m"])
        # the marker stands on the perceived ground under the UGV (not on Z = 0: relief moves the fix)
        ground = (lambda x, y: float(scene.ground_z_at(np.array([[x, y]]), body_r)[0])) if scene is not None else 0.0
        pose = detect_start(image, cal, self._perception_config(), ground)
        if pose is None:
            return None
        return float(pose.x_m), float(pose.y_m), float(pose.yaw_rad)

    def pose_estimate(self) -> tuple[float, float, float]:
        if self._ekf is None:
            return (math.nan, math.nan, math.nan)
        return self._ekf.pose

    def features_px(self) -> dict[str, np.ndarray]:
        """Detected features in left-image pixels, for drawing."""
        if self.scene is None:
            return {}
        f = self.scene.features
        return {"image_corners_px": f.image_corners_px, "disparity_corners_px": f.disparity_corners_px,
                "segment_endpoints_px": f.segment_endpoints_px}
