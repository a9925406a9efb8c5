"""Planner speed and path length side by side, on an 800 x 800 arena grid and on maze512.

    python benchmarks/planning_speed.py [--repeats 7] [--json PATH]

Scenes: (1) "arena800": the default 10 m arena at 0.0125 m cells (800 x 800), seeded random
discs (hills/pits), blocks and a wall, two of them across the start-goal line, UGV radius 0.29 m;
perception-like features = obstacle outline corners and edges plus free-space "texture" corners
up to 500 candidates.  (2) "maze512": MovingAI maze512-32-9 (cell 1 m, radius 0), its longest
listed scenario; image_based uses grid-derived corners only there.  (3) "clutter800": A* alone on
four heavily cluttered 800 x 800 maps (60-80 seeded boxes and discs, radius 0.29 m, start and
goal in opposite corners; one has no path, so the search covers all it can reach).  Times are
medians after one warm-up run (numba compile excluded).  The paper's figures (Iz & Unel, Tables
I-IV, whole pipeline on a laptop, other scenes) are printed beside, for scale only.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from stereopath.planning import Features, GridMap, PlanProblem, make_planner, ompl_available  # noqa: E402
from stereopath.planning.astar_reference import astar_grid_reference  # noqa: E402
from stereopath.planning.grid_query import prepare_grid_query  # noqa: E402
from stereopath.planning.inflate import inflate_occupancy  # noqa: E402
from stereopath.planning.path_check import path_is_collision_free  # noqa: E402

PAPER_S = {"astar": (109.42, 157.78), "prm": (2.52, 4.89), "image_based": (1.61, 3.38)}
MOVINGAI = ROOT.parent / "shared" / "external" / "movingai"


def arena_scene(seed: int = 2024, n_candidates: int = 500) -> PlanProblem:
    rng = np.random.default_rng(seed)
    n, h = 800, 0.0125
    grid_origin = (-5.0 + h / 2, -5.0 + h / 2)
    occ = np.zeros((n, n), dtype=bool)
    ys, xs = np.mgrid[0:n, 0:n] * h
    xs = xs + grid_origin[0]
    ys = ys + grid_origin[1]
    start, goal = np.array([-4.0, -3.5]), np.array([4.0, 3.5])
    corners: list[np.ndarray] = []
    segments: list[np.ndarray] = []

    def on_line(t: float) -> np.ndarray:
        return start + t * (goal - start) + rng.normal(0, 0.3, 2)

    discs = [on_line(0.35), rng.uniform(-4, 4, 2), rng.uniform(-4, 4, 2), rng.uniform(-4, 4, 2)]
    for centre in discs:
        radius = rng.uniform(0.55, 1.0)
        occ |= (xs - centre[0]) ** 2 + (ys - centre[1]) ** 2 <= radius**2
        ang = np.linspace(0, 2 * np.pi, 13)[:-1]
        poly = centre + radius * np.column_stack([np.cos(ang), np.sin(ang)])
        corners.extend(poly)
        segments.extend(np.stack([poly, np.roll(poly, -1, axis=0)], axis=1))
    boxes = [(on_line(0.7), 0.8, 0.8)] + [(rng.uniform(-4, 4, 2), rng.uniform(0.4, 0.9), rng.uniform(0.4, 0.9))
                                          for _ in range(3)]
    boxes.append((rng.uniform(-3, 3, 2), 2.5, 0.2))  # a wall
    for centre, w, hgt in boxes:
        x0, x1, y0, y1 = centre[0] - w / 2, centre[0] + w / 2, centre[1] - hgt / 2, centre[1] + hgt / 2
        occ |= (xs >= x0) & (xs <= x1) & (ys >= y0) & (ys <= y1)
        poly = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
        corners.extend(poly)
        segments.extend(np.stack([poly, np.roll(poly, -1, axis=0)], axis=1))
    grid = GridMap(occ, h, grid_origin)
    blocked = inflate_occupancy(occ, 0.29, h)
    extra = []
    while len(corners) + len(extra) < n_candidates:
        p = rng.uniform(-4.9, 4.9, 2)
        rc = grid.world_to_cell(p)
        if not occ[rc[0], rc[1]]:
            extra.append(p)
    feats = Features(np.array(corners + extra), np.array(segments))
    for p in (start, goal):
        rc = grid.world_to_cell(p)
        assert not blocked[rc[0], rc[1]], "benchmark start/goal must be free"
    return PlanProblem(stereo_map=grid, image_map=grid, start_xy_m=tuple(start), goal_xy_m=tuple(goal),
                       footprint_radius_m=0.29, features=feats)


def clutter_scene(seed: int, n_obstacles: int) -> PlanProblem:
    """A heavily cluttered 800 x 800 map (A* only): seeded boxes and discs, far-apart corners."""
    rng = np.random.default_rng(seed)
    n, h = 800, 0.0125
    occ = np.zeros((n, n), dtype=bool)
    ii, jj = np.mgrid[0:n, 0:n]
    for _ in range(n_obstacles):
        if rng.random() < 0.5:
            r, c = rng.integers(0, n, 2)
            rh, cw = rng.integers(8, 80, 2)
            occ[r : r + rh, c : c + cw] = True
        else:
            ci, cj = rng.uniform(0, n, 2)
            occ |= (ii - ci) ** 2 + (jj - cj) ** 2 <= rng.uniform(5, 40) ** 2
    grid = GridMap(occ, h, (-5.0 + h / 2, -5.0 + h / 2))
    free = np.argwhere(~inflate_occupancy(occ, 0.29, h))
    start, goal = free[np.argmin(free.sum(axis=1))], free[np.argmax(free.sum(axis=1))]
    return PlanProblem(grid, grid, tuple(grid.cell_to_world(start)), tuple(grid.cell_to_world(goal)), 0.29)


def bench_clutter(repeats: int) -> dict:
    out = {}
    for seed, n_obstacles in ((1, 60), (6, 60), (3, 80), (6, 80)):  # the last one has no path
        problem = clutter_scene(seed, n_obstacles)
        res, med = timed(make_planner("astar"), problem, repeats)
        out[f"seed{seed}_{n_obstacles}"] = {"success": res.success, "median_s": med,
                                             "expansions": res.stats.get("expansions", 0.0)}
    return out


def maze_scene() -> PlanProblem | None:
    path = MOVINGAI / "maze512-32-9.map"
    if not path.exists():
        return None
    lines = path.read_text().splitlines()
    h, w = int(lines[1].split()[1]), int(lines[2].split()[1])
    occ = np.array([[ch not in ".GS" for ch in row[:w]] for row in lines[4 : 4 + h]], dtype=bool)
    scen = [ln.split("\t") for ln in (MOVINGAI / "maze512-32-9.map.scen").read_text().splitlines()[1:] if ln]
    best = max(scen, key=lambda f: float(f[8]))
    grid = GridMap(occ, 1.0, (0.0, 0.0))
    return PlanProblem(grid, grid, (float(best[4]), float(best[5])), (float(best[6]), float(best[7])), 0.0,
                       outside_is_obstacle=False)


def timed(planner, problem: PlanProblem, repeats: int):
    planner.plan(problem)  # warm-up (numba compile / cache load)
    runs = [planner.plan(problem) for _ in range(repeats)]
    return runs[-1], statistics.median(r.compute_s for r in runs)


def bench_scene(label: str, problem: PlanProblem, repeats: int, with_paper: bool) -> dict:
    out: dict[str, dict] = {}
    grid = problem.selected_map
    blocked = inflate_occupancy(grid.occupied, problem.footprint_radius_m, grid.cell_size_m,
                                problem.outside_is_obstacle)
    specs = [("astar", {}), ("theta_star", {}), ("prm", {"seed": 0, "n_samples": 1000, "k": 10}),
             ("image_based", {})]
    if with_paper:
        specs.append(("image_based_paper", {}))
    for name, opts in specs:
        res, med = timed(make_planner(name, **opts), problem, repeats)
        out[name] = {"success": res.success, "length_m": res.cost_m, "median_s": med, "reason": res.reason,
                     "collision_free": bool(res.success and path_is_collision_free(grid, blocked, res.waypoints_m)),
                     "stats": res.stats}
    # A* search only (inflation excluded) and the plain-Python reference
    astar = make_planner("astar")
    query = prepare_grid_query(problem, "astar", 0.0)
    astar.search(query)
    search_s = []
    for _ in range(repeats):
        t = time.perf_counter()
        astar.search(query)
        search_s.append(time.perf_counter() - t)
    out["astar"]["search_only_median_s"] = statistics.median(search_s)
    ref_s = []
    for _ in range(2):
        t = time.perf_counter()
        _, ref_cost, _ = astar_grid_reference(query.blocked, query.start_rc, query.goal_rc)
        ref_s.append(time.perf_counter() - t)
    out["astar_python_reference"] = {"median_s": statistics.median(ref_s),
                                     "length_cells_equal": math.isclose(
                                         ref_cost, out["astar"]["stats"].get("grid_cost_m", math.inf)
                                         / grid.cell_size_m, abs_tol=1e-6)}
    if ompl_available():
        res, med = timed(make_planner("ompl_prm", seed=0, time_limit_s=5.0), problem, max(3, repeats // 2))
        out["ompl_prm"] = {"success": res.success, "length_m": res.cost_m, "median_s": med, "reason": res.reason,
                           "collision_free": bool(res.success and path_is_collision_free(grid, blocked,
                                                                                        res.waypoints_m))}
    return out


def print_table(label: str, shape: tuple[int, int], rows: dict) -> None:
    print(f"\n== {label}: {shape[0]} x {shape[1]} cells ==")
    print(f"{'planner':<24}{'ok':>4}{'free':>6}{'length m':>11}{'median ms':>12}   notes / paper (s)")
    a = rows["astar"]
    for name, r in rows.items():
        if name == "astar_python_reference":
            ratio = r["median_s"] / a["search_only_median_s"]
            print(f"{'astar (plain Python)':<24}{'':>4}{'':>6}{'':>11}{r['median_s'] * 1e3:>12.1f}   "
                  f"numba search is {ratio:.0f}x faster; equal cost: {r['length_cells_equal']}")
            continue
        note = ""
        if name == "astar":
            note = f"search only {r['search_only_median_s'] * 1e3:.1f} ms; paper {PAPER_S['astar']}"
        elif name == "prm":
            note = f"{int(r['stats'].get('samples', 0))} samples; paper {PAPER_S['prm']}"
        elif name.startswith("image_based"):
            note = (f"{int(r['stats'].get('graph_nodes', 0))} nodes, {int(r['stats'].get('segments', 0))} segments; "
                    f"paper {PAPER_S['image_based']} (whole pipeline)")
        elif name == "ompl_prm" and "prm" in rows and r["success"] and rows["prm"]["success"]:
            note = (f"vs our prm: length x{r['length_m'] / rows['prm']['length_m']:.3f}, "
                    f"time x{r['median_s'] / rows['prm']['median_s']:.2f}")
        length = f"{r['length_m']:.3f}" if r["success"] else "-"
        print(f"{name:<24}{'y' if r['success'] else 'n':>4}{'y' if r['collision_free'] else 'n':>6}"
              f"{length:>11}{r['median_s'] * 1e3:>12.1f}   {note}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--json", type=Path, default=None, help="write all figures as one JSON object")
    args = ap.parse_args(argv)
    if args.repeats < 1:
        ap.error("--repeats must be >= 1")
    figures: dict = {"paper_s": PAPER_S, "targets_s": {"astar": 0.05, "image_based": 0.02, "prm": 0.15}}
    arena = arena_scene()
    figures["arena800"] = bench_scene("arena800", arena, args.repeats, with_paper=True)
    figures["arena800"]["n_candidates"] = int(arena.features.corners_m.shape[0])
    print_table("arena800 (10 m arena, 0.0125 m cells, radius 0.29 m, "
                f"{arena.features.corners_m.shape[0]} feature corners)", arena.selected_map.shape,
                {k: v for k, v in figures["arena800"].items() if isinstance(v, dict)})
    maze = maze_scene()
    if maze is not None:
        figures["maze512"] = bench_scene("maze512", maze, args.repeats, with_paper=False)
        print_table("maze512-32-9 (longest scenario, radius 0)", maze.selected_map.shape, figures["maze512"])
    else:
        print(f"\nmaze512 skipped: {MOVINGAI} not found")
    figures["clutter800"] = bench_clutter(args.repeats)
    print("\n== clutter800: A* on heavily cluttered 800 x 800 maps (radius 0.29 m) ==")
    for key, r in figures["clutter800"].items():
        print(f"{'astar ' + key:<24}{'y' if r['success'] else 'n':>4}{'':>6}{'':>11}{r['median_s'] * 1e3:>12.1f}   "
              f"{int(r['expansions'])} expansions")
    print(f"\nOMPL installed: {ompl_available()}")
    if args.json is not None:
        args.json.write_text(json.dumps(figures, indent=2, default=float))
        print(f"figures written to {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
