"""A kinematic unicycle with noisy wheel odometry and noisy pose fixes, for tests of control/.

Model (ours, a test fixture, not a physics model): the commanded (v, omega) are the wheels'
rates. The ground moves the robot by  (1 - slip) * (v, omega)  integrated exactly along an arc;
``slip`` is 0 except during slip events (Poisson, ``slip_rate_hz``) that last ``slip_duration_s``
and lose a uniform fraction in ``slip_fraction_range`` of the motion. Odometry reports the wheel
rates times (1 + e_v), (1 + e_w) (per-run scale errors, std ``odom_scale_std``) plus white noise,
so it over-reports during slips. Pose fixes (ArUco-like) come every ``1 / fix_rate_hz`` s: missed
with probability ``fix_miss_prob``, otherwise the true pose plus gaussian noise, or with
probability ``fix_outlier_prob`` an outlier (position off by 0.3 .. 1.0 m, yaw by up to pi).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SimNoise:
    """Noise of ``UnicycleSim`` (defaults: close to the envs' odometry and 2 Hz tracking)."""

    odom_scale_std: float = 0.02  # [-] per-run relative error of measured speed and yaw rate
    odom_speed_noise_mps: float = 0.01  # [m/s] white noise of measured speed
    odom_yaw_rate_noise_radps: float = 0.02  # [rad/s] white noise of measured yaw rate
    slip_rate_hz: float = 0.1  # [1/s] slip events per second
    slip_duration_s: float = 0.5  # [s]
    slip_fraction_range: tuple[float, float] = (0.1, 0.3)  # fraction of the motion lost in a slip
    fix_rate_hz: float = 2.0  # [Hz]
    fix_pos_std_m: float = 0.015  # [m]
    fix_yaw_std_rad: float = math.radians(1.0)  # [rad]
    fix_miss_prob: float = 0.1
    fix_outlier_prob: float = 0.05

    def __post_init__(self) -> None:
        for name in ("odom_scale_std", "odom_speed_noise_mps", "odom_yaw_rate_noise_radps", "slip_rate_hz",
                     "slip_duration_s", "fix_pos_std_m", "fix_yaw_std_rad"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 <= value <= 10.0):
                raise ValueError(f"{name} must be in [0, 10], got {value!r}")
        lo, hi = self.slip_fraction_range
        if not 0.0 <= lo <= hi < 1.0:
            raise ValueError(f"slip_fraction_range must satisfy 0 <= lo <= hi < 1, got {self.slip_fraction_range}")
        if not 0.0 <= self.fix_rate_hz <= 100.0:
            raise ValueError(f"fix_rate_hz must be in [0, 100], got {self.fix_rate_hz!r}")
        for name in ("fix_miss_prob", "fix_outlier_prob"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)!r}")


@dataclass(frozen=True)
class Fix:
    """A pose fix as a tracker would report it; ``outlier`` is ground truth for tests only."""

    x_m: float
    y_m: float
    yaw_rad: float
    outlier: bool


class UnicycleSim:
    """Ground-truth unicycle stepped at a fixed ``dt_s``; returns odometry and, when due, a fix."""

    def __init__(self, x_m: float, y_m: float, yaw_rad: float, *, rng: np.random.Generator,
                 noise: SimNoise | None = None, dt_s: float = 0.05) -> None:
        if not (math.isfinite(dt_s) and 0.0 < dt_s <= 1.0):
            raise ValueError(f"dt_s must be in (0, 1] s, got {dt_s!r}")
        self.noise = SimNoise() if noise is None else noise
        self.rng = rng
        self.dt_s = dt_s
        self.pose = np.array([x_m, y_m, yaw_rad], dtype=float)
        self.t_s = 0.0
        self._scale = 1.0 + self.noise.odom_scale_std * rng.standard_normal(2)
        self._slip_until_s = -1.0
        self._slip = 0.0
        self._next_fix_s = 0.0 if self.noise.fix_rate_hz > 0 else math.inf

    def step(self, v_mps: float, omega_radps: float) -> tuple[float, float]:
        """Advance by dt with wheel rates (v, omega); returns the odometry (v [m/s], omega [rad/s])."""
        n, dt = self.noise, self.dt_s
        if self.t_s >= self._slip_until_s:
            self._slip = 0.0
            if self.rng.random() < n.slip_rate_hz * dt:
                self._slip = float(self.rng.uniform(*n.slip_fraction_range))
                self._slip_until_s = self.t_s + n.slip_duration_s
        v, w = (1.0 - self._slip) * v_mps, (1.0 - self._slip) * omega_radps
        x, y, yaw = self.pose
        if abs(w) > 1e-9:  # exact arc
            x += v / w * (math.sin(yaw + w * dt) - math.sin(yaw))
            y -= v / w * (math.cos(yaw + w * dt) - math.cos(yaw))
        else:
            x += v * dt * math.cos(yaw)
            y += v * dt * math.sin(yaw)
        yaw = (yaw + w * dt + math.pi) % (2.0 * math.pi) - math.pi
        self.pose = np.array([x, y, yaw])
        self.t_s += dt
        return (float(v_mps * self._scale[0] + n.odom_speed_noise_mps * self.rng.standard_normal()),
                float(omega_radps * self._scale[1] + n.odom_yaw_rate_noise_radps * self.rng.standard_normal()))

    def fix(self) -> Fix | None:
        """A pose fix if one is due at the current time (and not missed), else None."""
        if self.t_s + 1e-9 < self._next_fix_s:
            return None
        self._next_fix_s += 1.0 / self.noise.fix_rate_hz
        n, rng = self.noise, self.rng
        if rng.random() < n.fix_miss_prob:
            return None
        x, y, yaw = self.pose
        if rng.random() < n.fix_outlier_prob:
            angle = rng.uniform(-math.pi, math.pi)
            dist = rng.uniform(0.3, 1.0)
            yaw_out = (yaw + rng.uniform(-math.pi, math.pi) + math.pi) % (2.0 * math.pi) - math.pi
            return Fix(x + dist * math.cos(angle), y + dist * math.sin(angle), yaw_out, True)
        yaw_fix = (yaw + n.fix_yaw_std_rad * rng.standard_normal() + math.pi) % (2.0 * math.pi) - math.pi
        return Fix(float(x + n.fix_pos_std_m * rng.standard_normal()),
                   float(y + n.fix_pos_std_m * rng.standard_normal()), float(yaw_fix), False)
