"""Speed of StereoPath-v0: reset time and simulation real-time factor, side by side.

Targets (issue "StereoPath-v0"): reset at defaults under 0.6 s (terrain plus the stereo pair); real-time
factor without tracking images at least 30x, with tracking at the default 2 Hz at least 8x.

    python benchmarks/env_speed.py [--resets 10] [--seconds 20] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import gymnasium as gym
import numpy as np

import stereopath  # noqa: F401  (registers StereoPath-v0)


def time_resets(n: int) -> list[float]:
    env = gym.make("StereoPath-v0")
    env.reset(seed=0)  # warm-up
    out = []
    for s in range(1, n + 1):
        t0 = time.perf_counter()
        env.reset(seed=s)
        out.append(time.perf_counter() - t0)
    env.close()
    return out


def real_time_factor(tracking_hz: float, sim_seconds: float) -> float:
    env = gym.make("StereoPath-v0", tracking_hz=tracking_hz, max_episode_steps=10**6)
    env.reset(seed=0)
    steps = int(sim_seconds * env.unwrapped.config.control_hz)
    rng = np.random.default_rng(0)
    wall = 0.0  # step time only; resets after a termination are not counted
    done_steps = 0
    while done_steps < steps:
        action = rng.uniform([-0.3, -1.0], [0.3, 1.0]).astype(np.float32)
        t0 = time.perf_counter()
        _, _, term, trunc, _ = env.step(action)
        wall += time.perf_counter() - t0
        done_steps += 1
        if term or trunc:
            env.reset(seed=done_steps)
    env.close()
    return (done_steps / env.unwrapped.config.control_hz) / wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resets", type=int, default=10)
    ap.add_argument("--seconds", type=float, default=20.0, help="simulated seconds per RTF measurement")
    ap.add_argument("--json", type=str, default=None)
    args = ap.parse_args()
    resets = time_resets(args.resets)
    rtf_none = real_time_factor(0.0, args.seconds)
    rtf_track = real_time_factor(2.0, args.seconds)
    rows = [
        ("reset median [s]", statistics.median(resets), "< 0.6"),
        ("reset max [s]", max(resets), ""),
        ("RTF, no tracking images [x]", rtf_none, ">= 30"),
        ("RTF, tracking at 2 Hz [x]", rtf_track, ">= 8"),
    ]
    print(f"{'measure':34s} {'value':>10s}  target")
    for name, value, target in rows:
        print(f"{name:34s} {value:10.3f}  {target}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"reset_median_s": statistics.median(resets), "reset_max_s": max(resets),
                       "rtf_no_tracking": rtf_none, "rtf_tracking_2hz": rtf_track}, f, indent=2)


if __name__ == "__main__":
    main()
