"""Controllers by spec: ``make_controller("pure_pursuit", trajectory, limits)``, or an outside one.

A spec is a built-in name (:data:`BUILTIN_CONTROLLERS`), the name of an entry point in the group
``stereopath.controllers``, or ``"module:Class"`` (see :mod:`stereopath.plugins`). The protocol
is documented in :mod:`stereopath.control.protocol`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from stereopath.control.limits import MotionLimits
from stereopath.control.protocol import Controller
from stereopath.control.pure_pursuit import PurePursuitConfig, RegulatedPurePursuit
from stereopath.control.smoothing import Trajectory
from stereopath.plugins import CONTROLLER_GROUP, PluginProtocolError, accepts_keyword, entry_point_names, resolve

DEFAULT_CONTROLLER = "pure_pursuit"


def _pure_pursuit(trajectory: Trajectory, limits: MotionLimits, config: PurePursuitConfig | None = None,
                  **fields: Any) -> RegulatedPurePursuit:
    """Regulated pure pursuit; options are ``config=PurePursuitConfig(...)`` or its fields."""
    if fields:
        if config is not None:
            raise ValueError("pure_pursuit: give either config=PurePursuitConfig(...) or its fields, not both")
        config = PurePursuitConfig(**fields)
    return RegulatedPurePursuit(trajectory, limits, config)


BUILTIN_CONTROLLERS: dict[str, Callable[..., Controller]] = {"pure_pursuit": _pure_pursuit}


def available_controllers() -> tuple[str, ...]:
    """The built-in names, then the entry points of group ``stereopath.controllers``."""
    names = tuple(BUILTIN_CONTROLLERS)
    return names + tuple(n for n in entry_point_names(CONTROLLER_GROUP) if n not in names)


def resolve_controller(spec: str) -> Callable[..., Controller]:
    """The factory (class) ``spec`` names; :class:`~stereopath.plugins.PluginError` (a ValueError) if none."""
    return resolve(spec, CONTROLLER_GROUP, BUILTIN_CONTROLLERS, "controller")


def controller_accepts_seed(spec: str) -> bool:
    """True when the controller's constructor has a ``seed`` parameter."""
    if spec in BUILTIN_CONTROLLERS:
        return False
    return accepts_keyword(resolve_controller(spec), "seed")


def make_controller(spec: str, trajectory: Trajectory, limits: MotionLimits, **options: Any) -> Controller:
    """Build a controller from its spec, the smoothed trajectory, the motion limits and keyword options.

    Raises ValueError for an unknown spec, TypeError when the object built has no ``step`` method.
    """
    controller = resolve_controller(spec)(trajectory, limits, **options)
    if not isinstance(controller, Controller):
        raise PluginProtocolError(f"controller {spec!r} built a {type(controller).__name__}, which lacks the "
                                  "controller protocol: a step(pose, dt_s) -> (v_mps, omega_radps, done) method")
    return controller
