"""One headless episode: env + agent, metrics against the truth, pictures of the run.

This is evaluation code: it reads the env's ground truth (true poses, the truth's optimal length)
to score the run and to draw the driven trace. The agent it drives never sees any of it.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import gymnasium as gym
import numpy as np

import stereopath  # noqa: F401  (registers StereoPath-v0)
from stereopath.control.agent import Agent, AgentConfig, AgentStatus
from stereopath.control.metrics import cross_track_error
from stereopath.control.registry import DEFAULT_CONTROLLER
from stereopath.envs.cameras import PinholeCamera
from stereopath.envs.difficulty import DIFFICULTY_FIELDS, measure_terrain
from stereopath.envs.ladder import LADDER_VERSION
from stereopath.envs.physical_events import EVENT_KINDS
from stereopath.envs.terrain import DISTRACTOR_RGB, GOAL_RGB
from stereopath.provenance import provenance

MAP_CHOICES = ("stereo", "image")

#: the columns of metrics.json / a sweep's episodes.csv, in order. ``success`` = goal reached with no
#: pit, hill or box collision and no physical event (BARN); ``reached_goal`` = goal reached, collisions or
#: not. ``events_*`` (:data:`EVENT_FIELDS`): the physical events' entries (stall, tip, wheel loss, body contact).
#: ``ladder_version``: the version of the ladder's level definitions (:mod:`stereopath.envs.ladder`;
#: 0 = no ladder yet). The scene's measured difficulty (:data:`DIFFICULTY_FIELDS`, from the truth by
#: :mod:`stereopath.envs.difficulty`) follows the obstacle counts. ``vehicle_map``: how the plan used
#: perception's vehicle (C-space) grid (``AgentStatus.vehicle_map``: "margin M m" or "off").
#: the physical events' entry counts (``score["physical_events"]``, ``physical_events.EVENT_KINDS``)
EVENT_FIELDS = tuple(f"events_{k}" for k in EVENT_KINDS)
METRIC_FIELDS = (
    "seed", "planner", "map", "difficulty", "ladder_version", "success", "reached_goal", "reason", "time_s",
    "path_length_m", "optimal_length_m", "barn_score", "collisions_pit", "collisions_hill", "collisions_box",
    "events_stall", "events_tip", "events_wheel_loss", "events_body_contact",
    "perception_s", "planning_s", "smoothing_s", "vehicle_map", "tracking_rmse_m", "tracking_max_m",
    "localization_rmse_m", "heading_rmse_deg", "obstacles_requested", "obstacles_placed", *DIFFICULTY_FIELDS,
    "steps", "wall_s",
)

#: provenance of the row (issue 26; :mod:`stereopath.provenance`): the package version, the code's commit
#: (``git describe`` of the package's checkout, or "unknown"), the config fields away from the
#: difficulty's preset (compact JSON), the terrain's source (family; a DEM's or heightmap's file name and
#: sha256, first 12 hex digits) and numba's compile time during the agent's reset [s] (JIT compiles and
#: cache loads; ``perception_s``, ``planning_s`` and ``smoothing_s`` exclude it)
PROVENANCE_FIELDS = ("stereopath_version", "code_commit", "config_overrides", "terrain_family", "terrain_file",
                     "terrain_sha256", "compile_s")
METRIC_FIELDS += PROVENANCE_FIELDS


@dataclass
class EpisodeRecord:
    """What an episode leaves behind for pictures: the images, the plan and the traces."""

    left: np.ndarray
    calibration: dict
    agent: Agent
    true_xy: list[np.ndarray] = field(default_factory=list)
    true_yaw: list[float] = field(default_factory=list)
    est_xy: list[np.ndarray] = field(default_factory=list)
    est_yaw: list[float] = field(default_factory=list)
    t_s: list[float] = field(default_factory=list)
    v_cmd: list[float] = field(default_factory=list)
    w_cmd: list[float] = field(default_factory=list)
    frames: list[np.ndarray] = field(default_factory=list)
    final_true_xy: np.ndarray | None = None  # the true centre after the last step (true_xy holds those before)
    n_distractors: int = 0  # look-alike discs in the scene (the truth's; for the overlay's legend)


def run_episode(seed: int, planner: str = "image_based", map_kind: str = "stereo", difficulty: str = "default",
                env_kwargs: dict[str, Any] | None = None, video: bool = False,
                progress: Callable[[float, str], None] | None = None,
                track_true_pose: bool = False,
                controller: str = DEFAULT_CONTROLLER,
                agent_options: dict[str, Any] | None = None) -> tuple[dict[str, Any], EpisodeRecord]:
    """Run one episode; returns the metrics dict and the record for pictures.

    ``agent_options``: further :class:`~stereopath.control.agent.AgentConfig` fields (e.g.
    ``{"plan_on_vehicle_map": False}`` or ``{"vehicle_map_margin_m": 0.1}``; evaluation and ablations).

    ``planner`` / ``controller``: specs, a built-in name, an entry point or ``"module:Class"``
    (see :mod:`stereopath.plugins`). ``track_true_pose`` (evaluation of the controller alone) feeds
    the true pose to the controller instead of the EKF estimate; everything else is unchanged.
    """
    if map_kind not in MAP_CHOICES:
        raise ValueError(f"map_kind={map_kind!r} must be one of {MAP_CHOICES}")
    own = {"planner", "map_kind", "seed", "controller"}  # set from run_episode's own arguments
    allowed = sorted(f.name for f in dataclasses.fields(AgentConfig) if f.name not in own)
    for key in agent_options or {}:
        if key not in allowed:
            raise ValueError(f"agent_options: {key!r} is not an AgentConfig field it may set; allowed: "
                             + ", ".join(allowed))
    wall0 = time.perf_counter()
    kwargs = dict(env_kwargs or {})
    # run_episode's own setting, not an override of the caller's (provenance's config_overrides leaves it out)
    own_settings = () if "survey_in_observation" in kwargs else ("survey_in_observation",)
    # the survey pair once, in reset's info, not copied into every step's observation (2 x 1.9 MB a
    # step at 800x800: about 7 % of an episode); the agent reads it from either place, so the episode
    # is the same, bit for bit. A caller's explicit setting is kept.
    kwargs.setdefault("survey_in_observation", False)
    render_mode = "rgb_array" if video else None
    env = gym.make("StereoPath-v0", difficulty=difficulty, render_mode=render_mode, **kwargs)
    try:
        obs, info = env.reset(seed=seed)
        reset_info = info
        ugv = info["ugv"]
        # the scene's measured difficulty, from the truth (evaluation only: the agent never sees it)
        scene_difficulty = measure_terrain(env.unwrapped.ground_truth(),
                                           footprint_radius_m=float(ugv["footprint_radius_m"]),
                                           climbable_slope_deg=float(ugv["climbable_slope_deg"])).as_dict()
        agent = Agent(AgentConfig(planner=planner, map_kind="depth-aware" if map_kind == "stereo" else "depth-blind",
                                  seed=seed, controller=controller, **(agent_options or {})), ugv)
        status = agent.reset(obs, info)
        survey = obs if "left" in obs else info["survey"]  # survey_in_observation=False: in reset's info
        rec = EpisodeRecord(left=survey["left"], calibration=info["calibration"], agent=agent,
                            n_distractors=len(env.unwrapped.ground_truth().distractors))
        score = info["score"]
        reason = None if status.ok else status.reason
        steps = 0
        max_steps = env.spec.max_episode_steps if env.spec is not None else 1200
        unwrapped = env.unwrapped
        if status.ok:
            override = None
            while True:
                if track_true_pose:
                    tp = unwrapped.ground_truth().ugv_pose
                    override = (float(tp[0]), float(tp[1]), float(tp[5]))
                action = agent.act(obs, pose_override=override)
                # the estimate and the truth at the same instant: the time of this observation
                truth = unwrapped.ground_truth().ugv_pose
                est = agent.pose_estimate()
                rec.true_xy.append(truth[:2].copy())
                rec.true_yaw.append(float(truth[5]))
                rec.est_xy.append(np.array(est[:2]))
                rec.est_yaw.append(float(est[2]))
                rec.t_s.append(float(obs["time_s"][0]))
                obs, _, terminated, truncated, info = env.step(action)
                steps += 1
                rec.v_cmd.append(float(action[0]))
                rec.w_cmd.append(float(action[1]))
                if video and steps % 4 == 0:
                    rec.frames.append(env.render())
                if progress is not None and steps % 20 == 0:
                    progress(steps / max_steps, f"t={obs['time_s'][0]:.1f}s")
                score = info["score"]
                if terminated or truncated:
                    reason = info["termination"] or ("time_limit" if truncated else None)
                    break
                if agent.gave_up is not None:
                    reason = agent.gave_up
                    break
        if steps:
            rec.final_true_xy = unwrapped.ground_truth().ugv_pose[:2].copy()
        metrics = _metrics(seed, planner, map_kind, difficulty, score, reason, agent, status, rec, steps)
        # how many obstacles the scene holds against how many its config drew (a crowded arena holds fewer)
        counts = reset_info.get("obstacles") or {}
        metrics["obstacles_requested"] = sum(c["requested"] for c in counts.values()) if counts else None
        metrics["obstacles_placed"] = sum(c["placed"] for c in counts.values()) if counts else None
        metrics.update(scene_difficulty)
        metrics["ladder_version"] = LADDER_VERSION
        metrics["controller"] = controller
        metrics.update(provenance(unwrapped.config, ignore=own_settings), compile_s=status.compile_s)
        metrics["wall_s"] = time.perf_counter() - wall0
        return metrics, rec
    finally:
        env.close()


def _rmse(a: np.ndarray) -> float:
    return float(math.sqrt(np.mean(np.square(a)))) if len(a) else math.nan


def _metrics(seed: int, planner: str, map_kind: str, difficulty: str, score: dict, reason: str | None,
             agent: Agent, status: AgentStatus, rec: EpisodeRecord, steps: int) -> dict[str, Any]:
    true_xy = np.array(rec.true_xy).reshape(-1, 2)
    est_xy = np.array(rec.est_xy).reshape(-1, 2)
    tracking = math.nan
    tracking_max = math.nan
    loc = math.nan
    heading = math.nan
    traj = agent.trajectory
    if traj is not None and len(true_xy):
        cte = cross_track_error(traj.pos_m, true_xy)
        tracking, tracking_max = _rmse(cte), float(np.max(np.abs(cte)))
        loc = _rmse(np.linalg.norm(est_xy - true_xy, axis=1))
        dyaw = np.angle(np.exp(1j * (np.array(rec.est_yaw) - np.array(rec.true_yaw))))
        heading = math.degrees(_rmse(dyaw))
    col = score["collisions"]
    ev = score["physical_events"]
    return {
        "seed": int(seed), "planner": planner, "map": map_kind, "difficulty": difficulty,
        "success": bool(score["success"]), "reached_goal": bool(score["reached_goal"]),
        "reason": reason or ("goal_reached" if score["reached_goal"] else "unknown"),
        "time_s": float(score["time_s"]), "path_length_m": float(score["path_length_m"]),
        "optimal_length_m": float(score["optimal_length_m"]), "barn_score": float(score["barn_score"]),
        "collisions": {"pit": int(col["pit"]), "hill": int(col["hill"]), "box": int(col["box"])},
        "collisions_pit": int(col["pit"]), "collisions_hill": int(col["hill"]), "collisions_box": int(col["box"]),
        "physical_events": {k: int(ev[k]) for k in EVENT_KINDS},
        **{f"events_{k}": int(ev[k]) for k in EVENT_KINDS},
        "perception_s": status.perception_s, "planning_s": status.planning_s, "smoothing_s": status.smoothing_s,
        "vehicle_map": status.vehicle_map,
        "tracking_rmse_m": tracking, "tracking_max_m": tracking_max, "localization_rmse_m": loc,
        "heading_rmse_deg": heading, "steps": int(steps),
    }


# --- pictures -------------------------------------------------------------------------------------
def left_camera(calibration: dict) -> PinholeCamera:
    k = calibration["K"]
    w, h = calibration["image_size"]
    return PinholeCamera(k[0, 0], k[1, 1], k[0, 2], k[1, 2], int(w), int(h), np.asarray(calibration["left_pose"]))


def _px(cam: PinholeCamera, xy: np.ndarray, z_m: float | np.ndarray = 0.0) -> np.ndarray:
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    return cam.project(np.c_[xy, np.broadcast_to(np.asarray(z_m, dtype=float), (len(xy),))])


def ground_pixels(cam: PinholeCamera, xy: np.ndarray, scene: Any) -> np.ndarray:
    """Left-image pixels of world points (N, 2) at the height perception measured there
    (``scene.height_at``; Z = 0 without a scene). Not Z = 0: on relief a point drawn at Z = 0 lands
    off by its height times its distance from nadir over the altitude (1 m, 5 m off nadir at 12 m:
    about 0.45 m on the ground)."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    return _px(cam, xy, scene.height_at(xy) if scene is not None else 0.0)


#: the overlay's marks, one BGR colour per meaning (no two marks share a colour), and how each is drawn
#: (its legend sample): "line", "cross" (+), "star" (*), "x", "square", "ring" or "outline"
OVERLAY_MARKS: dict[str, tuple[tuple[int, int, int], str]] = {
    "stereo obstacles": ((0, 165, 255), "outline"),  # orange
    "vehicle grid (C-space)": ((180, 130, 255), "outline"),  # pink
    "driven (true)": ((0, 0, 255), "line"),  # red, wide, under the plan
    "trajectory (smoothed)": ((255, 255, 0), "line"),  # cyan
    "plan (waypoints)": ((255, 120, 0), "line"),  # azure, dots at the waypoints
    "image corners +": ((0, 200, 0), "cross"),  # green
    "disparity corners *": ((255, 60, 160), "star"),  # violet
    "segment endpoints x": ((255, 255, 255), "x"),  # white
    "start (marker)": ((255, 0, 0), "square"),  # blue
    "goal (perceived)": ((0, 0, 0), "ring"),  # black, a white rim (not the scene's magenta or yellow discs)
}
#: what the scene itself shows (not marks): the goal disc and, when there are any, its look-alikes
SCENE_ENTRIES = {"goal disc (in the scene)": (GOAL_RGB[::-1],),
                 "look-alike discs (in the scene)": (DISTRACTOR_RGB[::-1], GOAL_RGB[::-1])}
SCALE_BAR_CHOICES_M = (0.25, 0.5, 1.0, 2.0, 5.0, 10.0)  # the scale bar's length: the one nearest 1/5 of the width


@dataclass
class Overlay:
    """The episode overlay and what is on it: ``legend`` names every mark drawn (keys of
    :data:`OVERLAY_MARKS`, in that order), then the scene's discs (:data:`SCENE_ENTRIES`); the scale
    bar is ``scale_bar_m`` long, ``scale_bar_px`` pixels at ground level (Z = 0), its left end at
    ``scale_bar_origin_px`` (u, v)."""

    image: np.ndarray  # BGR uint8, the left image's size
    legend: list[str]
    scale_bar_m: float
    scale_bar_px: int
    scale_bar_origin_px: tuple[int, int]


def _draw_sample(img: np.ndarray, kind: str, color: tuple[int, int, int], u: int, v: int) -> None:
    """A mark's legend sample, 16 px wide, centred at (u + 8, v)."""
    if kind == "line":
        cv2.line(img, (u, v), (u + 16, v), color, 2, cv2.LINE_AA)
    elif kind == "outline":
        cv2.rectangle(img, (u + 1, v - 5), (u + 15, v + 5), color, 1, cv2.LINE_AA)
    elif kind == "cross":
        cv2.drawMarker(img, (u + 8, v), color, cv2.MARKER_CROSS, 8, 1)
    elif kind == "star":
        cv2.drawMarker(img, (u + 8, v), color, cv2.MARKER_STAR, 8, 1)
    elif kind == "x":
        cv2.drawMarker(img, (u + 8, v), color, cv2.MARKER_TILTED_CROSS, 9, 2)
    elif kind == "square":
        cv2.rectangle(img, (u + 4, v - 4), (u + 12, v + 4), color, -1)
    elif kind == "ring":
        _ring(img, (u + 8, v), color)
    else:
        raise ValueError(f"kind={kind!r}: allowed line, outline, cross, star, x, square, ring")


def _ring(img: np.ndarray, centre: tuple[int, int], color: tuple[int, int, int]) -> None:
    """The perceived goal's mark: a 5 px ring of ``color`` on a white rim (visible on any ground)."""
    cv2.circle(img, centre, 5, (255, 255, 255), 4, cv2.LINE_AA)
    cv2.circle(img, centre, 5, color, 2, cv2.LINE_AA)


def _panel(img: np.ndarray, x0: int, y0: int, x1: int, y1: int) -> None:
    """A dark, 80 % opaque panel behind the legend and the scale bar (readable on any ground)."""
    h, w = img.shape[:2]
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
    if x1 > x0 and y1 > y0:
        roi = img[y0:y1, x0:x1]
        roi[:] = (0.2 * roi.astype(np.float32) + 0.8 * 30.0).astype(np.uint8)


def draw_overlay(rec: EpisodeRecord) -> np.ndarray:
    """The left image with the paper's markings (Figs. 6-9) plus the plan, trajectory and trace
    (:func:`render_overlay`'s image)."""
    return render_overlay(rec).image


def render_overlay(rec: EpisodeRecord) -> Overlay:
    """The left image with the paper's markings (Figs. 6-9), the plan, trajectory and driven trace, a
    legend entry for every mark drawn (one colour per meaning, :data:`OVERLAY_MARKS`) and a metre scale
    bar. The driven trace lies under the smoothed trajectory and the plan (drawn wider, so both show)."""
    img = cv2.cvtColor(np.ascontiguousarray(rec.left), cv2.COLOR_RGB2BGR)
    cam = left_camera(rec.calibration)
    agent = rec.agent
    feats = agent.features_px()
    scene = agent.scene
    drawn: set[str] = set()

    def color(name: str) -> tuple[int, int, int]:
        drawn.add(name)
        return OVERLAY_MARKS[name][0]

    def on_ground(xy: np.ndarray) -> np.ndarray:
        return ground_pixels(cam, xy, scene)

    def poly(xy: np.ndarray | None, name: str, thick: int) -> bool:
        if xy is None or len(xy) < 2:
            return False
        p = on_ground(xy)
        cv2.polylines(img, [np.round(p).astype(np.int32).reshape(-1, 1, 2)], False, color(name), thick, cv2.LINE_AA)
        return True

    def outlines(mask: np.ndarray, name: str) -> None:
        contours, _ = cv2.findContours(np.asarray(mask, dtype=np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        ox, oy = scene.grid.origin_m
        cell = scene.grid.cell_size_m
        for cnt in contours:
            c = cnt.reshape(-1, 2).astype(float)
            p = on_ground(np.c_[ox + c[:, 0] * cell, oy + c[:, 1] * cell])
            cv2.polylines(img, [np.round(p).astype(np.int32).reshape(-1, 1, 2)], True, color(name), 1, cv2.LINE_AA)

    markers = (("image_corners_px", "image corners +", cv2.MARKER_CROSS, 8, 1),
               ("disparity_corners_px", "disparity corners *", cv2.MARKER_STAR, 8, 1),
               ("segment_endpoints_px", "segment endpoints x", cv2.MARKER_TILTED_CROSS, 9, 2))
    for key, name, marker, size, thick in markers:
        for (u, v) in feats.get(key, np.zeros((0, 2))):
            cv2.drawMarker(img, (int(round(u)), int(round(v))), color(name), marker, size, thick)
    if scene is not None:  # what stereo found not traversable (hills, pits, boxes), as outlines
        vehicle_used = agent.status is not None and agent.status.vehicle_map.startswith("margin")
        if vehicle_used and scene.vehicle_obstacles is not None:  # the C-space grid the plan went around
            outlines(scene.vehicle_obstacles, "vehicle grid (C-space)")
        outlines(scene.obstacles, "stereo obstacles")
    if rec.true_xy:  # first, and wide: the trajectory and the plan drawn over it stay visible
        poly(np.array(rec.true_xy), "driven (true)", 5)
    if agent.trajectory is not None:
        poly(agent.trajectory.pos_m, "trajectory (smoothed)", 1)
    if agent.plan is not None and agent.plan.success and poly(agent.plan.waypoints_m, "plan (waypoints)", 2):
        for q in on_ground(agent.plan.waypoints_m):
            cv2.circle(img, (int(round(q[0])), int(round(q[1]))), 3, color("plan (waypoints)"), -1)
    if agent.start_pose is not None:
        s = on_ground(agent.start_pose[:2])[0]
        cv2.rectangle(img, (int(s[0]) - 4, int(s[1]) - 4), (int(s[0]) + 4, int(s[1]) + 4), color("start (marker)"), -1)
    if agent.goal_xy is not None:
        g = on_ground(agent.goal_xy)[0]
        _ring(img, (int(round(g[0])), int(round(g[1]))), color("goal (perceived)"))

    legend = [name for name in OVERLAY_MARKS if name in drawn]
    scene_entries = ["goal disc (in the scene)"] + (["look-alike discs (in the scene)"] if rec.n_distractors else [])
    font, scale, line_h = cv2.FONT_HERSHEY_SIMPLEX, 0.45, 16
    rows = legend + scene_entries
    width = max(cv2.getTextSize(t, font, scale, 1)[0][0] for t in rows) + 38
    _panel(img, 2, 2, 2 + width, 8 + line_h * len(rows))
    for i, name in enumerate(rows):
        v = 14 + line_h * i
        if name in OVERLAY_MARKS:
            _draw_sample(img, OVERLAY_MARKS[name][1], OVERLAY_MARKS[name][0], 8, v)
        else:  # the scene's discs: filled circles of their colours
            for k, c in enumerate(SCENE_ENTRIES[name]):
                cv2.circle(img, (12 + 9 * k, v), 4, tuple(int(x) for x in c), -1, cv2.LINE_AA)
        cv2.putText(img, name, (30, v + 5), font, scale, (255, 255, 255), 1, cv2.LINE_AA)
    bar_m, bar_px, origin = _scale_bar(img, cam, font, scale)
    return Overlay(img, rows, bar_m, bar_px, origin)


def _scale_bar(img: np.ndarray, cam: PinholeCamera, font: int, scale: float) -> tuple[float, int, tuple[int, int]]:
    """Draw a metre scale bar (alternate white and black halves, its length above it) at the lower left;
    its length is the one of :data:`SCALE_BAR_CHOICES_M` nearest a fifth of the image width at ground
    level (Z = 0: on relief the ground's own scale differs by its height over the altitude).
    Returns (length [m], length [px], left end (u, v) [px])."""
    h, w = img.shape[:2]
    centre = cam.position_m[:2]  # the ground below the camera
    ends = _px(cam, np.array([[centre[0], centre[1]], [centre[0] + 1.0, centre[1]]]))
    px_per_m = float(np.linalg.norm(ends[1] - ends[0]))
    bar_m = min(SCALE_BAR_CHOICES_M, key=lambda m: abs(m * px_per_m - w / 5.0))
    bar_px = int(round(bar_m * px_per_m))
    label = f"{bar_m:g} m (at ground level)"
    text_w = cv2.getTextSize(label, font, scale, 1)[0][0]
    u0, v0 = 14, h - 14
    _panel(img, u0 - 8, v0 - 30, u0 + max(bar_px, text_w) + 8, v0 + 10)
    half = bar_px // 2
    cv2.rectangle(img, (u0, v0 - 4), (u0 + half, v0 + 4), (255, 255, 255), -1)
    cv2.rectangle(img, (u0 + half, v0 - 4), (u0 + bar_px, v0 + 4), (0, 0, 0), -1)
    cv2.rectangle(img, (u0, v0 - 4), (u0 + bar_px, v0 + 4), (255, 255, 255), 1)
    cv2.putText(img, label, (u0, v0 - 10), font, scale, (255, 255, 255), 1, cv2.LINE_AA)
    return bar_m, bar_px, (u0, v0)


TURN_IN_PLACE_MAX_SPEED_MPS = 0.02  # a command this slow (|v|) ...
TURN_IN_PLACE_MIN_RATE_RADPS = 0.05  # ... that still turns this fast (|omega|) turns on the spot


def turn_in_place_intervals(t_s: np.ndarray | list[float], v_cmd_mps: np.ndarray | list[float],
                            w_cmd_radps: np.ndarray | list[float]) -> list[tuple[float, float]]:
    """The (start, end) times [s] of each run of commands that turn on the spot (|v| below
    :data:`TURN_IN_PLACE_MAX_SPEED_MPS`, |omega| above :data:`TURN_IN_PLACE_MIN_RATE_RADPS`); a
    command holds until the next one's time (the last one for the median step)."""
    t = np.asarray(t_s, dtype=float)
    v, w = np.asarray(v_cmd_mps, dtype=float), np.asarray(w_cmd_radps, dtype=float)
    if not (t.shape == v.shape == w.shape) or t.ndim != 1:
        raise ValueError(f"t_s {t.shape}, v_cmd_mps {v.shape} and w_cmd_radps {w.shape} must be equal 1-D shapes")
    turning = (np.abs(v) < TURN_IN_PLACE_MAX_SPEED_MPS) & (np.abs(w) > TURN_IN_PLACE_MIN_RATE_RADPS)
    step = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    ends = np.append(t[1:], t[-1] + step) if len(t) else t
    out = []
    i = 0
    while i < len(t):
        if turning[i]:
            j = i
            while j + 1 < len(t) and turning[j + 1]:
                j += 1
            out.append((float(t[i]), float(ends[j])))
            i = j + 1
        else:
            i += 1
    return out


def draw_trajectory_plot(rec: EpisodeRecord, path: Path) -> list[tuple[float, float]]:
    """trajectory.png: planned, true and commanded speed, true and EKF heading over time, with the
    turns on the spot shaded (:func:`turn_in_place_intervals`): the planned speed's clock starts at
    t = 0 while the UGV may still turn to face the path, so the curves run apart by that long. Returns
    the shaded intervals [s]."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    t = np.array(rec.t_s)
    turns = turn_in_place_intervals(t, rec.v_cmd, rec.w_cmd) if len(t) else []
    for ax in axes:
        for k, (a, b) in enumerate(turns):
            ax.axvspan(a, b, color="0.85", zorder=0, label="turning in place (v = 0)" if k == 0 else None)
    if turns and turns[0][0] <= t[0]:
        a, b = turns[0]
        axes[0].annotate(f"turning in place {b - a:.1f} s:\nthe planned speed runs ahead", xy=(b, 0.5),
                         xycoords=("data", "axes fraction"), xytext=(4, 0), textcoords="offset points", fontsize=8,
                         va="center")
    traj = rec.agent.trajectory
    if traj is not None:
        axes[0].plot(traj.t_s, traj.speed_mps, label="planned speed (ruckig)", lw=1)
    if len(t) > 1:
        true_xy = np.array(rec.true_xy)
        v_true = np.linalg.norm(np.diff(true_xy, axis=0), axis=1) / np.diff(t)
        axes[0].plot(t[1:], v_true, label="true speed", lw=1)
        axes[0].plot(t, rec.v_cmd, label="commanded v", lw=1, alpha=0.7)
        axes[1].plot(t, np.degrees(np.unwrap(rec.true_yaw)), label="true heading")
        axes[1].plot(t, np.degrees(np.unwrap(rec.est_yaw)), "--", label="EKF heading")
    axes[0].set_ylabel("speed [m/s]")
    axes[1].set_ylabel("heading [deg]")
    axes[1].set_xlabel("time [s]")
    for ax in axes:
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return turns


def write_outputs(metrics: dict[str, Any], rec: EpisodeRecord, out_dir: Path, video: bool = False) -> list[Path]:
    """metrics.json, overlay.png, trajectory.png (and episode.mp4) in ``out_dir``, each written to a
    temporary name and renamed (:mod:`stereopath.outputs`); a failed write raises ``OutputError``."""
    from stereopath import outputs

    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    mpath = out_dir / "metrics.json"
    # strict JSON: a figure that does not exist for this run (e.g. no trajectory) is null, not NaN
    clean = {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in metrics.items()}
    written.append(outputs.write_text(mpath, json.dumps(clean, indent=2, allow_nan=False), root=out_dir))
    written.append(outputs.write_image(out_dir / "overlay.png", draw_overlay(rec), root=out_dir))
    written.append(outputs.write_atomic(out_dir / "trajectory.png", lambda tmp: draw_trajectory_plot(rec, tmp),
                                        root=out_dir))
    if video:
        import imageio.v2 as imageio

        def write_video(tmp: Path) -> None:
            with imageio.get_writer(str(tmp), fps=5) as writer:
                for frame in rec.frames:
                    writer.append_data(frame)

        written.append(outputs.write_atomic(out_dir / "episode.mp4", write_video, root=out_dir))
    return written
