"""Planners by name, for configs and the CLI: ``make_planner("astar")``."""

from __future__ import annotations

from typing import Any

from stereopath.planning.astar import AStarPlanner
from stereopath.planning.image_based import ImageBasedPlanner
from stereopath.planning.ompl_adapter import OMPL_PLANNERS, OMPLPlanner, ompl_available
from stereopath.planning.prm import PRMPlanner
from stereopath.planning.problem import Planner
from stereopath.planning.theta_star import ThetaStarPlanner

_CORE = ("image_based", "image_based_paper", "astar", "prm", "theta_star")


def available_planners() -> tuple[str, ...]:
    """Names accepted by :func:`make_planner`; OMPL ones only when ``ompl`` is installed."""
    return _CORE + (tuple(OMPL_PLANNERS) if ompl_available() else ())


def make_planner(name: str, **options: Any) -> Planner:
    """Build a planner by name.  Options are the planner's dataclass fields (e.g. ``seed=0``).

    Unknown names raise ValueError listing the known ones; an OMPL name without ``ompl``
    installed raises ImportError saying how to install it.
    """
    if "name" in options:
        raise ValueError("the planner name is the first argument of make_planner, not an option")
    if name == "image_based":
        return ImageBasedPlanner(name=name, **options)
    if name == "image_based_paper":
        if options.get("paper_faithful", True) is not True:
            raise ValueError("image_based_paper is the paper-faithful configuration: paper_faithful must be True")
        options.pop("paper_faithful", None)
        return ImageBasedPlanner(paper_faithful=True, name=name, **options)
    if name == "astar":
        return AStarPlanner(name=name, **options)
    if name == "theta_star":
        return ThetaStarPlanner(name=name, **options)
    if name == "prm":
        return PRMPlanner(name=name, **options)
    if name in OMPL_PLANNERS:
        return OMPLPlanner(planner=OMPL_PLANNERS[name], name=name, **options)
    known = _CORE + tuple(OMPL_PLANNERS)
    raise ValueError(f"unknown planner {name!r}; known: {', '.join(known)}")
