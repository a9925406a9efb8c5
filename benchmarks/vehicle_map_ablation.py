"""Planning with and without perception's vehicle grid, side by side: success and collisions per setting.

Each setting is an :class:`~stereopath.control.agent.AgentConfig` variant run on the same seeds
(``stereopath.episode.run_episode(..., agent_options=...)``), the default pipeline otherwise
(image_based on the stereo map, pure pursuit): ``geometric`` (``plan_on_vehicle_map=False``: the
geometric grid inflated by the footprint, as before the vehicle map), and ``margin M`` for each M of
``--margins`` (the vehicle grid grown by M m, the agent's fallback to no margin and then to the
geometric grid included). Printed per setting: successes, episodes with a pit/hill collision,
planning failures, and which map the plans used. This is how ``vehicle_map_margin_m`` was chosen
(README "Closed loop on natural relief and DEM windows": tuned on natural seeds 0-19, checked on
100-119).

    python benchmarks/vehicle_map_ablation.py --terrain natural --seeds 0-19 [--margins 0,0.06,0.12,0.19,0.25]
    python benchmarks/vehicle_map_ablation.py --terrain dem --dem ../shared/external/dem/hydrosheds_dem.npy --seeds 0-39
"""

from __future__ import annotations

import argparse
import collections
import sys
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context

from stereopath.bench import parse_seeds
from stereopath.episode_cmd import add_terrain_options, benchmark_terrain


def _run(job: tuple[int, dict, dict]) -> dict:
    from stereopath.episode import run_episode

    seed, env_kwargs, options = job
    metrics, _ = run_episode(seed, "image_based", "stereo", env_kwargs=env_kwargs, agent_options=options)
    return metrics


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_terrain_options(ap)  # --terrain (here default natural), --dem, --heightmap ...: as in the CLI
    ap.add_argument("--seeds", default="0-19")
    ap.add_argument("--margins", default="0.19", help="vehicle grid margins [m], comma-separated")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    env_kwargs = benchmark_terrain(ap, args, "natural")
    try:
        margins = [float(m) for m in args.margins.split(",") if m.strip()]
    except ValueError:
        ap.error(f"--margins={args.margins!r}: comma-separated numbers [m]")
    settings = {"geometric": {"plan_on_vehicle_map": False}}
    settings.update({f"margin {m:.2f} m": {"vehicle_map_margin_m": m} for m in margins})
    seeds = parse_seeds(args.seeds)
    jobs = [(name, (s, env_kwargs, opts)) for name, opts in settings.items() for s in seeds]
    with ProcessPoolExecutor(max_workers=max(1, args.workers), mp_context=get_context("spawn")) as pool:
        results = list(pool.map(_run, [j for _, j in jobs]))
    rows: dict[str, list[dict]] = collections.defaultdict(list)
    for (name, _), m in zip(jobs, results, strict=True):
        rows[name].append(m)
    print(f"{env_kwargs.get('terrain', 'heightmap')}, seeds {args.seeds}, image_based on the stereo map")
    print(f"{'setting':16s} {'success':>8s} {'collided':>9s} {'no plan':>8s}  maps used")
    for name, ms in rows.items():
        ok = sum(bool(m["success"]) for m in ms)
        hit = sum(m["collisions_pit"] + m["collisions_hill"] > 0 for m in ms)
        no_plan = sum(str(m["reason"]).startswith("planning_failed") for m in ms)
        used = dict(collections.Counter(m["vehicle_map"] for m in ms).most_common())
        print(f"{name:16s} {ok:>4d}/{len(ms):<3d} {hit:>5d}/{len(ms):<3d} {no_plan:>8d}  {used}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
