"""What each kind of natural feature costs the closed loop, on the stereo map and the depth-blind one.

The ``natural`` family's local features (``n_valleys``, ``n_plateaus``, ``n_mounds``, ``n_ditches``,
``n_rough_patches``; envs/terrain_natural.py) are switched on one kind at a time over its large-scale
relief with its rocks and walls (the other kinds' counts set to 0, the kind kept at its default
count), plus the relief alone and ``terrain="mixed"`` without the natural features (the relief with
the blobs' hills and pits). Each setting runs the default pipeline (image_based, pure pursuit) on the
stereo and on the single-image map over the same seeds (``stereopath.episode.run_episode``).
Printed per setting: successes and episodes with a pit/hill collision, per map. The README's table
"which natural feature costs what" is this command's output (``--markdown``).

    python benchmarks/natural_feature_costs.py [--seeds 0-11] [--workers 2] [--markdown]
"""

from __future__ import annotations

import argparse
import sys
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context

from stereopath.bench import parse_seeds

FEATURES = ("n_valleys", "n_plateaus", "n_mounds", "n_ditches", "n_rough_patches")
MAPS = ("stereo", "image")


def settings() -> dict[str, dict]:
    """Setting name -> env keyword arguments."""
    none = {f: (0, 0) for f in FEATURES}
    out = {"none (relief, rocks and walls)": {"terrain": "natural", **none}}
    for f in FEATURES:
        out[f"{f[2:].replace('_', ' ')} alone"] = {"terrain": "natural", **{g: (0, 0) for g in FEATURES if g != f}}
    out["mixed without them (relief + blobs)"] = {"terrain": "mixed", **none}
    return out


def _run(job: tuple[int, str, dict]) -> dict:
    from stereopath.episode import run_episode

    seed, map_kind, env_kwargs = job
    metrics, _ = run_episode(seed, "image_based", map_kind, env_kwargs=env_kwargs)
    return metrics


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", default="0-11")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--markdown", action="store_true", help="print a markdown table")
    args = ap.parse_args()
    seeds = parse_seeds(args.seeds)
    jobs = [(name, m, (s, m, kw)) for name, kw in settings().items() for m in MAPS for s in seeds]
    with ProcessPoolExecutor(max_workers=max(1, args.workers), mp_context=get_context("spawn")) as pool:
        results = list(pool.map(_run, [j for _, _, j in jobs]))
    table: dict[str, dict[str, list[dict]]] = {}
    for (name, m, _), metrics in zip(jobs, results, strict=True):
        table.setdefault(name, {}).setdefault(m, []).append(metrics)
    n = len(seeds)
    head = ["features (natural)", *(f"{m}: success / collided" for m in MAPS)]
    rows = []
    for name, by_map in table.items():
        cells = []
        for m in MAPS:
            ms = by_map[m]
            ok = sum(bool(x["success"]) for x in ms)
            hit = sum(x["collisions_pit"] + x["collisions_hill"] > 0 for x in ms)
            cells.append(f"{ok} / {n}, {hit} / {n}")
        rows.append([name, *cells])
    print(f"seeds {args.seeds}, image_based, pure pursuit")
    if args.markdown:
        print("| " + " | ".join(head) + " |\n|" + "---|" * len(head))
        for r in rows:
            print("| " + " | ".join(r) + " |")
    else:
        print(f"{head[0]:40s}" + "".join(f"{h:>28s}" for h in head[1:]))
        for r in rows:
            print(f"{r[0]:40s}" + "".join(f"{c:>28s}" for c in r[1:]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
