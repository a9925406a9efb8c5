"""Closed loop on the real env: success rates, the paper's premise, localisation and tracking errors.

Fixed seeds 0..19 at the default difficulty; episodes run in two processes (the machine's two cores).
"""

from __future__ import annotations

import math
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context

import gymnasium as gym
import numpy as np
import pytest

import stereopath  # noqa: F401  (registers StereoPath-v0)
from stereopath.control.agent import Agent, AgentConfig
from stereopath.episode import run_episode

SEEDS = tuple(range(20))
COMBOS = (("image_based", "stereo"), ("astar", "image"), ("astar", "stereo"))
# wall-clock figures (compile_s: the first run in a process compiles numba kernels)
TIMING = {"wall_s", "perception_s", "planning_s", "smoothing_s", "compile_s"}


def _episode(job: tuple[str, str, int, bool]) -> dict:
    planner, map_kind, seed, true_pose = job
    metrics, rec = run_episode(seed, planner, map_kind, track_true_pose=true_pose)
    # per-step errors for pooled RMSEs (evaluation: the truth is read here, never by the agent)
    true_xy = np.array(rec.true_xy).reshape(-1, 2)
    est_xy = np.array(rec.est_xy).reshape(-1, 2)
    metrics["_loc_err"] = np.linalg.norm(est_xy - true_xy, axis=1).tolist()
    metrics["_yaw_err"] = np.angle(np.exp(1j * (np.array(rec.est_yaw) - np.array(rec.true_yaw)))).tolist()
    if rec.agent.trajectory is not None and len(true_xy):
        from stereopath.control.metrics import cross_track_error

        metrics["_cte"] = cross_track_error(rec.agent.trajectory.pos_m, true_xy).tolist()
    else:
        metrics["_cte"] = []
    return metrics


@pytest.fixture(scope="module")
def results() -> dict[tuple[str, str, bool], list[dict]]:
    jobs = [(p, m, s, False) for p, m in COMBOS for s in SEEDS]
    jobs += [("image_based", "stereo", s, True) for s in SEEDS[:10]]
    with ProcessPoolExecutor(max_workers=2, mp_context=get_context("spawn")) as pool:
        out = list(pool.map(_episode, jobs))
    grouped: dict[tuple[str, str, bool], list[dict]] = {}
    for job, m in zip(jobs, out, strict=True):
        grouped.setdefault((job[0], job[1], job[3]), []).append(m)
    return grouped


def _relief_rate(rows: list[dict]) -> float:
    return float(np.mean([(r["collisions_pit"] + r["collisions_hill"]) > 0 for r in rows]))


def _success_rate(rows: list[dict]) -> float:
    return float(np.mean([r["success"] for r in rows]))


def _why(rows: list[dict]) -> str:
    return "; ".join(f"seed {r['seed']}: {r['reason']}" for r in rows if not r["success"])


def test_default_pipeline_succeeds_and_avoids_relief(results):
    rows = results[("image_based", "stereo", False)]
    assert _success_rate(rows) >= 0.90, _why(rows)
    assert _relief_rate(rows) <= 0.05


def test_depth_blind_astar_falls_into_what_it_cannot_see(results):
    blind = results[("astar", "image", False)]
    default = results[("image_based", "stereo", False)]
    assert _relief_rate(blind) >= 0.30
    assert _relief_rate(blind) >= 3 * _relief_rate(default)


def test_depth_aware_astar_succeeds(results):
    rows = results[("astar", "stereo", False)]
    assert _success_rate(rows) >= 0.90, _why(rows)


def _pooled_rms(rows: list[dict], key: str) -> float:
    vals = np.concatenate([np.asarray(r[key], float) for r in rows if len(r[key])])
    return float(math.sqrt(np.mean(vals**2)))


def test_localisation_error_against_truth(results):
    rows = [r for r in results[("image_based", "stereo", False)] if r["steps"] > 0]
    assert _pooled_rms(rows, "_loc_err") <= 0.05
    assert math.degrees(_pooled_rms(rows, "_yaw_err")) <= 2.0


def test_tracking_error_with_true_pose_and_with_ekf(results):
    true_rows = [r for r in results[("image_based", "stereo", True)] if r["_cte"]]
    assert _pooled_rms(true_rows, "_cte") <= 0.05
    assert max(max(r["_cte"]) for r in true_rows) <= 0.15
    ekf_rows = [r for r in results[("image_based", "stereo", False)] if r["_cte"]]
    assert _pooled_rms(ekf_rows, "_cte") <= 0.08


def test_same_seed_same_episode():
    a, _ = run_episode(3, "prm", "stereo")
    b, _ = run_episode(3, "prm", "stereo")
    for k in a:
        if k not in TIMING:
            assert a[k] == b[k] or (isinstance(a[k], float) and math.isnan(a[k]) and math.isnan(b[k])), k


def test_agent_reports_perception_failure_as_a_status():
    env = gym.make("StereoPath-v0", ugv_marker_id=7)
    obs, info = env.reset(seed=0)
    ugv = dict(info["ugv"], marker_id=3)  # the agent looks for a marker that is not there
    agent = Agent(AgentConfig(), ugv)
    status = agent.reset(obs, info)
    env.close()
    assert not status.ok and status.reason.startswith("perception_failed")
    assert np.array_equal(agent.act(obs), np.zeros(2, np.float32))


def test_episode_command_writes_metrics_and_pictures(tmp_path):
    import json

    from stereopath.cli import main

    out = tmp_path / "run"
    assert main(["episode", "--seed", "0", "--planner", "astar", "--map", "stereo", "--out", str(out)]) == 0
    metrics = json.loads((out / "metrics.json").read_text())  # strict JSON (no NaN)
    for key in ("seed", "planner", "map", "success", "reason", "time_s", "path_length_m", "optimal_length_m",
                "barn_score", "collisions", "perception_s", "planning_s", "tracking_rmse_m", "localization_rmse_m"):
        assert key in metrics, key
    assert set(metrics["collisions"]) == {"pit", "hill", "box"}
    assert metrics["seed"] == 0 and metrics["planner"] == "astar" and metrics["map"] == "stereo"
    # provenance (issue 26): what produced the run, and numba's compile time apart from the stages
    from stereopath import __version__
    from stereopath.provenance import code_commit

    assert metrics["stereopath_version"] == __version__ and metrics["code_commit"] == code_commit()
    assert (metrics["config_overrides"], metrics["terrain_family"], metrics["terrain_file"]) == ("{}", "blobs", "")
    assert metrics["compile_s"] >= 0.0 and metrics["perception_s"] > 0.0
    for name in ("overlay.png", "trajectory.png"):
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000
