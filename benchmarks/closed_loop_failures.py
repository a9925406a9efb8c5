"""Why closed-loop episodes fail: every entry of the UGV's centre into a truth obstacle, with what the maps said.

Runs the default episode (``stereopath.episode.run_episode``) per seed and, from the driven trace (the
true centre before each control step), lists each entry into a hill or pit cell of the truth
(``Terrain.kind``): when, where, the vehicle rule's failed checks at that cell on the true heights
(``stereopath.vehicle.traversable``: slope, step, roughness, approach, high-centring, departure) and
whether perception's geometric grid (``SceneModel.obstacles``) and its vehicle grid
(``SceneModel.vehicle_obstacles``) marked the cell. Evaluation code: it reads the env's truth after the
episode, nothing of it reaches the agent. At the end, entries counted per truth reason and per
"seen by" class.

    python benchmarks/closed_loop_failures.py --terrain natural --map stereo --seeds 0-19
    python benchmarks/closed_loop_failures.py --terrain dem --dem ../shared/external/dem/hydrosheds_dem.npy --seeds 0-39
"""

from __future__ import annotations

import argparse
import collections
import sys

import cv2
import gymnasium as gym
import numpy as np

import stereopath  # noqa: F401  (registers StereoPath-v0)
from stereopath.bench import parse_seeds
from stereopath.envs.terrain import HILL, PIT
from stereopath.episode import run_episode
from stereopath.episode_cmd import add_terrain_options, benchmark_terrain
from stereopath.vehicle import REASON_NAMES, VehicleCapability, traversable


def _names(bits: int) -> str:
    return "+".join(n for b, n in REASON_NAMES.items() if bits & b) or "none"


def _off_path_m(p: np.ndarray, waypoints: np.ndarray) -> float:
    """Distance [m] from ``p`` to the polyline ``waypoints`` (N, 2)."""
    w = np.asarray(waypoints, float).reshape(-1, 2)
    if len(w) == 1:
        return float(np.hypot(*(p - w[0])))
    a, b = w[:-1], w[1:]
    ab = b - a
    t = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12), 0.0, 1.0)
    return float(np.min(np.hypot(*(a + t[:, None] * ab - p).T)))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_terrain_options(ap)  # --terrain (here default natural), --dem, --heightmap ...: as in the CLI
    ap.add_argument("--map", choices=("stereo", "image"), default="stereo")
    ap.add_argument("--planner", default="image_based")
    ap.add_argument("--seeds", default="0-9", help="e.g. 0-19 or 1,4,7")
    args = ap.parse_args()
    kw = benchmark_terrain(ap, args, "natural")
    by_reason: collections.Counter[str] = collections.Counter()
    by_seen: collections.Counter[str] = collections.Counter()
    for seed in parse_seeds(args.seeds):
        metrics, rec = run_episode(seed, args.planner, args.map, env_kwargs=kw)
        env = gym.make("StereoPath-v0", **kw)
        try:
            env.reset(seed=seed)
            truth = env.unwrapped.ground_truth()
            cap = VehicleCapability(climbable_slope_deg=env.unwrapped.config.ugv_climbable_slope_deg,
                                    climbable_step_m=env.unwrapped.config.ugv_climbable_step_m)
        finally:
            env.close()
        _, reasons = traversable(truth.heights_m, truth.cell_size_m, cap)
        print(f"seed {seed}: {metrics['reason']}; success {metrics['success']}; pit {metrics['collisions_pit']}, "
              f"hill {metrics['collisions_hill']}, box {metrics['collisions_box']}; vehicle map "
              f"{metrics['vehicle_map']}")
        xy = np.asarray(rec.true_xy).reshape(-1, 2)
        scene = rec.agent.scene
        if len(xy) == 0 or scene is None:
            continue
        kinds = truth.kind_at(xy)
        relief = (kinds == HILL) | (kinds == PIT)
        entries = np.flatnonzero(relief[1:] & ~relief[:-1]) + 1
        veh = scene.vehicle_obstacles
        # where the grid stood: the distance from each entry to its nearest vehicle-grid cell, how much of the
        # truth obstacle entered (its 8-connected component) the grid marked, and how far the UGV was off its
        # planned path (tracking) -- a missed feature, an edge misplaced, or a path not followed
        _, comp = cv2.connectedComponents((truth.kind == HILL).astype(np.uint8) | (truth.kind == PIT), 8)
        gxs, _ = scene.grid.centres_m()
        if veh is not None and veh.any():
            vdist_cells = cv2.distanceTransform((~np.asarray(veh, bool)).astype(np.uint8), cv2.DIST_L2, 5)
        else:
            vdist_cells = None
        plan = rec.agent.plan.waypoints_m if rec.agent.plan is not None else None
        for i in entries:
            p = xy[i]
            r, c = truth.world_to_cell(p[None])[0]
            pr, pc = scene.grid.world_to_cell(p[None])[0]
            inside = 0 <= pr < scene.obstacles.shape[0] and 0 <= pc < scene.obstacles.shape[1]
            geo = bool(scene.obstacles[pr, pc]) if inside else False
            vm = bool(veh[pr, pc]) if (inside and veh is not None) else False
            why = _names(int(reasons[r, c]))
            seen = "geometric" if geo else ("vehicle only" if vm else "neither")
            near = (f"{vdist_cells[pr, pc] * scene.grid.cell_size_m:.2f} m" if (inside and vdist_cells is not None)
                    else "-")
            lab = comp[r, c]
            cells = comp == lab
            tpts = np.stack([truth.origin_m[0] + np.nonzero(cells)[1] * truth.cell_size_m,
                             truth.origin_m[1] + np.nonzero(cells)[0] * truth.cell_size_m], axis=1)
            gc = scene.grid.world_to_cell(tpts)
            ok = (gc[:, 0] >= 0) & (gc[:, 0] < gxs.shape[0]) & (gc[:, 1] >= 0) & (gc[:, 1] < gxs.shape[1])
            share = float(np.mean(veh[gc[ok, 0], gc[ok, 1]])) if (veh is not None and ok.any()) else 0.0
            off = _off_path_m(p, plan) if plan is not None else float("nan")
            by_reason[why] += 1
            by_seen[seen] += 1
            kind = "hill" if kinds[i] == HILL else "pit"
            print(f"  entry t={rec.t_s[i]:5.1f} s at ({p[0]:+.2f}, {p[1]:+.2f}) m: {kind}, rule fails: {why}; "
                  f"marked by: {seen}; nearest vehicle-grid cell {near}; the grid marks {share:.0%} of this "
                  f"obstacle ({int(cells.sum())} cells); {off:.2f} m off the planned path")
    print("\nentries per failed check of the rule:", dict(by_reason.most_common()))
    print("entries per grid that marked the cell:", dict(by_seen.most_common()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
