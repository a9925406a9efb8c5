"""Episode scoring against the ground truth (the env's side only).

Each control step the UGV's true centre and heading are looked up in the heading-aware truth
(``envs/truth.py``: per cell and per heading, 16 of them, whether the UGV centred there heading that
way would touch, tip, stall or climb beyond its limits): a *pit* or *hill* collision is counted once per
distinct entry (the step the centre comes to a cell that fails at the UGV's nearest truth heading, after
a step where it did not; named by the cell's hill/pit side), a *box* collision once per distinct contact
(PyBullet contact points between the UGV and one box, rising edge).

*Physical events* (``physical_events``: stall, tip, wheel loss, body contact, measured in PyBullet
every physics step by :class:`~stereopath.envs.physical_events.PhysicalEventDetector`, entries counted
as for collisions) reach the score through :meth:`Scorer.record_physical_events`.

``reached_goal`` says the UGV entered the goal disc; ``success`` is stricter, as in BARN, where a
collision is a failure: the goal reached with no pit, hill or box collision and no physical event on
the way. A collision or an event does not end the episode (its count is measured), it only makes
success impossible.

``barn_score`` follows the BARN challenge metric (Perille et al., "Benchmarking Metric Ground
Navigation", SSRR 2020): success * T_opt / clip(T, 2 T_opt, 8 T_opt), with T_opt the optimal route
length on the truth divided by the UGV's maximum speed (0 for a run that reached the goal after a
collision or a physical event). The optimal length is the shorter of the heading-aware and the
conservative routes (``envs.route``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from stereopath.envs.physical_events import EVENT_KINDS, no_events
from stereopath.envs.route import heading_route_length_m
from stereopath.envs.terrain import BOX, GROUND, PIT, Terrain, box_clearance
from stereopath.planning.astar import astar_grid_kernel
from stereopath.planning.theta_star import theta_star_kernel
from stereopath.vehicle import UGV


def footprint_points_body(length_m: float = UGV.footprint_length_m, width_m: float = UGV.footprint_width_m,
                          n: int = 5) -> np.ndarray:
    """(n*n, 2) points covering the UGV's rectangle in its body frame [m]."""
    xs = np.linspace(-length_m / 2, length_m / 2, n)
    ys = np.linspace(-width_m / 2, width_m / 2, n)
    gx, gy = np.meshgrid(xs, ys)
    return np.stack([gx.ravel(), gy.ravel()], axis=1)


def geodesic_length_m(free: np.ndarray, cell_size_m: float, start_rc: tuple[int, int],
                      goal_rc: tuple[int, int]) -> float:
    """Shortest route length [m] through ``free`` cells; inf if there is none.

    Evaluation only (the optimal-length reference of the score), on the truth's free space, which
    already accounts for the footprint. The route is the shorter of the planning package's optimal
    8-connected A* and its any-angle Theta* (Nash et al. 2007), so it is not inflated by the
    8-connected grid's up-to-8% detours.
    """
    rows, cols = free.shape
    for r, c in (start_rc, goal_rc):
        if not (0 <= r < rows and 0 <= c < cols and free[r, c]):
            return math.inf
    blocked = ~free
    args = (int(start_rc[0]), int(start_rc[1]), int(goal_rc[0]), int(goal_rc[1]), False)
    path, cost_grid, _ = astar_grid_kernel(blocked, *args)
    if len(path) == 0:
        return math.inf
    path_any, cost_any, _, _ = theta_star_kernel(blocked, *args)
    best = min(float(cost_grid), float(cost_any)) if len(path_any) else float(cost_grid)
    return best * cell_size_m


@dataclass
class Score:
    success: bool = False  # goal reached with no collision and no physical event (BARN's success)
    reached_goal: bool = False  # goal reached, collisions or not
    time_s: float = 0.0
    path_length_m: float = 0.0
    collisions: dict[str, int] = field(default_factory=lambda: {"pit": 0, "hill": 0, "box": 0})
    optimal_length_m: float = math.nan
    barn_score: float = 0.0
    termination: str | None = None
    #: entries per physical event kind (EVENT_KINDS: stall, tip, wheel_loss, body_contact)
    physical_events: dict[str, int] = field(default_factory=no_events)

    def as_dict(self) -> dict:
        return {
            "success": bool(self.success), "reached_goal": bool(self.reached_goal), "time_s": float(self.time_s),
            "path_length_m": float(self.path_length_m), "collisions": dict(self.collisions),
            "optimal_length_m": float(self.optimal_length_m), "barn_score": float(self.barn_score),
            "termination": self.termination, "physical_events": dict(self.physical_events),
        }


def pit_rim_heights(kind: np.ndarray, heights_m: np.ndarray) -> np.ndarray:
    """Per cell of each 8-connected PIT region, the median height of the GROUND cells within two
    cells of it (NaN elsewhere; a region with no ground beside it takes its own highest cell)."""
    out = np.full(kind.shape, np.nan)
    pit = (kind == PIT).astype(np.uint8)
    n, lab = cv2.connectedComponents(pit, connectivity=8)
    ground = kind == GROUND
    ring = np.ones((5, 5), np.uint8)
    for k in range(1, n):
        region = lab == k
        near = cv2.dilate(region.astype(np.uint8), ring).astype(bool) & ground
        out[region] = float(np.median(heights_m[near])) if near.any() else float(heights_m[region].max())
    return out


class Scorer:
    """Accumulates the score of one episode from the true UGV pose and box contacts."""

    def __init__(self, terrain: Terrain, max_speed_mps: float, footprint_radius_m: float) -> None:
        self.terrain = terrain
        self.max_speed_mps = max_speed_mps
        self.points_body = footprint_points_body()
        rc = terrain.world_to_cell(np.array([terrain.start_xy_m, terrain.goal_xy_m]))
        free = terrain.free_for_ugv
        assert free is not None
        # the episode ends on entering the goal disc: the shortest route to its centre minus its radius
        to_centre = geodesic_length_m(free, terrain.cell_size_m, tuple(rc[0]), tuple(rc[1]))
        if terrain.heading_ok is not None:
            clear = box_clearance(terrain.kind, terrain.cell_size_m, footprint_radius_m)
            to_centre = min(to_centre, heading_route_length_m(terrain.heading_ok, clear, terrain.cell_size_m,
                                                              terrain.n_headings, tuple(rc[0]), tuple(rc[1])))
        self.score = Score(optimal_length_m=max(to_centre - terrain.goal_radius_m, 0.0))
        self._inside = {"pit": False, "hill": False}
        self._touching: set[str] = set()
        self._last_xy: np.ndarray | None = None
        self._rim_z: np.ndarray | None = None  # computed on first use (pit_rim_z)

    def footprint_world(self, x_m: float, y_m: float, yaw_rad: float) -> np.ndarray:
        c, s = math.cos(yaw_rad), math.sin(yaw_rad)
        rot = np.array([[c, -s], [s, c]])
        return self.points_body @ rot.T + np.array([x_m, y_m])

    def update(self, x_m: float, y_m: float, yaw_rad: float, dt_s: float, touching_boxes: set[str]) -> dict[str, int]:
        """Advance by one control step; returns the new collision entries of this step per kind."""
        s = self.score
        xy = np.array([x_m, y_m])
        if self._last_xy is not None:
            s.path_length_m += float(np.linalg.norm(xy - self._last_xy))
        self._last_xy = xy
        s.time_s += dt_s
        new = {"pit": 0, "hill": 0, "box": 0}
        side = self.failing_side(x_m, y_m, yaw_rad)
        for name in ("pit", "hill"):
            now = side == name
            if now and not self._inside[name]:
                new[name] += 1
            self._inside[name] = now
        new["box"] = len(touching_boxes - self._touching)
        self._touching = set(touching_boxes)
        for k, v in new.items():
            s.collisions[k] += v
        return new

    def failing_side(self, x_m: float, y_m: float, yaw_rad: float) -> str | None:
        """``"hill"`` or ``"pit"`` when the truth fails at this pose (centre and nearest truth heading), else
        None. Box cells and the arena's edge are not relief: boxes count by contact."""
        t = self.terrain
        xy = np.array([[x_m, y_m]])
        kind = int(t.kind_at(xy)[0])
        if kind == BOX or not bool(t.fails_at(xy, yaw_rad)[0]):
            return None
        if t.hill_side is None:
            return "pit" if kind == PIT else "hill"
        r, c = t.world_to_cell(xy)[0]
        return "hill" if bool(t.hill_side[r, c]) else "pit"

    def record_physical_events(self, new: dict[str, int]) -> None:
        """Add new physical event entries (per kind of :data:`EVENT_KINDS`; other keys raise)."""
        unknown = set(new) - set(EVENT_KINDS)
        if unknown:
            raise KeyError(f"unknown physical event kind(s) {sorted(unknown)}; have {list(EVENT_KINDS)}")
        for k, v in new.items():
            self.score.physical_events[k] += int(v)

    @property
    def physical_event(self) -> bool:
        """Any physical event so far this episode."""
        return any(v > 0 for v in self.score.physical_events.values())

    def start(self, x_m: float, y_m: float) -> None:
        self._last_xy = np.array([x_m, y_m])

    def centre_kind(self, x_m: float, y_m: float) -> int:
        return int(self.terrain.kind_at(np.array([[x_m, y_m]]))[0])

    def pit_rim_z(self, x_m: float, y_m: float) -> float:
        """The ground level around the pit the point lies in: the median true height of the main
        ground's cells within two cells of that pit region [m] (NaN outside a pit). On relief a pit
        is judged against its own rim, not against the height the UGV started at."""
        if self._rim_z is None:
            self._rim_z = pit_rim_heights(self.terrain.kind, self.terrain.heights_m)
        rc = self.terrain.world_to_cell(np.array([[x_m, y_m]]))[0]
        rows, cols = self._rim_z.shape
        if not (0 <= rc[0] < rows and 0 <= rc[1] < cols):
            return math.nan
        return float(self._rim_z[rc[0], rc[1]])

    @property
    def collided(self) -> bool:
        """Any pit, hill or box collision so far this episode."""
        return any(v > 0 for v in self.score.collisions.values())

    def finish(self, reached_goal: bool, reason: str | None) -> None:
        """End the episode: success = ``reached_goal``, no collision and no physical event; its BARN score."""
        s = self.score
        s.reached_goal = bool(reached_goal)
        s.success = s.reached_goal and not self.collided and not self.physical_event
        s.termination = reason
        success = s.success
        t_opt = s.optimal_length_m / self.max_speed_mps
        if success and math.isfinite(t_opt) and t_opt > 0:
            s.barn_score = t_opt / float(np.clip(s.time_s, 2 * t_opt, 8 * t_opt))
        else:
            s.barn_score = 0.0


__all__ = ["BOX", "Score", "Scorer", "footprint_points_body", "geodesic_length_m"]
