"""The controller protocol: how the agent tracks the smoothed trajectory, and how to plug in another.

A controller is any class (or factory) built as ::

    controller = ControllerClass(trajectory, limits, **options)

from the ruckig-smoothed :class:`~stereopath.control.smoothing.Trajectory` (``pos_m``, ``vel_mps``,
``t_s``, ``sample(t)``, ...) and the UGV's :class:`~stereopath.control.limits.MotionLimits`, plus
keyword options; ``seed=<episode seed>`` is added when the constructor has a ``seed`` parameter. At
every control step the agent calls ::

    out = controller.step(pose, dt_s)

with ``pose = (x_m, y_m, yaw_rad)``, the EKF's estimate (world metres, yaw in radians), and
``dt_s`` [s] the time since the previous step (the control period; > 0). ``out`` is either a
3-sequence ``(v_mps, omega_radps, done)`` or an object with those attributes (such as
:class:`ControlCommand` or pure pursuit's ``TrackingCommand``): ``v_mps`` [m/s] the linear speed
command, ``omega_radps`` [rad/s] the yaw rate command, ``done`` True once the controller considers
the trajectory's end reached. The env saturates commands to the UGV's limits; a controller should
respect ``limits`` itself. An object output may also carry ``remaining_m`` [m] (the path length
left), which the agent's progress checker then uses; without it the agent measures the progress
along the trajectory itself (:class:`TrajectoryProgress`).

A controller sees the trajectory, the limits and the pose estimate: never the env's true pose.
Regulated pure pursuit (``"pure_pursuit"``, :mod:`stereopath.control.pure_pursuit`) is the default;
others are found by spec (a built-in name, an entry point in group ``stereopath.controllers``, or
``"module:Class"``) with :func:`stereopath.control.registry.make_controller`.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple, Protocol, runtime_checkable

import numpy as np

Pose = tuple[float, float, float]  # (x [m], y [m], yaw [rad])


class ControlCommand(NamedTuple):
    """One controller output: ``(v_mps, omega_radps, done)``."""

    v_mps: float  # [m/s]
    omega_radps: float  # [rad/s]
    done: bool


@runtime_checkable
class Controller(Protocol):
    """Anything with ``step(pose, dt_s)`` returning ``(v_mps, omega_radps, done)`` (see the module)."""

    def step(self, pose: Pose, dt_s: float) -> Any: ...


def as_command(out: Any, controller: str = "controller") -> tuple[ControlCommand, float | None]:
    """A controller's output as a finite :class:`ControlCommand`, and its ``remaining_m`` (or None).

    Raises ValueError naming the controller when the output is neither form or not finite.
    """
    remaining = None
    if all(hasattr(out, a) for a in ("v_mps", "omega_radps", "done")):
        v, w, done = out.v_mps, out.omega_radps, out.done
        r = getattr(out, "remaining_m", None)
        remaining = float(r) if r is not None else None
    else:
        try:
            v, w, done = out
        except (TypeError, ValueError):
            raise ValueError(f"{controller}.step must return (v_mps, omega_radps, done) or an object with those "
                             f"attributes, got {type(out).__name__}") from None
    try:
        v, w = float(v), float(w)
    except (TypeError, ValueError):
        raise ValueError(f"{controller}.step: v_mps and omega_radps must be numbers, got {v!r}, {w!r}") from None
    if not (math.isfinite(v) and math.isfinite(w)):
        raise ValueError(f"{controller}.step: v_mps and omega_radps must be finite, got {v!r}, {w!r}")
    return ControlCommand(v, w, bool(done)), remaining


class TrajectoryProgress:
    """The path length left on a trajectory, from a pose: the arc length after the trajectory
    sample nearest to the robot, searched in a window ahead of the previous progress (so it never
    moves back and does not jump across a loop of the path). For controllers that do not report
    ``remaining_m``."""

    def __init__(self, pos_m: np.ndarray, window_m: float = 1.5) -> None:
        pts = np.asarray(pos_m, dtype=np.float64).reshape(-1, 2)
        if pts.shape[0] < 1 or not np.all(np.isfinite(pts)):
            raise ValueError(f"pos_m must be a finite (N, 2) polyline with N >= 1, got shape {pts.shape}")
        self._pts = pts
        self._arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
        self._window_m = float(window_m)
        self._k = 0

    def remaining_m(self, xy_m: tuple[float, float]) -> float:
        hi = int(np.searchsorted(self._arc, self._arc[self._k] + self._window_m, side="right"))
        window = self._pts[self._k : max(hi, self._k + 1)]
        d2 = np.sum((window - np.asarray(xy_m, dtype=np.float64)) ** 2, axis=1)
        self._k += int(np.argmin(d2))  # the window starts at the last progress: never back
        return float(self._arc[-1] - self._arc[self._k])
