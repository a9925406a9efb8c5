"""Regulated Pure Pursuit path tracking for a differential-drive robot.

References: S. Macenski, S. Singh, F. Martin and J. Gines, "Regulated Pure Pursuit for Robot Path
Tracking", Autonomous Robots 47, 2023 (the Nav2 controller); pure pursuit itself: R. C. Coulter,
"Implementation of the Pure Pursuit Path Tracking Algorithm", CMU-RI-TR-92-01, 1992.

Every control step, from the pose (x, y, yaw):

1. Progress: the path vertex closest to the robot within a window ahead of the previous progress
   (the progress never moves back, and never jumps ahead across a loop of the path).
2. Adaptive lookahead  L = clamp(lookahead_time_s * |v_prev|, min_lookahead_m, max_lookahead_m).
   The lookahead point is where the circle of radius L around the robot leaves the path after the
   progress point (interpolated on the path), or the path's end if the circle contains the rest.
3. In the robot frame the lookahead point is (dx, dy): heading error  alpha = atan2(dy, dx)  and
   pure-pursuit curvature  kappa = 2 dy / (dx^2 + dy^2).
4. Rotate to heading: if |alpha| > rotate_min_angle_rad the robot turns on the spot (v -> 0) with
   |omega| = min(rotate_speed_radps, sqrt(2 * 0.9 * yaw_accel_max * |alpha|)) (so it can stop at
   alpha = 0), until |alpha| < rotate_exit_angle_rad.
5. Otherwise the speed is regulated, in this order: the reference v_ref (the trajectory's speed at
   the progress point, or v_max for a bare polyline; at least min_regulated_speed_mps); the
   curvature heuristic  v *= R / R_min  when the lookahead radius R = 1 / |kappa| < R_min (floored
   at min_regulated_speed_mps); the approach heuristic  v *= d / approach_distance_m  when the
   remaining path length d is shorter (floored at min_approach_speed_mps); then omega = v kappa,
   and if |omega| > omega_max the speed is lowered to omega_max / |kappa| (the curvature is kept).
6. Saturation (documented behaviour): v and omega change by at most a_max dt and alpha_max dt per
   step (when v is rate-limited, omega follows v kappa), |v| <= v_max and |omega| <= omega_max.
7. Done when the robot is within goal_tolerance_m of the path's end and the progress has reached
   the last max_lookahead_m of it; the command then ramps to (0, 0) and ``done`` stays set.

Not implemented from Nav2's controller: the obstacle-proximity speed heuristic (no costmap here;
the smoother keeps the trajectory in free space), reversing, and rotating to a goal heading.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from stereopath.control.limits import MotionLimits
from stereopath.control.smoothing import Trajectory

_PATH_SPACING_M = 0.01  # [m] vertex spacing of the internal path
_SEARCH_WINDOW_EXTRA_M = 0.5  # [m] progress search window beyond the largest lookahead


def _check(name: str, value: float, low: float, high: float) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
            or not low <= value <= high:
        raise ValueError(f"{name} must be in [{low}, {high}], got {value!r}")


@dataclass(frozen=True)
class PurePursuitConfig:
    """Parameters of ``RegulatedPurePursuit`` (names follow Nav2's where they exist)."""

    lookahead_time_s: float = 0.5  # [s] lookahead distance per unit speed
    min_lookahead_m: float = 0.15  # [m]
    max_lookahead_m: float = 0.5  # [m]
    regulated_min_radius_m: float = 0.3  # [m] below this lookahead radius the speed scales down
    min_regulated_speed_mps: float = 0.08  # [m/s] floor of the reference and curvature-regulated speed
    approach_distance_m: float = 0.5  # [m] remaining path length where the approach slowdown starts
    min_approach_speed_mps: float = 0.05  # [m/s] floor of the approach-regulated speed
    rotate_min_angle_rad: float = math.radians(50.0)  # [rad] heading error that starts a turn on the spot
    rotate_exit_angle_rad: float = math.radians(12.0)  # [rad] heading error that ends it
    rotate_speed_radps: float = 1.8  # [rad/s] yaw rate of a turn on the spot
    goal_tolerance_m: float = 0.05  # [m]
    use_trajectory_speed: bool = True  # False: v_ref = v_max also for a Trajectory

    def __post_init__(self) -> None:
        _check("lookahead_time_s", self.lookahead_time_s, 0.0, 10.0)
        _check("min_lookahead_m", self.min_lookahead_m, 0.01, 5.0)
        _check("max_lookahead_m", self.max_lookahead_m, self.min_lookahead_m, 10.0)
        _check("regulated_min_radius_m", self.regulated_min_radius_m, 0.0, 10.0)
        _check("min_regulated_speed_mps", self.min_regulated_speed_mps, 0.0, 5.0)
        _check("approach_distance_m", self.approach_distance_m, 0.0, 10.0)
        _check("min_approach_speed_mps", self.min_approach_speed_mps, 0.001, 5.0)
        _check("rotate_min_angle_rad", self.rotate_min_angle_rad, 0.0, math.pi)
        _check("rotate_exit_angle_rad", self.rotate_exit_angle_rad, 0.0, self.rotate_min_angle_rad)
        _check("rotate_speed_radps", self.rotate_speed_radps, 0.01, 20.0)
        _check("goal_tolerance_m", self.goal_tolerance_m, 0.001, 5.0)
        if not isinstance(self.use_trajectory_speed, bool):
            raise ValueError(f"use_trajectory_speed must be a bool, got {self.use_trajectory_speed!r}")


@dataclass(frozen=True)
class TrackingCommand:
    """One controller output and what produced it."""

    v_mps: float  # [m/s] linear speed command
    omega_radps: float  # [rad/s] yaw rate command
    done: bool  # within the goal tolerance at the path's end
    rotating: bool  # turning on the spot to face the path
    lookahead_m: float  # [m] lookahead distance used
    distance_to_path_m: float  # [m] distance from the robot to the progress vertex
    remaining_m: float  # [m] path length left after the progress vertex


def _densify(points: np.ndarray, speeds: np.ndarray, spacing_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Insert vertices so consecutive ones are at most spacing_m apart; speeds are interpolated."""
    out_p, out_v = [points[:1]], [speeds[:1]]
    for k in range(1, points.shape[0]):
        n = max(1, int(math.ceil(np.linalg.norm(points[k] - points[k - 1]) / spacing_m)))
        f = np.arange(1, n + 1)[:, None] / n
        out_p.append(points[k - 1] + f * (points[k] - points[k - 1]))
        out_v.append(speeds[k - 1] + f[:, 0] * (speeds[k] - speeds[k - 1]))
    return np.vstack(out_p), np.concatenate(out_v)


def _path_from(path: Trajectory | np.ndarray, vmax: float, use_speed: bool) -> tuple[np.ndarray, np.ndarray]:
    if isinstance(path, Trajectory):
        n = max(2, int(math.ceil(path.duration_s * vmax / _PATH_SPACING_M)) + 1)
        t = np.linspace(0.0, path.duration_s, n)
        pts, vel, _ = path.sample(t)
        speeds = np.linalg.norm(vel, axis=1) if use_speed else np.full(n, vmax)
    else:
        pts = np.asarray(path, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 2 or not np.all(np.isfinite(pts)):
            raise ValueError(f"path must be a Trajectory or a finite (N, 2) polyline with N >= 2, "
                             f"got shape {pts.shape}")
        speeds = np.full(pts.shape[0], vmax)
    keep = np.concatenate([[True], np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-6])
    keep[-1] = True
    pts, speeds = pts[keep], speeds[keep]
    if pts.shape[0] < 2 or float(np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1))) < 1e-3:
        raise ValueError("path must be at least 1 mm long")
    return _densify(pts, speeds, _PATH_SPACING_M)


class RegulatedPurePursuit:
    """Tracks a ``Trajectory`` (its geometry and speed profile) or an (N, 2) polyline.

    Implements the controller protocol of :mod:`stereopath.control.protocol` (built from the
    trajectory and the limits, ``step(pose, dt_s)``); the agent's default controller."""

    def __init__(self, path: Trajectory | np.ndarray, limits: MotionLimits | None = None,
                 config: PurePursuitConfig | None = None) -> None:
        self.limits = MotionLimits() if limits is None else limits
        self.config = PurePursuitConfig() if config is None else config
        if not isinstance(self.limits, MotionLimits):
            raise ValueError(f"limits must be a MotionLimits, got {type(self.limits).__name__}")
        if not isinstance(self.config, PurePursuitConfig):
            raise ValueError(f"config must be a PurePursuitConfig, got {type(self.config).__name__}")
        self.points_m, self.ref_speed_mps = _path_from(path, self.limits.max_speed_mps,
                                                       self.config.use_trajectory_speed)
        self.arc_m = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(self.points_m, axis=0), axis=1))])
        self.reset()

    @property
    def length_m(self) -> float:
        return float(self.arc_m[-1])

    def reset(self) -> None:
        """Start again from the path's beginning, at rest."""
        self._progress = 0
        self._v = 0.0
        self._omega = 0.0
        self._rotating = False
        self._done = False
        self._started = False

    def _update_progress(self, robot: np.ndarray) -> int:
        c = self.config
        s0 = self.arc_m[self._progress]
        hi = int(np.searchsorted(self.arc_m, s0 + c.max_lookahead_m + _SEARCH_WINDOW_EXTRA_M, side="right"))
        if not self._started:  # first call: the robot may start anywhere near the path's beginning
            hi = max(hi, int(np.searchsorted(self.arc_m, 2.0 * (c.max_lookahead_m + _SEARCH_WINDOW_EXTRA_M))))
            self._started = True
        window = self.points_m[self._progress : max(hi, self._progress + 1)]
        k = self._progress + int(np.argmin(np.sum((window - robot) ** 2, axis=1)))
        self._progress = max(self._progress, k)
        return self._progress

    def _lookahead_point(self, robot: np.ndarray, start: int, lookahead_m: float) -> np.ndarray:
        d = np.linalg.norm(self.points_m[start:] - robot, axis=1)
        beyond = np.nonzero(d >= lookahead_m)[0]
        if beyond.size == 0:
            return self.points_m[-1]
        k = start + int(beyond[0])
        if k == start:
            return self.points_m[k]
        a, b = self.points_m[k - 1], self.points_m[k]
        ab, ar = b - a, a - robot  # solve |a + t ab - robot| = L for t in [0, 1]
        qa, qb, qc = ab @ ab, 2.0 * (ab @ ar), ar @ ar - lookahead_m**2
        disc = max(qb * qb - 4.0 * qa * qc, 0.0)
        t = float(np.clip((-qb + math.sqrt(disc)) / (2.0 * qa), 0.0, 1.0))
        return a + t * ab

    def step(self, pose: tuple[float, float, float], dt_s: float) -> TrackingCommand:
        """Command for the current pose estimate ``(x_m, y_m, yaw_rad)``; ``dt_s`` [s] is the control
        period. The controller protocol (:mod:`stereopath.control.protocol`)."""
        try:
            x_m, y_m, yaw_rad = pose
        except (TypeError, ValueError):
            raise ValueError(f"pose must be (x_m, y_m, yaw_rad), got {pose!r}") from None
        for name, value in (("x_m", x_m), ("y_m", y_m), ("yaw_rad", yaw_rad)):
            if isinstance(value, bool) or not isinstance(value, (int, float, np.floating)) or not math.isfinite(value):
                raise ValueError(f"{name} must be a finite number, got {value!r}")
        _check("dt_s", dt_s, 1e-4, 1.0)
        c, lim = self.config, self.limits
        robot = np.array([x_m, y_m], dtype=float)
        k = self._update_progress(robot)
        dist_to_path = float(np.linalg.norm(self.points_m[k] - robot))
        remaining = float(self.arc_m[-1] - self.arc_m[k])
        to_goal = float(np.linalg.norm(self.points_m[-1] - robot))
        lookahead = float(np.clip(c.lookahead_time_s * abs(self._v), c.min_lookahead_m, c.max_lookahead_m))
        if not self._done and to_goal <= c.goal_tolerance_m and remaining <= c.max_lookahead_m:
            self._done = True
        if self._done:
            v_target, omega_target, self._rotating = 0.0, 0.0, False
            kappa = None
        else:
            target = self._lookahead_point(robot, k, lookahead)
            dx, dy = target - robot
            cos_y, sin_y = math.cos(yaw_rad), math.sin(yaw_rad)
            fx, fy = cos_y * dx + sin_y * dy, -sin_y * dx + cos_y * dy  # robot frame
            alpha = math.atan2(fy, fx)
            threshold = c.rotate_exit_angle_rad if self._rotating else c.rotate_min_angle_rad
            self._rotating = abs(alpha) > threshold
            if self._rotating:
                kappa = None
                v_target = 0.0
                omega_target = math.copysign(min(c.rotate_speed_radps, lim.max_yaw_rate_radps,
                                                 math.sqrt(2.0 * 0.9 * lim.max_yaw_accel_radps2 * abs(alpha))), alpha)
            else:
                kappa = 2.0 * fy / max(fx * fx + fy * fy, 1e-12)
                v_target = self._regulated_speed(k, kappa, remaining + dist_to_path)
                omega_target = v_target * kappa
                if abs(omega_target) > lim.max_yaw_rate_radps:
                    v_target = lim.max_yaw_rate_radps / abs(kappa)
                    omega_target = math.copysign(lim.max_yaw_rate_radps, kappa)
        self._v, self._omega = self._saturate(v_target, omega_target, kappa, dt_s)
        return TrackingCommand(v_mps=self._v, omega_radps=self._omega, done=self._done, rotating=self._rotating,
                               lookahead_m=lookahead, distance_to_path_m=dist_to_path, remaining_m=remaining)

    def _regulated_speed(self, k: int, kappa: float, remaining_m: float) -> float:
        c, lim = self.config, self.limits
        v = max(float(self.ref_speed_mps[k]), c.min_regulated_speed_mps)
        radius = 1.0 / abs(kappa) if abs(kappa) > 1e-9 else math.inf
        if radius < c.regulated_min_radius_m:
            v = max(v * radius / c.regulated_min_radius_m, c.min_regulated_speed_mps)
        if remaining_m < c.approach_distance_m:
            v = max(v * remaining_m / c.approach_distance_m, c.min_approach_speed_mps)
        return min(v, lim.max_speed_mps)

    def _saturate(self, v_target: float, omega_target: float, kappa: float | None,
                  dt_s: float) -> tuple[float, float]:
        lim = self.limits
        dv = lim.max_accel_mps2 * dt_s
        v = float(np.clip(v_target, self._v - dv, self._v + dv))
        v = float(np.clip(v, -lim.max_speed_mps, lim.max_speed_mps))
        if kappa is not None and v != v_target:
            omega_target = v * kappa  # keep the curvature while the speed is rate-limited
        dw = lim.max_yaw_accel_radps2 * dt_s
        omega = float(np.clip(omega_target, self._omega - dw, self._omega + dw))
        omega = float(np.clip(omega, -lim.max_yaw_rate_radps, lim.max_yaw_rate_radps))
        return v, omega
