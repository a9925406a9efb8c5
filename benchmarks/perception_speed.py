"""Speed of perception: each stage and the whole, on the default 800x800 StereoPath-v0 pair.

Target (issue "Perception"): the whole of ``perceive`` at most 80 ms median on the 2-core machine
(the paper's whole pipeline took 1.6 to 3.4 s). Stages are timed inside ``perceive``
(``scene.timings_s``; stages on the second thread overlap the others, so their sum exceeds the
wall time); "total" is the wall time of the call. Also printed per call: CPU time, page faults.

The machine's state is printed beside the figures: this 2-core machine shares its host, and how
much of the second core it gives varies over minutes (seen: from about 1.9 cores' worth down to
about 1.3). The probe times one SGBM call on the first pair alone, then two at once in two threads
(OpenCV single-threaded, the GIL released): "capacity" = 2 x alone / together (medians over the
rounds), 2.0 meaning two free cores. A probe round runs after every 5 timed calls. The "alone"
time also shows how fast the host runs even one core: about 32-36 ms when it is quiet, seen up to
52 ms when it is not (then every figure is slower by about as much, whatever the capacity).

Perception's process-wide settings (perception/runtime.py) are off when it is called as a library
(``PerceptionConfig``'s defaults) and on where a process opts in (``PROCESS_TUNING``: the agent of
``stereopath episode`` / ``bench``). ``--compare-runtime`` runs the benchmark in fresh processes,
alternating, for the library default, the opt-in settings and the thread limits alone, and prints
them side by side: they are process-wide, so they cannot be compared inside one process. A plain
run measures one ``--variant`` in this process (default: the opt-in settings, as episodes run).

    python benchmarks/perception_speed.py [--variant opt_in] [--repeats 30] [--seeds 3] [--json PATH]
    python benchmarks/perception_speed.py --compare-runtime [--rounds 3] [--repeats 10]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from typing import Any

import cv2
import gymnasium as gym
import numpy as np

import stereopath  # noqa: F401  (registers StereoPath-v0)
from stereopath.perception import PROCESS_TUNING, PerceptionConfig, perceive
from stereopath.perception.stereo import arena_roi, sgbm_disparity

# process-level settings compared by --compare-runtime: (retain_freed_memory, opencv_threads, blas_threads)
_LIBRARY = PerceptionConfig()
VARIANTS = {
    "library_default": (_LIBRARY.retain_freed_memory, _LIBRARY.opencv_threads, _LIBRARY.blas_threads),
    "opt_in": (PROCESS_TUNING["retain_freed_memory"], PROCESS_TUNING["opencv_threads"], PROCESS_TUNING["blas_threads"]),
    "thread_limits_only": (False, PROCESS_TUNING["opencv_threads"], PROCESS_TUNING["blas_threads"]),
}


class MachineProbe:
    """SGBM on the first pair's whole frame, one call alone and then two at once in two threads
    (OpenCV single-threaded, the GIL released); a round runs after every few timed calls."""

    def __init__(self, left: np.ndarray, right: np.ndarray, cfg: PerceptionConfig, scene: Any) -> None:
        self._gl, self._gr = cv2.cvtColor(left, cv2.COLOR_RGB2GRAY), cv2.cvtColor(right, cv2.COLOR_RGB2GRAY)
        self._roi = arena_roi(None, self._gl.shape, scene.disparity_range, 0)
        self._rng, self._stereo = scene.disparity_range, cfg.stereo
        self.alone: list[float] = []
        self.together: list[float] = []

    def _one(self, out: list[float]) -> None:
        t0 = time.perf_counter()
        sgbm_disparity(self._gl, self._gr, self._rng, self._stereo, self._roi)
        out.append(time.perf_counter() - t0)

    def round(self) -> None:
        before = cv2.getNumThreads()
        cv2.setNumThreads(1)
        try:
            self._one(self.alone)
            threads = [threading.Thread(target=self._one, args=(self.together,)) for _ in range(2)]
            for th in threads:
                th.start()
            for th in threads:
                th.join()
        finally:
            cv2.setNumThreads(before)

    def summary(self) -> dict[str, float]:
        alone, both = statistics.median(self.alone), statistics.median(self.together)
        return {"rounds": len(self.alone), "sgbm_alone_ms": alone * 1000.0, "sgbm_two_at_once_ms": both * 1000.0,
                "capacity_cores": 2.0 * alone / both}


def measure(seeds: int, repeats: int, variant: str) -> dict[str, Any]:
    retain, cv_threads, blas = VARIANTS[variant]
    env = gym.make("StereoPath-v0")
    pairs = []
    for seed in range(seeds):
        obs, info = env.reset(seed=seed)
        cfg = PerceptionConfig.from_ugv_info(info["ugv"], retain_freed_memory=retain, opencv_threads=cv_threads,
                                             blas_threads=blas)
        pairs.append((obs["left"], obs["right"], info["calibration"], cfg))
    env.close()

    stage_times: dict[str, list[float]] = {}
    totals: list[float] = []
    for left, right, cal, cfg in pairs:
        for _ in range(3):
            scene = perceive(left, right, cal, cfg)
    probe = MachineProbe(pairs[0][0], pairs[0][1], pairs[0][3], scene)
    probe.round()
    user = system = faults = 0.0
    for left, right, cal, cfg in pairs:
        for _ in range(repeats):
            r0 = resource.getrusage(resource.RUSAGE_SELF)
            t0 = time.perf_counter()
            scene = perceive(left, right, cal, cfg)
            totals.append(time.perf_counter() - t0)
            r1 = resource.getrusage(resource.RUSAGE_SELF)
            user += r1.ru_utime - r0.ru_utime
            system += r1.ru_stime - r0.ru_stime
            faults += r1.ru_minflt - r0.ru_minflt
            for k, v in scene.timings_s.items():
                if k != "total":
                    stage_times.setdefault(k, []).append(v)
            if len(totals) % 5 == 0:
                probe.round()
    n = len(totals)

    def ms(values: list[float], q: float) -> float:
        return float(np.percentile(values, q) * 1000.0)

    rows = sorted(((k, ms(v, 50), ms(v, 90)) for k, v in stage_times.items()), key=lambda r: -r[1])
    return {"variant": variant, "scenes": len(pairs), "repeats": repeats, "cpus": os.cpu_count(),
            "load_1min": os.getloadavg()[0], "opencv_threads_outside": cv2.getNumThreads(),
            "stages_ms": {name: {"median": med, "p90": p90} for name, med, p90 in rows},
            "total_ms": {"median": ms(totals, 50), "p90": ms(totals, 90), "min": min(totals) * 1000.0,
                         "mean": statistics.fmean(totals) * 1000.0},
            "per_call": {"user_ms": user / n * 1000.0, "sys_ms": system / n * 1000.0, "page_faults": faults / n},
            "machine": probe.summary(),
            "target_ms": 80.0, "target_met": ms(totals, 50) <= 80.0}


def report(out: dict[str, Any]) -> None:
    rows = [(k, v["median"], v["p90"]) for k, v in out["stages_ms"].items()]
    width = max(len(r[0]) for r in rows + [("total (wall)", 0, 0)])
    print(f"perception speed: {out['scenes']} scene(s) x {out['repeats']} calls, 800x800, {out['cpus']} CPUs, "
          f"load {out['load_1min']:.2f}, settings {out['variant']} {VARIANTS[out['variant']]}")
    print(f"{'stage':<{width}}  {'median ms':>9}  {'p90 ms':>7}")
    for name, med, p90 in rows:
        print(f"{name:<{width}}  {med:9.1f}  {p90:7.1f}")
    pc = out["per_call"]
    print(f"per call: CPU {pc['user_ms']:.1f} ms user + {pc['sys_ms']:.1f} ms system, "
          f"{pc['page_faults']:.0f} page faults")
    m = out["machine"]
    print(f"machine, {m['rounds']} probe rounds among the calls: SGBM (whole frame) {m['sgbm_alone_ms']:.1f} ms alone, "
          f"{m['sgbm_two_at_once_ms']:.1f} ms two at once -> capacity {m['capacity_cores']:.2f} of 2 cores")
    t = out["total_ms"]
    note = "" if m["capacity_cores"] >= 1.7 else \
        f" (the host left {m['capacity_cores']:.2f} of the 2 cores: see the module docstring)"
    print(f"{'total (wall)':<{width}}  {t['median']:9.1f}  {t['p90']:7.1f}   target <= 80 ms median: "
          f"{'met' if out['target_met'] else 'NOT met'}{note}")


def compare(rounds: int, seeds: int, repeats: int) -> None:
    results: dict[str, list[dict[str, Any]]] = {v: [] for v in VARIANTS}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(rounds):
            order = list(VARIANTS) if r % 2 == 0 else list(reversed(VARIANTS))
            for variant in order:
                path = os.path.join(tmp, f"{variant}-{r}.json")
                subprocess.run([sys.executable, __file__, "--variant", variant, "--seeds", str(seeds),
                                "--repeats", str(repeats), "--json", path, "--quiet"], check=True)
                with open(path) as f:
                    results[variant].append(json.load(f))
    print(f"perception speed, {rounds} alternating rounds of fresh processes ({seeds} scenes x {repeats} calls each)")
    print(f"{'settings':<20} {'(retain, cv, blas)':<22} {'median ms per round':<30} {'CPU ms/call':>11} "
          f"{'faults/call':>11} {'capacity':>9}")
    for variant, outs in results.items():
        meds = [o["total_ms"]["median"] for o in outs]
        cpu = statistics.median(o["per_call"]["user_ms"] + o["per_call"]["sys_ms"] for o in outs)
        faults = statistics.median(o["per_call"]["page_faults"] for o in outs)
        cap = statistics.median(o["machine"]["capacity_cores"] for o in outs)
        print(f"{variant:<20} {str(VARIANTS[variant]):<22} {' '.join(f'{m:5.1f}' for m in meds):<30} "
              f"{cpu:11.1f} {faults:11.0f} {cap:9.2f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=30, help="timed calls per scene (after 3 warm-up calls)")
    ap.add_argument("--seeds", type=int, default=3, help="scenes (env seeds 0..N-1)")
    ap.add_argument("--json", type=str, default=None, help="also write the figures as one JSON object")
    ap.add_argument("--variant", choices=sorted(VARIANTS), default="opt_in",
                    help="process-level settings (see perception/runtime.py)")
    ap.add_argument("--compare-runtime", action="store_true",
                    help="compare the process-level settings side by side in fresh processes")
    ap.add_argument("--rounds", type=int, default=3, help="with --compare-runtime: alternating rounds")
    ap.add_argument("--quiet", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.repeats < 1 or args.seeds < 1 or args.rounds < 1:
        ap.error("--repeats, --seeds and --rounds must be at least 1")
    if args.compare_runtime:
        compare(args.rounds, args.seeds, args.repeats)
        return
    out = measure(args.seeds, args.repeats, args.variant)
    if not args.quiet:
        report(out)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=2)


if __name__ == "__main__":
    main()
