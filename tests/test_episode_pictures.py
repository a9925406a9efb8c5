"""Pictures a person can read alone (issue 26 item 6): the episode overlay's legend names every mark, one
colour per meaning, a metre scale bar, the plan over the driven trace; trajectory.png shades the turns
on the spot. A fake record (no episode: no PyBullet, no perception) on a real rig's calibration."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from stereopath.envs.cameras import make_rig
from stereopath.envs.terrain import DISTRACTOR_RGB, GOAL_RGB
from stereopath.episode import (
    OVERLAY_MARKS,
    SCALE_BAR_CHOICES_M,
    SCENE_ENTRIES,
    EpisodeRecord,
    _px,
    draw_trajectory_plot,
    left_camera,
    render_overlay,
    turn_in_place_intervals,
)

SIZE_PX = 400
PLAN = np.array([[-3.0, -2.0], [0.0, -2.0], [3.0, 1.0]])  # the first leg runs along image row v = const


def _record(full: bool = True) -> EpisodeRecord:
    calib = make_rig(np.array([0.0, 0.0, 12.0]), 0.2, 60.0, SIZE_PX, SIZE_PX).calibration()
    mask = np.zeros((100, 100), bool)
    mask[60:70, 60:70] = True
    scene = SimpleNamespace(grid=SimpleNamespace(origin_m=(-5.0, -5.0), cell_size_m=0.1), obstacles=mask,
                            vehicle_obstacles=np.roll(mask, 5, axis=0), height_at=lambda xy: np.zeros(len(xy)))
    feats = {"image_corners_px": np.array([[20.0, 380.0]]), "disparity_corners_px": np.array([[300.0, 300.0]]),
             "segment_endpoints_px": np.array([[330.0, 60.0]])}
    dense = np.vstack([np.linspace(PLAN[i], PLAN[i + 1], 40) for i in range(len(PLAN) - 1)])
    agent = SimpleNamespace(
        features_px=lambda: feats if full else {}, scene=scene if full else None,
        status=SimpleNamespace(vehicle_map="margin 0.19 m"),
        plan=SimpleNamespace(success=True, waypoints_m=PLAN) if full else None,
        trajectory=SimpleNamespace(pos_m=dense + [0.0, 0.6]) if full else None,
        start_pose=np.array([-3.0, -2.0, 0.0]), goal_xy=np.array([3.0, 1.0]))
    left = np.full((SIZE_PX, SIZE_PX, 3), 128, np.uint8)
    true_xy = list(dense) if full else []  # driven exactly along the plan: the plan must stay on top
    return EpisodeRecord(left=left, calibration=calib, agent=agent, true_xy=true_xy, n_distractors=2 if full else 0)


def test_every_mark_has_a_legend_entry_and_its_own_colour():
    ov = render_overlay(_record())
    assert ov.legend == list(OVERLAY_MARKS) + list(SCENE_ENTRIES)  # all marks drawn, all named
    colours = [c for c, _ in OVERLAY_MARKS.values()]
    assert len(set(colours)) == len(colours)  # one colour per meaning
    scene_bgr = {tuple(GOAL_RGB[::-1]), tuple(DISTRACTOR_RGB[::-1])}
    assert not scene_bgr & set(colours)  # no mark looks like the scene's own discs


def test_the_legend_names_only_what_is_drawn():
    ov = render_overlay(_record(full=False))
    assert ov.legend == ["start (marker)", "goal (perceived)", "goal disc (in the scene)"]


def test_the_scale_bar_is_a_round_length_at_the_ground_scale():
    rec = _record()
    ov = render_overlay(rec)
    cam = left_camera(rec.calibration)
    px_per_m = float(np.linalg.norm(np.diff(_px(cam, np.array([[0.0, 0.0], [1.0, 0.0]])), axis=0)))
    assert ov.scale_bar_m in SCALE_BAR_CHOICES_M
    assert ov.scale_bar_m == min(SCALE_BAR_CHOICES_M, key=lambda m: abs(m * px_per_m - SIZE_PX / 5))
    assert ov.scale_bar_px == round(ov.scale_bar_m * px_per_m)
    u0, v0 = ov.scale_bar_origin_px
    img = ov.image
    assert tuple(img[v0, u0 + 2]) == (255, 255, 255)  # the first half white, the second black
    assert tuple(img[v0, u0 + ov.scale_bar_px - 2]) == (0, 0, 0)


def test_the_plan_is_drawn_over_the_driven_trace():
    rec = _record()
    ov = render_overlay(rec)
    cam = left_camera(rec.calibration)
    plan_bgr = OVERLAY_MARKS["plan (waypoints)"][0]
    driven_bgr = OVERLAY_MARKS["driven (true)"][0]
    a, b = _px(cam, PLAN[:2])  # the first leg, between two waypoint dots
    for f in (0.3, 0.5, 0.7):
        u, v = np.round(a + f * (b - a)).astype(int)
        assert tuple(ov.image[v, u]) == plan_bgr  # on the common line: the plan
        column = [tuple(px) for px in ov.image[v - 4:v + 5, u]]
        assert driven_bgr in column  # beside it, the wider trace still shows


def test_turn_in_place_intervals():
    t = np.arange(60) * 0.05
    v = np.r_[np.zeros(20), np.full(20, 0.5), np.zeros(20)]
    w = np.r_[np.full(20, 1.0), np.full(20, 0.2), np.zeros(10), np.full(10, -0.8)]
    assert turn_in_place_intervals(t, v, w) == [(0.0, pytest.approx(1.0)), (pytest.approx(2.5), pytest.approx(3.0))]
    assert turn_in_place_intervals(t, np.full(60, 0.5), w) == []
    with pytest.raises(ValueError, match="w_cmd_radps"):
        turn_in_place_intervals(t, v, w[:-1])


def test_trajectory_plot_shades_the_turn_on_the_spot(tmp_path):
    rec = _record()
    n = len(rec.true_xy)
    rec.t_s = list(np.arange(n) * 0.05)
    rec.v_cmd = [0.0] * 10 + [0.5] * (n - 10)
    rec.w_cmd = [1.2] * 10 + [0.0] * (n - 10)
    rec.true_yaw = rec.est_yaw = list(np.linspace(0.0, 1.0, n))
    rec.agent.trajectory = SimpleNamespace(pos_m=np.array(rec.true_xy), t_s=np.array(rec.t_s),
                                           speed_mps=np.full(n, 0.5))
    path = tmp_path / "trajectory.png"
    turns = draw_trajectory_plot(rec, path)
    assert turns == [(0.0, pytest.approx(0.5))]
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
