"""Tests of control.pure_pursuit (and control.metrics) in closed loop with control.unicycle_sim."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from stereopath.control.limits import MotionLimits
from stereopath.control.localization import PoseEKF
from stereopath.control.metrics import cross_track_error
from stereopath.control.pure_pursuit import PurePursuitConfig, RegulatedPurePursuit, TrackingCommand
from stereopath.control.smoothing import Trajectory, smooth_path
from stereopath.control.unicycle_sim import SimNoise, UnicycleSim

DT = 0.05  # [s] envs' control_hz = 20
LIM = MotionLimits()
EXACT = SimNoise(odom_scale_std=0.0, odom_speed_noise_mps=0.0, odom_yaw_rate_noise_radps=0.0, slip_rate_hz=0.0,
                 fix_rate_hz=0.0)
PATHS = {
    "L": [[0.0, 0.0], [2.5, 0.0], [2.5, 2.5]],
    "zigzag": [[0.0, 0.0], [1.0, 0.6], [2.0, 0.0], [3.0, 0.6], [4.0, 0.0]],
    "S": [[-2.0, -2.0], [0.0, -2.0], [0.0, 0.0], [-1.5, 0.0], [-1.5, 2.0]],
    "hairpin": [[0.0, 0.0], [2.0, 0.0], [0.5, 0.4], [2.0, 1.5]],
}


@dataclass
class Run:
    positions: np.ndarray  # (M, 2) true positions
    yaws: np.ndarray  # (M,)
    commands: list[TrackingCommand]
    cte: np.ndarray  # (M,) cross-track error against the smoothed trajectory
    done: bool


def _start_yaw(traj: Trajectory) -> float:
    d = traj.sample(min(1.0, traj.duration_s))[0] - traj.waypoints_m[0]
    return math.atan2(d[1], d[0])


def _run(path: Trajectory | np.ndarray, *, reference: np.ndarray, noise: SimNoise = EXACT, use_ekf: bool = False,
         seed: int = 0, yaw0: float | None = None, config: PurePursuitConfig | None = None,
         timeout_s: float = 60.0) -> Run:
    rng = np.random.default_rng(seed)
    start = reference[0]
    if yaw0 is None:
        yaw0 = _start_yaw(path) if isinstance(path, Trajectory) else math.atan2(*(reference[1] - start)[::-1])
    sim = UnicycleSim(start[0], start[1], yaw0, rng=rng, noise=noise, dt_s=DT)
    ekf = PoseEKF(*sim.pose)
    tracker = RegulatedPurePursuit(path, LIM, config)
    positions, yaws, commands = [], [], []
    done = False
    for _ in range(int(timeout_s / DT)):
        pose = ekf.pose if use_ekf else tuple(sim.pose)
        cmd = tracker.step(pose, DT)
        commands.append(cmd)
        if cmd.done and cmd.v_mps == 0.0 and cmd.omega_radps == 0.0:
            done = True
            break
        v_odo, w_odo = sim.step(cmd.v_mps, cmd.omega_radps)
        ekf.predict(v_odo, w_odo, DT)
        fix = sim.fix()
        if fix is not None:
            ekf.update_fix(fix.x_m, fix.y_m, fix.yaw_rad)
        positions.append(sim.pose[:2].copy())
        yaws.append(sim.pose[2])
    pos = np.array(positions)
    return Run(positions=pos, yaws=np.array(yaws), commands=commands, cte=cross_track_error(reference, pos),
               done=done)


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def _assert_commands_within_limits(commands: list[TrackingCommand]) -> None:
    v = np.array([0.0] + [c.v_mps for c in commands])  # the robot starts at rest
    w = np.array([0.0] + [c.omega_radps for c in commands])
    assert np.all(np.abs(v) <= LIM.max_speed_mps + 1e-12)
    assert np.all(np.abs(w) <= LIM.max_yaw_rate_radps + 1e-12)
    assert np.all(np.abs(np.diff(v)) <= LIM.max_accel_mps2 * DT + 1e-12)
    assert np.all(np.abs(np.diff(w)) <= LIM.max_yaw_accel_radps2 * DT + 1e-12)


@pytest.mark.parametrize("name", sorted(PATHS))
def test_tracking_with_the_true_pose(name: str) -> None:
    traj = smooth_path(np.array(PATHS[name]))
    run = _run(traj, reference=traj.pos_m)
    assert run.done
    assert _rms(run.cte) <= 0.05
    assert np.max(run.cte) <= 0.15
    goal = traj.waypoints_m[-1]
    assert np.linalg.norm(run.positions[-1] - goal) <= PurePursuitConfig().goal_tolerance_m + 0.01
    assert len(run.commands) * DT <= traj.duration_s * 1.5  # keeps roughly to the trajectory's pace
    _assert_commands_within_limits(run.commands)


@pytest.mark.parametrize(("name", "seed"), [("L", 1), ("L", 2), ("zigzag", 3), ("zigzag", 4), ("S", 5)])
def test_tracking_with_the_ekf_in_the_loop(name: str, seed: int) -> None:
    traj = smooth_path(np.array(PATHS[name]))
    run = _run(traj, reference=traj.pos_m, noise=SimNoise(), use_ekf=True, seed=seed)
    assert run.done
    assert _rms(run.cte) <= 0.08
    _assert_commands_within_limits(run.commands)


def test_rotates_in_place_when_started_facing_away() -> None:
    traj = smooth_path(np.array(PATHS["L"]))
    yaw0 = _start_yaw(traj) + math.pi
    run = _run(traj, reference=traj.pos_m, yaw0=yaw0)
    rotating = [c.rotating for c in run.commands]
    assert rotating[0]
    n_turn = rotating.index(False)
    turn = run.commands[:n_turn]
    assert all(c.v_mps == 0.0 for c in turn) and max(abs(c.omega_radps) for c in turn) > 1.0
    assert np.linalg.norm(run.positions[n_turn - 1] - traj.waypoints_m[0]) < 1e-9  # turned on the spot
    heading_err = math.atan2(math.sin(run.yaws[n_turn - 1] - _start_yaw(traj)),
                             math.cos(run.yaws[n_turn - 1] - _start_yaw(traj)))
    assert abs(heading_err) < math.radians(20.0)
    assert run.done and np.max(run.cte) <= 0.15
    _assert_commands_within_limits(run.commands)


def test_lookahead_grows_with_speed_within_bounds() -> None:
    cfg = PurePursuitConfig()
    traj = smooth_path(np.array([[0.0, 0.0], [5.0, 0.0]]))
    run = _run(traj, reference=traj.pos_m)
    prev_v = np.array([0.0] + [c.v_mps for c in run.commands[:-1]])
    lookahead = np.array([c.lookahead_m for c in run.commands])
    expected = np.clip(cfg.lookahead_time_s * prev_v, cfg.min_lookahead_m, cfg.max_lookahead_m)
    assert np.allclose(lookahead, expected)
    assert lookahead.min() == cfg.min_lookahead_m and lookahead.max() == pytest.approx(0.4, abs=0.01)


def test_speed_is_regulated_by_curvature_and_on_approach() -> None:
    """A bare polyline (v_ref = v_max): a 0.5 m-radius arc with R_min = 1 m is driven at about
    v_max * 0.5, the straights at v_max, and the speed falls linearly over the approach distance."""
    cfg = PurePursuitConfig(regulated_min_radius_m=1.0, approach_distance_m=0.8)
    straight1 = np.column_stack([np.linspace(-3.0, 0.0, 31), np.zeros(31)])
    a = np.linspace(-math.pi / 2, math.pi / 2, 60)
    arc = np.column_stack([0.5 * np.cos(a), 0.5 + 0.5 * np.sin(a)])
    straight2 = np.column_stack([np.linspace(0.0, -3.0, 31), np.ones(31)])
    poly = np.vstack([straight1, arc[1:], straight2[1:]])
    run = _run(poly, reference=poly, config=cfg, yaw0=0.0)
    assert run.done
    v = np.array([c.v_mps for c in run.commands[: len(run.positions)]])
    on_arc = (run.positions[:, 0] > 0.3)
    assert np.all(v[on_arc] <= 0.8 * 0.5 * 1.25)
    assert np.max(v[run.positions[:, 0] < -1.5]) == pytest.approx(0.8)
    remaining = np.array([c.remaining_m + c.distance_to_path_m for c in run.commands[: len(run.positions)]])
    near = remaining < cfg.approach_distance_m
    assert np.all(v[near] <= np.maximum(0.8 * remaining[near] / cfg.approach_distance_m, cfg.min_approach_speed_mps)
                  + LIM.max_accel_mps2 * DT + 1e-9)
    _assert_commands_within_limits(run.commands)


def test_done_latches_and_stops() -> None:
    traj = smooth_path(np.array([[0.0, 0.0], [4.0, 0.0]]))
    tracker = RegulatedPurePursuit(traj)
    cmd = tracker.step((4.0, 0.01, 0.0), DT)
    assert cmd.done is False  # at the goal, but the progress must reach the end first
    tracker.reset()
    x = 0.0
    for _ in range(400):
        cmd = tracker.step((x, 0.0, 0.0), DT)
        x += cmd.v_mps * DT
        if cmd.done:
            break
    assert cmd.done and abs(x - 4.0) <= 0.05
    for _ in range(3):
        cmd = tracker.step((x, 0.0, 0.0), DT)
    assert cmd.done and cmd.v_mps == 0.0 and cmd.omega_radps == 0.0


def test_bad_input_raises() -> None:
    with pytest.raises(ValueError, match="path"):
        RegulatedPurePursuit(np.zeros((1, 2)))
    with pytest.raises(ValueError, match="max_lookahead_m"):
        PurePursuitConfig(min_lookahead_m=0.5, max_lookahead_m=0.2)
    tracker = RegulatedPurePursuit(np.array([[0.0, 0.0], [1.0, 0.0]]))
    with pytest.raises(ValueError, match="dt_s"):
        tracker.step((0.0, 0.0, 0.0), 0.0)
    with pytest.raises(ValueError, match="yaw_rad"):
        tracker.step((0.0, 0.0, float("nan")), DT)


def test_cross_track_error_against_brute_force() -> None:
    path = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0]])
    pts = np.array([[1.0, 0.5], [3.0, 1.0], [-1.0, 0.0], [2.5, 2.5], [1.9, 0.1]])
    expected = [0.5, 1.0, 1.0, math.hypot(0.5, 0.5), 0.1]
    assert np.allclose(cross_track_error(path, pts), expected)
    rng = np.random.default_rng(0)
    path = rng.uniform(-2, 2, (30, 2))
    pts = rng.uniform(-3, 3, (100, 2))
    dense = np.vstack([path[i] + np.linspace(0, 1, 1001)[:, None] * (path[i + 1] - path[i]) for i in range(29)])
    brute = np.min(np.linalg.norm(pts[:, None] - dense[None], axis=2), axis=1)
    assert np.allclose(cross_track_error(path, pts, chunk=64), brute, atol=2e-3)
    with pytest.raises(ValueError, match="positions"):
        cross_track_error(path, np.zeros((3, 3)))
