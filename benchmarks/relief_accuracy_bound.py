"""How accurate must the heights be? The vehicle grid's recall / precision against a height error.

Issue 13 asks perception's C-space grid for recall >= 95 % and precision >= 85 % against the
vehicle-aware truth (``Terrain.kind``) on ``natural`` and ``dem``. This benchmark measures what
that asks of the height map, apart from stereo:

1. **The rig's error.** ``--measure N`` scenes per family are rendered and perceived (the default
   pipeline); the perceived height minus the true surface, over the cells perception calls valid
   (the UGV's own body left out), gives the error's robust std (1.4826 MAD) and its lag-1
   correlation between neighbouring cells (from the robust std of their differences), fitted as a
   Gaussian-correlated field (sigma of the correlation kernel [cells]). The grid's own recall /
   precision on those scenes is printed beside it.
2. **The bound.** On ``--seeds`` scenes per family, the TRUE heights plus a synthetic error field
   (white Gaussian, blurred to the measured correlation, scaled to each ``--stds`` value) go through
   the vehicle grid's filter (``perception.vehicle_map.vehicle_obstacle_map``: the UGV's rule after a
   3 x 3 median and a Gaussian of ``--smooth`` cells, step and clearance raised by ``k`` times the
   error's std) for every smoothing and ``k`` in ``--k``. Scored against ``Terrain.kind``; cells within
   the chassis' reach of a box are left out on both sides (a box is scored by contact, its C-space is
   the rule's -- see ``tests/relief_scenes.truth_maps``). For each error level the best setting is
   printed: the highest recall with precision >= the target, else the highest recall + precision.

Evaluation only: it reads the ground truth (heights, kind) to make and score its inputs; nothing here
feeds perception. The error field's generator is seeded (``--seed``).

    python benchmarks/relief_accuracy_bound.py [--seeds 10] [--measure 6] [--families natural,dem]
        [--stds 0,0.25,0.5,1,1.5,2] [--smooth 0,0.75,1.5] [--k 0,1] [--set FIELD=VALUE ...] [--markdown]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import relief_scenes as rs  # noqa: E402

TARGET_RECALL, TARGET_PRECISION = 0.95, 0.85


def _env_kwargs(family: str, overrides: dict) -> dict:
    kw = {"terrain": family, **overrides}
    if family == "dem":
        path = rs.dem_path()
        if path is None:
            raise SystemExit("the DEM is not found (set STEREOPATH_EXTERNAL): cannot run the dem family")
        kw.setdefault("dem_path", str(path))
    return kw


def _truth(family: str, seed: int, overrides: dict):
    import gymnasium as gym

    import stereopath.envs  # noqa: F401  (registers the env)

    env = gym.make("StereoPath-v0", **_env_kwargs(family, overrides))
    try:
        env.reset(seed=seed)
        return env.unwrapped.ground_truth()
    finally:
        env.close()


def _near_boxes(kind: np.ndarray, cell_m: float) -> np.ndarray:
    """Cells within the chassis' half-diagonal of a box (kind 3): left out of the bound's scoring."""
    from stereopath.envs.truth import REACH_M

    r = int(math.ceil(REACH_M / cell_m))
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    return cv2.dilate((kind == 3).astype(np.uint8), disc).astype(bool)


def _error_field(rng: np.random.Generator, shape: tuple[int, int], std_m: float, corr_cells: float) -> np.ndarray:
    e = rng.standard_normal(shape).astype(np.float32)
    if corr_cells > 0:
        e = cv2.GaussianBlur(e, (0, 0), corr_cells)
    return e * np.float32(std_m / max(float(e.std()), 1e-12))


def _corr_sigma(rho1: float) -> float:
    """Sigma [cells] of the Gaussian kernel whose blurred white noise has lag-1 correlation ``rho1``
    (blurring by s gives the correlation exp(-L^2 / (4 s^2)))."""
    rho1 = min(max(rho1, 1e-3), 0.999)
    return math.sqrt(1.0 / (4.0 * -math.log(rho1)))


def measure(family: str, n: int, overrides: dict) -> dict:
    """The perceived map's error on ``n`` scenes: robust std, lag-1 correlation, the grid's R / P."""
    errs, rho, tp, fn, fp = [], [], 0, 0, 0
    for seed in range(n):
        _, scene, gt = rs.run_scene(f"{family} {seed}", seed, **_env_kwargs(family, overrides))
        xs, ys = scene.grid.centres_m()
        e = (scene.height_m - rs.true_surface(gt, xs, ys)).astype(np.float64)
        pose = np.asarray(gt.ugv_pose, float)
        ok = scene.valid & np.isfinite(e) & (np.hypot(xs - pose[0], ys - pose[1]) > 0.4)
        e = np.where(ok, e - np.median(e[ok]), np.nan)
        errs.append(e[ok])
        # robust lag-1 correlation: var(e(i+1) - e(i)) = 2 s^2 (1 - rho), both from robust stds (the
        # error has heavy tails at occlusion edges, which a Pearson coefficient would follow)
        s = 1.4826 * float(np.median(np.abs(e[ok])))
        d = np.concatenate([(e[:, 1:] - e[:, :-1]).ravel(), (e[1:, :] - e[:-1, :]).ravel()])
        d = d[np.isfinite(d)]
        sd = 1.4826 * float(np.median(np.abs(d - np.median(d))))
        rho.append(1.0 - sd * sd / (2.0 * s * s))
        truth = rs.truth_maps(gt, xs, ys, scene.config.ugv.climbable_slope_deg, scene.config.ugv.climbable_step_m)
        obs, t = np.asarray(scene.vehicle_obstacles, bool), truth["vehicle"]
        tp += int((obs & t).sum())
        fn += int((~obs & t).sum())
        fp += int((obs & ~t).sum())
    allerr = np.concatenate(errs)
    return {"std_m": 1.4826 * float(np.median(np.abs(allerr))), "rms_m": float(np.sqrt(np.mean(allerr ** 2))),
            "rho1": float(np.median(rho)), "recall": tp / max(tp + fn, 1), "precision": tp / max(tp + fp, 1)}


def bound(truths: list, std_m: float, corr_cells: float, smooth_cells: float, k: float, seed: int,
          slope_deg: float, step_m: float, min_area_m2: float) -> tuple[float, float]:
    from stereopath.perception.vehicle_map import vehicle_obstacle_map

    rng = np.random.default_rng(seed)
    tp = fn = fp = 0
    for gt in truths:
        h = gt.heights_m.astype(np.float32)
        use = ~_near_boxes(gt.kind, gt.cell_size_m)
        truth = gt.kind != 0
        z = h + _error_field(rng, h.shape, std_m, corr_cells) if std_m > 0 else h
        obs = vehicle_obstacle_map(z, np.ones(h.shape, bool), gt.cell_size_m, slope_deg, step_m, std_m,
                                   smooth_cells, k, min_area_m2)
        tp += int((obs & truth & use).sum())
        fn += int((~obs & truth & use).sum())
        fp += int((obs & ~truth & use).sum())
    return tp / max(tp + fn, 1), tp / max(tp + fp, 1)


def _floats(text: str) -> list[float]:
    return [float(v) for v in text.split(",") if v.strip()]


def main() -> int:
    from stereopath.envs.config import StereoPathConfig
    from stereopath.episode_cmd import parse_overrides
    from stereopath.perception.config import MapParams

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--families", default="natural,dem", help="comma list of natural, dem")
    ap.add_argument("--seeds", type=int, default=10, help="scenes per family for the bound (seeds 0..N-1; 0: skip)")
    ap.add_argument("--measure", type=int, default=6, help="scenes per family rendered and perceived (0: skip)")
    ap.add_argument("--stds", default="0,0.25,0.5,1,1.5,2", help="synthetic error std values [cm]")
    ap.add_argument("--smooth", default="0,0.75,1.5", help="the filter's Gaussian sigma values [cells]")
    ap.add_argument("--k", default="0,1", help="noise factors of the step and clearance limits")
    ap.add_argument("--corr", type=float, default=None,
                    help="correlation sigma of the synthetic error [cells] (default: fitted to the measured error)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the synthetic error fields")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="FIELD=VALUE",
                    help="env config override for every scene, e.g. --set baseline_m=2.0 (repeatable)")
    ap.add_argument("--markdown", action="store_true", help="print markdown tables")
    args = ap.parse_args()
    overrides = parse_overrides(args.overrides)
    families = [f.strip() for f in args.families.split(",") if f.strip()]
    for f in families:
        if f not in ("natural", "dem"):
            ap.error(f"--families: {f!r} is not one of natural, dem")
    stds, smooths, ks = _floats(args.stds), _floats(args.smooth), _floats(args.k)
    min_area = MapParams().vehicle_min_area_m2

    def table(head: list[str], rows: list[list[str]]) -> None:
        if args.markdown:
            print("| " + " | ".join(head) + " |\n|" + "---|" * len(head))
            for r in rows:
                print("| " + " | ".join(r) + " |")
        else:
            for r in [head, *rows]:
                print("  ".join(f"{v:>14s}" for v in r))
        print()

    t0 = time.perf_counter()
    print(f"targets: recall >= {TARGET_RECALL}, precision >= {TARGET_PRECISION}; overrides: {overrides or 'none'}\n")
    measured: dict[str, dict] = {}
    if args.measure > 0:
        rows = []
        for f in families:
            m = measure(f, args.measure, overrides)
            measured[f] = m
            rows.append([f, str(args.measure), f"{100 * m['std_m']:.2f}", f"{100 * m['rms_m']:.2f}", f"{m['rho1']:.2f}",
                         f"{_corr_sigma(m['rho1']):.2f}", f"{m['recall']:.3f}", f"{m['precision']:.3f}"])
        print("the rig's height error (perceived - true) and its vehicle grid against Terrain.kind")
        table(["family", "scenes", "robust std [cm]", "rms [cm]", "lag-1 corr", "corr sigma [cells]", "grid R",
               "grid P"], rows)
    for f in families if args.seeds > 0 else ():
        corr = args.corr if args.corr is not None else (_corr_sigma(measured[f]["rho1"]) if f in measured else 1.0)
        truths = [_truth(f, s, overrides) for s in range(args.seeds)]
        cfg = StereoPathConfig(**_env_kwargs(f, overrides))
        slope, step = cfg.ugv_climbable_slope_deg, cfg.ugv_climbable_step_m
        rows, best_rows = [], []
        for sd in stds:
            results = []
            for sm in smooths:
                for k in ks:
                    r, p = bound(truths, sd / 100.0, corr, sm, k, args.seed, slope, step, min_area)
                    results.append((sm, k, r, p))
                    rows.append([f"{sd:.2f}", f"{sm:.2f}", f"{k:g}", f"{r:.3f}", f"{p:.3f}"])
            ok = [x for x in results if x[3] >= TARGET_PRECISION]
            best = max(ok, key=lambda x: x[2]) if ok else max(results, key=lambda x: x[2] + x[3])
            met = best[2] >= TARGET_RECALL and best[3] >= TARGET_PRECISION
            best_rows.append([f"{sd:.2f}", f"{best[0]:.2f}", f"{best[1]:g}", f"{best[2]:.3f}", f"{best[3]:.3f}",
                              "yes" if met else "no"])
        print(f"{f}: the filter on the true heights + a synthetic error (correlation sigma {corr:.2f} cells), "
              f"{args.seeds} scenes")
        table(["error std [cm]", "smooth [cells]", "k", "recall", "precision"], rows)
        print(f"{f}: best setting per error level")
        table(["error std [cm]", "smooth [cells]", "k", "recall", "precision", "targets met"], best_rows)
    print(f"({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
