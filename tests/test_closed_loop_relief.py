"""The closed loop on natural relief and on DEM windows (issue 13, item 7), a few seeds per family.

The full runs are committed results (``docs/results/natural/``, ``docs/results/dem/``; README
"Closed loop on natural relief and DEM windows"). Here: seeds the default pipeline (image_based on the
stereo map, pure pursuit) passes in every run so far, and one episode per family that drives into a
pit, whose entry the score must count -- checked against the driven trace over the
truth's own kind map.
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from stereopath.envs.terrain import HILL, PIT
from stereopath.episode import run_episode

_ROOT = Path(__file__).resolve().parents[1]
_DEM_REL = "shared/external/dem/hydrosheds_dem.npy"


def _dem_path() -> Path | None:
    import os

    env = os.environ.get("STEREOPATH_EXTERNAL")
    cands = [Path(env) / "dem" / "hydrosheds_dem.npy"] if env else []
    cands += [d / _DEM_REL for d in (_ROOT.parent, _ROOT.parent.parent)]
    return next((p for p in cands if p.is_file()), None)


def _family(name: str) -> dict:
    if name == "natural":
        return {"terrain": "natural"}
    path = _dem_path()
    if path is None:
        pytest.skip(f"the shipped DEM ({_DEM_REL}) is not found; set STEREOPATH_EXTERNAL")
    return {"terrain": "dem", "dem_path": str(path)}


#: (family, map, seed): successes of the default pipeline; episodes that end in a pit (a pit cell the
#: stereo map misses on natural seed 14, a pit the depth-blind map cannot see on dem seed 28)
SUCCESS = (("natural", "stereo", 0), ("natural", "stereo", 16), ("dem", "stereo", 4), ("dem", "stereo", 6))
INTO_A_PIT = (("natural", "stereo", 14), ("dem", "image", 28))


def _episode(job: tuple[dict, str, int]) -> dict:
    kw, map_kind, seed = job
    metrics, rec = run_episode(seed, "image_based", map_kind, env_kwargs=kw)
    trace = [*rec.true_xy, *([rec.final_true_xy] if rec.final_true_xy is not None else [])]
    metrics["_true_xy"] = np.array(trace).reshape(-1, 2)
    return metrics


@pytest.fixture(scope="module")
def results() -> dict[tuple[str, str, int], dict]:
    jobs = SUCCESS + INTO_A_PIT
    kws = [_family(f) for f, _, _ in jobs]
    with ProcessPoolExecutor(max_workers=2, mp_context=get_context("spawn")) as pool:
        out = list(pool.map(_episode, [(kw, m, s) for kw, (_, m, s) in zip(kws, jobs, strict=True)]))
    return dict(zip(jobs, out, strict=True))


@pytest.mark.parametrize("job", SUCCESS, ids=[f"{f}-{m}-{s}" for f, m, s in SUCCESS])
def test_default_pipeline_reaches_the_goal_without_collision(results: dict, job: tuple[str, str, int]) -> None:
    m = results[job]
    assert m["success"] and m["reached_goal"], m["reason"]
    assert m["collisions_pit"] == m["collisions_hill"] == m["collisions_box"] == 0
    assert m["path_length_m"] <= 1.6 * m["optimal_length_m"]
    assert m["vehicle_map"] == "margin 0.19 m"  # planned around perception's vehicle grid, grown by its margin


@pytest.mark.parametrize("job", INTO_A_PIT, ids=[f"{f}-{m}-{s}" for f, m, s in INTO_A_PIT])
def test_a_drive_into_a_pit_is_counted(results: dict, job: tuple[str, str, int]) -> None:
    m = results[job]
    family, _, seed = job
    assert not m["success"] and not m["reached_goal"]
    assert m["collisions_pit"] >= 1 and m["reason"] == "trapped_in_pit"
    # independently: the driven trace (the true centre before each control step, and after the last one)
    # enters a hill or pit cell of the truth at least as often as counted
    env = gym.make("StereoPath-v0", **_family(family))
    try:
        env.reset(seed=seed)
        truth = env.unwrapped.ground_truth()
        kinds = truth.kind_at(m["_true_xy"])
    finally:
        env.close()
    relief = (kinds == HILL) | (kinds == PIT)
    entries = int(np.count_nonzero(relief[1:] & ~relief[:-1]))
    assert entries >= 1
    assert m["collisions_pit"] + m["collisions_hill"] >= entries


def test_after_a_re_initialisation_the_agent_rejoins_the_plan_from_the_new_pose() -> None:
    """The EKF jumped to the fixes: the new trajectory starts at the re-initialised pose and follows the
    plan's waypoints after the closest segment to its end (no truth involved: the agent's own plan)."""
    from stereopath.control.agent import Agent, AgentConfig
    from stereopath.envs.config import StereoPathConfig
    from stereopath.planning.problem import GridMap

    cfg = StereoPathConfig()
    ugv = {"max_speed_mps": cfg.ugv_max_speed_mps, "max_accel_mps2": cfg.ugv_max_accel_mps2,
           "max_jerk_mps3": cfg.ugv_max_jerk_mps3, "max_yaw_rate_radps": cfg.ugv_max_yaw_rate_radps,
           "footprint_radius_m": 0.29}
    agent = Agent(AgentConfig(), ugv)
    agent._waypoints = np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 3.0], [0.0, 3.0]])
    agent._inflated = (np.zeros((101, 101), bool), GridMap(np.zeros((101, 101), bool), 0.1, (-5.0, -5.0)))
    agent._rejoin(3.2, 1.0)  # beside the second segment
    traj = agent.trajectory
    assert agent.rejoins == 1 and traj is not None
    assert np.allclose(traj.pos_m[0], [3.2, 1.0]) and np.allclose(traj.pos_m[-1], [0.0, 3.0], atol=1e-6)
    assert np.allclose(traj.waypoints_m[1:], [[3.0, 3.0], [0.0, 3.0]])
    before = agent.trajectory
    agent._inflated = (np.ones((101, 101), bool), agent._inflated[1])  # the pose on an inflated cell
    agent._rejoin(1.0, 0.1)
    assert agent.trajectory is before and agent.rejoins == 1  # kept the old trajectory


def test_agent_config_checks_the_vehicle_map_fields() -> None:
    from stereopath.control.agent import AgentConfig, grow

    with pytest.raises(ValueError, match="^vehicle_map_margin_m=-0.1 must be a number in"):
        AgentConfig(vehicle_map_margin_m=-0.1)
    with pytest.raises(ValueError, match="^plan_on_vehicle_map=1 must be True or False"):
        AgentConfig(plan_on_vehicle_map=1)
    dot = np.zeros((21, 21), bool)
    dot[10, 10] = True
    assert grow(dot, 0.0, 0.0625) is dot
    grown = grow(dot, 0.19, 0.0625)  # 3 cells: a disc
    assert grown[10, 7] and grown[10, 13] and grown[7, 10] and not grown[10, 6] and not grown[7, 7]


def test_run_episode_takes_agent_options_and_names_a_bad_one() -> None:
    with pytest.raises(ValueError, match="^agent_options: 'margin' is not an AgentConfig field.*vehicle_map_margin_m"):
        run_episode(0, agent_options={"margin": 0.1})
    with pytest.raises(ValueError, match="^agent_options: 'seed' is not"):  # run_episode's own argument
        run_episode(0, agent_options={"seed": 3})
    small = {"image_width_px": 320, "image_height_px": 320, "tracking_roi_px": 128}
    m, _ = run_episode(0, env_kwargs=small, agent_options={"plan_on_vehicle_map": False})
    assert m["vehicle_map"] == "off"
