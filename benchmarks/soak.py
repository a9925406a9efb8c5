"""Soak: many resets and steps of StereoPath-v0 in one process; memory, descriptors, threads and ids stay flat.

Issue 26's budget, for RL runs of hundreds of thousands of resets: after the first ``--warmup`` (100)
resets, RSS grows by at most 50 MB over the rest of the run, the process's open file descriptors
(``/proc/self/fd``) and threads do not grow, and no PyBullet id accumulates (bodies, visual and
collision shapes, textures, the client id).

Phases, each on one env, seeds 0, 1, 2, ... (default config unless ``--set``: distractors on, the
survey pair in the observation):

- ``resets``: ``--resets`` (10,000) resets;
- ``steps``: ``--steps`` (100,000) steps of random actions (fixed seed, uniform in the action space),
  a reset whenever an episode ends;
- ``family:NAME``: ``--family-resets`` (2,000) resets of each terrain family (blobs, natural, dem,
  mixed). dem reads ``--dem`` or the shipped DEM (``$STEREOPATH_EXTERNAL/dem/hydrosheds_dem.npy`` or
  ``shared/external/dem/hydrosheds_dem.npy`` beside the checkout, as benchmarks/truth_vs_physics.py).

RSS is read after glibc's ``malloc_trim`` (memory held, not memory malloc keeps cached); ``peak_rss_mb``
is the process's high-water mark (VmHWM, untrimmed). Per phase: RSS, fds and threads after the warm-up
and at the end, and the PyBullet counts of the last episode beside the largest seen (an id that
accumulates across episodes shows as a growing maximum). The full run takes about an hour of one core.

    python benchmarks/soak.py [--resets 10000] [--steps 100000] [--family-resets 2000] [--warmup 100]
                              [--families blobs,natural,dem,mixed] [--set FIELD=VALUE ...] [--json PATH]
"""

from __future__ import annotations

import argparse
import ctypes
import json
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import stereopath  # noqa: F401  (registers StereoPath-v0)

RSS_BUDGET_MB = 50.0  # issue 26: RSS growth after the warm-up resets, whole run
FAMILIES = ("blobs", "natural", "dem", "mixed")
_DEM_REL = "dem/hydrosheds_dem.npy"


def external_dem() -> Path | None:
    """The shipped DEM: ``$STEREOPATH_EXTERNAL/dem/...`` or ``shared/external/dem/...`` beside the checkout."""
    env = os.environ.get("STEREOPATH_EXTERNAL")
    root = Path(__file__).resolve().parents[1]
    cands = ([Path(env) / _DEM_REL] if env else []) + [d / "shared/external" / _DEM_REL
                                                        for d in (root.parent, root.parent.parent)]
    return next((c for c in cands if c.exists()), None)


def rss_mb() -> float:
    """Resident set size [MB] after glibc's malloc_trim (where there is one)."""
    trim = getattr(ctypes.CDLL(None), "malloc_trim", None)
    if trim is not None:
        trim(0)
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def peak_rss_mb() -> float:
    """The process's RSS high-water mark [MB] (VmHWM, not trimmed)."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def open_fds() -> int:
    """Open file descriptors of this process (entries of /proc/self/fd, less the one listing it)."""
    return len(os.listdir("/proc/self/fd")) - 1


def threads() -> int:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("Threads:"):
                return int(line.split()[1])
    return -1


def pybullet_counts(env: gym.Env) -> dict[str, int]:
    """What the env's current PyBullet client holds (:meth:`Sim.id_counts <stereopath.envs.sim.Sim.id_counts>`)."""
    return env.unwrapped.sim.id_counts()


def _probe() -> dict[str, float]:
    return {"rss_mb": rss_mb(), "fds": open_fds(), "threads": threads()}


def _phase_summary(name: str, n: int, warm: dict, end: dict, counts_last: dict, counts_warm_max: dict,
                   counts_max: dict, wall_s: float, samples: list[dict]) -> dict[str, Any]:
    return {
        "phase": name, "count": n, "wall_s": round(wall_s, 1),
        "rss_after_warmup_mb": round(warm["rss_mb"], 1), "rss_end_mb": round(end["rss_mb"], 1),
        "rss_growth_after_warmup_mb": round(end["rss_mb"] - warm["rss_mb"], 2),
        "fds_after_warmup": warm["fds"], "fds_end": end["fds"],
        "threads_after_warmup": warm["threads"], "threads_end": end["threads"],
        "pybullet_last": counts_last, "pybullet_max_warmup": counts_warm_max, "pybullet_max": counts_max,
        "samples": samples,
    }


def _update_max(acc: dict[str, int], counts: dict[str, int]) -> None:
    for k, v in counts.items():
        acc[k] = max(acc.get(k, v), v)


def soak_resets(kwargs: dict[str, Any], n: int, warmup: int = 100, name: str = "resets",
                samples: int = 50) -> dict[str, Any]:
    """``n`` resets (seeds 0..n-1) of one env built with ``kwargs``; figures after ``warmup`` resets and at
    the end, and about ``samples`` (reset, RSS) points between."""
    if not 0 < warmup < n:
        raise ValueError(f"warmup={warmup} must be in [1, n - 1] (n={n})")
    env = gym.make("StereoPath-v0", **kwargs)
    every = max(1, n // samples)
    counts_max: dict[str, int] = {}
    counts_warm_max: dict[str, int] = {}
    series: list[dict] = []
    t0 = time.perf_counter()
    warm = None
    counts = {}
    for i in range(n):
        env.reset(seed=i)
        counts = pybullet_counts(env)
        _update_max(counts_max if i + 1 > warmup else counts_warm_max, counts)
        if i + 1 == warmup:
            warm = _probe()
            series.append({"resets": i + 1, "rss_mb": round(warm["rss_mb"], 1)})
        elif (i + 1) % every == 0:
            series.append({"resets": i + 1, "rss_mb": round(rss_mb(), 1)})
    end = _probe()
    env.close()
    return _phase_summary(name, n, warm, end, counts, counts_warm_max, counts_max, time.perf_counter() - t0, series)


def soak_steps(kwargs: dict[str, Any], n: int, warmup_steps: int = 2000, samples: int = 50) -> dict[str, Any]:
    """``n`` steps of random actions (seeded) on one env; a reset (next seed) when an episode ends."""
    if not 0 < warmup_steps < n:
        raise ValueError(f"warmup_steps={warmup_steps} must be in [1, n - 1] (n={n})")
    env = gym.make("StereoPath-v0", **kwargs)
    rng = np.random.default_rng(0)
    lo, hi = env.action_space.low, env.action_space.high
    every = max(1, n // samples)
    seed = 0
    env.reset(seed=seed)
    counts_max: dict[str, int] = {}
    counts_warm_max = pybullet_counts(env)
    series: list[dict] = []
    t0 = time.perf_counter()
    warm = None
    episodes = 1
    for i in range(n):
        _, _, term, trunc, _ = env.step(rng.uniform(lo, hi).astype(np.float32))
        if term or trunc:
            seed += 1
            episodes += 1
            env.reset(seed=seed)
            _update_max(counts_max if i + 1 > warmup_steps else counts_warm_max, pybullet_counts(env))
        if i + 1 == warmup_steps:
            warm = _probe()
            series.append({"steps": i + 1, "rss_mb": round(warm["rss_mb"], 1)})
        elif (i + 1) % every == 0:
            series.append({"steps": i + 1, "rss_mb": round(rss_mb(), 1)})
    end = _probe()
    counts = pybullet_counts(env)
    _update_max(counts_max, counts)
    env.close()
    out = _phase_summary("steps", n, warm, end, counts, counts_warm_max, counts_max, time.perf_counter() - t0,
                         series)
    out["episodes"] = episodes
    out["warmup_steps"] = warmup_steps
    return out


#: PyBullet counts that grow across episodes if ids accumulate (bodies and shapes vary with the scene)
ACCUMULATING = ("body_id_gap", "visual_shapes_per_body_extra", "max_texture_id", "client_id")


def no_id_accumulation(phase: dict) -> bool:
    """After the warm-up, no accumulating count (:data:`ACCUMULATING`) exceeds its warm-up maximum, and
    body ids stay dense (0 .. bodies - 1)."""
    warm, after = phase["pybullet_max_warmup"], phase["pybullet_max"]
    return after.get("body_id_gap", 0) == 0 and all(after.get(k, warm[k]) <= warm[k] for k in ACCUMULATING)


def verdict(phases: list[dict]) -> dict[str, bool]:
    """Issue 26's budget over the phases: RSS growth after the warm-up <= 50 MB (each phase), fds and
    threads at the end no more than after the warm-up, and no PyBullet id accumulation."""
    return {
        "rss_within_budget": all(p["rss_growth_after_warmup_mb"] <= RSS_BUDGET_MB for p in phases),
        "fds_flat": all(p["fds_end"] <= p["fds_after_warmup"] for p in phases),
        "threads_flat": all(p["threads_end"] <= p["threads_after_warmup"] for p in phases),
        "no_id_accumulation": all(no_id_accumulation(p) for p in phases),
    }


def _parse_set(items: list[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for item in items:
        field, sep, text = item.partition("=")
        if not sep:
            raise SystemExit(f"soak.py: --set {item!r}: expected FIELD=VALUE")
        try:
            out[field] = json.loads(text)
        except json.JSONDecodeError:
            out[field] = text
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resets", type=int, default=10_000)
    ap.add_argument("--steps", type=int, default=100_000)
    ap.add_argument("--family-resets", type=int, default=2_000)
    ap.add_argument("--warmup", type=int, default=100, help="resets before the baseline (each reset phase)")
    ap.add_argument("--families", default=",".join(FAMILIES))
    ap.add_argument("--dem", default=None, help="the DEM file of the dem family (default: the shipped one)")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE", help="a config field (JSON value)")
    ap.add_argument("--json", type=Path, default=None, help="write the figures there")
    args = ap.parse_args(argv)
    base = _parse_set(args.set)
    families = [f for f in args.families.split(",") if f]
    unknown = sorted(set(families) - set(FAMILIES))
    if unknown:
        ap.error(f"--families: unknown {unknown}; allowed {list(FAMILIES)}")
    dem = args.dem or (str(external_dem()) if external_dem() else None)
    if "dem" in families and args.family_resets > 0 and dem is None:
        ap.error("--families dem: no DEM found; give --dem PATH or set STEREOPATH_EXTERNAL")
    phases = []
    t0 = time.perf_counter()
    if args.resets > 0:
        phases.append(soak_resets(base, args.resets, args.warmup))
        _report(phases[-1])
    if args.steps > 0:
        phases.append(soak_steps(base, args.steps, warmup_steps=min(2000, args.steps // 5)))
        _report(phases[-1])
    if args.family_resets > 0:
        for fam in families:
            kw = {**base, "terrain": fam} | ({"dem_path": dem} if fam == "dem" else {})
            phases.append(soak_resets(kw, args.family_resets, args.warmup, name=f"family:{fam}"))
            _report(phases[-1])
    result = {
        "command": " ".join(["python", "benchmarks/soak.py", *(sys.argv[1:] if argv is None else argv)]),
        "config_overrides": base, "python": platform.python_version(), "pybullet": _pybullet_version(),
        "stereopath": stereopath.__version__, "wall_s": round(time.perf_counter() - t0, 1),
        "peak_rss_mb": round(peak_rss_mb(), 1), "phases": phases, "verdict": verdict(phases),
    }
    print(f"verdict: {result['verdict']}  (peak RSS {result['peak_rss_mb']} MB, {result['wall_s']} s)")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=1) + "\n")
    return 0 if all(result["verdict"].values()) else 1


def _pybullet_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("pybullet")
    except PackageNotFoundError:
        return "unknown"


def _report(p: dict) -> None:
    print(f"{p['phase']:>15}: {p['count']:>6}  RSS {p['rss_after_warmup_mb']:.1f} -> {p['rss_end_mb']:.1f} MB "
          f"(+{p['rss_growth_after_warmup_mb']:.1f} after warm-up)  fds {p['fds_after_warmup']} -> {p['fds_end']}  "
          f"threads {p['threads_after_warmup']} -> {p['threads_end']}  ids "
          f"{'flat' if no_id_accumulation(p) else 'ACCUMULATE'} (max {p['pybullet_max']})  {p['wall_s']:.0f} s",
          flush=True)


if __name__ == "__main__":
    sys.exit(main())
