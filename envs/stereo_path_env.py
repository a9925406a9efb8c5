"""StereoPath-v0: a UAV's stereo survey of a procedural terrain and a UGV to drive across it."""

from __future__ import annotations

import dataclasses
import math
import os
import sys
import time
from typing import Any

import cv2
import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.envs.registration import EnvSpec

from stereopath.envs.cameras import PinholeCamera, StereoRig, make_rig, nadir_camera, rotation_xyz
from stereopath.envs.config import UGV_FOOTPRINT_RADIUS_M, StereoPathConfig, config_from_kwargs
from stereopath.envs.physical_events import PhysicalEventDetector, no_events
from stereopath.envs.scoring import Scorer
from stereopath.envs.sim import BASE_HEIGHT_M, Sim, body_velocity, wheel_targets
from stereopath.envs.terrain import PIT, Terrain, generate
from stereopath.vehicle import UGV

TRAPPED_SINK_M = 0.10  # [m] base this far below its resting height on the pit's rim = trapped
TIPPED_ANGLE_RAD = math.radians(60.0)
MAX_TIME_S = 1.0e6  # upper bound of the time fields of the observation space


class StereoPathEnv(gym.Env):
    """A drone's stereo survey of a terrain with hills, pits and boxes; drive the UGV to the goal.

    **Scene.** At ``reset`` a seeded generator builds a PyBullet heightfield (flat ground, hills and
    pits with flanks steeper than the UGV can climb) with blue box obstacles, a yellow goal disc,
    goal-like distractor discs and a differential-drive UGV carrying an ArUco marker. A drone hovers
    at ``altitude_m`` with a calibrated, downward-looking stereo rig (horizontal baseline).
    One texture covers ground, hills and pits under flat light: only stereo depth reveals relief.

    **Observation** (``Dict``; nothing in it is ground truth unless ``privileged=True``):

    - ``left``, ``right``: the stereo survey pair taken at reset, ``(H, W, 3)`` uint8 RGB, repeated
      (as fresh copies) at every step. With ``survey_in_observation=False`` they are left out of the
      observation (space and values) and handed out once, in reset's ``info["survey"]`` =
      ``{"left", "right"}`` -- for RL and vector envs, which otherwise copy ~3.8 MB per env and step.
    - ``tracking``: the drone's latest tracking image of the UGV, ``(R, R, 3)`` uint8, a window of the
      left camera's sensor (``tracking_roi_px``); rendered at ``tracking_hz``, between renders the
      last image is repeated. ``tracking_origin_px`` = (u0, v0) of that window on the full sensor, so a
      window pixel (u, v) is sensor pixel (u + u0, v + v0) with the calibration's K.
      ``tracking_time_s``: simulated time of that image. The window follows the drone's own marker
      tracker (OpenCV ArUco on the previous tracking image); when it loses the marker it renders the
      whole sensor once to re-acquire it. The window never uses the true pose.
    - ``odometry``: measured wheel odometry over the last control step, (v [m/s], omega [rad/s]), with a
      per-episode scale error (slip/wheel radius) and white noise.
    - ``time_s``: simulated time.
    - privileged only: ``ugv_pose`` (x, y, yaw) and ``goal_xy`` — the truth, for RL users.

    ``info`` at reset holds ``calibration`` (K, fx, fy, cx, cy, baseline_m, image_size,
    camera_height_m, left_pose, right_pose: the *calibrated* rig; robustness options make the truth
    differ), ``tracking_roi_px``, ``ugv`` (documented capability and limits), ``obstacles``
    (``{kind: {"requested": n, "placed": m}}`` for hill, pit, block, wall: a crowded arena may hold
    fewer than the config's ranges drew; {} for a user heightmap) and ``score``.

    **Action**: ``Box([-v_max, -w_max], [v_max, w_max])`` = (linear velocity [m/s], angular velocity
    [rad/s]). A non-finite action raises ``ValueError``; a finite action beyond the limits saturates
    at the limit like a motor does (``info["action_saturated"]`` says when). Wheel velocity motors,
    physics at ``physics_hz`` (240), control at ``control_hz`` (20).

    **Reward**: ``reward_progress`` (decrease of the true distance to the goal times
    ``reward_progress_per_m``) ``+ reward_collision`` (minus ``reward_collision_penalty`` per new pit,
    hill or box collision) ``+ reward_time`` (minus ``reward_time_penalty_per_s`` per second)
    ``+ reward_success`` (``reward_success_bonus`` on reaching the goal, after collisions too: they
    already paid their penalty); each part in ``info``.

    **Termination**: goal reached (UGV centre within ``goal_radius_m`` of the goal centre); trapped in
    a pit (centre over a pit and the base 10 cm below its resting height on the pit's rim: the median
    ground height beside that pit region, so on relief a pit is judged against its own rim); tipped
    over (roll or pitch above 60 deg); left the arena.
    ``info["termination"]`` names it. A pit, hill or box collision or a physical event does not end the episode.
    Truncation: ``max_episode_steps`` (1200 = 60 s at 20 Hz) by Gymnasium's ``TimeLimit``. A ``step``
    after termination or truncation (or before the first ``reset``) raises
    ``gymnasium.error.ResetNeeded``: the env refuses a step after it terminated, and the
    :class:`EpisodeGuard` that the registration wraps around the ``TimeLimit`` one after truncation.

    **Score**: ``info["score"]`` at every step, cumulative: ``success`` (the goal reached with no pit,
    hill or box collision and no physical event, as BARN counts a collision as a failure),
    ``reached_goal`` (the goal reached, collisions and events or not), ``time_s``, ``path_length_m``,
    ``collisions`` {pit, hill, box} (distinct entries / contacts: a pit or hill entry is the centre's
    arrival on a cell whose truth fails at the UGV's nearest truth heading, 16 of them, after a step where
    it did not; ``envs/scoring.py``), ``optimal_length_m`` (shortest feasible route to the goal disc: the
    shorter of the heading-aware 8-connected route and the any-angle route through cells that pass at every
    heading, to its centre minus its radius; ``envs/route.py``), ``barn_score`` (0 unless ``success``),
    ``termination``, ``physical_events`` {stall, tip, wheel_loss, body_contact} (exactly these keys:
    entries, each counted once per rising edge like collisions, measured in PyBullet at every physics substep by
    :class:`~stereopath.envs.physical_events.PhysicalEventDetector`, the criteria of
    ``benchmarks/truth_vs_physics.py``): *stall* = less than 0.10 m of progress along the heading over
    the last 2.0 s while the commanded travel (integral of ``|v|``) over them was at least 0.2 m (never
    when turning in place or standing); *tip* = the body's up axis more than 40 deg from vertical;
    *wheel_loss* = a driven wheel without a terrain contact point (<= 1 mm) for 0.25 s in a row;
    *body_contact* = the chassis touching the terrain (<= 1 mm) for 0.1 s in a row.

    **Determinism**: ``reset(seed=s)`` gives the same observation, info and (for the same actions)
    step stream whatever the env did before: every episode runs on a new PyBullet client
    (:meth:`Sim.reset_world <stereopath.envs.sim.Sim.reset_world>`), so no texture, body or cache
    of an earlier episode survives.

    **Reset options**: ``{"ugv_pose": (x, y, yaw)}`` puts the UGV there instead of the generated start
    (scripted scenarios and tests; the generator's feasibility guarantee then no longer applies); a pose
    within ``goal_radius_m`` + the footprint radius of the goal is refused (ValueError).

    **Ground truth** for evaluation code and tests: ``env.unwrapped.ground_truth()``.

    **Rendering**: ``render_mode="rgb_array"``: ``render()`` returns a top view with the UGV's trail,
    ``render_width_px`` x ``render_height_px`` (400 x 400). ``render_mode="human"``: PyBullet's own GUI
    window of that size, updated at every reset and step and paced to real time (``render_fps``); it
    needs a display (on Linux ``DISPLAY`` or ``WAYLAND_DISPLAY``; without one the constructor raises
    ``RuntimeError`` saying so) and PyBullet allows one GUI per process. ``metadata["render_fps"]`` is
    per instance and equals ``control_hz`` (one frame per step), so ``RecordVideo`` (``pip install
    "stereopath[video]"``: moviepy) writes real-time videos. An instance's ``metadata["render_modes"]``
    lists the modes this process can open: ``"human"`` only where there is a display (the class lists
    both, so ``gym.make`` accepts ``"human"`` and the constructor says what is missing).

    **Spec and pickling**: ``env.spec`` keeps its ``gym.make`` keywords in JSON form (arrays such as
    ``heightmap`` as nested lists, a ``config=`` object as its fields), so ``env.spec.to_json()`` works
    and ``gym.make(EnvSpec.from_json(...))`` builds the same config. ``pickle``/``copy.deepcopy`` of an
    env give the env as constructed -- same config, render mode and random generator state -- but not
    the episode in progress: PyBullet's world lives in a process-local physics client that cannot be
    serialised, so the copy must be ``reset()`` before ``step()``.

    Version history:

    - v0 (unreleased, same id, issue 21: the ruler): the truth is heading-aware: per cell and per heading (16)
      the vehicle rule, its slope check against an envelope measured in PyBullet by the direction of travel
      (uphill 23.7, across 29.4, downhill 20.8 deg; ``ugv_climbable_slope_deg`` scales it); a collision is
      the entry into a cell failing at the UGV's actual heading; ``Terrain.kind`` gains CONDITIONAL (fails
      at some headings) and hill/pit means every heading fails; traversable ground cut off by obstacles is
      ground; a heightmap coarser than 0.0625 m is refined bilinearly (the rule's verdict no longer depends
      on the sampling) and PyBullet gets the refined grid; ``optimal_length_m`` takes the heading-aware
      route. Scenes of a seed can change where the feasibility check now judges differently.

    - v0 (unreleased, same id, issue 21): physical events in every episode: ``info["score"]`` gains
      ``physical_events`` {stall, tip, wheel_loss, body_contact} (entry counts, see Score), and
      ``success`` (so the BARN score) now also requires no physical event; ``reached_goal``, rewards,
      trajectories and collisions of a seed are unchanged. metrics.json and the sweep CSV carry
      ``events_stall``, ``events_tip``, ``events_wheel_loss``, ``events_body_contact``.

    - v0 (unreleased, same id, after issue 13's terrain work): the natural family's features are config
      fields (``n_valleys``, ``n_plateaus``, ``n_mounds``, ``n_ditches``, ``n_rough_patches``,
      ``near_limit_band_deg``, ``ditch_width_m``, ``ditch_depth_m``, ``rough_step_scale``; defaults give
      the same scenes); a family's own field set away from its default in another family raises
      (``config.FAMILY_FIELDS``; before, it was ignored), and presets drop their blob fields there; so
      does a generator field with a user heightmap (``config.HEIGHTMAP_UNUSED``). New
      family ``terrain="mixed"`` (natural relief with the blobs' hills and pits). The natural relief's ridge
      crests are rounded (``terrain_natural.RIDGE_ROUNDING``) and so are the valleys' bends
      (``VALLEY_BEND_ROUNDING_M``): natural (and mixed) scenes of a seed change.
    - v0: initial release. Additions that keep the default contract: ``render_mode="human"``,
      render size options, per-instance ``render_fps``, ``survey_in_observation``, JSON-safe spec, pickling.
    - v0 (unreleased, same id): ``success`` requires no collision and ``reached_goal`` is the old
      meaning; ``barn_score`` is 0 after a collision; the success bonus still pays on reaching the
      goal. ``step`` after the end of an episode raises ``ResetNeeded`` (it used to keep stepping and
      pay the bonus again). ``reset(seed)`` no longer depends on earlier episodes (the ground texture
      of the first episode was shown in every later one).
    - v0 (unreleased, same id, issue 26): refused now: a start inside the goal disc plus the footprint
      (``start_goal_separation_m``'s min <= ``goal_radius_m`` + 0.29 m, such a heightmap, such a
      ``ugv_pose``), nodata samples in heightmaps and DEMs, integer heights without the new field
      ``heightmap_scale_m`` (an integer array, accepted with it); new field ``heightmap_nodata``.
      Accepted configs give the same scenes.
    - v0 (unreleased, same id, issue 13, later): ``trapped_in_pit`` compares the base with its resting
      height on the pit's rim, not with the height it started at (on relief a UGV driving downhill
      past a pit cell was "trapped"); natural scenes have smooth valley rims and rounded ramp and
      mound feet; dem windows span ``dem_window_samples`` (default 8-48) samples and are area-averaged
      over one sample after the bilinear resampling. Blobs scenes are unchanged.
    - v0 (unreleased, same id, issue 13): the truth is vehicle-aware; ``ugv_climbable_slope_deg`` is
      21 deg (the rule's pitch and roll limit); ``optimal_length_m`` is measured on the centre's free
      space without eroding relief a second time; physics runs 50 solver iterations (no creep at zero
      action): every episode's trajectory changes slightly. New fields ``terrain`` (blobs, natural,
      dem), ``terrain_relief_m``, ``dem_path``, ``heightmap_datum_m``, ``heightmap_path``,
      ``heightmap_texture_path``, ``ground_texture`` and the sun's; the goal disc is draped on the
      ground and the UGV spawns settled (``info["spawn"]``); defaults keep the blobs scene of a seed.
    """

    # the class's metadata (what gym.make checks); each instance's render_fps follows its control_hz
    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 20}

    def __init__(self, render_mode: str | None = None, **kwargs: Any) -> None:
        self.config: StereoPathConfig = config_from_kwargs(**kwargs)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode={render_mode!r} must be None or one of {self.metadata['render_modes']}")
        self.render_mode = render_mode
        cfg = self.config
        # per instance: one frame per control step, and the modes this process can open ("human" needs a display)
        modes = [m for m in type(self).metadata["render_modes"] if m != "human" or _display_available()]
        self.metadata = {**type(self).metadata, "render_modes": modes, "render_fps": cfg.control_hz}
        self._sim: Sim | None = None  # set last, once nothing else can fail (close() stays safe)
        gui_size = None
        if render_mode == "human":
            _require_display()
            gui_size = (cfg.render_width_px, cfg.render_height_px)
        self._last_frame_s = 0.0
        w, h, r = cfg.image_width_px, cfg.image_height_px, cfg.tracking_roi_px
        # measured wheel odometry cannot exceed twice the motor limits plus ten noise sigmas
        odom_hi = np.array([2 * cfg.ugv_max_speed_mps + 10 * cfg.odom_speed_noise_mps,
                            2 * cfg.ugv_max_yaw_rate_radps + 10 * cfg.odom_yaw_rate_noise_radps], np.float32)
        obs = {
            "left": spaces.Box(0, 255, (h, w, 3), np.uint8),
            "right": spaces.Box(0, 255, (h, w, 3), np.uint8),
        } if cfg.survey_in_observation else {}
        obs |= {
            "tracking": spaces.Box(0, 255, (r, r, 3), np.uint8),
            "tracking_origin_px": spaces.Box(np.array([0, 0]), np.array([w - r, h - r]), (2,), np.int32),
            "tracking_time_s": spaces.Box(0.0, MAX_TIME_S, (1,), np.float32),
            "odometry": spaces.Box(-odom_hi, odom_hi, (2,), np.float32),
            "time_s": spaces.Box(0.0, MAX_TIME_S, (1,), np.float32),
        }
        if cfg.privileged:
            half = cfg.arena_size_m / 2.0
            obs["ugv_pose"] = spaces.Box(np.array([-half, -half, -math.pi], np.float32),
                                         np.array([half, half, math.pi], np.float32), (3,), np.float32)
            obs["goal_xy"] = spaces.Box(-half, half, (2,), np.float32)
        self.observation_space = spaces.Dict(obs)
        lim = np.array([cfg.ugv_max_speed_mps, cfg.ugv_max_yaw_rate_radps], dtype=np.float32)
        self.action_space = spaces.Box(-lim, lim, (2,), np.float32)
        self._terrain: Terrain | None = None
        self._rig: StereoRig | None = None
        # the drone's own marker tracker (places the tracking window; never sees the true pose)
        self._aruco = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50),
                                              cv2.aruco.DetectorParameters())
        self._sim = Sim(cfg.physics_hz, gui_size_px=gui_size)

    # --- Gymnasium API ---------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        super().reset(seed=seed)
        if self._sim is None:
            raise RuntimeError("the env is closed")
        # until this reset completes, step() raises ResetNeeded (a reset that raised left no episode)
        self._terrain = None
        cfg, rng, sim = self.config, self.np_random, self._sim
        user_pose = None
        if options:
            unknown = set(options) - {"ugv_pose"}
            if unknown:
                raise ValueError(f"unknown reset option(s) {sorted(unknown)}; allowed: ['ugv_pose']")
            if "ugv_pose" in options:
                user_pose = np.asarray(options["ugv_pose"], dtype=float)
                half = cfg.arena_size_m / 2.0
                if (user_pose.shape != (3,) or not np.all(np.isfinite(user_pose))
                        or np.any(np.abs(user_pose[:2]) > half - 0.3)):
                    raise ValueError(f"options['ugv_pose'] must be finite (x, y, yaw) with |x|, |y| <= {half - 0.3} m")
        terrain = generate(cfg, rng, UGV_FOOTPRINT_RADIUS_M)
        if user_pose is not None:
            reach = cfg.goal_radius_m + UGV_FOOTPRINT_RADIUS_M  # a start inside it would "succeed" at once
            gap = math.dist(user_pose[:2], terrain.goal_xy_m)
            if gap <= reach:
                pose_text = ", ".join(f"{v:.3f}" for v in user_pose)
                goal_text = ", ".join(f"{v:.3f}" for v in terrain.goal_xy_m)
                raise ValueError(f"options['ugv_pose']=({pose_text}) is {gap:.3f} m from the goal ({goal_text}), "
                                 "inside the goal disc plus the UGV's footprint "
                                 f"(goal_radius_m + {UGV_FOOTPRINT_RADIUS_M} = {reach:.3f} m); allowed: farther")
            terrain.start_xy_m = (float(user_pose[0]), float(user_pose[1]))
            terrain.start_yaw_rad = float(user_pose[2])
        self._terrain = terrain
        sim.reset_world()
        sim.set_sun(cfg.sun_elevation_deg, cfg.sun_azimuth_deg, cfg.sun_ambient)
        sim.load_terrain(terrain)
        ground = float(terrain.height_at(np.array([terrain.start_xy_m]))[0])
        # spawned standing on the ground under its wheels, then physics until it is at rest (<= 1 s)
        sim.load_ugv(terrain.start_xy_m, terrain.start_yaw_rad, ground, cfg.ugv_marker_id, terrain=terrain)
        center = np.array([0.0, 0.0, cfg.altitude_m])
        sim.load_drone(center)
        settle_steps, at_rest = sim.settle_ugv()

        # the calibrated rig (handed to perception) and the true one (robustness options)
        self._rig = make_rig(center, cfg.baseline_m, cfg.fov_deg, cfg.image_width_px, cfg.image_height_px)
        true_right = self._true_right_camera(rng)
        left = self._noisy(sim.render(self._rig.left), rng)
        right = self._noisy(sim.render(true_right), rng)
        self._left, self._right = left, right
        self._odom_scale = 1.0 + cfg.odom_scale_error_std * float(rng.standard_normal())
        self._time_s = 0.0
        self._odom = np.zeros(2, np.float32)
        self._steps_per_control = cfg.physics_hz // cfg.control_hz
        # the tracking window starts where the drone's tracker sees the marker in the survey image
        self._roi_center = self._detect_marker_px(left)
        self._tracking_full_frame = self._roi_center is None
        if self._roi_center is None:
            self._roi_center = np.array([cfg.image_width_px / 2.0, cfg.image_height_px / 2.0])
        self._tracking_img, self._tracking_origin = self._crop(left, self._roi_center)
        self._tracking_time = 0.0
        self._next_tracking_s = (1.0 / cfg.tracking_hz) if cfg.tracking_hz > 0 else math.inf
        pose = sim.ugv_pose()
        self._scorer = Scorer(terrain, cfg.ugv_max_speed_mps, UGV_FOOTPRINT_RADIUS_M)
        self._events = PhysicalEventDetector(1.0 / cfg.physics_hz)
        self._scorer.start(pose[0], pose[1])
        # the base's resting height above the ground under it (trapped_in_pit compares with a pit's rim)
        self._rest_above_ground_m = float(pose[2] - terrain.height_at(np.array([pose[:2]]))[0])
        self._dist = self._goal_distance(pose)
        self._trail = [pose[:2].copy()]
        self._done = False
        info = {
            "calibration": self._rig.calibration(),
            "tracking_roi_px": cfg.tracking_roi_px,
            "ugv": self.ugv_capability(),
            "obstacles": terrain.obstacle_counts(),
            "score": self._scorer.score.as_dict(),
            "spawn": {"settle_steps": settle_steps, "at_rest": at_rest},
        }
        if not cfg.survey_in_observation:
            info["survey"] = {"left": left.copy(), "right": right.copy()}
        if self.render_mode == "human":
            sim.client.removeAllUserDebugItems()
            self._render_human()
        return self._observation(pose), info

    def step(self, action: Any) -> tuple[dict, float, bool, bool, dict]:
        if self._sim is None:
            raise RuntimeError("the env is closed")
        if self._terrain is None:
            raise gym.error.ResetNeeded("call reset() before step()")
        if self._done:
            raise gym.error.ResetNeeded(
                f"the episode has terminated ({self._scorer.score.termination}); call reset() before step()")
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (2,):
            raise ValueError(f"action must have shape (2,) = (v [m/s], omega [rad/s]); got shape {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action must be finite; got {a.tolist()}")
        cfg, sim = self.config, self._sim
        lim = np.array([cfg.ugv_max_speed_mps, cfg.ugv_max_yaw_rate_radps])
        sat = np.clip(a, -lim, lim)  # motor saturation (documented), reported in info
        left_t, right_t = wheel_targets(float(sat[0]), float(sat[1]))
        sim.set_wheel_speeds_radps(left_t, right_t)
        wl = wr = 0.0
        v_cmd, events = float(sat[0]), self._events
        entered = no_events()
        for _ in range(self._steps_per_control):
            sim.step()
            l_, r_ = sim.wheel_speeds_radps()
            wl += l_
            wr += r_
            # the physical events, every physics substep (the env's scoring reads PyBullet)
            wheels, chassis = sim.ugv_terrain_contacts()
            position, rotation = sim.ugv_position_rotation()
            for kind in events.update(position, rotation, wheels, chassis, v_cmd):
                entered[kind] += 1
        self._scorer.record_physical_events(entered)
        n = self._steps_per_control
        v, w = body_velocity(wl / n, wr / n)
        rng = self.np_random
        self._odom = np.array([
            self._odom_scale * v + cfg.odom_speed_noise_mps * rng.standard_normal(),
            self._odom_scale * w + cfg.odom_yaw_rate_noise_radps * rng.standard_normal(),
        ], dtype=np.float32)
        self._time_s += cfg.control_dt_s
        tracking_updated = False
        if self._time_s + 1e-9 >= self._next_tracking_s:
            self._update_tracking()
            self._next_tracking_s += 1.0 / cfg.tracking_hz
            tracking_updated = True

        pose = sim.ugv_pose()
        self._trail.append(pose[:2].copy())
        touching = {name for name in sim.body_names() if name.startswith("box_") and sim.touching("ugv", name)}
        new = self._scorer.update(pose[0], pose[1], pose[5], cfg.control_dt_s, touching)
        dist = self._goal_distance(pose)
        r_progress = cfg.reward_progress_per_m * (self._dist - dist)
        self._dist = dist
        r_collision = -cfg.reward_collision_penalty * float(sum(new.values()))
        r_time = -cfg.reward_time_penalty_per_s * cfg.control_dt_s
        reason = self._termination(pose, dist)
        reached_goal = reason == "goal_reached"
        # the bonus pays on reaching the goal; collisions on the way already paid their penalty
        r_success = cfg.reward_success_bonus if reached_goal else 0.0
        terminated = reason is not None
        if terminated:
            self._scorer.finish(reached_goal, reason)
            self._done = True
        reward = float(r_progress + r_collision + r_time + r_success)
        info = {
            "reward_progress": float(r_progress), "reward_collision": float(r_collision),
            "reward_time": float(r_time), "reward_success": float(r_success),
            "action_saturated": bool(np.any(sat != a)), "termination": reason,
            "tracking_updated": tracking_updated, "score": self._scorer.score.as_dict(),
        }
        if self.render_mode == "human":
            self._render_human()
        return self._observation(pose), reward, terminated, False, info

    def render(self) -> np.ndarray | None:
        """``rgb_array``: the top view with the trail; ``human``: the GUI is drawn by reset/step (None)."""
        if self.render_mode != "rgb_array" or self._sim is None or self._rig is None:
            return None
        cfg = self.config
        cam = nadir_camera(np.array([0.0, 0.0, cfg.altitude_m]), cfg.fov_deg, cfg.render_width_px,
                           cfg.render_height_px)
        img = self._sim.render(cam)
        trail = np.array(self._trail)
        pts = cam.project(np.c_[trail, np.zeros(len(trail))])
        img = np.ascontiguousarray(img)
        cv2.polylines(img, [np.round(pts).astype(np.int32).reshape(-1, 1, 2)], False, (255, 40, 40), 2)
        return img

    def close(self) -> None:
        if getattr(self, "_sim", None) is not None:
            self._sim.close()
            self._sim = None
        super().close()

    # --- spec and pickling ----------------------------------------------------------------------------
    @property
    def spec(self) -> EnvSpec | None:  # type: ignore[override]
        return getattr(self, "_spec", None)

    @spec.setter
    def spec(self, value: EnvSpec | None) -> None:
        """``gym.make`` sets the spec after construction; its keywords are kept in JSON form."""
        self._spec = _json_safe_spec(value)

    def __getstate__(self) -> dict[str, Any]:
        """The env as constructed (config, render mode, random generator), not the episode: see the class doc."""
        return {"config": self.config, "render_mode": self.render_mode, "spec": self.spec,
                "np_random": self._np_random, "np_random_seed": self._np_random_seed}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__init__(render_mode=state["render_mode"], config=state["config"])  # type: ignore[misc]
        self._spec = state["spec"]
        self._np_random, self._np_random_seed = state["np_random"], state["np_random_seed"]

    # --- accessors for evaluation code and tests --------------------------------------------------
    def ground_truth(self) -> Terrain:
        """The truth of the current scene (Terrain) with the UGV's true pose as ``ugv_pose``.

        For the env's scoring, evaluation code and tests only: agents must not read it.
        """
        if self._terrain is None or self._sim is None:
            raise RuntimeError("call reset() first")
        t = self._terrain
        t.ugv_pose = self._sim.ugv_pose()
        return t

    @property
    def sim(self) -> Sim:
        if self._sim is None:
            raise RuntimeError("the env is closed")
        return self._sim

    def ugv_capability(self) -> dict[str, float]:
        cfg = self.config
        return {
            "footprint_radius_m": UGV_FOOTPRINT_RADIUS_M, "length_m": UGV.footprint_length_m,
            "width_m": UGV.footprint_width_m,
            "max_speed_mps": cfg.ugv_max_speed_mps, "max_yaw_rate_radps": cfg.ugv_max_yaw_rate_radps,
            "max_accel_mps2": cfg.ugv_max_accel_mps2, "max_jerk_mps3": cfg.ugv_max_jerk_mps3,
            "climbable_slope_deg": cfg.ugv_climbable_slope_deg, "climbable_step_m": cfg.ugv_climbable_step_m,
            "marker_id": cfg.ugv_marker_id, "marker_side_m": 0.27, "marker_height_m": 0.1625,
            "goal_radius_m": cfg.goal_radius_m, "arena_size_m": cfg.arena_size_m,
        }

    # --- internals ------------------------------------------------------------------------------
    def _render_human(self) -> None:
        """One frame of the GUI: the camera over the arena, the trail's new segment, real-time pacing."""
        assert self._sim is not None
        c, cfg = self._sim.client, self.config
        if len(self._trail) == 1:
            c.resetDebugVisualizerCamera(cameraDistance=1.1 * cfg.arena_size_m, cameraYaw=0.0, cameraPitch=-70.0,
                                         cameraTargetPosition=[0.0, 0.0, 0.0])
        else:
            (x0, y0), (x1, y1) = self._trail[-2], self._trail[-1]
            c.addUserDebugLine([x0, y0, 0.05], [x1, y1, 0.05], lineColorRGB=[1.0, 0.15, 0.15], lineWidth=3.0)
        # one frame per control step shown at render_fps = control_hz: simulated time runs at wall-clock speed
        wait = self._last_frame_s + 1.0 / self.metadata["render_fps"] - time.perf_counter()
        if wait > 0:
            time.sleep(wait)
        self._last_frame_s = time.perf_counter()

    def _true_right_camera(self, rng: np.random.Generator) -> PinholeCamera:
        cfg = self.config
        assert self._rig is not None
        pos = self._rig.left.position_m + np.array([cfg.baseline_m + cfg.baseline_error_m, 0.0, 0.0])
        rot = None
        if cfg.camera_jitter_m > 0:
            pos = pos + cfg.camera_jitter_m * rng.standard_normal(3)
        if cfg.camera_jitter_deg > 0:
            rpy = np.radians(cfg.camera_jitter_deg) * rng.standard_normal(3)
            rot = rotation_xyz(*rpy)
        return nadir_camera(pos, cfg.fov_deg, cfg.image_width_px, cfg.image_height_px, rot)

    def _noisy(self, img: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        if self.config.image_noise_std <= 0:
            return img
        noise = rng.normal(0.0, self.config.image_noise_std, img.shape)
        # pixel values saturate at the sensor's range: a physical clip, not a hidden one
        return np.clip(img.astype(np.float64) + noise, 0, 255).astype(np.uint8)

    def _detect_marker_px(self, img: np.ndarray) -> np.ndarray | None:
        """The drone-side tracker: centre of the UGV's marker in ``img`` (pixels), or None."""
        corners, ids, _ = self._aruco.detectMarkers(img)
        if ids is None or len(corners) == 0:
            return None
        for c, i in zip(corners, ids.ravel(), strict=True):
            if int(i) == self.config.ugv_marker_id:
                return c.reshape(4, 2).mean(axis=0)
        return None

    def _roi_origin(self, center_px: np.ndarray) -> tuple[int, int]:
        """(u0, v0) of the tracking window centred on ``center_px``, kept on the sensor."""
        cfg = self.config
        r = cfg.tracking_roi_px
        u0 = int(np.clip(round(center_px[0] - r / 2), 0, cfg.image_width_px - r))
        v0 = int(np.clip(round(center_px[1] - r / 2), 0, cfg.image_height_px - r))
        return u0, v0

    def _crop(self, img: np.ndarray, center_px: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        r = self.config.tracking_roi_px
        u0, v0 = self._roi_origin(center_px)
        return np.ascontiguousarray(img[v0:v0 + r, u0:u0 + r]), np.array([u0, v0], np.int32)

    def _update_tracking(self) -> None:
        assert self._rig is not None and self._sim is not None
        cfg = self.config
        rng = self.np_random
        if self._tracking_full_frame:
            full = self._noisy(self._sim.render(self._rig.left), rng)
            found = self._detect_marker_px(full)
            if found is not None:
                self._roi_center = found
                self._tracking_full_frame = False
            img, origin = self._crop(full, self._roi_center)
        else:
            r = cfg.tracking_roi_px
            u0, v0 = self._roi_origin(self._roi_center)
            img = self._noisy(self._sim.render(self._rig.left.crop(u0, v0, r, r)), rng)
            origin = np.array([u0, v0], np.int32)
            found = self._detect_marker_px(img)
            if found is None:
                self._tracking_full_frame = True
            else:
                self._roi_center = found + origin
        self._tracking_img, self._tracking_origin = img, origin
        self._tracking_time = self._time_s

    def _goal_distance(self, pose: np.ndarray) -> float:
        assert self._terrain is not None
        g = self._terrain.goal_xy_m
        return float(math.hypot(pose[0] - g[0], pose[1] - g[1]))

    def _termination(self, pose: np.ndarray, dist: float) -> str | None:
        assert self._terrain is not None
        cfg = self.config
        if dist <= cfg.goal_radius_m:
            return "goal_reached"
        if abs(pose[3]) > TIPPED_ANGLE_RAD or abs(pose[4]) > TIPPED_ANGLE_RAD:
            return "tipped_over"
        if self._scorer.centre_kind(pose[0], pose[1]) == PIT:
            rim_z = self._scorer.pit_rim_z(pose[0], pose[1])
            if pose[2] < rim_z + self._rest_above_ground_m - TRAPPED_SINK_M:
                return "trapped_in_pit"
        half = cfg.arena_size_m / 2.0
        if abs(pose[0]) > half - 0.05 or abs(pose[1]) > half - 0.05:
            return "left_arena"
        return None

    def _observation(self, pose: np.ndarray) -> dict:
        obs = {"left": self._left.copy(), "right": self._right.copy()} if self.config.survey_in_observation else {}
        obs |= {
            "tracking": self._tracking_img.copy(),
            "tracking_origin_px": self._tracking_origin.copy(),
            "tracking_time_s": np.array([self._tracking_time], np.float32),
            "odometry": self._odom.copy(),
            "time_s": np.array([self._time_s], np.float32),
        }
        if self.config.privileged:
            assert self._terrain is not None
            obs["ugv_pose"] = np.array([pose[0], pose[1], pose[5]], np.float32)
            obs["goal_xy"] = np.array(self._terrain.goal_xy_m, np.float32)
        return obs


class EpisodeGuard(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """``step`` after ``terminated`` or ``truncated`` raises ``gymnasium.error.ResetNeeded``.

    The env itself refuses a step after it terminated; truncation is decided outside it, by
    Gymnasium's ``TimeLimit`` (whose length ``gym.make(..., max_episode_steps=N)`` may change), so
    this wrapper, which ``StereoPath-v0``'s registration puts outside the ``TimeLimit``, watches
    both flags.
    """

    def __init__(self, env: gym.Env) -> None:
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.Wrapper.__init__(self, env)
        self._ended = False

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[Any, dict]:
        self._ended = True  # a reset that raises leaves no episode to step
        out = self.env.reset(seed=seed, options=options)
        self._ended = False
        return out

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict]:
        if self._ended:
            raise gym.error.ResetNeeded("the episode has ended (terminated or truncated); call reset() before step()")
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._ended = bool(terminated or truncated)
        return obs, reward, terminated, truncated, info


def _display_available() -> bool:
    """False on Linux without X11/Wayland (where PyBullet's GUI cannot open); other systems: assumed True."""
    return not sys.platform.startswith("linux") or bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _require_display() -> None:
    """PyBullet's GUI needs a display: on Linux (X11/Wayland) say so clearly instead of crashing in C."""
    if not _display_available():
        raise RuntimeError("render_mode='human' opens PyBullet's GUI window and needs a display, but neither "
                           "DISPLAY nor WAYLAND_DISPLAY is set; on a headless machine use render_mode='rgb_array' "
                           "(or run under xvfb-run)")


def _json_safe(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (tuple, list)):
        return [_json_safe(v) for v in value]
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    return value


def _json_safe_spec(spec: EnvSpec | None) -> EnvSpec | None:
    """The spec with its keywords in JSON form: arrays as nested lists, a ``config=`` object as its fields
    (each field, then the explicit overrides), so ``to_json`` works and the keywords rebuild the same config."""
    if spec is None or not spec.kwargs:
        return spec
    kwargs = dict(spec.kwargs)
    cfg = kwargs.pop("config", None)
    if isinstance(cfg, StereoPathConfig):
        kwargs = {**cfg.to_kwargs(), **kwargs}
    elif cfg is not None:
        kwargs["config"] = cfg  # not a config: left for config_from_kwargs to reject
    return dataclasses.replace(spec, kwargs={k: _json_safe(v) for k, v in kwargs.items()})


__all__ = ["BASE_HEIGHT_M", "EpisodeGuard", "StereoPathEnv", "UGV_FOOTPRINT_RADIUS_M"]
