"""StereoPath-v0 as a Gymnasium vector env: four envs in four worker processes, stepped together.

For RL, leave the 800x800 survey pair out of every step's observation (``survey_in_observation=False``):
each env then hands it out once, in reset's ``info["survey"]``, instead of copying ~3.8 MB per env and
step through the workers' shared memory. ``benchmarks/env_speed.py`` measures both side by side.

    python docs/examples/vector_env.py [--envs 4] [--steps 100] [--sync]
"""

from __future__ import annotations

import argparse
from typing import Any

import gymnasium as gym
import numpy as np


def run(num_envs: int = 4, steps: int = 100, mode: str = "async", seed: int = 0, **env_kwargs: Any) -> dict:
    """Step ``num_envs`` envs with random actions; returns the survey shapes and episode counts."""
    # "stereopath:" makes gym import the package (and register the env) in every worker process
    vec = gym.make_vec("stereopath:StereoPath-v0", num_envs=num_envs, vectorization_mode=mode,
                       survey_in_observation=False, **env_kwargs)
    try:
        obs, info = vec.reset(seed=seed)  # seeds seed, seed + 1, ... for the envs
        lefts = info["survey"]["left"]  # (num_envs, H, W, 3): each env's survey image, once per episode
        rng = np.random.default_rng(seed)
        finished = 0
        for _ in range(steps):
            actions = rng.uniform(vec.action_space.low, vec.action_space.high).astype(np.float32)
            obs, reward, terminated, truncated, info = vec.step(actions)
            finished += int(np.sum(terminated | truncated))
            # an env that ended resets on its next step (Gymnasium's next-step autoreset); its new
            # survey pair is then in that step's info["survey"] (masked by info["_survey"])
        return {"survey_left": lefts.shape, "tracking": obs["tracking"].shape, "episodes_ended": finished}
    finally:
        vec.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--envs", type=int, default=4)
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--sync", action="store_true", help="SyncVectorEnv (one process) instead of AsyncVectorEnv")
    args = ap.parse_args()
    print(run(args.envs, args.steps, "sync" if args.sync else "async"))


if __name__ == "__main__":
    main()
