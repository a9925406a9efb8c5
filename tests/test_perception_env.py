"""Perception against the ground truth of StereoPath-v0 scenes (fixed seeds).

One module-scoped fixture resets the env for 100 seeds and runs ``perceive`` on each; the tests
score the results against ``env.unwrapped.ground_truth()`` (tests only -- perception never sees it).

Truth on the perception grid: the default perception grid (0.0625 m cells, centres from -5 to 5 m)
coincides with the env's terrain grid, and the truth is looked up at each perception cell's centre
(nearest terrain cell), so no resampling error enters; both kind maps are scored: the geometric
``Terrain.kind_shape`` (today's targets) and the vehicle-aware ``Terrain.kind``. The true surface
height of a box cell is its top (the heightfield under the box's centre + the box height - 1 cm,
as the sim places it). The UGV's body is not in the truth heights: cells within 0.35 m of its
true position are left out of the height-error statistics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")
envs = pytest.importorskip("envs")
pytest.importorskip("stereopath.envs.stereo_path_env")

from relief_scenes import true_surface  # noqa: E402 (tests/ is on sys.path: conftest)

from stereopath.envs.truth import reachable_ground  # noqa: E402
from stereopath.perception import PerceptionConfig, perceive  # noqa: E402

N_SEEDS = 100  # start / goal detection
N_FULL = 24  # height map, traversability, single-image map
# the C-space grid against Terrain.kind over the N_FULL seeds, measured 0.98 / 0.72 (README "Perception on natural
# relief"): what it reaches, short of the geometric targets (see the strict xfail below)
# against the heading-aware truth (issue 21): 16 headings, the measured envelope (20.8 deg downhill) and exact
# wheel contacts make more cells fail at some heading than the worst-of-8 rule at 21 deg did; the same seeds
# measure recall 0.948, precision 0.668 (against the former truth 0.976 / 0.71, floors 0.97 / 0.68). Lowered
# for that change of the ruler, not of perception.
RECALL_VEH_BLOBS, PRECISION_VEH_BLOBS = 0.94, 0.65
SEED0 = 0


@dataclass
class Record:
    seed: int
    height_m: np.ndarray | None
    valid: np.ndarray | None
    obstacles: np.ndarray | None
    image_occupancy: np.ndarray | None
    true_surface: np.ndarray | None
    kind: np.ndarray | None  # the geometric kind map (Terrain.kind_shape)
    kind_vehicle: np.ndarray | None  # the vehicle-aware truth (Terrain.kind)
    centres: tuple[np.ndarray, np.ndarray] | None
    start: object
    start_error: str | None
    goal: object
    goal_error: str | None
    true_pose: np.ndarray
    true_goal: tuple[float, float]
    distractors: list
    boxes: list
    flags: tuple[str, ...]
    stereo_status: str
    vehicle_obstacles: np.ndarray | None = None  # the C-space grid (SceneModel.vehicle_obstacles)


def config_from_info(info: dict) -> PerceptionConfig:
    return PerceptionConfig.from_ugv_info(info["ugv"])


@pytest.fixture(scope="module")
def records() -> list[Record]:
    env = gym.make("StereoPath-v0")
    out: list[Record] = []
    try:
        for i in range(N_SEEDS):
            seed = SEED0 + i
            obs, info = env.reset(seed=seed)
            scene = perceive(obs["left"], obs["right"], info["calibration"], config_from_info(info))
            gt = env.unwrapped.ground_truth()
            full = i < N_FULL
            xs, ys = scene.grid.centres_m()
            pts = np.stack([xs.ravel(), ys.ravel()], axis=1)
            kind = kind_vehicle = None
            if full:
                rc = gt.world_to_cell(pts)  # the grids coincide: every centre is a terrain cell
                # failing cells and the ground they cut off (the vehicle grid marks what the UGV cannot reach;
                # the heading-aware truth keeps that ground as ground: envs.truth.reachable_ground)
                kind_vehicle = np.where(reachable_ground(gt.kind)[rc[:, 0], rc[:, 1]], 0,
                                        np.maximum(gt.kind_at(pts), 1)).reshape(xs.shape)
                kind = gt.kind_shape[rc[:, 0], rc[:, 1]].reshape(xs.shape)
            out.append(Record(
                seed, scene.height_m if full else None, scene.valid if full else None,
                scene.obstacles if full else None, scene.image_occupancy if full else None,
                true_surface(gt, xs, ys) if full else None, kind, kind_vehicle, (xs, ys) if full else None,
                scene.start, scene.start_error, scene.goal, scene.goal_error, np.asarray(gt.ugv_pose, float),
                gt.goal_xy_m, list(gt.distractors), list(gt.boxes), scene.reliability.flags, scene.status["stereo"],
                scene.vehicle_obstacles if full else None))
    finally:
        env.close()
    return out


def _angle_diff(a: float, b: float) -> float:
    return (a - b + math.pi) % (2 * math.pi) - math.pi


def test_start_detected_and_accurate(records: list[Record]) -> None:
    found = [r for r in records if r.start is not None]
    assert len(found) >= 99, [(r.seed, r.start_error) for r in records if r.start is None]
    pos = np.array([math.hypot(r.start.x_m - r.true_pose[0], r.start.y_m - r.true_pose[1]) for r in found])
    yaw = np.array([abs(math.degrees(_angle_diff(r.start.yaw_rad, r.true_pose[5]))) for r in found])
    assert pos.max() <= 0.03, f"start position error max {pos.max():.4f} m (median {np.median(pos):.4f})"
    assert yaw.max() <= 2.0, f"start heading error max {yaw.max():.2f} deg (median {np.median(yaw):.2f})"


def test_goal_detected_accurate_and_never_a_distractor(records: list[Record]) -> None:
    found = [r for r in records if r.goal is not None]
    assert len(found) >= 99, [(r.seed, r.goal_error) for r in records if r.goal is None]
    err = np.array([math.hypot(r.goal.x_m - r.true_goal[0], r.goal.y_m - r.true_goal[1]) for r in found])
    assert err.max() <= 0.03, f"goal centre error max {err.max():.4f} m (median {np.median(err):.4f})"
    for r in found:
        for d in r.distractors:
            assert math.hypot(r.goal.x_m - d.center_xy_m[0], r.goal.y_m - d.center_xy_m[1]) > d.radius_m


def test_height_map_accuracy_and_coverage(records: list[Record]) -> None:
    med, p95, cov = [], [], []
    for r in records[:N_FULL]:
        xs, ys = r.centres
        not_ugv = np.hypot(xs - r.true_pose[0], ys - r.true_pose[1]) > 0.35
        use = r.valid & not_ugv
        e = np.abs(r.height_m - r.true_surface)[use]
        med.append(np.median(e))
        p95.append(np.percentile(e, 95))
        cov.append(r.valid.mean())
    assert max(med) <= 0.035, f"median abs height error per seed: max {max(med):.4f} m"
    assert max(p95) <= 0.12, f"95th percentile per seed: max {max(p95):.4f} m"
    assert min(cov) >= 0.95, f"valid coverage per seed: min {min(cov):.4f}"


def test_traversability_recall_and_precision(records: list[Record]) -> None:
    tp = fn = fp = 0
    for r in records[:N_FULL]:
        truth = r.kind != 0
        tp += int((r.obstacles & truth).sum())
        fn += int((~r.obstacles & truth).sum())
        fp += int((r.obstacles & ~truth).sum())
    recall, precision = tp / (tp + fn), tp / (tp + fp)
    assert recall >= 0.98, f"obstacle recall {recall:.4f} (pooled over {N_FULL} seeds)"
    assert precision >= 0.90, f"obstacle precision {precision:.4f} (pooled over {N_FULL} seeds)"


def _pooled(pairs) -> tuple[float, float]:
    tp = fn = fp = 0
    for obs, truth in pairs:
        tp += int((obs & truth).sum())
        fn += int((~obs & truth).sum())
        fp += int((obs & ~truth).sum())
    return tp / (tp + fn), tp / (tp + fp)


@pytest.mark.xfail(strict=True, reason="issue 13 item 5: against the vehicle-aware truth (a C-space map of the UGV's "
                   "centre) the geometric grid's recall is 0.68; the C-space grid (the UGV's rule on the perceived "
                   "heights) reaches recall 0.98 but precision 0.72 (0.87 when the boxes' own C-space counts as "
                   "obstacle): README, Perception on natural relief")
def test_traversability_against_the_vehicle_aware_truth(records: list[Record]) -> None:
    """Today's targets (recall >= 0.98, precision >= 0.90) against the new map, ``Terrain.kind``, for the
    vehicle-aware grid (``SceneModel.vehicle_obstacles``)."""
    recall, precision = _pooled((r.vehicle_obstacles, r.kind_vehicle != 0) for r in records[:N_FULL])
    assert recall >= 0.98, f"obstacle recall {recall:.4f} against the vehicle-aware truth"
    assert precision >= 0.90, f"obstacle precision {precision:.4f} against the vehicle-aware truth"


def test_vehicle_grid_finds_the_vehicle_aware_obstacles(records: list[Record]) -> None:
    """What the C-space grid reaches against ``Terrain.kind`` (pooled over the seeds), and that it finds
    more of it than the geometric grid (recall 0.68)."""
    recall, precision = _pooled((r.vehicle_obstacles, r.kind_vehicle != 0) for r in records[:N_FULL])
    geo_recall, _ = _pooled((r.obstacles, r.kind_vehicle != 0) for r in records[:N_FULL])
    assert recall >= RECALL_VEH_BLOBS and recall >= geo_recall + 0.2, (recall, geo_recall)
    assert precision >= PRECISION_VEH_BLOBS, f"precision {precision:.4f} (recall {recall:.4f})"


def test_ugv_and_goal_never_obstacles(records: list[Record]) -> None:
    for r in records[:N_FULL]:
        xs, ys = r.centres
        ugv = np.hypot(xs - r.true_pose[0], ys - r.true_pose[1]) <= 0.25
        goal = np.hypot(xs - r.true_goal[0], ys - r.true_goal[1]) <= 0.30
        assert not (r.obstacles & ugv).any(), f"seed {r.seed}: UGV cells marked as obstacles"
        assert not (r.obstacles & goal).any(), f"seed {r.seed}: goal cells marked as obstacles"
        assert not (r.image_occupancy & ugv).any() and not (r.image_occupancy & goal).any()


def test_single_image_map_sees_boxes_not_relief(records: list[Record]) -> None:
    box_found = box_total = 0
    for r in records[:N_FULL]:
        box = r.kind == 3
        box_found += int((r.image_occupancy & box).sum())
        box_total += int(box.sum())
        relief = (r.kind == 1) | (r.kind == 2)
        # a box's top falls on the ground plane outwards of its footprint (depth-blind projection):
        # relief cells are only allowed under that spill, within 0.3 m of a box
        xs, ys = r.centres
        near_box = np.zeros_like(relief)
        for b in r.boxes:
            near_box |= np.hypot(xs - b.center_xy_m[0], ys - b.center_xy_m[1]) <= 0.5 * math.hypot(*b.size_xy_m) + 0.3
        assert not (r.image_occupancy & relief & ~near_box).any(), f"seed {r.seed}: image map marks relief"
    assert box_found / box_total >= 0.95, f"single-image map finds {box_found / box_total:.3f} of box cells"


def test_default_scenes_are_flagged_reliable(records: list[Record]) -> None:
    unreliable = [(r.seed, r.flags) for r in records[:N_FULL] if r.flags]
    assert not unreliable, unreliable
    assert all(r.stereo_status == "ok" for r in records[:N_FULL])


# --- robustness: the truth differs from the calibration the agent receives -------------------------------
ROBUSTNESS = [
    ("noise", {"image_noise_std": 8.0}),
    ("baseline", {"baseline_error_m": 0.05}),
    ("jitter", {"camera_jitter_m": 0.01, "camera_jitter_deg": 0.1}),
    ("strong_jitter", {"camera_jitter_m": 0.02, "camera_jitter_deg": 0.5}),
]


@pytest.fixture(scope="module")
def robustness_scenes() -> dict:
    out = {}
    for name, opts in ROBUSTNESS:
        env = gym.make("StereoPath-v0", **opts)
        try:
            obs, info = env.reset(seed=5)
            scene = perceive(obs["left"], obs["right"], info["calibration"], config_from_info(info))
            gt = env.unwrapped.ground_truth()
            xs, ys = scene.grid.centres_m()
            rc = gt.world_to_cell(np.stack([xs.ravel(), ys.ravel()], axis=1))
            kind = gt.kind_shape[rc[:, 0], rc[:, 1]].reshape(xs.shape)  # the geometric map (today's targets)
            out[name] = (scene, np.asarray(gt.ugv_pose, float), gt.goal_xy_m, true_surface(gt, xs, ys), kind)
        finally:
            env.close()
    return out


def _scores(item) -> tuple[float, float, float]:
    scene, _, _, surface, kind = item
    err = float(np.median(np.abs(scene.height_m - surface)[scene.valid]))
    truth = kind != 0
    tp = (scene.obstacles & truth).sum()
    return err, tp / truth.sum(), tp / max(scene.obstacles.sum(), 1)


def test_noise_degrades_gracefully_and_is_flagged(robustness_scenes: dict) -> None:
    scene, pose, goal, *_ = robustness_scenes["noise"]
    err, recall, precision = _scores(robustness_scenes["noise"])
    assert scene.start is not None and scene.goal is not None
    assert err < 0.05 and recall > 0.9 and precision > 0.8, (err, recall, precision)
    assert scene.reliability.image_noise_grey > 3.0
    assert "high_matching_residual" in scene.reliability.flags


def test_baseline_error_is_detected_and_relevelled(robustness_scenes: dict) -> None:
    scene, pose, goal, *_ = robustness_scenes["baseline"]
    err, recall, precision = _scores(robustness_scenes["baseline"])
    assert "ground_plane_offset_corrected" in scene.reliability.flags
    assert abs(scene.reliability.ground_offset_m) > 0.3  # what the calibration alone would have said
    assert err < 0.05 and recall > 0.95, (err, recall, precision)
    assert math.hypot(scene.start.x_m - pose[0], scene.start.y_m - pose[1]) < 0.03


def test_jitter_is_detected_and_corrected(robustness_scenes: dict) -> None:
    scene, pose, goal, *_ = robustness_scenes["jitter"]
    err, recall, precision = _scores(robustness_scenes["jitter"])
    assert any(f.startswith("epipolar_misaligned") for f in scene.reliability.flags)
    assert scene.reliability.epipolar is not None and scene.reliability.epipolar.corrected
    assert err < 0.05 and recall > 0.9, (err, recall, precision)


def test_strong_jitter_is_flagged_unreliable(robustness_scenes: dict) -> None:
    scene = robustness_scenes["strong_jitter"][0]
    assert not scene.reliability.reliable
    assert {"high_matching_residual", "height_noise_above_capability"} & set(scene.reliability.flags)


# --- the CLI on a rendered pair, with and without the marker ---------------------------------------------
def _write_pair(tmp: Path, left: np.ndarray, right: np.ndarray, cal: dict) -> None:
    import json

    import cv2

    cv2.imwrite(str(tmp / "left.png"), cv2.cvtColor(left, cv2.COLOR_RGB2BGR))
    cv2.imwrite(str(tmp / "right.png"), cv2.cvtColor(right, cv2.COLOR_RGB2BGR))
    plain = {k: (np.asarray(v).tolist() if isinstance(v, (np.ndarray, tuple)) else v) for k, v in cal.items()}
    (tmp / "calib.json").write_text(json.dumps(plain))


def test_cli_on_rendered_pairs(tmp_path) -> None:
    import json

    import cv2

    from stereopath.cli import main

    env = gym.make("StereoPath-v0")
    try:
        obs, info = env.reset(seed=3)
        gt = env.unwrapped.ground_truth()
        cal = info["calibration"]
        _write_pair(tmp_path, obs["left"], obs["right"], cal)
        out = tmp_path / "out"
        assert main(["perceive", str(tmp_path / "left.png"), str(tmp_path / "right.png"), "--calib",
                     str(tmp_path / "calib.json"), "--out", str(out), "--arena-size", "10"]) == 0
        scene = json.loads((out / "scene.json").read_text())
        assert scene["start"] is not None and scene["goal"] is not None and scene["not_found"] == []
        assert math.hypot(scene["start"]["x_m"] - gt.ugv_pose[0], scene["start"]["y_m"] - gt.ugv_pose[1]) < 0.03
        disp = np.load(out / "disparity.npy")
        assert disp.shape == obs["left"].shape[:2] and disp.dtype == np.float32
        assert (out / "overlay.png").exists() and np.load(out / "depth.npy").shape == disp.shape
        # the same pair with the UGV painted over (earth-tone grey in both views): no start, exit 0
        left, right = obs["left"].copy(), obs["right"].copy()
        u, v = scene["start"]["centre_px"]
        d = float(np.nanmedian(disp[int(v) - 3:int(v) + 4, int(u) - 3:int(u) + 4]))
        cv2.circle(left, (int(round(u)), int(round(v))), 16, (120, 110, 90), -1)
        cv2.circle(right, (int(round(u - d)), int(round(v))), 16, (120, 110, 90), -1)
        _write_pair(tmp_path, left, right, cal)
        out2 = tmp_path / "out2"
        assert main(["perceive", str(tmp_path / "left.png"), str(tmp_path / "right.png"), "--calib",
                     str(tmp_path / "calib.json"), "--out", str(out2), "--arena-size", "10"]) == 0
        scene2 = json.loads((out2 / "scene.json").read_text())
        assert scene2["start"] is None and "start" in scene2["not_found"] and scene2["start_error"]
        assert scene2["goal"] is not None
        assert np.isfinite(np.load(out2 / "disparity.npy")).mean() > 0.4
    finally:
        env.close()
