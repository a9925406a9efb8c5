"""Tests of control.limits and control.smoothing (ruckig chaining) on synthetic polylines."""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
import pytest
import ruckig
from hypothesis import given, settings
from hypothesis import strategies as st

from stereopath.control import smoothing
from stereopath.control.limits import MotionLimits
from stereopath.control.metrics import cross_track_error
from stereopath.control.simplify import simplify_polyline
from stereopath.control.smoothing import grid_occupancy, smooth_path

LIM = MotionLimits()
TOL = 1.01  # limits must hold within 1 %

PATHS = {
    "straight": [[0.0, 0.0], [5.0, 0.0]],
    "L": [[0.0, 0.0], [2.5, 0.0], [2.5, 2.5]],
    "zigzag": [[0.0, 0.0], [1.0, 0.6], [2.0, 0.0], [3.0, 0.6], [4.0, 0.0]],
    "S": [[0.0, 0.0], [1.5, 0.0], [1.5, 1.5], [0.5, 1.5], [0.5, 3.0]],
    "octagon": [[2.0 * math.cos(a), 2.0 * math.sin(a)] for a in np.linspace(0.0, 2.0 * math.pi, 9)[:-1]],
    "hairpin": [[0.0, 0.0], [2.0, 0.0], [0.5, 0.4], [2.0, 1.5]],
    "gentle": [[0.0, 0.0], [1.0, 0.1], [2.0, 0.3], [3.0, 0.6], [4.0, 1.0]],
    "short_legs": [[0.0, 0.0], [0.3, 0.05], [0.5, 0.3], [0.55, 0.6], [1.0, 0.7]],
}


def _dense(traj: smoothing.Trajectory, dt_s: float = 0.002) -> tuple[np.ndarray, ...]:
    t = np.arange(0.0, traj.duration_s, dt_s)
    return (t, *traj.sample(t))


def _assert_within_limits(traj: smoothing.Trajectory, limits: MotionLimits = LIM) -> None:
    _, p, v, a = _dense(traj)
    assert np.max(np.linalg.norm(v, axis=1)) <= limits.max_speed_mps * TOL
    assert np.max(np.linalg.norm(a, axis=1)) <= limits.max_accel_mps2 * TOL
    jerk = np.diff(a, axis=0) / 0.002  # finite differences of the exact acceleration
    assert np.max(np.linalg.norm(jerk, axis=1)) <= limits.max_jerk_mps3 * TOL
    assert traj.jerk_bound_mps3 <= limits.max_jerk_mps3 * TOL  # from ruckig's own phase jerks
    speed = np.linalg.norm(v, axis=1)
    moving = speed >= 0.1  # the path's yaw rate (v x a / |v|^2) suits a diff-drive wherever it moves
    yaw_rate = np.abs(v[moving, 0] * a[moving, 1] - v[moving, 1] * a[moving, 0]) / speed[moving] ** 2
    assert np.all(yaw_rate <= limits.max_yaw_rate_radps * TOL)
    assert np.max(traj.speed_mps) <= limits.max_speed_mps * TOL  # the stored samples too
    assert np.max(np.linalg.norm(traj.acc_mps2, axis=1)) <= limits.max_accel_mps2 * TOL


# --- MotionLimits ---------------------------------------------------------------------------------

def test_limits_defaults_match_conventions() -> None:
    assert (LIM.max_speed_mps, LIM.max_accel_mps2, LIM.max_jerk_mps3) == (0.8, 1.0, 4.0)
    assert (LIM.max_yaw_rate_radps, LIM.max_yaw_accel_radps2) == (2.0, 4.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        LIM.max_speed_mps = 1.0  # type: ignore[misc]


@pytest.mark.parametrize("field", ["max_speed_mps", "max_accel_mps2", "max_jerk_mps3", "max_yaw_rate_radps",
                                   "max_yaw_accel_radps2"])
@pytest.mark.parametrize("bad", [0.0, -1.0, float("nan"), float("inf"), 1e9])
def test_limits_reject_bad_values(field: str, bad: float) -> None:
    with pytest.raises(ValueError, match=field):
        MotionLimits(**{field: bad})


# --- limits, waypoints, continuity ------------------------------------------------------------------

@pytest.mark.parametrize("name", sorted(PATHS))
def test_limits_hold_at_every_sample(name: str) -> None:
    traj = smooth_path(np.array(PATHS[name]), LIM)
    _assert_within_limits(traj)
    assert np.allclose(traj.vel_mps[[0, -1]], 0.0) and np.allclose(traj.acc_mps2[[0, -1]], 0.0)
    assert np.allclose(traj.pos_m[0], PATHS[name][0]) and np.allclose(traj.pos_m[-1], PATHS[name][-1])
    assert np.all(np.diff(traj.t_s) > 0.0) and np.all(np.diff(traj.t_s) <= 0.05 + 1e-12)


@pytest.mark.parametrize("name", sorted(PATHS))
def test_passes_every_waypoint_within_the_stated_distance(name: str) -> None:
    w = np.array(PATHS[name])
    cut = 0.10  # the default max_corner_cut_m
    traj = smooth_path(w, LIM)
    at_pass, _, _ = traj.sample(traj.waypoint_t_s)
    miss = np.linalg.norm(at_pass - w, axis=1)
    assert np.allclose(miss, traj.waypoint_miss_m, atol=1e-9)
    assert np.all(miss <= cut + 1e-9)
    assert miss[0] < 1e-9 and miss[-1] < 1e-9
    stops = traj.corner_speed_mps == 0.0
    assert np.all(miss[stops] < 1e-6)  # a corner taken from rest is passed exactly
    assert np.all(np.diff(traj.waypoint_t_s) > 0.0)
    # the whole trajectory stays close to the polyline (blends only cut corners)
    _, p, _, _ = _dense(traj)
    assert np.max(cross_track_error(w, p)) <= cut


def test_tighter_corner_cut_is_honoured() -> None:
    w = np.array(PATHS["zigzag"])
    loose, tight = smooth_path(w), smooth_path(w, max_corner_cut_m=0.01)
    assert np.max(loose.waypoint_miss_m) > 0.02  # the default really cuts here
    assert np.max(tight.waypoint_miss_m) <= 0.01 + 1e-9
    assert tight.duration_s >= loose.duration_s


@pytest.mark.parametrize("name", ["L", "zigzag", "S", "octagon", "gentle"])
def test_velocity_and_acceleration_continuous_at_joins(name: str) -> None:
    traj = smooth_path(np.array(PATHS[name]))
    joins = traj.join_t_s
    assert joins.size >= 2
    eps = 1e-7
    p0, v0, a0 = traj.sample(joins - eps)
    p1, v1, a1 = traj.sample(joins + eps)
    assert np.max(np.linalg.norm(p1 - p0, axis=1)) < 1e-6
    assert np.max(np.linalg.norm(v1 - v0, axis=1)) < 1e-5
    assert np.max(np.linalg.norm(a1 - a0, axis=1)) < 1e-5
    # and some joins are passed at speed (corners blended, not all stops)
    assert np.max(np.linalg.norm(traj.sample(joins)[1], axis=1)) > 0.1


def test_sharp_turns_are_taken_from_rest_and_gentle_ones_at_speed() -> None:
    hairpin = smooth_path(np.array(PATHS["hairpin"]))
    assert np.all(hairpin.corner_speed_mps == 0.0)
    gentle = smooth_path(np.array(PATHS["gentle"]))
    assert np.all(gentle.corner_speed_mps[1:-1] > 0.6)
    lshape = smooth_path(np.array(PATHS["L"]))
    assert 0.0 < lshape.corner_speed_mps[1] < gentle.corner_speed_mps[1]


# --- time optimality ------------------------------------------------------------------------------

def _rest_to_rest_s(length_m: float) -> float:
    inp = ruckig.InputParameter(1)
    inp.current_position, inp.target_position = [0.0], [length_m]
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [0.8], [1.0], [4.0]
    traj = ruckig.Trajectory(1)
    ruckig.Ruckig(1).calculate(inp, traj)
    return traj.duration


def _turn_on_spot_s(angle_rad: float) -> float:
    w, a = LIM.max_yaw_rate_radps, LIM.max_yaw_accel_radps2
    return 2.0 * math.sqrt(angle_rad / a) if angle_rad <= w * w / a else angle_rad / w + w / a


def test_straight_line_is_time_optimal() -> None:
    traj = smooth_path(np.array(PATHS["straight"]))
    analytic = 5.0 / 0.8 + 0.8 / 1.0 + 1.0 / 4.0  # cruise + accel phase + jerk phase = 7.3 s
    assert traj.duration_s == pytest.approx(analytic, rel=1e-3)


@pytest.mark.parametrize("name", sorted(PATHS))
def test_not_slower_than_stop_turn_go(name: str) -> None:
    """Sanity: never slower than stopping at every waypoint and turning on the spot, never faster
    than the polyline at top speed, and clearly faster than stop-turn-go where corners are mild."""
    w = np.array(PATHS[name])
    traj = smooth_path(w)
    legs = np.linalg.norm(np.diff(w, axis=0), axis=1)
    d = np.diff(w, axis=0) / legs[:, None]
    turns = [math.acos(float(np.clip(d[i] @ d[i + 1], -1.0, 1.0))) for i in range(len(d) - 1)]
    stop_turn_go = sum(_rest_to_rest_s(x) for x in legs) + sum(_turn_on_spot_s(x) for x in turns)
    assert traj.duration_s <= stop_turn_go * 1.001
    assert traj.duration_s >= traj.path_length_m / LIM.max_speed_mps
    if name in ("zigzag", "octagon", "gentle"):
        assert traj.duration_s <= 0.8 * stop_turn_go


def test_twenty_waypoints_are_fast() -> None:
    rng = np.random.default_rng(3)
    w = np.cumsum(rng.uniform(0.3, 0.8, size=(20, 2)) * rng.choice([-1.0, 1.0], size=(20, 2)), axis=0)
    smooth_path(w)  # warm-up
    start = time.perf_counter()
    smooth_path(w)
    assert time.perf_counter() - start < 0.5


# --- occupancy ------------------------------------------------------------------------------------

def _l_corner_grid() -> tuple[np.ndarray, float, tuple[float, float]]:
    """A block filling the inside of the L corner at (2.5, 0), its edge 4 cm off both legs."""
    cell, origin = 0.02, (-1.0, -1.0)
    xs = origin[0] + cell * np.arange(250)
    ys = origin[1] + cell * np.arange(250)
    grid = (ys[:, None] >= 0.04) & (xs[None, :] <= 2.46)  # rows: y, cols: x
    grid &= (ys[:, None] <= 2.0) & (xs[None, :] >= 0.5)
    return grid, cell, origin


def test_corner_cut_that_would_clip_an_obstacle_is_slowed() -> None:
    w = np.array(PATHS["L"])
    grid, cell, origin = _l_corner_grid()
    blocked = grid_occupancy(grid, cell, origin)
    naive = smooth_path(w)
    assert np.any(blocked(_dense(naive)[1])), "the test map must make the naive corner cut clip the block"
    safe = smooth_path(w, occupancy=grid, cell_size_m=cell, origin_m=origin)
    _, p, _, _ = _dense(safe, dt_s=0.005)  # <= 4 mm apart at top speed, well under a cell
    assert not np.any(blocked(p))
    assert safe.corner_speed_mps[1] < naive.corner_speed_mps[1]
    assert safe.waypoint_miss_m[1] < naive.waypoint_miss_m[1]
    _assert_within_limits(safe)


def test_callable_occupancy_disc_inside_a_zigzag_corner() -> None:
    w = np.array(PATHS["zigzag"])
    centre, radius = np.array([1.0, 0.545]), 0.02  # just inside the apex at (1, 0.6)

    def blocked(points: np.ndarray) -> np.ndarray:
        return np.linalg.norm(points - centre, axis=1) <= radius

    naive = smooth_path(w)
    assert np.any(blocked(_dense(naive)[1]))
    safe = smooth_path(w, occupancy=blocked)
    assert not np.any(blocked(_dense(safe, dt_s=0.005)[1]))
    assert safe.corner_speed_mps[1] < naive.corner_speed_mps[1]
    assert safe.corner_speed_mps[3] == pytest.approx(naive.corner_speed_mps[3])  # other corners untouched


def test_blocked_polyline_raises() -> None:
    grid, cell, origin = _l_corner_grid()
    with pytest.raises(ValueError, match="waypoints_m"):
        smooth_path(np.array([[0.0, 1.0], [3.0, 1.0]]), occupancy=grid, cell_size_m=cell, origin_m=origin)
    with pytest.raises(ValueError, match="cell_size_m"):
        smooth_path(np.array(PATHS["L"]), occupancy=grid)


def test_outside_the_grid_counts_as_blocked() -> None:
    grid = np.zeros((10, 10), dtype=bool)
    blocked = grid_occupancy(grid, 0.1, (0.0, 0.0))
    assert list(blocked(np.array([[0.0, 0.0], [0.94, 0.94], [0.96, 0.0], [-0.06, 0.0]]))) == [False, False, True,
                                                                                                True]


# --- input validation and the cloud-only ruckig feature ---------------------------------------------

@pytest.mark.parametrize(("kwargs", "field"), [
    ({"waypoints_m": np.zeros((1, 2))}, "waypoints_m"),
    ({"waypoints_m": np.zeros((3, 3))}, "waypoints_m"),
    ({"waypoints_m": np.array([[0.0, 0.0], [0.0, 0.0], [1.0, 0.0]])}, "waypoints_m"),
    ({"waypoints_m": np.array([[0.0, 0.0], [np.nan, 1.0]])}, "waypoints_m"),
    ({"dt_s": 0.0}, "dt_s"),
    ({"stop_turn_angle_rad": 4.0}, "stop_turn_angle_rad"),
    ({"max_corner_cut_m": -0.1}, "max_corner_cut_m"),
    ({"lateral_share": 1.0}, "lateral_share"),
    ({"limits": "fast"}, "limits"),
])
def test_bad_input_raises_naming_the_field(kwargs: dict, field: str) -> None:
    args = {"waypoints_m": np.array(PATHS["L"])} | kwargs
    with pytest.raises(ValueError, match=field):
        smooth_path(**args)


def test_sample_rejects_negative_time_and_rests_after_the_end() -> None:
    traj = smooth_path(np.array(PATHS["L"]))
    with pytest.raises(ValueError, match="t_s"):
        traj.sample(-0.1)
    p, v, a = traj.sample(traj.duration_s + 5.0)
    assert np.allclose(p, PATHS["L"][-1]) and np.allclose(v, 0.0) and np.allclose(a, 0.0)
    assert not traj.pos_m.flags.writeable


def test_never_sets_intermediate_positions(monkeypatch: pytest.MonkeyPatch) -> None:
    class Guarded(ruckig.InputParameter):
        def __setattr__(self, name: str, value: object) -> None:
            if name == "intermediate_positions":
                raise AssertionError("intermediate_positions needs ruckig's cloud service")
            super().__setattr__(name, value)

    monkeypatch.setattr(smoothing.ruckig, "InputParameter", Guarded)
    smooth_path(np.array(PATHS["octagon"]))


@settings(max_examples=25, deadline=None)
@given(st.lists(st.tuples(st.floats(-3.0, 3.0), st.floats(-3.0, 3.0)), min_size=2, max_size=7))
def test_random_polylines_keep_every_guarantee(points: list[tuple[float, float]]) -> None:
    w = np.array(points)
    keep = np.concatenate([[True], np.linalg.norm(np.diff(w, axis=0), axis=1) >= 0.05])
    w = w[keep]
    if w.shape[0] < 2:
        return
    traj = smooth_path(w)
    _assert_within_limits(traj)
    assert np.all(traj.waypoint_miss_m <= 0.10 + 1e-9)
    eps = 1e-7
    joins = traj.join_t_s
    if joins.size:
        _, v0, a0 = traj.sample(joins - eps)
        _, v1, a1 = traj.sample(joins + eps)
        # turns below 1e-3 rad are not blended: the velocity may turn by that much at the join
        assert np.max(np.abs(v1 - v0)) < 1e-5 + 1e-3 * LIM.max_speed_mps
        assert np.max(np.abs(a1 - a0)) < 1e-5


# --- simplification of dense grid paths -----------------------------------------------------------

def _staircase() -> np.ndarray:
    """An 8-connected grid path (0.05 m cells) from (0, 0) to (3, 1): a 45-degree turn every few cells."""
    cells = [(0, 0)]
    x = y = 0
    while x < 60:
        x += 1
        y += int(y < 20 and x % 3 == 0)
        cells.append((x, y))
    return np.array(cells, dtype=float) * 0.05


def test_simplified_staircase_is_close_and_much_faster() -> None:
    dense = _staircase()
    simple = simplify_polyline(dense, tolerance_m=0.05)
    assert simple.shape[0] <= 4
    assert np.allclose(simple[[0, -1]], dense[[0, -1]])
    assert np.max(cross_track_error(simple, dense)) <= 0.05 + 1e-9
    assert smooth_path(simple).duration_s < 0.25 * smooth_path(dense).duration_s


def test_simplification_keeps_legs_free() -> None:
    f = np.linspace(0.0, 1.0, 31)[:, None]
    dense = np.vstack([f * [1.5, 0.3], [1.5, 0.3] + f[1:] * [1.5, -0.3]])  # a shallow bump, 0.05 m steps
    centre = np.array([1.5, 0.05])  # a small disc under the bump, on the straight shortcut

    def blocked(points: np.ndarray) -> np.ndarray:
        return np.linalg.norm(points - centre, axis=1) <= 0.1

    assert not np.any(blocked(dense))
    assert simplify_polyline(dense, tolerance_m=0.5).shape[0] == 2  # the naive shortcut crosses the disc
    free = simplify_polyline(dense, tolerance_m=0.5, occupancy=blocked)
    assert free.shape[0] == 3
    for a, b in zip(free[:-1], free[1:], strict=True):
        assert not np.any(blocked(a + np.linspace(0.0, 1.0, 400)[:, None] * (b - a)))
    with pytest.raises(ValueError, match="tolerance_m"):
        simplify_polyline(dense, tolerance_m=-1.0)


def test_simplify_never_cuts_the_corner_of_a_blocked_cell() -> None:
    """A shortcut that clips a blocked cell's corner by a few mm must be refused: the grid is tested
    exactly, cell by cell, as the planners test it (sampling the chord stepped over such slivers; seed 8
    of the default sweep then failed in smoothing with 'the polyline itself touches a blocked cell')."""
    from stereopath.planning.raster import segment_free

    grid = np.zeros((10, 10), dtype=bool)
    grid[5, 5] = True  # the cell x, y in [4.5, 5.5] m (cell 1 m, origin = centre of cell [0, 0])
    a, b = np.array([5.0, 4.005]), np.array([6.0, 5.005])  # the chord crosses the cell's corner (5.5, 4.5)
    via = np.array([6.3, 4.2])  # both legs through via stay clear of the cell
    path = np.array([a, via, b])
    rc = lambda p: (p[1], p[0])  # noqa: E731  (row = y, col = x here)
    assert segment_free(grid, *rc(a), *rc(via)) and segment_free(grid, *rc(via), *rc(b))
    assert not segment_free(grid, *rc(a), *rc(b))
    out = simplify_polyline(path, tolerance_m=5.0, occupancy=grid, cell_size_m=1.0, origin_m=(0.0, 0.0))
    np.testing.assert_array_equal(out, path)  # the via point stays
