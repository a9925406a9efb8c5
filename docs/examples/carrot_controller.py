"""An outside controller for StereoPath: follow-the-carrot with a proportional heading loop.

Run it from this folder (the current directory is importable, as with ``python -m``)::

    stereopath episode --seed 0 --controller carrot_controller:CarrotController --out runs/carrot
    stereopath bench --planners astar --controller carrot_controller:CarrotController --seeds 0-4 --out runs/c

The controller protocol (``stereopath.control.protocol``): built as
``CarrotController(trajectory, limits, **options)`` from the ruckig-smoothed trajectory and the
UGV's motion limits; ``step(pose, dt_s)`` returns ``(v_mps, omega_radps, done)``.

Each step: the progress point is the trajectory sample nearest to the robot within a window ahead
of the last one (never moving back); the carrot is the sample ``carrot_m`` further along the path.
The heading error to the carrot sets omega = k_heading * error; the speed is the trajectory's own
speed at the progress point (at least ``min_speed_mps``), scaled by cos(error) (zero when the carrot
is behind: turn on the spot first) and by the remaining length near the end. Both commands are
rate-limited by the acceleration limits and clipped to the speed limits. Done within
``goal_tolerance_m`` of the trajectory's end. Unlike the default regulated pure pursuit it has no
curvature regulation and no rotate-to-heading hysteresis: a simple baseline to compare against.
"""

from __future__ import annotations

import math

import numpy as np

from stereopath.control.limits import MotionLimits
from stereopath.control.smoothing import Trajectory


class CarrotController:
    """Follow-the-carrot (see the module docstring)."""

    def __init__(self, trajectory: Trajectory, limits: MotionLimits, carrot_m: float = 0.2,
                 k_heading: float = 2.5, min_speed_mps: float = 0.1, goal_tolerance_m: float = 0.05) -> None:
        for name, value, low, high in (("carrot_m", carrot_m, 0.05, 5.0), ("k_heading", k_heading, 0.1, 20.0),
                                       ("min_speed_mps", min_speed_mps, 0.0, 5.0),
                                       ("goal_tolerance_m", goal_tolerance_m, 0.001, 5.0)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not low <= value <= high:
                raise ValueError(f"{name} must be in [{low}, {high}], got {value!r}")
        self.limits = limits
        self.carrot_m, self.k_heading = float(carrot_m), float(k_heading)
        self.min_speed_mps, self.goal_tolerance_m = float(min_speed_mps), float(goal_tolerance_m)
        self._pts = np.asarray(trajectory.pos_m, dtype=np.float64)
        self._speed = np.asarray(trajectory.speed_mps, dtype=np.float64)
        self._arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(self._pts, axis=0), axis=1))])
        self._k = 0
        self._v = 0.0
        self._omega = 0.0
        self._done = False

    def step(self, pose: tuple[float, float, float], dt_s: float) -> tuple[float, float, bool]:
        x, y, yaw = (float(p) for p in pose)
        robot = np.array([x, y])
        hi = int(np.searchsorted(self._arc, self._arc[self._k] + 2.0 * self.carrot_m + 0.5, side="right"))
        window = self._pts[self._k : max(hi, self._k + 1)]
        self._k += int(np.argmin(np.sum((window - robot) ** 2, axis=1)))
        remaining = float(self._arc[-1] - self._arc[self._k])
        if not self._done and np.linalg.norm(self._pts[-1] - robot) <= self.goal_tolerance_m \
                and remaining <= 2.0 * self.carrot_m:
            self._done = True
        if self._done:
            v_target = omega_target = 0.0
        else:
            j = min(int(np.searchsorted(self._arc, self._arc[self._k] + self.carrot_m)), len(self._pts) - 1)
            dx, dy = self._pts[j] - robot
            error = math.atan2(dy, dx) - yaw
            error = math.atan2(math.sin(error), math.cos(error))
            v_ref = max(float(self._speed[self._k]), self.min_speed_mps)
            to_go = remaining + float(np.linalg.norm(self._pts[self._k] - robot))
            v_target = v_ref * max(math.cos(error), 0.0) * min(1.0, to_go / 0.5)
            v_target = min(max(v_target, 0.02 if math.cos(error) > 0.5 else 0.0), self.limits.max_speed_mps)
            omega_target = self.k_heading * error
        lim = self.limits
        self._v = float(np.clip(v_target, self._v - lim.max_accel_mps2 * dt_s, self._v + lim.max_accel_mps2 * dt_s))
        self._omega = float(np.clip(omega_target, self._omega - lim.max_yaw_accel_radps2 * dt_s,
                                    self._omega + lim.max_yaw_accel_radps2 * dt_s))
        self._v = float(np.clip(self._v, 0.0, lim.max_speed_mps))
        self._omega = float(np.clip(self._omega, -lim.max_yaw_rate_radps, lim.max_yaw_rate_radps))
        return self._v, self._omega, self._done
