"""Path planners behind one interface: ``make_planner(name).plan(problem) -> PlanResult``.

Planners: "image_based" (the paper's visibility graph over corners, with grid clearance),
"image_based_paper" (paper-faithful), "astar", "prm", "theta_star", and OMPL's planners
("ompl_prm", "ompl_rrtstar", ...) when the optional ``ompl`` package is installed; outside
planners by entry point (group ``stereopath.planners``) or ``"module:Class"``. The protocol is
:class:`Planner`.
"""

from stereopath.planning.astar import AStarPlanner
from stereopath.planning.image_based import ImageBasedPlanner
from stereopath.planning.inflate import inflate_occupancy
from stereopath.planning.ompl_adapter import OMPLPlanner, ompl_available
from stereopath.planning.prm import PRMPlanner
from stereopath.planning.problem import (
    Features,
    GridMap,
    Planner,
    PlanProblem,
    PlanResult,
    TerrainMaps,
    polyline_length_m,
)
from stereopath.planning.registry import available_planners, make_planner, resolve_planner
from stereopath.planning.theta_star import ThetaStarPlanner

__all__ = [
    "AStarPlanner",
    "Features",
    "GridMap",
    "ImageBasedPlanner",
    "OMPLPlanner",
    "PRMPlanner",
    "PlanProblem",
    "PlanResult",
    "Planner",
    "TerrainMaps",
    "ThetaStarPlanner",
    "available_planners",
    "inflate_occupancy",
    "make_planner",
    "ompl_available",
    "polyline_length_m",
    "resolve_planner",
]
