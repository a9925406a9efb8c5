"""Planners by spec, for configs and the CLI: ``make_planner("astar")``, ``make_planner("mymod:MyPlanner")``.

A spec is a built-in name (:data:`BUILTIN_PLANNERS`, OMPL's when ``ompl`` is installed), the name
of an entry point in the group ``stereopath.planners``, or a ``"module:Class"`` string (see
:mod:`stereopath.plugins`). The planner protocol is :class:`stereopath.planning.problem.Planner`.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

from stereopath.planning.astar import AStarPlanner
from stereopath.planning.image_based import ImageBasedPlanner
from stereopath.planning.ompl_adapter import OMPL_PLANNERS, OMPLPlanner, ompl_available
from stereopath.planning.prm import PRMPlanner
from stereopath.planning.problem import Planner
from stereopath.planning.theta_star import ThetaStarPlanner
from stereopath.plugins import (
    PLANNER_GROUP,
    PluginError,
    PluginProtocolError,
    accepts_keyword,
    entry_point_names,
    resolve,
)

_CORE = ("image_based", "image_based_paper", "astar", "prm", "theta_star")


def _image_based_paper(**options: Any) -> ImageBasedPlanner:
    if options.get("paper_faithful", True) is not True:
        raise ValueError("image_based_paper is the paper-faithful configuration: paper_faithful must be True")
    options.pop("paper_faithful", None)
    return ImageBasedPlanner(paper_faithful=True, name="image_based_paper", **options)


def _builtins() -> dict[str, Callable[..., Planner]]:
    table: dict[str, Callable[..., Planner]] = {
        "image_based": functools.partial(ImageBasedPlanner, name="image_based"),
        "image_based_paper": _image_based_paper,
        "astar": functools.partial(AStarPlanner, name="astar"),
        "prm": functools.partial(PRMPlanner, name="prm"),
        "theta_star": functools.partial(ThetaStarPlanner, name="theta_star"),
    }
    for name, ompl_name in OMPL_PLANNERS.items():
        table[name] = functools.partial(OMPLPlanner, planner=ompl_name, name=name)
    return table


#: the built-in planners' factories (OMPL ones are listed even without ``ompl``; building one then
#: raises ImportError saying how to install it)
BUILTIN_PLANNERS: dict[str, Callable[..., Planner]] = _builtins()
_SEEDED_BUILTINS = {"prm": PRMPlanner, **{name: OMPLPlanner for name in OMPL_PLANNERS}}


def available_planners() -> tuple[str, ...]:
    """Names accepted by :func:`make_planner`: the built-ins (OMPL's only when ``ompl`` is installed),
    then the entry points of group ``stereopath.planners``. ``module:Class`` specs come on top."""
    names = _CORE + (tuple(OMPL_PLANNERS) if ompl_available() else ())
    return names + tuple(n for n in entry_point_names(PLANNER_GROUP) if n not in names)


def resolve_planner(spec: str) -> Callable[..., Planner]:
    """The factory (class) ``spec`` names; :class:`~stereopath.plugins.PluginError` (a ValueError) if none.

    Importing a ``module:Class`` spec's module happens here, so a CLI can validate specs before
    any episode starts.
    """
    return resolve(spec, PLANNER_GROUP, BUILTIN_PLANNERS, "planner")


def planner_accepts_seed(spec: str) -> bool:
    """True when the planner's constructor has a ``seed`` parameter (the agent then passes its seed)."""
    if spec in BUILTIN_PLANNERS:
        return spec in _SEEDED_BUILTINS
    return accepts_keyword(resolve_planner(spec), "seed")


def make_planner(name: str, **options: Any) -> Planner:
    """Build a planner from its spec and keyword options (e.g. ``seed=0``, a planner's dataclass fields).

    Unknown specs raise ValueError listing the known ones; an OMPL name without ``ompl`` installed
    raises ImportError saying how to install it; an outside planner that lacks ``name`` or ``plan``
    raises TypeError.
    """
    if "name" in options:
        raise ValueError("the planner name is the first argument of make_planner, not an option")
    factory = resolve_planner(name)
    planner = factory(**options)
    if not isinstance(planner, Planner):
        raise PluginProtocolError(f"planner {name!r} built a {type(planner).__name__}, which lacks the planner "
                                  "protocol: a `name` attribute and a `plan(problem) -> PlanResult` method")
    return planner


__all__ = ["BUILTIN_PLANNERS", "PluginError", "available_planners", "make_planner", "planner_accepts_seed",
           "resolve_planner"]
