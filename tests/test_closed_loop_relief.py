"""The closed loop on natural relief and on DEM windows, a few seeds per family.

The full runs are committed results (``docs/results/natural/``, ``docs/results/dem/``; README
"Closed loop on natural relief and DEM windows"). Here the seeds are chosen by a property of the scene,
never by what the pipeline did there: the first seeds (from 0) whose straight start-goal line -- what a
depth-blind plan drives where no box is in the way -- crosses at least 0.2 m of cells the heading-aware truth
fails at the line's heading, and whose optimal route is not that straight line (at least 2 % longer). On
them the score must count every entry the driven trace makes into the truth (checked independently,
pose by pose), and depth must pay: the stereo map's episodes enter relief no more often and succeed no
less often than the single-image map's (a comparison, not a floor fitted to the code's figures).
"""

from __future__ import annotations

import math
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

import numpy as np
import pytest
from gymnasium.utils import seeding

from stereopath.envs.config import UGV_FOOTPRINT_RADIUS_M, StereoPathConfig
from stereopath.envs.scoring import Scorer
from stereopath.envs.terrain import generate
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


def straight_line_crosses_relief(kw: dict, seed: int) -> bool:
    """The scene property (truth only, no pipeline): the straight start-goal line crosses >= 0.2 m of cells
    failing at its heading, and the optimal route is >= 2 % longer than the straight distance to the disc."""
    rng, _ = seeding.np_random(seed)  # the env's own seeding: reset(seed) draws the scene first
    t = generate(StereoPathConfig(**kw), rng, UGV_FOOTPRINT_RADIUS_M)
    a, b = np.array(t.start_xy_m), np.array(t.goal_xy_m)
    n = int(np.linalg.norm(b - a) / 0.02) + 1
    pts = a + np.linspace(0.0, 1.0, n)[:, None] * (b - a)
    yaw = math.atan2(*(b - a)[::-1])
    crossing_m = float(np.count_nonzero(t.fails_at(pts, yaw))) * 0.02
    straight_m = float(np.linalg.norm(b - a)) - t.goal_radius_m
    optimal_m = Scorer(t, 1.0, UGV_FOOTPRINT_RADIUS_M).score.optimal_length_m
    return crossing_m >= 0.2 and optimal_m >= 1.02 * straight_m


def property_seeds(family: str, k: int) -> list[int]:
    kw = _family(family)
    out = [s for s in range(200) if straight_line_crosses_relief(kw, s)][:k]
    assert len(out) == k, (family, out)
    return out


N_SEEDS = {"natural": 3, "dem": 2}


def _episode(job: tuple[dict, str, int]) -> dict:
    kw, map_kind, seed = job
    metrics, rec = run_episode(seed, "image_based", map_kind, env_kwargs=kw)
    xy = [*rec.true_xy, *([rec.final_true_xy] if rec.final_true_xy is not None else [])]
    metrics["_true_xy"] = np.array(xy).reshape(-1, 2)
    metrics["_true_yaw"] = np.array(rec.true_yaw, float)
    return metrics


@pytest.fixture(scope="module")
def results() -> dict[tuple[str, str, int], dict]:
    jobs, kws = [], []
    for family, k in N_SEEDS.items():
        kw = _family(family) if family == "natural" or _dem_path() is not None else None
        if kw is None:
            continue
        for s in property_seeds(family, k):
            for m in ("stereo", "image"):
                jobs.append((family, m, s))
                kws.append(kw)
    with ProcessPoolExecutor(max_workers=2, mp_context=get_context("spawn")) as pool:
        out = list(pool.map(_episode, [(kw, m, s) for kw, (_, m, s) in zip(kws, jobs, strict=True)]))
    return dict(zip(jobs, out, strict=True))


def test_the_score_counts_every_entry_into_the_truth(results: dict) -> None:
    """Independently of the scorer: the entries the driven trace (the true centre and heading at each control
    step) makes into cells failing at its heading are all counted; the single-image map's drives, blind to
    relief on lines that cross it, enter it at least once."""
    import gymnasium as gym

    for (family, map_kind, seed), m in results.items():
        env = gym.make("StereoPath-v0", **_family(family))
        try:
            env.reset(seed=seed)
            truth = env.unwrapped.ground_truth()
        finally:
            env.close()
        n = min(len(m["_true_yaw"]), len(m["_true_xy"]))
        bad = truth.fails_at(m["_true_xy"][:n], m["_true_yaw"][:n]) & (truth.kind_at(m["_true_xy"][:n]) != 3)
        entries = int(np.count_nonzero(bad[1:] & ~bad[:-1]) + int(bad[0]))
        counted = m["collisions_pit"] + m["collisions_hill"]
        assert counted >= entries, (family, map_kind, seed, counted, entries)
    blind = [m for (f, mk, s), m in results.items() if mk == "image"]
    assert sum(m["collisions_pit"] + m["collisions_hill"] > 0 for m in blind) >= 1


def test_depth_pays_on_seeds_whose_straight_line_crosses_relief(results: dict) -> None:
    for family in N_SEEDS:
        stereo = [m for (f, mk, s), m in results.items() if f == family and mk == "stereo"]
        image = [m for (f, mk, s), m in results.items() if f == family and mk == "image"]
        if not stereo:
            continue
        entries = lambda ms: sum(m["collisions_pit"] + m["collisions_hill"] for m in ms)  # noqa: E731
        assert entries(stereo) <= entries(image), family
        assert sum(m["success"] for m in stereo) >= sum(m["success"] for m in image), family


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
