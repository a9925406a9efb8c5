"""Adapter to OMPL's geometric planners (optional extra: ``pip install ompl``).

Reference: I. A. Sucan, M. Moll, L. E. Kavraki, "The Open Motion Planning Library", IEEE
Robotics & Automation Magazine 19(4), 2012.  Planners: PRM (Kavraki et al. 1996), PRM* and
RRT* (Karaman & Frazzoli 2011), RRT (LaValle 1998), RRTConnect (Kuffner & LaValle 2000),
Informed RRT* (Gammell et al. 2014).

The state space is R^2 bounded by the map's extent in world metres.  A state is valid iff its
cell is free on the inflated selected map; a motion is valid iff the straight segment is free
(the same exact grid test as every other planner, ``stereopath.planning.raster.segment_free``, installed
as OMPL's motion validator).  Samples come from the numpy Generator passed in (uniform in the
bounds; valid samples by rejection), but OMPL planners stop on a wall-clock budget
(``time_limit_s``), PRM grows its roadmap in a second thread, and OMPL keeps internal random
generators of its own, so OMPL results are not bit-reproducible.  ``ompl`` is imported only
when an OMPL planner is built.
"""

from __future__ import annotations

import importlib
import importlib.util
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from stereopath.planning.grid_query import prepare_grid_query
from stereopath.planning.problem import PlanProblem, PlanResult, failure, success
from stereopath.planning.raster import polyline_free, segment_free

OMPL_PLANNERS: dict[str, str] = {
    "ompl_prm": "PRM",
    "ompl_prmstar": "PRMstar",
    "ompl_rrt": "RRT",
    "ompl_rrtstar": "RRTstar",
    "ompl_rrtconnect": "RRTConnect",
    "ompl_informed_rrtstar": "InformedRRTstar",
}
_OPTIMIZING = {"PRMstar", "RRTstar", "InformedRRTstar"}


def ompl_available() -> bool:
    """True when the optional ``ompl`` package can be imported (checked without importing it)."""
    return importlib.util.find_spec("ompl") is not None


def _import_ompl() -> tuple[Any, Any, Any]:
    try:
        ob = importlib.import_module("ompl.base")
        og = importlib.import_module("ompl.geometric")
        ou = importlib.import_module("ompl.util")
    except ImportError as exc:
        raise ImportError(
            "OMPL planners need the optional extra 'ompl' (pip install ompl, or pip install stereopath[ompl])"
        ) from exc
    return ob, og, ou


@dataclass
class OMPLPlanner:
    """One OMPL geometric planner behind the common interface."""

    planner: str = "PRM"
    rng: np.random.Generator | None = None
    seed: int | None = None
    time_limit_s: float = 1.0
    simplify: bool = False
    quiet: bool = True
    name: str = "ompl_prm"
    _rng: np.random.Generator = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if self.planner not in OMPL_PLANNERS.values():
            raise ValueError(f"planner must be one of {sorted(OMPL_PLANNERS.values())}, got {self.planner!r}")
        if not (isinstance(self.time_limit_s, (int, float)) and 0.0 < float(self.time_limit_s) <= 600.0):
            raise ValueError(f"time_limit_s must be in (0, 600] s, got {self.time_limit_s!r}")
        if self.rng is not None and not isinstance(self.rng, np.random.Generator):
            raise ValueError(f"rng must be a numpy.random.Generator, got {type(self.rng).__name__}")
        if self.rng is None and self.seed is None:
            raise ValueError(f"{self.name} needs its randomness passed in: give rng=np.random.Generator or seed=int")
        if self.rng is not None and self.seed is not None:
            raise ValueError(f"give either rng or seed to {self.name}, not both")
        self._rng = self.rng if self.rng is not None else np.random.default_rng(int(self.seed))
        _import_ompl()  # fail here, clearly, when the extra is missing

    def plan(self, problem: PlanProblem) -> PlanResult:
        t0 = time.perf_counter()
        ob, og, ou = _import_ompl()
        query = prepare_grid_query(problem, self.name, 0.0)
        if isinstance(query, PlanResult):
            return failure(self.name, query.reason, time.perf_counter() - t0)
        if self.quiet:
            ou.setLogLevel(ou.LOG_NONE)
        grid, blocked = query.grid, query.blocked
        rows, cols = blocked.shape
        x_min, x_max, y_min, y_max = grid.extent_m
        x0, y0 = grid.origin_m
        h = grid.cell_size_m
        rng = self._rng
        counters = {"state_checks": 0, "motion_checks": 0, "samples": 0}

        def free_xy(x: float, y: float) -> bool:
            c = int(np.floor((x - x0) / h + 0.5))
            r = int(np.floor((y - y0) / h + 0.5))
            return 0 <= r < rows and 0 <= c < cols and not blocked[r, c]

        def valid(state: Any) -> bool:
            counters["state_checks"] += 1
            return free_xy(state[0], state[1])

        class GridMotionValidator(ob.MotionValidator):
            def checkMotion(self, s1: Any, s2: Any, *_: Any) -> bool:  # noqa: N802 (OMPL's name)
                counters["motion_checks"] += 1
                return bool(segment_free(blocked, (s1[1] - y0) / h, (s1[0] - x0) / h,
                                         (s2[1] - y0) / h, (s2[0] - x0) / h))

        class UniformSampler(ob.ValidStateSampler):
            def sample(self, state: Any) -> bool:
                for _ in range(1000):
                    x, y = rng.uniform(x_min, x_max), rng.uniform(y_min, y_max)
                    if free_xy(x, y):
                        state[0], state[1] = x, y
                        counters["samples"] += 1
                        return True
                return False

            def sampleNear(self, state: Any, near: Any, distance: float) -> bool:  # noqa: N802
                return self.sample(state)

        space = ob.RealVectorStateSpace(2)
        bounds = ob.RealVectorBounds(2)
        bounds.setLow(0, x_min)
        bounds.setHigh(0, x_max)
        bounds.setLow(1, y_min)
        bounds.setHigh(1, y_max)
        space.setBounds(bounds)
        si = ob.SpaceInformation(space)
        si.setStateValidityChecker(valid)
        validator = GridMotionValidator(si)
        si.setMotionValidator(validator)
        si.setValidStateSamplerAllocator(lambda s: UniformSampler(s))
        si.setup()
        ss = og.SimpleSetup(si)
        start = space.allocState()
        start[0], start[1] = problem.start_xy_m
        goal = space.allocState()
        goal[0], goal[1] = problem.goal_xy_m
        ss.setStartAndGoalStates(start, goal)
        if self.planner in _OPTIMIZING:
            ss.setOptimizationObjective(ob.PathLengthOptimizationObjective(si))
        planner = getattr(og, self.planner)(si)
        ss.setPlanner(planner)
        status = ss.solve(float(self.time_limit_s))
        stats = {k: float(v) for k, v in counters.items()}
        if not ss.haveExactSolutionPath():
            return failure(self.name, f"no path: OMPL {self.planner} found no exact solution in "
                           f"{self.time_limit_s:g} s ({status})", time.perf_counter() - t0, stats)
        if self.simplify:
            ss.simplifySolution()
        path = ss.getSolutionPath()
        wp = np.array([[path.getState(i)[0], path.getState(i)[1]] for i in range(path.getStateCount())])
        if not polyline_free(blocked, grid.world_to_cell_float(wp)):
            return failure(self.name, f"OMPL {self.planner} returned a path that fails the grid check",
                           time.perf_counter() - t0, stats)
        return success(self.name, wp, time.perf_counter() - t0, stats)
