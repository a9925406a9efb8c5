"""Speed of perception: each stage and the whole, on the default 800x800 StereoPath-v0 pair.

Target (issue "Perception"): the whole of ``perceive`` at most 80 ms median on the 2-core machine
(the paper's whole pipeline took 1.6 to 3.4 s). Stages are timed inside ``perceive``
(``scene.timings_s``); "total" is the wall time of the call.

    python benchmarks/perception_speed.py [--repeats 30] [--seeds 3] [--json PATH]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

import cv2
import gymnasium as gym
import numpy as np

import envs  # noqa: F401  (registers StereoPath-v0)
from perception import PerceptionConfig, perceive


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=30, help="timed calls per scene (after 3 warm-up calls)")
    ap.add_argument("--seeds", type=int, default=3, help="scenes (env seeds 0..N-1)")
    ap.add_argument("--json", type=str, default=None, help="also write the figures as one JSON object")
    args = ap.parse_args()

    env = gym.make("StereoPath-v0")
    pairs = []
    for seed in range(args.seeds):
        obs, info = env.reset(seed=seed)
        pairs.append((obs["left"], obs["right"], info["calibration"], PerceptionConfig.from_ugv_info(info["ugv"])))
    env.close()

    stage_times: dict[str, list[float]] = {}
    totals: list[float] = []
    for left, right, cal, cfg in pairs:
        for _ in range(3):
            perceive(left, right, cal, cfg)
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            scene = perceive(left, right, cal, cfg)
            totals.append(time.perf_counter() - t0)
            for k, v in scene.timings_s.items():
                if k != "total":
                    stage_times.setdefault(k, []).append(v)

    def ms(values: list[float], q: float) -> float:
        return float(np.percentile(values, q) * 1000.0)

    rows = [(k, ms(v, 50), ms(v, 90)) for k, v in stage_times.items()]
    rows.sort(key=lambda r: -r[1])
    width = max(len(r[0]) for r in rows + [("total (wall)", 0, 0)])
    print(f"perception speed: {len(pairs)} scene(s) x {args.repeats} calls, 800x800, "
          f"cv2 threads {cv2.getNumThreads()}, {os.cpu_count()} CPUs, load {os.getloadavg()[0]:.2f}")
    print(f"{'stage':<{width}}  {'median ms':>9}  {'p90 ms':>7}")
    for name, med, p90 in rows:
        print(f"{name:<{width}}  {med:9.1f}  {p90:7.1f}")
    print(f"{'sum of stages':<{width}}  {sum(r[1] for r in rows):9.1f}")
    total_med, total_p90 = ms(totals, 50), ms(totals, 90)
    print(f"{'total (wall)':<{width}}  {total_med:9.1f}  {total_p90:7.1f}   target <= 80 ms median: "
          f"{'met' if total_med <= 80.0 else 'NOT met'}")
    if args.json:
        out = {"scenes": len(pairs), "repeats": args.repeats, "cv2_threads": cv2.getNumThreads(),
               "cpus": os.cpu_count(), "load_1min": os.getloadavg()[0],
               "stages_ms": {name: {"median": med, "p90": p90} for name, med, p90 in rows},
               "total_ms": {"median": total_med, "p90": total_p90, "min": min(totals) * 1000.0,
                            "mean": statistics.fmean(totals) * 1000.0},
               "target_ms": 80.0, "target_met": total_med <= 80.0}
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)


if __name__ == "__main__":
    main()
