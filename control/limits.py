"""Motion limits of the UGV shared by the smoother and the path tracker.

The defaults are the UGV capability of docs/CONVENTIONS.md ("UGV capability"). Linear limits bound
the norm of the 2-D velocity, acceleration and jerk vectors of a trajectory and the linear command
of the tracker; yaw limits bound the tracker's angular command.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

# Allowed range of every field: (lower bound, exclusive), (upper bound, inclusive).
_RANGES: tuple[tuple[str, float, float], ...] = (
    ("max_speed_mps", 0.0, 10.0),
    ("max_accel_mps2", 0.0, 50.0),
    ("max_jerk_mps3", 0.0, 500.0),
    ("max_yaw_rate_radps", 0.0, 20.0),
    ("max_yaw_accel_radps2", 0.0, 200.0),
)


@dataclass(frozen=True)
class MotionLimits:
    """Kinematic limits of a differential-drive UGV (all strictly positive)."""

    max_speed_mps: float = 0.8  # [m/s] norm of the planar velocity
    max_accel_mps2: float = 1.0  # [m/s^2] norm of the planar acceleration
    max_jerk_mps3: float = 4.0  # [m/s^3] norm of the planar jerk
    max_yaw_rate_radps: float = 2.0  # [rad/s]
    max_yaw_accel_radps2: float = 4.0  # [rad/s^2]

    def __post_init__(self) -> None:
        for name, low, high in _RANGES:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"{name} must be a number in ({low}, {high}], got {value!r}")
            if not math.isfinite(value) or not (low < value <= high):
                raise ValueError(f"{name} must be in ({low}, {high}], got {value!r}")
