"""Data types shared by every planner: the map, the scene features, the problem and the result.

Grid conventions (docs/CONVENTIONS.md): a grid is indexed ``[row, col]``; ``col`` grows with
world x and ``row`` grows with world y; ``origin_m = (x0, y0)`` is the world position of the
*centre* of cell ``[0, 0]``, and cell ``[i, j]`` covers the closed square

    x in [x0 + (j - 1/2) h, x0 + (j + 1/2) h],   y in [y0 + (i - 1/2) h, y0 + (i + 1/2) h]

with ``h = cell_size_m``.  World (x, y) -> col = round((x - x0) / h), row = round((y - y0) / h),
where round is ``floor(v + 1/2)`` (halves go up).

Malformed input raises ``ValueError`` naming the field and its allowed range.  Failures that
belong to planning itself (no path, start inside an obstacle, start equal to goal) are not
exceptions: a planner returns ``PlanResult(success=False, reason=...)`` with an empty path.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal, Protocol, runtime_checkable

import numpy as np

MapKind = Literal["depth-aware", "depth-blind"]
MAP_KINDS: tuple[str, ...] = ("depth-aware", "depth-blind")


def _finite_pair(value: object, name: str) -> tuple[float, float]:
    """Return ``value`` as a tuple of two finite floats, or raise ValueError naming ``name``."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be two finite numbers (x, y) in metres, got {value!r}") from exc
    if arr.shape != (2,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be two finite numbers (x, y) in metres, got {value!r}")
    return float(arr[0]), float(arr[1])


@dataclass(frozen=True)
class GridMap:
    """A boolean occupancy grid in world metres (True = occupied / not traversable)."""

    occupied: np.ndarray
    cell_size_m: float
    origin_m: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        occ = self.occupied
        if not isinstance(occ, np.ndarray):
            raise ValueError(f"occupied must be a numpy bool array [rows, cols], got {type(occ).__name__}")
        if occ.dtype != np.bool_:
            raise ValueError(f"occupied must have dtype bool, got {occ.dtype}")
        if occ.ndim != 2:
            raise ValueError(f"occupied must be 2-D [rows, cols], got shape {occ.shape}")
        if occ.shape[0] < 1 or occ.shape[1] < 1:
            raise ValueError(f"occupied must have at least 1 row and 1 column, got shape {occ.shape}")
        h = self.cell_size_m
        if isinstance(h, bool) or not isinstance(h, (int, float, np.floating, np.integer)):
            raise ValueError(f"cell_size_m must be a number > 0, got {h!r}")
        if not math.isfinite(float(h)) or float(h) <= 0.0:
            raise ValueError(f"cell_size_m must be finite and > 0, got {h!r}")
        object.__setattr__(self, "cell_size_m", float(h))
        object.__setattr__(self, "origin_m", _finite_pair(self.origin_m, "origin_m"))
        # A private read-only copy: a frozen map must not change under a planner's feet.
        frozen = np.array(occ, dtype=np.bool_, copy=True, order="C")
        frozen.setflags(write=False)
        object.__setattr__(self, "occupied", frozen)

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, cols)."""
        return int(self.occupied.shape[0]), int(self.occupied.shape[1])

    @property
    def extent_m(self) -> tuple[float, float, float, float]:
        """World bounds of the covered area: (x_min, x_max, y_min, y_max), cell edges included."""
        rows, cols = self.shape
        x0, y0 = self.origin_m
        h = self.cell_size_m
        return (x0 - 0.5 * h, x0 + (cols - 0.5) * h, y0 - 0.5 * h, y0 + (rows - 0.5) * h)

    def world_to_cell_float(self, xy_m: np.ndarray) -> np.ndarray:
        """Continuous (row, col) cell coordinates of world points, shape (..., 2) -> (..., 2)."""
        xy = np.asarray(xy_m, dtype=np.float64)
        x0, y0 = self.origin_m
        rc = np.empty_like(xy)
        rc[..., 0] = (xy[..., 1] - y0) / self.cell_size_m
        rc[..., 1] = (xy[..., 0] - x0) / self.cell_size_m
        return rc

    def world_to_cell(self, xy_m: np.ndarray | tuple[float, float]) -> np.ndarray:
        """Integer (row, col) of the cells containing world points; may lie outside the grid."""
        return np.floor(self.world_to_cell_float(np.asarray(xy_m, dtype=np.float64)) + 0.5).astype(np.int64)

    def cell_to_world(self, rc: np.ndarray | tuple[int, int]) -> np.ndarray:
        """World (x, y) of cell centres; ``rc`` has shape (..., 2) as (row, col)."""
        arr = np.asarray(rc, dtype=np.float64)
        x0, y0 = self.origin_m
        xy = np.empty_like(arr)
        xy[..., 0] = x0 + arr[..., 1] * self.cell_size_m
        xy[..., 1] = y0 + arr[..., 0] * self.cell_size_m
        return xy

    def contains_cell(self, rc: np.ndarray | tuple[int, int]) -> bool:
        """True when the integer cell (row, col) lies on the grid."""
        r, c = int(rc[0]), int(rc[1])
        rows, cols = self.shape
        return 0 <= r < rows and 0 <= c < cols


@dataclass(frozen=True)
class Features:
    """Scene features from perception, in world metres.

    ``corners_m`` (N, 2): candidate way-points (the corners that survived the paper's
    elimination).  ``corner_source`` (N,) optional tag per corner, e.g. "image" / "disparity".
    ``segments_m`` (M, 2, 2): obstacle edge segments, ``segments_m[k] = [[xa, ya], [xb, yb]]``.
    """

    corners_m: np.ndarray
    segments_m: np.ndarray
    corner_source: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        corners = np.asarray(self.corners_m, dtype=np.float64)
        if corners.size == 0:
            corners = corners.reshape(0, 2)
        if corners.ndim != 2 or corners.shape[1] != 2:
            raise ValueError(f"corners_m must have shape (N, 2), got {corners.shape}")
        if not np.all(np.isfinite(corners)):
            raise ValueError("corners_m must be finite (no NaN or inf)")
        segments = np.asarray(self.segments_m, dtype=np.float64)
        if segments.size == 0:
            segments = segments.reshape(0, 2, 2)
        if segments.ndim != 3 or segments.shape[1:] != (2, 2):
            raise ValueError(f"segments_m must have shape (M, 2, 2), got {segments.shape}")
        if not np.all(np.isfinite(segments)):
            raise ValueError("segments_m must be finite (no NaN or inf)")
        if self.corner_source is not None:
            tags = tuple(str(t) for t in self.corner_source)
            if len(tags) != corners.shape[0]:
                raise ValueError(
                    f"corner_source must have one tag per corner ({corners.shape[0]}), got {len(tags)}"
                )
            object.__setattr__(self, "corner_source", tags)
        corners.setflags(write=False)
        segments.setflags(write=False)
        object.__setattr__(self, "corners_m", corners)
        object.__setattr__(self, "segments_m", segments)


#: traversal cost per metre on the traversability limit, above flat ground's 1 (see :class:`TerrainMaps`)
TRAVERSAL_COST_WEIGHT = 4.0


def _float_grid(value: object, name: str, shape: tuple[int, int] | None) -> np.ndarray:
    if not isinstance(value, np.ndarray) or value.ndim != 2 or value.shape[0] < 1 or value.shape[1] < 1:
        shape_text = getattr(value, "shape", type(value).__name__)
        raise ValueError(f"{name} must be a 2-D numpy float array [rows, cols], got {shape_text}")
    if not np.issubdtype(value.dtype, np.floating):
        raise ValueError(f"{name} must have a float dtype, got {value.dtype}")
    if shape is not None and value.shape != shape:
        raise ValueError(f"{name} must have the shape of height_m {shape}, got {value.shape}")
    frozen = np.array(value, dtype=np.float32, copy=True, order="C")
    frozen.setflags(write=False)
    return frozen


@dataclass(frozen=True)
class TerrainMaps:
    """Perceived terrain on the planning grid (same cells as the problem's GridMaps), for planners
    that plan by cost rather than on the boolean grids.

    ``height_m``: height above the perceived ground plane [m] (float32, NaN = unknown; world Z
    when perception's traversability stage did not run, see :meth:`from_scene`).
    ``slope_deg``: terrain slope [deg] (float32, NaN = unknown).
    ``cost``: traversal cost per metre of travel relative to flat ground (float32, no NaN):
    ``1 + TRAVERSAL_COST_WEIGHT * (1 - score)`` on traversable cells, where ``score`` in [0, 1] is
    perception's traversability margin (1 = flat and smooth, 0 = at the slope / step / roughness
    limit), so it grows from 1 to 5; ``inf`` on the cells of the obstacle grid (``scene.obstacles``,
    the depth-aware map); unknown cells that perception did not make obstacles cost 5.
    A path's cost is the sum over its steps of length [m] x the cost of the cells it crosses.
    ``cell_size_m`` / ``origin_m``: as :class:`GridMap` (``origin_m`` = centre of cell [0, 0]).

    Built from perception's SceneModel only (:meth:`from_scene`), never from the env's truth.
    """

    height_m: np.ndarray
    slope_deg: np.ndarray
    cost: np.ndarray
    cell_size_m: float
    origin_m: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        height = _float_grid(self.height_m, "height_m", None)
        object.__setattr__(self, "height_m", height)
        object.__setattr__(self, "slope_deg", _float_grid(self.slope_deg, "slope_deg", height.shape))
        cost = _float_grid(self.cost, "cost", height.shape)
        if np.isnan(cost).any() or (cost < 1.0).any():
            raise ValueError("cost must be >= 1 everywhere (inf = not traversable), with no NaN")
        object.__setattr__(self, "cost", cost)
        h = self.cell_size_m
        if isinstance(h, bool) or not isinstance(h, (int, float, np.floating, np.integer)) \
                or not math.isfinite(float(h)) or float(h) <= 0.0:
            raise ValueError(f"cell_size_m must be finite and > 0, got {h!r}")
        object.__setattr__(self, "cell_size_m", float(h))
        object.__setattr__(self, "origin_m", _finite_pair(self.origin_m, "origin_m"))

    @property
    def shape(self) -> tuple[int, int]:
        """(rows, cols)."""
        return int(self.height_m.shape[0]), int(self.height_m.shape[1])

    @classmethod
    def from_scene(cls, scene: object) -> TerrainMaps:
        """The terrain maps of a perception result (``stereopath.perception.SceneModel``).

        Height: the traversability stage's height above the ground plane where it ran, else the
        raw height map. Slope: its slope map (NaN where it did not run). Cost: from its score; the
        obstacle grid (``scene.obstacles``) is ``inf`` in any case.
        """
        grid = scene.grid  # type: ignore[attr-defined]
        obstacles = np.asarray(scene.obstacles, dtype=bool)  # type: ignore[attr-defined]
        trav = getattr(scene, "traversability", None)
        if trav is not None:
            height = np.asarray(trav.relative_height_m, dtype=np.float32)
            slope = np.asarray(trav.slope_deg, dtype=np.float32)
            score = np.clip(np.nan_to_num(np.asarray(trav.score, dtype=np.float32), nan=0.0), 0.0, 1.0)
            cost = 1.0 + TRAVERSAL_COST_WEIGHT * (1.0 - score)  # NaN score (unknown) -> 0 -> the top cost
        else:
            height = np.asarray(scene.height_m, dtype=np.float32)  # type: ignore[attr-defined]
            slope = np.full(obstacles.shape, np.nan, np.float32)
            cost = np.ones(obstacles.shape, np.float32)
        cost = np.where(obstacles, np.float32(np.inf), cost).astype(np.float32)
        return cls(height_m=height, slope_deg=slope, cost=cost, cell_size_m=grid.cell_size_m,
                   origin_m=grid.origin_m)


@dataclass(frozen=True)
class PlanProblem:
    """One planning query.  ``map_kind`` selects which map grid planners use.

    "depth-aware" -> ``stereo_map`` (the stereo traversability grid), "depth-blind" ->
    ``image_map`` (the paper's single-image occupancy grid).  ``outside_is_obstacle``: the area
    beyond the grid counts as occupied when obstacles are inflated, so the footprint stays on
    the mapped area.

    ``vehicle_map`` (optional, depth-aware only): a configuration-space grid on the stereo map's
    cells, True where the UGV's CENTRE cannot be at some heading (perception's vehicle rule on the
    perceived heights, ``SceneModel.vehicle_obstacles``). Its cells already include the body, so
    they are not inflated again: :meth:`blocked_cells` is the selected map inflated by the
    footprint, OR this grid. The depth-blind map has no heights, so it never gets one.
    """

    stereo_map: GridMap | None
    image_map: GridMap | None
    start_xy_m: tuple[float, float]
    goal_xy_m: tuple[float, float]
    footprint_radius_m: float
    start_yaw_rad: float = 0.0
    features: Features | None = None
    map_kind: MapKind = "depth-aware"
    outside_is_obstacle: bool = True
    terrain: TerrainMaps | None = None
    vehicle_map: GridMap | None = None

    def __post_init__(self) -> None:
        if self.vehicle_map is not None:
            v, st = self.vehicle_map, self.stereo_map
            if not isinstance(v, GridMap):
                raise ValueError(f"vehicle_map must be a GridMap or None, got {type(v).__name__}")
            if st is None or v.shape != st.shape or v.cell_size_m != st.cell_size_m or v.origin_m != st.origin_m:
                other = "no stereo_map" if st is None else f"{st.shape} at {st.cell_size_m} m from {st.origin_m}"
                raise ValueError("vehicle_map must lie on stereo_map's cells (same shape, cell_size_m and origin_m), "
                                 f"got {v.shape} at {v.cell_size_m} m from {v.origin_m} against {other}")
        if self.terrain is not None and not isinstance(self.terrain, TerrainMaps):
            raise ValueError(f"terrain must be a TerrainMaps or None, got {type(self.terrain).__name__}")
        for name in ("stereo_map", "image_map"):
            value = getattr(self, name)
            if value is not None and not isinstance(value, GridMap):
                raise ValueError(f"{name} must be a GridMap or None, got {type(value).__name__}")
        if self.features is not None and not isinstance(self.features, Features):
            raise ValueError(f"features must be a Features or None, got {type(self.features).__name__}")
        if self.map_kind not in MAP_KINDS:
            raise ValueError(f"map_kind must be one of {MAP_KINDS}, got {self.map_kind!r}")
        object.__setattr__(self, "start_xy_m", _finite_pair(self.start_xy_m, "start_xy_m"))
        object.__setattr__(self, "goal_xy_m", _finite_pair(self.goal_xy_m, "goal_xy_m"))
        r = self.footprint_radius_m
        if isinstance(r, bool) or not isinstance(r, (int, float, np.floating, np.integer)):
            raise ValueError(f"footprint_radius_m must be a number >= 0, got {r!r}")
        if not math.isfinite(float(r)) or float(r) < 0.0:
            raise ValueError(f"footprint_radius_m must be finite and >= 0, got {r!r}")
        object.__setattr__(self, "footprint_radius_m", float(r))
        yaw = self.start_yaw_rad
        if isinstance(yaw, bool) or not isinstance(yaw, (int, float, np.floating, np.integer)):
            raise ValueError(f"start_yaw_rad must be a finite number, got {yaw!r}")
        if not math.isfinite(float(yaw)):
            raise ValueError(f"start_yaw_rad must be finite, got {yaw!r}")
        object.__setattr__(self, "start_yaw_rad", float(yaw))

    @property
    def selected_map(self) -> GridMap | None:
        """The map chosen by ``map_kind`` (may be None when perception did not provide it)."""
        return self.stereo_map if self.map_kind == "depth-aware" else self.image_map

    def blocked_cells(self) -> np.ndarray | None:
        """Cells the footprint's centre must avoid on the selected map: its obstacles inflated by
        ``footprint_radius_m`` (``outside_is_obstacle`` as set), OR ``vehicle_map`` for the
        depth-aware map (C-space cells, not inflated again). None without a selected map."""
        from stereopath.planning.inflate import inflate_occupancy  # here: numba stays out of the CLI's start-up

        grid = self.selected_map
        if grid is None:
            return None
        blocked = inflate_occupancy(grid.occupied, self.footprint_radius_m, grid.cell_size_m, self.outside_is_obstacle)
        if self.map_kind == "depth-aware" and self.vehicle_map is not None:
            blocked = blocked | self.vehicle_map.occupied
        return blocked

    @property
    def selected_map_field(self) -> str:
        """Name of the field that ``map_kind`` selects, for failure messages."""
        return "stereo_map" if self.map_kind == "depth-aware" else "image_map"


@dataclass(frozen=True)
class PlanResult:
    """What every planner returns.

    ``waypoints_m`` (K, 2) world metres, first = start, last = goal; empty (0, 2) on failure.
    ``cost_m`` = polyline length (inf on failure).  ``compute_s`` = wall time of ``plan``.
    ``stats``: planner counters (expansions, samples, graph_nodes, graph_edges, ...).
    """

    waypoints_m: np.ndarray
    success: bool
    reason: str
    cost_m: float
    compute_s: float
    planner: str = ""
    stats: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        wp = np.asarray(self.waypoints_m, dtype=np.float64).reshape(-1, 2)
        wp.setflags(write=False)
        object.__setattr__(self, "waypoints_m", wp)
        if self.success and wp.shape[0] < 2:
            raise ValueError("a successful PlanResult needs at least 2 waypoints")
        if not self.success and wp.shape[0] != 0:
            raise ValueError("a failed PlanResult must carry no waypoints")


@runtime_checkable
class Planner(Protocol):
    """The planner protocol: anything with a ``name`` and ``plan(problem) -> PlanResult``.

    - Construction: the class (or factory) is called with keyword options only
      (``make_planner(spec, **options)``); the agent adds ``seed=<episode seed>`` when the
      constructor has a ``seed`` parameter and no ``seed`` / ``rng`` option is given, so a sampling
      planner draws from ``np.random.default_rng(seed)`` and nothing else (no hidden RNGs).
    - ``name`` (str): the label of its results (``PlanResult.planner``).
    - ``plan(problem)``: reads the problem only (its arrays are read-only); returns
      ``PlanResult`` with world-metre waypoints from start to goal. No path is a result
      (``success=False`` with a reason, see :func:`failure`), not an exception; an exception is
      an error row in a benchmark. The map to plan on is ``problem.selected_map`` (boolean,
      not inflated: keep ``problem.footprint_radius_m`` of clearance, e.g. with
      ``stereopath.planning.inflate_occupancy``) and, on the depth-aware map, ``problem.vehicle_map``
      (C-space cells, avoided as they are); ``problem.blocked_cells()`` is both in one grid, what the
      built-in grid planners search. Cost-aware planners use ``problem.terrain``.
    - Found by spec: a built-in name, an entry point in group ``stereopath.planners``, or
      ``"module:Class"`` (:mod:`stereopath.planning.registry`).

    Everything a planner sees comes from perception (pixels + calibration), never the env's truth.
    """

    name: str

    def plan(self, problem: PlanProblem) -> PlanResult: ...


def polyline_length_m(waypoints_m: np.ndarray) -> float:
    """Sum of the segment lengths of a (K, 2) polyline."""
    wp = np.asarray(waypoints_m, dtype=np.float64)
    if wp.shape[0] < 2:
        return 0.0
    return float(np.sum(np.hypot(np.diff(wp[:, 0]), np.diff(wp[:, 1]))))


def failure(planner: str, reason: str, compute_s: float, stats: dict[str, float] | None = None) -> PlanResult:
    """A failed result: no waypoints, infinite cost, the reason spelled out."""
    return PlanResult(
        waypoints_m=np.zeros((0, 2)),
        success=False,
        reason=reason,
        cost_m=math.inf,
        compute_s=compute_s,
        planner=planner,
        stats=dict(stats or {}),
    )


def success(planner: str, waypoints_m: np.ndarray, compute_s: float, stats: dict[str, float]) -> PlanResult:
    """A successful result; the cost is the polyline length of the waypoints."""
    wp = np.asarray(waypoints_m, dtype=np.float64)
    return PlanResult(
        waypoints_m=wp,
        success=True,
        reason="ok",
        cost_m=polyline_length_m(wp),
        compute_s=compute_s,
        planner=planner,
        stats=dict(stats),
    )
