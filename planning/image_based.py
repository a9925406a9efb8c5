"""The paper's image-based planner: shortest path over a visibility graph of corner way-points.

Reference: S. A. Iz, M. Unel, "An image-based path planning algorithm using a UAV equipped with
stereo vision", Section II.A (corners that survived the elimination are the candidate
way-points; g) the line-intersection test between trajectory lines and obstacle edge lines).

Graph.  Nodes are the start, the goal and the candidate corners.  Two nodes are joined iff the
straight segment between them intersects no obstacle edge segment (the lambda test of
``stereopath.planning.visibility``) and keeps at least the UGV's footprint radius from every edge segment
(segments fattened into capsules: the UGV fits between objects).  The edge cost is its length.

Search.  A* over that graph with the straight-line distance to the goal as heuristic (admissible
and consistent, so the result is the shortest path of the graph).  The edges of a node are
tested when the node is expanded, and only towards neighbours whose cost would improve; this
finds the same shortest path as building the whole graph first, while testing far fewer pairs.
The search and the per-pair lambda test run compiled (``stereopath.planning.visibility_search``); the
numpy-vectorised lambda test of ``stereopath.planning.visibility`` (all pairs x all segments) is the
reference the tests check the compiled search against.

Corners are lifted off the obstacles first (``stereopath.planning.visibility.lift_corners``, run compiled
by ``stereopath.planning.corner_lift``): perception's corners lie on obstacle outlines, and a way-point must
keep the footprint radius from the edges.

Configurations.
- ``paper_faithful=True`` (registry name "image_based_paper"): exactly the above, on the
  features only.  The selected map is used for nothing but rejecting a start or goal that lies
  inside an inflated obstacle; the path may cross obstacles that perception saw no edges of.
- default ("image_based"): additionally (1) every graph edge must be free on the inflated
  selected map (``stereopath.planning.raster.segment_free``), so a returned path never crosses the inflated
  map; (2) corner candidates read off the inflated map (``stereopath.planning.grid_corners``) are added to
  perception's corners, so paths are still found when features are sparse or absent;
  candidates inside inflated obstacles are dropped; and (3) an edge segment counts as an obstacle
  edge only where the selected map corroborates it: at least half of its points must lie within
  ``corroboration_m`` of an occupied cell (Hough segments on ground texture, with no obstacle
  under them, would otherwise wall off free ground); and (4) the ends of those edge segments give
  candidates too (``stereopath.planning.visibility.segment_end_candidates``, lifted like the corners): a
  fattened edge segment is an obstacle of the visibility test, and where it reaches beyond what
  the map shows, neither perception's corners nor the map's give a way around its ends (seen:
  start and goal left unconnected on paper scenes 1 and 3).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import cv2
import numpy as np

from stereopath.planning.corner_lift import lift_corners_compiled
from stereopath.planning.grid_corners import contour_corner_candidates
from stereopath.planning.grid_query import endpoint_failure
from stereopath.planning.problem import GridMap, PlanProblem, PlanResult, failure, success
from stereopath.planning.visibility import segment_end_candidates
from stereopath.planning.visibility_search import visibility_astar


def corroborated_segments(segments_m: np.ndarray, grid: GridMap, tolerance_m: float,
                          outside_is_obstacle: bool, samples: int = 9) -> np.ndarray:
    """(M,) bool: segments with at least half of ``samples`` evenly spaced points within
    ``tolerance_m`` of an occupied cell of ``grid`` (points beyond the grid count as near one when
    the outside is an obstacle)."""
    occ = grid.occupied
    dist_cells = cv2.distanceTransform((~occ).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    t = np.linspace(0.0, 1.0, samples)
    seg = np.asarray(segments_m, dtype=np.float64).reshape(-1, 2, 2)
    pts = seg[:, None, 0, :] + t[None, :, None] * (seg[:, None, 1, :] - seg[:, None, 0, :])  # (M, S, 2)
    rc = grid.world_to_cell(pts.reshape(-1, 2))
    rows, cols = occ.shape
    inside = (rc[:, 0] >= 0) & (rc[:, 0] < rows) & (rc[:, 1] >= 0) & (rc[:, 1] < cols)
    near = np.full(rc.shape[0], outside_is_obstacle)
    near[inside] = dist_cells[rc[inside, 0], rc[inside, 1]] * grid.cell_size_m <= tolerance_m
    return near.reshape(seg.shape[0], samples).mean(axis=1) >= 0.5


@dataclass(frozen=True)
class ImageBasedPlanner:
    """Visibility-graph planner over perception's corners and edge segments."""

    paper_faithful: bool = False
    grid_clearance_check: bool | None = None  # None -> (not paper_faithful)
    grid_corners: bool | None = None  # None -> (not paper_faithful)
    lift: bool = True
    lift_margin_m: float = 0.02  # lifted corners keep footprint_radius_m + this from edge segments
    max_grid_corners: int = 400
    corroborate_segments: bool | None = None  # None -> (not paper_faithful)
    corroboration_m: float = 0.15  # a corroborated segment point lies this close to an occupied cell
    segment_end_corners: bool | None = None  # None -> (not paper_faithful)
    name: str = "image_based"

    def __post_init__(self) -> None:
        for fname in ("paper_faithful", "lift"):
            if not isinstance(getattr(self, fname), bool):
                raise ValueError(f"{fname} must be a bool, got {getattr(self, fname)!r}")
        for fname in ("grid_clearance_check", "grid_corners", "corroborate_segments", "segment_end_corners"):
            value = getattr(self, fname)
            if value is not None and not isinstance(value, bool):
                raise ValueError(f"{fname} must be a bool or None, got {value!r}")
        if not (isinstance(self.corroboration_m, (int, float)) and 0.0 <= float(self.corroboration_m) <= 2.0):
            raise ValueError(f"corroboration_m must be in [0, 2] m, got {self.corroboration_m!r}")
        if not (isinstance(self.lift_margin_m, (int, float)) and 0.0 <= float(self.lift_margin_m) <= 1.0):
            raise ValueError(f"lift_margin_m must be in [0, 1] m, got {self.lift_margin_m!r}")
        if isinstance(self.max_grid_corners, bool) or not isinstance(self.max_grid_corners, int) or not (
            0 <= self.max_grid_corners <= 5000
        ):
            raise ValueError(f"max_grid_corners must be an int in [0, 5000], got {self.max_grid_corners!r}")

    @property
    def uses_grid_check(self) -> bool:
        return (not self.paper_faithful) if self.grid_clearance_check is None else self.grid_clearance_check

    @property
    def uses_grid_corners(self) -> bool:
        return (not self.paper_faithful) if self.grid_corners is None else self.grid_corners

    @property
    def uses_corroboration(self) -> bool:
        return (not self.paper_faithful) if self.corroborate_segments is None else self.corroborate_segments

    @property
    def uses_segment_end_corners(self) -> bool:
        return (not self.paper_faithful) if self.segment_end_corners is None else self.segment_end_corners

    def plan(self, problem: PlanProblem) -> PlanResult:
        t0 = time.perf_counter()
        grid = problem.selected_map
        feats = problem.features
        radius = problem.footprint_radius_m
        if feats is None and (grid is None or not self.uses_grid_corners):
            return failure(self.name, "no candidate way-points: problem.features is None"
                           + ("" if grid is not None else f" and problem.{problem.selected_map_field} is None"),
                           time.perf_counter() - t0)
        if (self.uses_grid_check or self.uses_grid_corners) and grid is None:
            return failure(self.name, f"no map for map_kind={problem.map_kind!r}: problem."
                           f"{problem.selected_map_field} is None (use image_based_paper for features only)",
                           time.perf_counter() - t0)
        blocked = None
        if grid is not None:
            blocked = problem.blocked_cells()
            why = endpoint_failure(problem, grid, blocked)
            if why is not None:
                return failure(self.name, why, time.perf_counter() - t0)
        start = np.asarray(problem.start_xy_m, dtype=np.float64)
        goal = np.asarray(problem.goal_xy_m, dtype=np.float64)
        if grid is None and math.hypot(*(goal - start)) < 1e-9:
            return failure(self.name, "start equals goal: nothing to plan", time.perf_counter() - t0)
        segments = feats.segments_m if feats is not None else np.zeros((0, 2, 2))
        stats: dict[str, float] = {"segments": float(segments.shape[0])}
        if self.uses_corroboration and grid is not None and segments.shape[0]:
            keep = corroborated_segments(segments, grid, float(self.corroboration_m), problem.outside_is_obstacle)
            segments = segments[keep]
            stats["segments_corroborated"] = float(segments.shape[0])

        # --- candidate way-points
        parts = []
        if feats is not None and feats.corners_m.shape[0]:
            corners = feats.corners_m
            if self.lift:
                corners, ok = lift_corners_compiled(corners, segments, radius + float(self.lift_margin_m))
                corners = corners[ok]
            parts.append(corners)
            stats["feature_corners"] = float(feats.corners_m.shape[0])
        if self.uses_segment_end_corners and segments.shape[0]:
            clearance = radius + float(self.lift_margin_m)
            ends, ok = lift_corners_compiled(segment_end_candidates(segments, clearance), segments, clearance)
            parts.append(ends[ok])
            stats["segment_end_corners"] = float(ok.sum())
        if self.uses_grid_corners and grid is not None and blocked is not None:
            gc = contour_corner_candidates(blocked, grid, max_corners=self.max_grid_corners)
            parts.append(gc)
            stats["grid_corners"] = float(gc.shape[0])
        cand = np.concatenate(parts, axis=0) if parts else np.zeros((0, 2))
        if grid is not None and blocked is not None and cand.shape[0]:
            rc = grid.world_to_cell(cand)
            rows, cols = blocked.shape
            inside = (rc[:, 0] >= 0) & (rc[:, 0] < rows) & (rc[:, 1] >= 0) & (rc[:, 1] < cols)
            free = np.zeros(cand.shape[0], dtype=bool)
            free[inside] = ~blocked[rc[inside, 0], rc[inside, 1]]
            if self.uses_grid_check:
                cand = cand[free]
            else:
                cand = cand[inside]
        if cand.shape[0]:
            cand = np.unique(cand, axis=0)  # sorted: a deterministic node order
        nodes = np.concatenate([start[None, :], goal[None, :], cand], axis=0)
        path, search_stats = self._search(nodes, segments, radius, grid, blocked)
        stats.update(search_stats)
        stats["graph_nodes"] = float(nodes.shape[0])
        if path is None:
            return failure(self.name, "no path: start and goal are not connected in the visibility graph",
                           time.perf_counter() - t0, stats)
        return success(self.name, nodes[path], time.perf_counter() - t0, stats)

    def _search(self, nodes, segments, radius, grid, blocked):
        """A* from node 0 to node 1 (compiled, ``stereopath.planning.visibility_search``).

        Returns (path | None, stats).
        """
        use_grid = bool(self.uses_grid_check and grid is not None and blocked is not None)
        grid_arr = blocked if use_grid else np.zeros((1, 1), dtype=bool)
        x0, y0 = grid.origin_m if grid is not None else (0.0, 0.0)
        cell = grid.cell_size_m if grid is not None else 1.0
        seg = np.ascontiguousarray(segments, dtype=np.float64).reshape(-1, 2, 2)
        path, _, expansions, tested, valid = visibility_astar(
            np.ascontiguousarray(nodes, dtype=np.float64), seg, float(radius), grid_arr, use_grid,
            float(x0), float(y0), float(cell))
        stats = {"expansions": float(expansions), "edges_checked": float(tested), "graph_edges": float(valid)}
        if path.shape[0] == 0:
            return None, stats
        return path, stats
