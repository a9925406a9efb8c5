"""Wall time of one default episode and the share of each stage.

Target (issue "Closed loop"): one default episode at most 6 s including reset, perception and
planning, on this 2-core machine.

    python benchmarks/episode_speed.py [--seeds 0-4] [--planner image_based] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import gymnasium as gym

import stereopath  # noqa: F401  (registers StereoPath-v0)
from stereopath.control.agent import Agent, AgentConfig


def one_episode(seed: int, planner: str) -> dict[str, float]:
    t0 = time.perf_counter()
    env = gym.make("StereoPath-v0")
    t_make = time.perf_counter()
    obs, info = env.reset(seed=seed)
    t_reset = time.perf_counter()
    agent = Agent(AgentConfig(planner=planner, seed=seed), info["ugv"])
    status = agent.reset(obs, info)
    t_agent = time.perf_counter()
    act_s = step_s = 0.0
    steps = 0
    success = False
    if status.ok:
        while True:
            a0 = time.perf_counter()
            action = agent.act(obs)
            a1 = time.perf_counter()
            obs, _, term, trunc, info = env.step(action)
            a2 = time.perf_counter()
            act_s += a1 - a0
            step_s += a2 - a1
            steps += 1
            if term or trunc:
                success = bool(info["score"]["success"])
                break
    env.close()
    total = time.perf_counter() - t0
    return {
        "total_s": total, "make_s": t_make - t0, "reset_s": t_reset - t_make,
        "perception_s": status.perception_s, "planning_s": status.planning_s, "smoothing_s": status.smoothing_s,
        "agent_reset_s": t_agent - t_reset, "env_steps_s": step_s, "agent_act_s": act_s,
        "steps": float(steps), "success": float(success),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0-4", help="range A-B of seeds")
    ap.add_argument("--planner", default="image_based")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    a, b = (int(x) for x in args.seeds.split("-"))
    one_episode(a, args.planner)  # warm-up (numba caches, imports)
    runs = [one_episode(s, args.planner) for s in range(a, b + 1)]
    keys = ["total_s", "reset_s", "perception_s", "planning_s", "smoothing_s", "env_steps_s", "agent_act_s"]
    med = {k: statistics.median(r[k] for r in runs) for k in keys}
    print(f"{len(runs)} default episodes ({args.planner}), medians; target total <= 6 s")
    print(f"{'stage':16s} {'median s':>9s} {'share':>7s}")
    for k in keys:
        share = med[k] / med["total_s"] if k != "total_s" else 1.0
        print(f"{k:16s} {med[k]:9.3f} {100 * share:6.1f}%")
    print(f"successes: {sum(r['success'] for r in runs):.0f}/{len(runs)}, "
          f"steps median {statistics.median(r['steps'] for r in runs):.0f}, "
          f"max total {max(r['total_s'] for r in runs):.2f} s")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"medians": med, "runs": runs}, f, indent=2, default=float)


if __name__ == "__main__":
    main()
