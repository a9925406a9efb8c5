"""Physical events (issue 21, item 3): the detector on synthetic feeds, the env in real PyBullet, the columns.

The detector (``envs/physical_events.py``) is fed as the env feeds it, once per physics step at 240 Hz.
The env tests build user heightmaps whose geometry makes the event certain: a 0.5 m tall block (no
wheel climbs it: the UGV driven into it stops), and a 19 deg ramp down onto flat ground (the grade
changes by more than the 11.7 deg approach angle, so the nose must strike the flat before the wheels
reach it).
"""

from __future__ import annotations

import csv
import math
from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest

import stereopath  # noqa: F401  (registers StereoPath-v0)
from stereopath import bench, report
from stereopath.envs import physical_events as pe
from stereopath.envs.physical_events import EVENT_KINDS, PhysicalEventDetector
from stereopath.envs.scoring import Score
from stereopath.envs.terrain import GROUND
from stereopath.episode import METRIC_FIELDS, _metrics

HZ = 240
DT = 1.0 / HZ
LEVEL = np.eye(3)
SMALL = dict(image_width_px=320, image_height_px=320, tracking_roi_px=128, tracking_hz=0.0)


def _rot(yaw_rad: float = 0.0, tilt_deg: float = 0.0) -> np.ndarray:
    """Rz(yaw) Ry(tilt): heading yaw, pitched by tilt."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    ct, st = math.cos(math.radians(tilt_deg)), math.sin(math.radians(tilt_deg))
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ np.array([[ct, 0, st], [0, 1, 0], [-st, 0, ct]])


_STATE: dict[int, dict] = {}  # the body's (xy, yaw) per detector between feeds


def _feed(det: PhysicalEventDetector, steps: int, *, v: float = 0.3, speed: float | None = None, yaw_rate: float = 0.0,
          tilt_deg: float = 0.0, wheels: tuple[bool, bool] = (True, True), chassis: bool = False,
          state: dict | None = None) -> list[str]:
    """``steps`` physics steps commanded at ``v`` [m/s], the body moving at ``speed`` (default ``v``) along
    its heading while turning at ``yaw_rate`` [rad/s], from where the last feed of ``det`` left it (or
    from ``state``); returns the kinds entered."""
    st = state if state is not None else _STATE.setdefault(id(det), {"xy": np.zeros(2), "yaw": 0.0})
    speed = v if speed is None else speed
    entered: list[str] = []
    for _ in range(steps):
        st["yaw"] += yaw_rate * DT
        st["xy"] = st["xy"] + speed * DT * np.array([math.cos(st["yaw"]), math.sin(st["yaw"])])
        entered += det.update(st["xy"], _rot(st["yaw"], tilt_deg), wheels, chassis, v)
    return entered


def test_detector_constants_are_the_benchmarks_criteria() -> None:
    assert (pe.STALL_WINDOW_S, pe.STALL_MIN_M, pe.TIP_DEG, pe.WHEEL_LOSS_S, pe.BODY_CONTACT_S, pe.CONTACT_M) == \
        (2.0, 0.10, 40.0, 0.25, 0.1, 0.001)
    assert EVENT_KINDS == ("stall", "tip", "wheel_loss", "body_contact")
    assert pe.STALL_COMMANDED_M <= 0.3 * pe.STALL_WINDOW_S  # the benchmark's 0.3 m/s drive always qualifies


def test_normal_driving_turning_in_place_and_standing_record_no_event() -> None:
    det = PhysicalEventDetector(DT)
    st = {"xy": np.zeros(2), "yaw": 0.0}
    assert _feed(det, 10 * HZ, v=0.3, yaw_rate=0.2, state=st) == []  # driving a curve at the commanded speed
    assert _feed(det, 10 * HZ, v=0.0, speed=0.0, yaw_rate=1.0, state=st) == []  # turning in place
    assert _feed(det, 10 * HZ, v=0.0, speed=0.0, state=st) == []  # standing still
    # creeping: commanded 0.05 m/s (0.1 m per window, under STALL_COMMANDED_M), not moving: no stall
    assert _feed(det, 10 * HZ, v=0.05, speed=0.0, state=st) == []
    assert det.counts == dict.fromkeys(EVENT_KINDS, 0) and not det.any_event


def test_stall_fires_once_per_stuck_episode_and_again_after_it_clears() -> None:
    det = PhysicalEventDetector(DT)
    st = {"xy": np.zeros(2), "yaw": 0.0}
    _feed(det, 3 * HZ, state=st)  # moving: no stall
    stuck = _feed(det, 10 * HZ, speed=0.0, state=st)  # commanded 0.3 m/s, stuck for 10 s: one stall
    assert stuck == ["stall"] and det.counts["stall"] == 1
    assert _feed(det, 3 * HZ, state=st) == [] and not det.active["stall"]  # moving again clears it
    assert _feed(det, 3 * HZ, speed=0.0, state=st) == ["stall"] and det.counts["stall"] == 2
    # sliding back while commanded forward is negative progress: a stall, though the body moves 0.3 m
    det2 = PhysicalEventDetector(DT)
    assert _feed(det2, 2 * HZ + 1, v=0.3, speed=-0.15) == ["stall"]
    # reversing as commanded is progress
    assert _feed(PhysicalEventDetector(DT), 5 * HZ, v=-0.3, speed=-0.3) == []


def test_stall_with_a_path_coordinate_is_the_benchmarks_rule() -> None:
    """Fed the benchmark's progress at 0.3 m/s: a stall iff less than 0.10 m of progress in 2.0 s (480 steps)."""
    for rate, want in ((0.10 / 2.0 * 0.999, True), (0.10 / 2.0 * 1.001, False)):
        det = PhysicalEventDetector(DT)
        fired_at = None
        for k in range(3 * HZ):
            if det.update((0.0, 0.0), LEVEL, (True, True), False, 0.3, progress_m=rate * k * DT) and fired_at is None:
                fired_at = k
        assert (fired_at is not None) == want
        if want:
            assert fired_at == 2 * HZ  # the first step with a full 2.0 s window behind it


def test_tip_counts_entries() -> None:
    det = PhysicalEventDetector(DT)
    assert _feed(det, HZ, tilt_deg=39.0) == []
    assert _feed(det, HZ, tilt_deg=41.0) == ["tip"]  # one entry, however long it stays tipped
    assert _feed(det, 10, tilt_deg=10.0) == [] and _feed(det, 10, tilt_deg=45.0) == ["tip"]
    assert det.counts["tip"] == 2 and det.max_tilt_deg == pytest.approx(45.0)


def test_wheel_loss_needs_a_quarter_second_in_a_row() -> None:
    det = PhysicalEventDetector(DT)
    n = round(pe.WHEEL_LOSS_S * HZ)  # 60 steps
    assert _feed(det, n - 1, wheels=(False, True)) == []
    assert _feed(det, 1, wheels=(True, True)) == []  # contact again: the count restarts
    assert _feed(det, n - 1, wheels=(True, False)) == []
    assert _feed(det, 1, wheels=(True, False)) == ["wheel_loss"]
    assert _feed(det, 3 * HZ, wheels=(False, False)) == []  # still lost: the same entry
    _feed(det, 1)
    assert _feed(det, n, wheels=(False, True)) == ["wheel_loss"] and det.counts["wheel_loss"] == 2


def test_body_contact_needs_a_tenth_of_a_second_in_a_row() -> None:
    det = PhysicalEventDetector(DT)
    n = round(pe.BODY_CONTACT_S * HZ)  # 24 steps
    for _ in range(5):  # brief touches (a bump) never add up
        assert _feed(det, n - 1, chassis=True) == [] and _feed(det, 1) == []
    assert _feed(det, n, chassis=True) == ["body_contact"]
    assert _feed(det, 2 * HZ, chassis=True) == []
    _feed(det, 1)
    assert _feed(det, n, chassis=True) == ["body_contact"] and det.counts == {
        "stall": 0, "tip": 0, "wheel_loss": 0, "body_contact": 2}


def test_score_has_exactly_the_four_event_keys() -> None:
    assert set(Score().as_dict()["physical_events"]) == set(EVENT_KINDS)


# --- the env, in PyBullet ------------------------------------------------------------------------------
N, CELL = 97, 0.0625  # a 6 m arena
_X, _Y = np.meshgrid(-3.0 + CELL * np.arange(N), -3.0 + CELL * np.arange(N))


def _env(h: np.ndarray) -> gym.Env:
    return gym.make("StereoPath-v0", heightmap=h, heightmap_cell_m=CELL, arena_size_m=6.0, altitude_m=8.0, **SMALL)


def test_driving_into_a_tall_block_stalls_once_and_turning_in_place_adds_no_stall() -> None:
    h = np.where((np.abs(_X) <= 0.6) & (np.abs(_Y) <= 0.6), 0.5, 0.0)  # a 1.2 m block, 0.5 m tall
    env = _env(h)
    _, info = env.reset(seed=0)
    assert info["score"]["physical_events"] == dict.fromkeys(EVENT_KINDS, 0)
    g = env.unwrapped.ground_truth().goal_xy_m
    side = 1.0 if g[0] < 0 else -1.0  # drive at the face away from the goal
    env.reset(seed=0, options={"ugv_pose": (-side * 1.2, 0.0, 0.0 if side > 0 else math.pi)})  # 0.6 m before it
    for _ in range(100):  # 5 s at 0.3 m/s: 1.5 m commanded, 0.6 m of room
        _, _, term, trunc, info = env.step(np.array([0.3, 0.0]))
        assert not (term or trunc)
    ev = info["score"]["physical_events"]
    assert tuple(ev) == EVENT_KINDS
    assert ev["stall"] == 1  # stuck for ~2.5 s: one entry
    assert abs(env.unwrapped.sim.ugv_pose()[0]) > 0.6 + 0.15  # it is outside the block
    assert ev["tip"] == 0 and env.unwrapped.sim.ugv_tilt_deg() < pe.TIP_DEG  # upright against it
    for _ in range(60):  # 3 s turning in place: commanded no forward travel, no new stall
        _, _, term, trunc, info = env.step(np.array([0.0, 1.0]))
    assert info["score"]["physical_events"]["stall"] == 1
    env.close()


def test_an_event_on_the_way_makes_reaching_the_goal_no_success() -> None:
    """A plateau 0.15 m up, its edge a 19 deg ramp; the UGV drives down it onto the flat towards a goal
    there. The truth's kind map is set to ground everywhere (no truth collision is possible), so the only
    failure is physical: the nose strikes the flat at the ramp's foot."""
    rise, slope = 0.15, math.radians(19.0)
    h = np.clip(_X * math.tan(slope), 0.0, rise)
    env = _env(h)
    for seed in range(40):  # a scene whose goal lies on the flat, well away from the ramp and the edges
        env.reset(seed=seed)
        g = np.array(env.unwrapped.ground_truth().goal_xy_m)
        if g[0] < -0.8 and abs(g[1]) < 2.2:
            break
    else:
        raise AssertionError("no goal on the flat in 40 seeds")
    env.reset(seed=seed, options={"ugv_pose": (1.0 + rise / math.tan(slope), float(g[1]), math.pi)})
    gt = env.unwrapped.ground_truth()
    gt.kind[:] = GROUND
    gt.heading_ok[:] = (1 << gt.n_headings) - 1  # every heading passes everywhere
    for _ in range(400):  # 0.3 m/s, steered at the goal from the true pose (a scripted test driver)
        x, y, yaw = env.unwrapped.sim.ugv_pose()[[0, 1, 5]]
        err = math.atan2(g[1] - y, g[0] - x) - yaw
        _, _, term, trunc, info = env.step(np.array([0.3, np.clip(2.0 * math.atan2(math.sin(err), math.cos(err)),
                                                                  -1.0, 1.0)]))
        if term or trunc:
            break
    score = info["score"]
    assert info["termination"] == "goal_reached"
    assert score["collisions"] == {"pit": 0, "hill": 0, "box": 0}
    assert set(score["physical_events"]) == set(EVENT_KINDS)
    assert score["physical_events"]["body_contact"] >= 1
    assert score["reached_goal"] is True and score["success"] is False and score["barn_score"] == 0.0
    env.close()


# --- metrics, CSV, summary ------------------------------------------------------------------------------
def test_metrics_and_csv_carry_the_four_counts_after_collisions_box() -> None:
    i = METRIC_FIELDS.index("collisions_box")
    block = ("events_stall", "events_tip", "events_wheel_loss", "events_body_contact")
    assert METRIC_FIELDS[i + 1:i + 5] == block
    assert set(block) <= set(bench.csv_fields())
    score = Score(physical_events={"stall": 2, "tip": 0, "wheel_loss": 1, "body_contact": 3}).as_dict()
    status = SimpleNamespace(perception_s=0.0, planning_s=0.0, smoothing_s=0.0, vehicle_map="off")
    m = _metrics(0, "astar", "stereo", "default", score, None, SimpleNamespace(trajectory=None), status,
                 SimpleNamespace(true_xy=[], est_xy=[]), 0)
    assert [m[f] for f in block] == [2, 0, 1, 3]
    assert m["physical_events"] == score["physical_events"]


def test_a_csv_without_the_event_columns_is_refused_on_resume(tmp_path) -> None:
    old = [f for f in bench.csv_fields() if not f.startswith("events_")]
    path = tmp_path / bench.CSV_NAME
    with open(path, "w", newline="") as fh:
        csv.writer(fh, lineterminator="\n").writerow(old)
    assert "without the physical event columns" in bench.csv_columns_problem(path)
    with pytest.raises(ValueError, match=r"physical event columns.*--out"):
        bench.CsvAppender(path, bench.csv_fields())


def test_summary_reports_the_truth_physics_agreement() -> None:
    def row(seed: int, pit: int, hill: int, events: tuple[int, int, int, int] | None) -> dict:
        r = {"seed": str(seed), "planner": "astar", "map": "stereo", "difficulty": "default", "settings": "{}",
             "success": "False", "error": "", "collisions_pit": str(pit), "collisions_hill": str(hill),
             "collisions_box": "0", "reason": "goal_reached"}
        if events is not None:
            r |= {f"events_{k}": str(v) for k, v in zip(EVENT_KINDS, events, strict=True)}
        return report.typed_row(r)

    rows = [row(0, 1, 0, (0, 0, 0, 0)), row(1, 0, 2, (0, 0, 0, 0)),  # truth only
            row(2, 0, 0, (0, 0, 0, 1)),  # physics only
            row(3, 1, 0, (1, 0, 0, 1)),  # both
            row(4, 0, 0, (0, 0, 0, 0)), row(5, 0, 0, None)]  # neither; not recorded
    g = report.truth_physics_agreement(rows)
    got = (g["truth_only"], g["physics_only"], g["both"], g["neither"], g["n"], g["not_recorded"])
    assert got == (2, 1, 1, 1, 5, 1)
    assert (g["stall"], g["body_contact"]) == (1, 2)
    text = report.summary_markdown(rows)
    assert "Truth vs physics, episode by episode" in text
    assert "| **all** | | | | 5 | 2 | 1 | 1 | 1 | 1 | 0 | 0 | 2 | 1 |" in text
