"""Wall time of one default episode and the share of each stage.

Target (issue "Closed loop"): one default episode at most 6 s including reset, perception and
planning, on this 2-core machine.

The agent opts in to perception's process-wide settings (``PROCESS_TUNING``, perception/runtime.py);
``--variant library_default`` runs it with perception's library defaults instead (nothing
process-wide changed), and ``--compare-runtime`` runs both in fresh processes, alternating, and
prints them side by side (process-wide settings cannot be compared inside one process).

    python benchmarks/episode_speed.py [--seeds 0-4] [--planner image_based] [--variant opt_in] [--json PATH]
    python benchmarks/episode_speed.py --compare-runtime [--rounds 2] [--seeds 0-2]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from typing import Any

import gymnasium as gym

import stereopath  # noqa: F401  (registers StereoPath-v0)
from stereopath.control.agent import Agent, AgentConfig
from stereopath.perception import PerceptionConfig

VARIANTS = ("opt_in", "library_default")


class LibraryDefaultAgent(Agent):
    """The agent with perception's library defaults: no process-wide setting is changed."""

    def _perception_config(self) -> Any:
        return PerceptionConfig.from_ugv_info(self.ugv)


def one_episode(seed: int, planner: str, variant: str = "opt_in") -> dict[str, float]:
    t0 = time.perf_counter()
    env = gym.make("StereoPath-v0")
    t_make = time.perf_counter()
    obs, info = env.reset(seed=seed)
    t_reset = time.perf_counter()
    agent_cls = Agent if variant == "opt_in" else LibraryDefaultAgent
    agent = agent_cls(AgentConfig(planner=planner, seed=seed), info["ugv"])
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


KEYS = ["total_s", "reset_s", "perception_s", "planning_s", "smoothing_s", "env_steps_s", "agent_act_s"]


def compare(rounds: int, seeds: str, planner: str) -> None:
    meds: dict[str, list[dict[str, float]]] = {v: [] for v in VARIANTS}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(rounds):
            for variant in (VARIANTS if r % 2 == 0 else VARIANTS[::-1]):
                path = os.path.join(tmp, f"{variant}-{r}.json")
                subprocess.run([sys.executable, __file__, "--variant", variant, "--seeds", seeds, "--planner",
                                planner, "--json", path, "--quiet"], check=True)
                with open(path) as f:
                    meds[variant].append(json.load(f)["medians"])
    print(f"default episodes ({planner}, seeds {seeds}), {rounds} alternating rounds of fresh processes; "
          "median seconds per round")
    print(f"{'stage':16s} " + " ".join(f"{v:>24s}" for v in VARIANTS))
    for k in KEYS:
        cells = [" ".join(f"{m[k]:6.3f}" for m in meds[v]) for v in VARIANTS]
        print(f"{k:16s} " + " ".join(f"{c:>24s}" for c in cells))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="0-4", help="range A-B of seeds")
    ap.add_argument("--planner", default="image_based")
    ap.add_argument("--json", default=None)
    ap.add_argument("--variant", choices=VARIANTS, default="opt_in",
                    help="perception's process-wide settings: the agent's opt-in or the library defaults")
    ap.add_argument("--compare-runtime", action="store_true", help="both variants side by side, fresh processes")
    ap.add_argument("--rounds", type=int, default=2, help="with --compare-runtime: alternating rounds")
    ap.add_argument("--quiet", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.compare_runtime:
        compare(args.rounds, args.seeds, args.planner)
        return
    a, b = (int(x) for x in args.seeds.split("-"))
    one_episode(a, args.planner, args.variant)  # warm-up (numba caches, imports)
    runs = [one_episode(s, args.planner, args.variant) for s in range(a, b + 1)]
    keys = KEYS
    med = {k: statistics.median(r[k] for r in runs) for k in keys}
    if args.quiet:
        with open(args.json, "w") as f:
            json.dump({"medians": med, "runs": runs}, f, indent=2, default=float)
        return
    print(f"{len(runs)} default episodes ({args.planner}, {args.variant}), medians; target total <= 6 s")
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
