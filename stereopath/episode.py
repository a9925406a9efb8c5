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
from stereopath.provenance import provenance

MAP_CHOICES = ("stereo", "image")

#: the columns of metrics.json / a sweep's episodes.csv, in order. ``success`` = goal reached with no
#: pit, hill or box collision (BARN); ``reached_goal`` = goal reached, collisions or not.
#: ``ladder_version``: the version of the ladder's level definitions (:mod:`stereopath.envs.ladder`;
#: 0 = no ladder yet). The scene's measured difficulty (:data:`DIFFICULTY_FIELDS`, from the truth by
#: :mod:`stereopath.envs.difficulty`) follows the obstacle counts. ``vehicle_map``: how the plan used
#: perception's vehicle (C-space) grid (``AgentStatus.vehicle_map``: "margin M m" or "off").
METRIC_FIELDS = (
    "seed", "planner", "map", "difficulty", "ladder_version", "success", "reached_goal", "reason", "time_s",
    "path_length_m", "optimal_length_m", "barn_score", "collisions_pit", "collisions_hill", "collisions_box",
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
        rec = EpisodeRecord(left=survey["left"], calibration=info["calibration"], agent=agent)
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
    return {
        "seed": int(seed), "planner": planner, "map": map_kind, "difficulty": difficulty,
        "success": bool(score["success"]), "reached_goal": bool(score["reached_goal"]),
        "reason": reason or ("goal_reached" if score["reached_goal"] else "unknown"),
        "time_s": float(score["time_s"]), "path_length_m": float(score["path_length_m"]),
        "optimal_length_m": float(score["optimal_length_m"]), "barn_score": float(score["barn_score"]),
        "collisions": {"pit": int(col["pit"]), "hill": int(col["hill"]), "box": int(col["box"])},
        "collisions_pit": int(col["pit"]), "collisions_hill": int(col["hill"]), "collisions_box": int(col["box"]),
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


def draw_overlay(rec: EpisodeRecord) -> np.ndarray:
    """The left image with the paper's markings (Figs. 6-9) plus the plan, trajectory and trace."""
    img = cv2.cvtColor(np.ascontiguousarray(rec.left), cv2.COLOR_RGB2BGR)
    cam = left_camera(rec.calibration)
    agent = rec.agent
    feats = agent.features_px()
    scene = agent.scene

    def on_ground(xy: np.ndarray) -> np.ndarray:
        return ground_pixels(cam, xy, scene)

    for (u, v) in feats.get("image_corners_px", np.zeros((0, 2))):
        cv2.drawMarker(img, (int(round(u)), int(round(v))), (0, 200, 0), cv2.MARKER_CROSS, 8, 1)
    for (u, v) in feats.get("disparity_corners_px", np.zeros((0, 2))):
        cv2.drawMarker(img, (int(round(u)), int(round(v))), (0, 0, 255), cv2.MARKER_STAR, 8, 1)
    for (u, v) in feats.get("segment_endpoints_px", np.zeros((0, 2))):
        cv2.drawMarker(img, (int(round(u)), int(round(v))), (0, 0, 255), cv2.MARKER_TILTED_CROSS, 9, 2)

    def poly(xy: np.ndarray | None, color: tuple[int, int, int], thick: int) -> None:
        if xy is None or len(xy) < 2:
            return
        p = on_ground(xy)
        cv2.polylines(img, [np.round(p).astype(np.int32).reshape(-1, 1, 2)], False, color, thick, cv2.LINE_AA)

    def outlines(mask: np.ndarray, color: tuple[int, int, int]) -> None:
        contours, _ = cv2.findContours(np.asarray(mask, dtype=np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        ox, oy = scene.grid.origin_m
        cell = scene.grid.cell_size_m
        for cnt in contours:
            c = cnt.reshape(-1, 2).astype(float)
            p = on_ground(np.c_[ox + c[:, 0] * cell, oy + c[:, 1] * cell])
            cv2.polylines(img, [np.round(p).astype(np.int32).reshape(-1, 1, 2)], True, color, 1, cv2.LINE_AA)

    legend = [("stereo obstacles", (0, 165, 255))]
    if scene is not None:  # what stereo found not traversable (hills, pits, boxes), as outlines
        vehicle_used = agent.status is not None and agent.status.vehicle_map.startswith("margin")
        if vehicle_used and scene.vehicle_obstacles is not None:  # the C-space grid the plan went around
            outlines(scene.vehicle_obstacles, (200, 60, 200))
            legend.append(("vehicle grid (C-space)", (200, 60, 200)))
        outlines(scene.obstacles, (0, 165, 255))
    if agent.plan is not None and agent.plan.success:
        poly(agent.plan.waypoints_m, (255, 120, 0), 2)
        for q in on_ground(agent.plan.waypoints_m):
            cv2.circle(img, (int(round(q[0])), int(round(q[1]))), 3, (255, 120, 0), -1)
    if agent.trajectory is not None:
        poly(agent.trajectory.pos_m, (255, 255, 0), 1)
    if rec.true_xy:
        poly(np.array(rec.true_xy), (0, 0, 255), 2)
    if agent.start_pose is not None:
        s = on_ground(agent.start_pose[:2])[0]
        cv2.rectangle(img, (int(s[0]) - 4, int(s[1]) - 4), (int(s[0]) + 4, int(s[1]) + 4), (255, 0, 0), -1)
    if agent.goal_xy is not None:
        g = on_ground(agent.goal_xy)[0]
        cv2.circle(img, (int(round(g[0])), int(round(g[1]))), 5, (255, 0, 255), 2)
    legend += [("plan", (255, 120, 0)), ("trajectory", (255, 255, 0)), ("driven", (0, 0, 255)),
               ("image corners +", (0, 200, 0)), ("disparity corners *", (0, 0, 255))]
    for i, (text, color) in enumerate(legend):
        cv2.putText(img, text, (8, 18 + 16 * i), cv2.FONT_HERSHEY_SIMPLEX, 0.45, color, 1, cv2.LINE_AA)
    return img


def draw_trajectory_plot(rec: EpisodeRecord, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    t = np.array(rec.t_s)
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


def write_outputs(metrics: dict[str, Any], rec: EpisodeRecord, out_dir: Path, video: bool = False) -> list[Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    mpath = out_dir / "metrics.json"
    # strict JSON: a figure that does not exist for this run (e.g. no trajectory) is null, not NaN
    clean = {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in metrics.items()}
    mpath.write_text(json.dumps(clean, indent=2, allow_nan=False))
    written.append(mpath)
    opath = out_dir / "overlay.png"
    cv2.imwrite(str(opath), draw_overlay(rec))
    written.append(opath)
    tpath = out_dir / "trajectory.png"
    draw_trajectory_plot(rec, tpath)
    written.append(tpath)
    if video:
        import imageio.v2 as imageio

        vpath = out_dir / "episode.mp4"
        with imageio.get_writer(str(vpath), fps=5) as writer:
            for frame in rec.frames:
                writer.append_data(frame)
        written.append(vpath)
    return written
