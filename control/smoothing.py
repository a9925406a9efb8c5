"""Jerk-limited time parameterisation of a waypoint polyline by chained single-target segments.

Reference: L. Berscheid and T. Kroeger, "Jerk-limited Real-time Trajectory Generation with Arbitrary
Target States", Robotics: Science and Systems (RSS) 2021 -- the ruckig library, used here offline
for every segment. The chaining below is ours: ruckig only ever sees one target state at a time
(its cloud-only ``intermediate_positions`` are never set).

Method
------
Waypoints W_0..W_{K-1}, legs j = W_j -> W_{j+1} with unit direction d_j and length L_j. An interior
waypoint i turns by phi_i (0 = straight on, pi = reversal) and is passed with the speed

    s_i = v_max * max(0, 1 - phi_i / phi_stop),        s_0 = s_{K-1} = 0,

so turns of ``stop_turn_angle_rad`` or sharper are taken from rest (the tracker turns on the spot).

* Corner blend. A corner with s_i > 0 is replaced by a blend segment from P_in = W_i - r_i d_{i-1}
  (velocity s_i d_{i-1}) to P_out = W_i + r_i d_i (velocity s_i d_i). In the frame of its chord
  (u along the bisector, w normal) both ends have along-track speed c = s cos(phi/2) and lateral
  speeds -/+ v_l, v_l = s sin(phi/2); the lateral axis needs the time T(2 v_l) of one jerk-limited
  speed change, during which the along axis covers c T = 2 r cos(phi/2):  r_i = s_i T / 2.
  The lateral budgets are  a_w = min(c_sh a_max, 0.75 omega_max c),  j_w = min(c_sh j_max,
  0.75 alpha_max c)  (c_sh = ``lateral_share``), because the path's yaw rate is about a_w / c and
  its yaw acceleration about j_w / c; the along axis gets sqrt(1 - c_sh^2) of a_max and j_max.
  Velocity budgets: v_w = v_l, v_u = sqrt(v_max^2 - v_l^2) >= c. Each axis stays within its box, the
  box lies inside the limit circle, so the norms of velocity, acceleration and jerk stay within the
  limits. The lateral profile is one monotone speed change, so the blend is convex and lies between
  its chord and the corner.
* Straight parts. Between blends (or rest points) a leg is a 1-DoF profile along d_j at the full
  limits: exactly straight.
* Joins. Every join has zero acceleration and a velocity shared by both segments, so velocity and
  acceleration are continuous across joins by construction (jerk may jump, as in any jerk-limited
  profile). Exception: a turn below 1e-3 rad gets no blend (ruckig cannot resolve such tiny
  lateral speeds); there the velocity direction turns by that angle, a jump < 1e-3 v_max.
* Feasibility and safety. Pass-through speeds are first lowered (x 0.9) until every leg has room
  for both blend radii and for the speed change between its ends. Each computed segment is then
  checked on a fine time grid: no backing up along its chord; a blend stays between its chord and
  the corner, misses the waypoint by at most ``max_corner_cut_m`` and keeps the path's yaw rate
  within the limit wherever the speed is >= 0.1 m/s; with an occupancy every sample is free. The
  corner speed(s) of a failing segment are multiplied by 0.7 (0 below 2% of v_max) and the chain is
  recomputed. A corner at speed 0 is the polyline itself, which is checked for collisions first,
  so the loop always ends.

Guarantees: the trajectory starts and ends at rest on the first and the last waypoint, passes an
interior waypoint exactly when it stops there and otherwise within ``max_corner_cut_m`` (cutting
the corner on its inside, see ``waypoint_miss_m``), never leaves a corner's triangle or a leg, and
keeps speed, acceleration and jerk norms within the limits (up to ruckig's round-off).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import ruckig

from stereopath.control.limits import MotionLimits

# (M, 2) world points [m] -> (M,) bool, True where the UGV centre must not be.
OccupancyFn = Callable[[np.ndarray], np.ndarray]

_YAW_MARGIN = 0.75  # lateral budgets aim at this fraction of the yaw-rate and yaw-accel limits
_YAW_CHECK_MIN_SPEED_MPS = 0.1  # [m/s] below this speed the path's yaw rate is not checked
_CAP_DECAY = 0.9  # speed factor while making room on the legs (before any ruckig call)
_REPAIR_DECAY = 0.7  # speed factor for the corners of a segment that failed a check
_SPEED_ZERO_FRACTION = 0.02  # pass-through speeds below this fraction of v_max become 0
_MIN_SEGMENT_M = 1e-3  # [m] shortest accepted distance between consecutive waypoints
_MIN_STRAIGHT_M = 5e-4  # [m] shortest straight part left between two blends
_MAX_ITERATIONS = 400
_STRAIGHT_TURN_RAD = 1e-3  # [rad] smaller turns get no blend: the velocity turns by < 1e-3 rad at the join


@dataclass(frozen=True)
class _Segment:
    """One ruckig profile in a chord-aligned frame (u along, w lateral), mapped to the world."""

    t0_s: float  # [s] start time in the whole trajectory
    duration_s: float  # [s]
    origin_m: np.ndarray  # (2,) world position of the segment start
    frame: np.ndarray  # (2, 2) columns u, w in world coordinates
    profile: ruckig.Trajectory
    dofs: int  # 1: along-track only (a straight part), 2: along and lateral (a corner blend)
    jerk_bound_mps3: float  # [m/s^3] bound on the jerk norm from the profile's phase jerks

    def local(self, t_local_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Local (along, lateral) position, velocity, acceleration at local times, (M, 2) each."""
        out = np.zeros((3, t_local_s.shape[0], 2))
        for k, t in enumerate(t_local_s):
            p, v, a = self.profile.at_time(float(t))
            out[0, k, : self.dofs] = p
            out[1, k, : self.dofs] = v
            out[2, k, : self.dofs] = a
        return out[0], out[1], out[2]

    def world(self, t_local_s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        p, v, a = self.local(t_local_s)
        return self.origin_m + p @ self.frame.T, v @ self.frame.T, a @ self.frame.T


@dataclass(frozen=True)
class Trajectory:
    """A time-parameterised planar trajectory, sampled every ``dt_s`` and at its end time.

    Arrays are read-only. ``sample`` evaluates the underlying profiles exactly at any time >= 0;
    after the end the trajectory rests at the last waypoint.
    """

    t_s: np.ndarray  # (N,) [s] sample times, 0 .. duration
    pos_m: np.ndarray  # (N, 2) [m] world x, y
    vel_mps: np.ndarray  # (N, 2) [m/s]
    acc_mps2: np.ndarray  # (N, 2) [m/s^2]
    waypoints_m: np.ndarray  # (K, 2) [m] the input waypoints
    waypoint_t_s: np.ndarray  # (K,) [s] time of passing each waypoint (closest approach for a blend)
    waypoint_miss_m: np.ndarray  # (K,) [m] distance from each waypoint at waypoint_t_s
    corner_speed_mps: np.ndarray  # (K,) [m/s] chosen pass-through speed at each waypoint
    jerk_bound_mps3: float  # [m/s^3] upper bound of the jerk norm, from ruckig's phase jerks
    _segments: tuple[_Segment, ...] = field(repr=False, compare=False)

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1])

    @property
    def speed_mps(self) -> np.ndarray:
        """(N,) [m/s] speed at the samples."""
        return np.linalg.norm(self.vel_mps, axis=1)

    @property
    def path_length_m(self) -> float:
        """Length of the sampled path [m]."""
        return float(np.sum(np.linalg.norm(np.diff(self.pos_m, axis=0), axis=1)))

    @property
    def join_t_s(self) -> np.ndarray:
        """[s] times of the joins between consecutive segments."""
        return np.array([s.t0_s for s in self._segments[1:]])

    def sample(self, t_s: float | np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Exact position [m], velocity [m/s] and acceleration [m/s^2] at time(s) ``t_s`` >= 0.

        A scalar time gives arrays of shape (2,), an array of M times gives (M, 2) each.
        """
        t = np.asarray(t_s, dtype=float)
        scalar = t.ndim == 0
        t = np.atleast_1d(t)
        if t.ndim != 1 or not np.all(np.isfinite(t)) or np.any(t < 0.0):
            raise ValueError("t_s must be finite times >= 0 [s]")
        pos = np.empty((t.size, 2))
        vel = np.zeros((t.size, 2))
        acc = np.zeros((t.size, 2))
        late = t >= self.duration_s
        pos[late] = self.waypoints_m[-1]
        starts = np.array([s.t0_s for s in self._segments])
        idx = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(self._segments) - 1)
        for j in np.unique(idx[~late]):
            sel = (~late) & (idx == j)
            seg = self._segments[j]
            pos[sel], vel[sel], acc[sel] = seg.world(t[sel] - seg.t0_s)
        if scalar:
            return pos[0], vel[0], acc[0]
        return pos, vel, acc


def grid_occupancy(grid: np.ndarray, cell_size_m: float, origin_m: tuple[float, float]) -> OccupancyFn:
    """Occupancy test for a bool grid (True = blocked, already inflated by the UGV radius).

    Indexing follows docs/CONVENTIONS.md (row with world y, col with world x, ``origin_m`` the
    centre of cell [0, 0]). Points outside the grid count as blocked.
    """
    g = np.asarray(grid)
    if g.ndim != 2 or g.dtype != bool or min(g.shape) < 1:
        raise ValueError(f"occupancy must be a non-empty 2-D bool grid, got shape {g.shape} dtype {g.dtype}")
    if not (isinstance(cell_size_m, (int, float)) and math.isfinite(cell_size_m) and 0.0 < cell_size_m <= 10.0):
        raise ValueError(f"cell_size_m must be in (0, 10] m, got {cell_size_m!r}")
    o = np.asarray(origin_m, dtype=float)
    if o.shape != (2,) or not np.all(np.isfinite(o)):
        raise ValueError(f"origin_m must be a finite (x0, y0) pair [m], got {origin_m!r}")
    g = g.copy()
    rows, cols = g.shape

    def blocked(points_m: np.ndarray) -> np.ndarray:
        p = np.asarray(points_m, dtype=float).reshape(-1, 2)
        col = np.floor((p[:, 0] - o[0]) / cell_size_m + 0.5).astype(np.int64)
        row = np.floor((p[:, 1] - o[1]) / cell_size_m + 0.5).astype(np.int64)
        inside = (row >= 0) & (row < rows) & (col >= 0) & (col < cols)
        out = np.ones(p.shape[0], dtype=bool)
        out[inside] = g[row[inside], col[inside]]
        return out

    return blocked


def _speed_change_time_s(dv_mps: float, a_max: float, j_max: float) -> float:
    """Shortest time [s] for a speed change dv with zero acceleration at both ends (jerk-limited)."""
    dv = abs(dv_mps)
    if dv >= a_max**2 / j_max:
        return dv / a_max + a_max / j_max
    return 2.0 * math.sqrt(dv / j_max)


def _speed_change_distance_m(v0: float, v1: float, a_max: float, j_max: float) -> float:
    """Distance [m] covered during that change; the profile is symmetric, so the mean speed is exact."""
    return 0.5 * (v0 + v1) * _speed_change_time_s(v1 - v0, a_max, j_max)


def _unit_frame(u: np.ndarray) -> np.ndarray:
    return np.column_stack([u, [-u[1], u[0]]])


class _Chain:
    """Polyline geometry, pass-through speeds -> blend radii, and the ruckig segments."""

    def __init__(self, waypoints_m: np.ndarray, limits: MotionLimits, lateral_share: float) -> None:
        self.w = waypoints_m
        self.lim = limits
        self.share_w = lateral_share
        self.share_u = math.sqrt(1.0 - lateral_share**2)
        chords = np.diff(waypoints_m, axis=0)
        self.length_m = np.linalg.norm(chords, axis=1)
        self.d = chords / self.length_m[:, None]
        self.k = waypoints_m.shape[0]
        self.turn_rad = np.zeros(self.k)
        for i in range(1, self.k - 1):
            self.turn_rad[i] = math.acos(float(np.clip(self.d[i - 1] @ self.d[i], -1.0, 1.0)))

    def blend_budgets(self, i: int, s: float) -> tuple[float, float, float, float]:
        """Along speed c, lateral speed v_l [m/s], lateral accel and jerk budgets of corner i."""
        half = 0.5 * self.turn_rad[i]
        c, v_l = s * math.cos(half), s * math.sin(half)
        a_w = min(self.lim.max_accel_mps2 * self.share_w, _YAW_MARGIN * self.lim.max_yaw_rate_radps * c)
        j_w = min(self.lim.max_jerk_mps3 * self.share_w, _YAW_MARGIN * self.lim.max_yaw_accel_radps2 * c)
        return c, v_l, a_w, j_w

    def blend_radius_m(self, i: int, s: float) -> float:
        """Distance r [m] from waypoint i to the blend's ends on both legs (0: no blend)."""
        if s <= 0.0 or i in (0, self.k - 1) or self.turn_rad[i] < _STRAIGHT_TURN_RAD:
            return 0.0
        _, v_l, a_w, j_w = self.blend_budgets(i, s)
        return 0.5 * s * _speed_change_time_s(2.0 * v_l, a_w, j_w)

    def make_room(self, speeds: np.ndarray) -> np.ndarray:
        """Lower speeds until every leg holds both blend radii and the speed change between them."""
        s = speeds.copy()
        vmax = self.lim.max_speed_mps
        for _ in range(_MAX_ITERATIONS):
            radii = [self.blend_radius_m(i, s[i]) for i in range(self.k)]
            crowded = []
            for j in range(self.k - 1):
                free = self.length_m[j] - radii[j] - radii[j + 1]
                need = _speed_change_distance_m(s[j], s[j + 1], self.lim.max_accel_mps2, self.lim.max_jerk_mps3)
                if free < need + _MIN_STRAIGHT_M:
                    crowded.extend(i for i in (j, j + 1) if s[i] >= max(s[j], s[j + 1]) and s[i] > 0.0)
            if not crowded:
                return s
            for i in set(crowded):
                s[i] *= _CAP_DECAY
            s[s < _SPEED_ZERO_FRACTION * vmax] = 0.0
        raise RuntimeError("smooth_path: could not fit the blends on the legs")  # pragma: no cover

    def _ruckig(self, p0: np.ndarray, v0: np.ndarray, p1: np.ndarray, v1: np.ndarray, v_lim: list[float],
                a_lim: list[float], j_lim: list[float], t0_s: float) -> _Segment | None:
        dofs = len(v_lim)
        chord = p1 - p0
        length = float(np.linalg.norm(chord))
        frame = _unit_frame(chord / length)
        v0l, v1l = frame.T @ v0, frame.T @ v1
        inp = ruckig.InputParameter(dofs)
        inp.current_position = [0.0] * dofs
        inp.current_velocity = [float(x) for x in v0l[:dofs]]
        inp.current_acceleration = [0.0] * dofs
        inp.target_position = [length, 0.0][:dofs]
        inp.target_velocity = [float(x) for x in v1l[:dofs]]
        inp.target_acceleration = [0.0] * dofs
        inp.max_velocity = v_lim
        inp.max_acceleration = a_lim
        inp.max_jerk = j_lim
        profile = ruckig.Trajectory(dofs)
        try:
            result = ruckig.Ruckig(dofs).calculate(inp, profile)
        except (RuntimeError, ruckig.RuckigError):
            return None
        if result not in (ruckig.Result.Working, ruckig.Result.Finished):
            return None
        jerk = math.sqrt(sum(max(abs(x) for x in profile.profiles[0][k].j) ** 2 for k in range(dofs)))
        return _Segment(t0_s=t0_s, duration_s=float(profile.duration), origin_m=p0.copy(), frame=frame,
                        profile=profile, dofs=dofs, jerk_bound_mps3=jerk)

    def straight(self, p0: np.ndarray, s0: float, p1: np.ndarray, s1: float, j: int, t0_s: float) -> _Segment | None:
        lim = self.lim
        return self._ruckig(p0, s0 * self.d[j], p1, s1 * self.d[j], [lim.max_speed_mps], [lim.max_accel_mps2],
                            [lim.max_jerk_mps3], t0_s)

    def blend(self, i: int, s: float, r: float, t0_s: float) -> _Segment | None:
        lim = self.lim
        _, v_l, a_w, j_w = self.blend_budgets(i, s)
        v_w = v_l * (1.0 + 1e-6)
        v_u = math.sqrt(max(lim.max_speed_mps**2 - v_w**2, 0.0))
        p0, p1 = self.w[i] - r * self.d[i - 1], self.w[i] + r * self.d[i]
        return self._ruckig(p0, s * self.d[i - 1], p1, s * self.d[i], [v_u, v_w],
                            [lim.max_accel_mps2 * self.share_u, a_w], [lim.max_jerk_mps3 * self.share_u, j_w], t0_s)


def _samples(seg: _Segment, check_dt_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    n = max(2, int(math.ceil(seg.duration_s / check_dt_s)) + 1)
    t = np.linspace(0.0, seg.duration_s, n)
    return (t, *seg.local(t))


def _straight_ok(seg: _Segment, check_dt_s: float, blocked: OccupancyFn | None) -> bool:
    _, p, v, _ = _samples(seg, check_dt_s)
    if np.any(v[:, 0] < -1e-6):  # backing up along the leg
        return False
    return blocked is None or not np.any(blocked(seg.origin_m + p @ seg.frame.T))


def _blend_ok(seg: _Segment, corner_m: np.ndarray, check_dt_s: float, limits: MotionLimits,
              max_corner_cut_m: float, blocked: OccupancyFn | None) -> bool:
    _, p, v, a = _samples(seg, check_dt_s)
    if np.any(v[:, 0] < -1e-6):
        return False
    corner_lat = float((seg.frame.T @ (corner_m - seg.origin_m))[1])
    side = p[:, 1] * math.copysign(1.0, corner_lat)  # must lie between the chord and the corner
    if np.any(side < -1e-6) or np.any(side > abs(corner_lat) + 1e-6):
        return False
    world = seg.origin_m + p @ seg.frame.T
    if float(np.min(np.linalg.norm(world - corner_m, axis=1))) > max_corner_cut_m:
        return False
    speed = np.linalg.norm(v, axis=1)
    moving = speed >= _YAW_CHECK_MIN_SPEED_MPS
    yaw_rate = np.abs(v[moving, 0] * a[moving, 1] - v[moving, 1] * a[moving, 0]) / speed[moving] ** 2
    if np.any(yaw_rate > limits.max_yaw_rate_radps):
        return False
    return blocked is None or not np.any(blocked(world))


def _unrepairable(leg: int, ruckig_failed: bool) -> None:
    if ruckig_failed:  # pragma: no cover - a rest-to-rest 1-DoF profile always exists
        raise RuntimeError(f"smooth_path: ruckig found no rest-to-rest profile for leg {leg}")
    raise ValueError(f"waypoints_m: leg {leg} -> {leg + 1} of the polyline itself touches a blocked cell; "
                     f"the polyline must be collision-free")


def _validate(waypoints_m: np.ndarray, dt_s: float, stop_turn_angle_rad: float, max_corner_cut_m: float,
              lateral_share: float, collision_step_m: float) -> np.ndarray:
    w = np.asarray(waypoints_m, dtype=float)
    if w.ndim != 2 or w.shape[1] != 2 or w.shape[0] < 2:
        raise ValueError(f"waypoints_m must have shape (K, 2) with K >= 2, got {w.shape}")
    if not np.all(np.isfinite(w)):
        raise ValueError("waypoints_m must be finite")
    gaps = np.linalg.norm(np.diff(w, axis=0), axis=1)
    if np.any(gaps < _MIN_SEGMENT_M):
        j = int(np.argmin(gaps))
        raise ValueError(f"waypoints_m: waypoints {j} and {j + 1} are {gaps[j]:.2e} m apart; "
                         f"consecutive waypoints must be >= {_MIN_SEGMENT_M} m apart")
    checks = (("dt_s", dt_s, 1e-3, 1.0), ("stop_turn_angle_rad", stop_turn_angle_rad, 0.05, math.pi),
              ("max_corner_cut_m", max_corner_cut_m, 0.0, 5.0), ("lateral_share", lateral_share, 0.05, 0.95),
              ("collision_step_m", collision_step_m, 1e-3, 1.0))
    for name, value, low, high in checks:
        if isinstance(value, bool) or not (isinstance(value, (int, float)) and math.isfinite(value)
                                           and low <= value <= high):
            raise ValueError(f"{name} must be in [{low}, {high}], got {value!r}")
    return w.copy()


def _resolve_occupancy(occupancy: OccupancyFn | np.ndarray | None, cell_size_m: float | None,
                       origin_m: tuple[float, float] | None, step_m: float) -> tuple[OccupancyFn | None, float]:
    if occupancy is None:
        return None, step_m
    if callable(occupancy):
        return occupancy, step_m
    if cell_size_m is None or origin_m is None:
        raise ValueError("occupancy: a grid needs cell_size_m and origin_m")
    return grid_occupancy(np.asarray(occupancy), cell_size_m, origin_m), min(step_m, 0.5 * cell_size_m)


def smooth_path(
    waypoints_m: np.ndarray,
    limits: MotionLimits | None = None,
    *,
    occupancy: OccupancyFn | np.ndarray | None = None,
    cell_size_m: float | None = None,
    origin_m: tuple[float, float] | None = None,
    dt_s: float = 0.05,
    stop_turn_angle_rad: float = math.radians(120.0),
    max_corner_cut_m: float = 0.10,
    lateral_share: float = 0.6,
    collision_step_m: float = 0.02,
) -> Trajectory:
    """Jerk-limited trajectory through ``waypoints_m`` (K, 2) [m], at rest at both ends.

    ``limits``: MotionLimits (default: the UGV's). ``occupancy``: None, a callable (M, 2) -> (M,)
    bool (True = blocked), or a bool grid (True = blocked, inflated by the UGV radius) with
    ``cell_size_m`` and ``origin_m`` (docs/CONVENTIONS.md grids; outside the grid counts as
    blocked). With an occupancy, every point of the trajectory (checked every <=
    ``collision_step_m``, and at most half a cell) is free; a polyline that is itself blocked raises
    ValueError. ``stop_turn_angle_rad``: turns this sharp or sharper are taken from rest.
    ``max_corner_cut_m``: largest distance by which a corner blend may miss its waypoint.
    ``lateral_share``: share of the acceleration and jerk limits given to a blend's lateral axis.
    ``dt_s``: spacing of the stored samples (``sample`` evaluates any time exactly).
    """
    limits = MotionLimits() if limits is None else limits
    if not isinstance(limits, MotionLimits):
        raise ValueError(f"limits must be a MotionLimits, got {type(limits).__name__}")
    w = _validate(waypoints_m, dt_s, stop_turn_angle_rad, max_corner_cut_m, lateral_share, collision_step_m)
    blocked, step_m = _resolve_occupancy(occupancy, cell_size_m, origin_m, collision_step_m)
    if blocked is not None:
        for j in range(w.shape[0] - 1):
            n = int(math.ceil(np.linalg.norm(w[j + 1] - w[j]) / step_m)) + 1
            pts = w[j] + np.linspace(0.0, 1.0, n)[:, None] * (w[j + 1] - w[j])
            hit = np.asarray(blocked(pts), dtype=bool)
            if np.any(hit):
                x, y = pts[int(np.argmax(hit))]
                raise ValueError(f"waypoints_m: leg {j} -> {j + 1} of the polyline itself crosses a blocked "
                                 f"cell at ({x:.3f}, {y:.3f}) m; the polyline must be collision-free")

    chain = _Chain(w, limits, lateral_share)
    vmax = limits.max_speed_mps
    check_dt_s = step_m / vmax
    speeds = vmax * np.maximum(0.0, 1.0 - chain.turn_rad / stop_turn_angle_rad)
    speeds[0] = speeds[-1] = 0.0
    for _ in range(_MAX_ITERATIONS):
        speeds = chain.make_room(speeds)
        radii = [chain.blend_radius_m(i, speeds[i]) for i in range(chain.k)]
        segments: list[_Segment] = []
        pass_t = np.zeros(chain.k)  # [s] time of passing each waypoint
        failing: set[int] = set()
        t0 = 0.0
        p0, s0 = w[0], 0.0
        for j in range(chain.k - 1):
            i = j + 1  # the waypoint ending leg j
            p1 = w[i] - radii[i] * chain.d[j]
            seg = chain.straight(p0, s0, p1, speeds[i], j, t0)
            if seg is None or not _straight_ok(seg, check_dt_s, blocked):
                if s0 == 0.0 and speeds[i] == 0.0:  # rest to rest: nothing left to slow down
                    _unrepairable(j, seg is None)
                failing.update(x for x in (j, i) if speeds[x] > 0.0)
            if seg is None:
                break
            segments.append(seg)
            t0 += seg.duration_s
            pass_t[i] = t0
            p0, s0 = p1, speeds[i]
            if radii[i] > 0.0:
                seg = chain.blend(i, speeds[i], radii[i], t0)
                if seg is None or not _blend_ok(seg, w[i], check_dt_s, limits, max_corner_cut_m, blocked):
                    failing.add(i)
                if seg is None:
                    break
                segments.append(seg)
                pass_t[i] = t0 + 0.5 * seg.duration_s  # a symmetric blend is closest to its corner half-way
                t0 += seg.duration_s
                p0 = w[i] + radii[i] * chain.d[i]
        if not failing:
            break
        for i in failing:
            speeds[i] *= _REPAIR_DECAY
        speeds[speeds < _SPEED_ZERO_FRACTION * vmax] = 0.0
    else:  # pragma: no cover - rest-to-rest legs are the checked polyline, the loop ends before
        raise RuntimeError("smooth_path: pass-through speeds did not converge")

    return _assemble(w, segments, pass_t, speeds, dt_s)


def _assemble(w: np.ndarray, segments: list[_Segment], waypoint_t: np.ndarray, speeds: np.ndarray,
              dt_s: float) -> Trajectory:
    duration = segments[-1].t0_s + segments[-1].duration_s
    t = np.arange(0.0, duration, dt_s)
    t = np.append(t[t < duration - 1e-9], duration)
    waypoint_t = waypoint_t.copy()
    waypoint_t[-1] = duration
    proto = Trajectory(t_s=t, pos_m=np.zeros((0, 2)), vel_mps=np.zeros((0, 2)), acc_mps2=np.zeros((0, 2)),
                       waypoints_m=w, waypoint_t_s=waypoint_t, waypoint_miss_m=np.zeros(w.shape[0]),
                       corner_speed_mps=speeds, jerk_bound_mps3=0.0, _segments=tuple(segments))
    miss = np.linalg.norm(proto.sample(waypoint_t)[0] - w, axis=1)
    pos, vel, acc = proto.sample(t[:-1])
    pos = np.vstack([pos, w[-1]])
    vel = np.vstack([vel, np.zeros(2)])
    acc = np.vstack([acc, np.zeros(2)])
    arrays = [t, pos, vel, acc, w, waypoint_t, miss, speeds.copy()]
    for a in arrays:
        a.setflags(write=False)
    return Trajectory(t_s=arrays[0], pos_m=arrays[1], vel_mps=arrays[2], acc_mps2=arrays[3],
                      waypoints_m=arrays[4], waypoint_t_s=arrays[5], waypoint_miss_m=arrays[6],
                      corner_speed_mps=arrays[7], jerk_bound_mps3=max(s.jerk_bound_mps3 for s in segments),
                      _segments=tuple(segments))
