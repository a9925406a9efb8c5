"""``stereopath episode``: one headless episode, its metrics and its pictures."""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import difflib
import json
import math
import sys
from pathlib import Path
from typing import Any

from stereopath.cli import UsageError, non_negative_int, out_dir_arg, prepare_out_dir, user_errors_exit_2

#: the files ``episode`` writes into --out (episode.mp4 with --video)
OUTPUT_FILES = ("metrics.json", "overlay.png", "trajectory.png")


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    from stereopath.envs.config import DIFFICULTIES
    from stereopath.planning.registry import available_planners

    p = subparsers.add_parser(
        "episode", help="run one headless episode and write metrics.json, overlay.png, trajectory.png",
        description="Run one closed-loop episode of StereoPath-v0 (perception -> planner -> ruckig -> EKF + "
        "pure pursuit) and write DIR/metrics.json, DIR/overlay.png (the paper's Figs. 6-9 style: corners, "
        "segment endpoints, plan, smoothed trajectory, driven trace) and DIR/trajectory.png (speed and heading).",
    )
    p.add_argument("--seed", type=non_negative_int, required=True,
                   help="episode seed, an integer >= 0 (reset(seed=...)); same seed, same run")
    p.add_argument("--planner", default="image_based", metavar="PLANNER",
                   help="planner: a name (" + ", ".join(available_planners()) + "; default image_based, the "
                   "paper's algorithm with a clearance check), an entry point of group stereopath.planners, or "
                   "module:Class (the current directory is importable)")
    p.add_argument("--controller", default="pure_pursuit", metavar="CONTROLLER",
                   help="path tracker: pure_pursuit (regulated pure pursuit, default), an entry point of group "
                   "stereopath.controllers, or module:Class")
    p.add_argument("--map", dest="map_kind", default="stereo", choices=("stereo", "image"),
                   help="stereo = depth-aware traversability map; image = the paper's depth-blind single-image map")
    p.add_argument("--difficulty", default="default", choices=DIFFICULTIES, help="scene preset")
    p.add_argument("--out", type=out_dir_arg, required=True,
                   help="output directory (created if missing; one holding an earlier run's files needs --force)")
    p.add_argument("--force", action="store_true",
                   help="replace an earlier run's files in DIR (without it, a DIR that holds any of them is refused)")
    p.add_argument("--video", action="store_true", help="also write DIR/episode.mp4 (top view with the trail)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="FIELD=VALUE",
                   help="override an env config field, e.g. --set image_noise_std=4 (repeatable; JSON values)")
    add_terrain_options(p)
    p.set_defaults(func=run)


def add_terrain_options(p: argparse.ArgumentParser) -> None:
    """--heightmap, --heightmap-cell-m, --heightmap-texture, --terrain, --dem (episode and bench)."""
    p.add_argument("--heightmap", type=Path, default=None, metavar="FILE",
                   help="drive on this heightmap instead of a generated scene: .npy, .npz (first array, or "
                   "FILE.npz:NAME), or a one-channel GeoTIFF/PNG OpenCV reads; heights [m] relative to the map's "
                   "median (or --set heightmap_datum_m=Z); integer heights (8/16-bit PNG grey levels) need --set "
                   "heightmap_scale_m=M (metres per level); nodata samples (the GeoTIFF's tag, --set "
                   "heightmap_nodata=V, -32768, -9999) are refused; config field heightmap_path")
    p.add_argument("--heightmap-cell-m", type=float, default=None, metavar="M",
                   help="the heightmap's cell size [m] (default: the arena, arena_size_m, over its side - 1; given, "
                   "the arena becomes (side - 1) x M unless --set arena_size_m is given)")
    p.add_argument("--heightmap-texture", type=Path, default=None, metavar="IMG",
                   help="the ground's texture for --heightmap: an image file (default: the procedural texture)")
    p.add_argument("--terrain", default=None, choices=("blobs", "natural", "dem", "mixed"),
                   help="terrain family (config field terrain; default blobs): blobs = hills, pits and boxes; "
                   "natural = seeded relief with ridges, valleys, cliffs, ditches, ramps and rough patches; dem = "
                   "random windows of --dem FILE")
    p.add_argument("--dem", type=Path, default=None, metavar="FILE",
                   help="the DEM of --terrain dem (.npy, .npz, GeoTIFF/PNG; implies --terrain dem); field dem_path")


def benchmark_terrain(ap: argparse.ArgumentParser, args: argparse.Namespace, default_terrain: str) -> dict[str, Any]:
    """The env keywords of a benchmark's terrain options (:func:`add_terrain_options`) at the default
    difficulty; ``--terrain`` is ``default_terrain`` when no terrain option is given. A bad option exits
    through ``ap.error`` (status 2), naming it."""
    if args.terrain is None and args.dem is None and args.heightmap is None:
        args.terrain = default_terrain
    try:
        return terrain_overrides(args, {}, "default")
    except UsageError as err:
        ap.error(str(err))
        raise  # ap.error exits; for the type checker


def terrain_overrides(args: argparse.Namespace, overrides: dict[str, Any], difficulty: str) -> dict[str, Any]:
    """``overrides`` with the fields the terrain options stand for (a field given twice: UsageError).

    Files are made absolute (a bench's workers, a resumed sweep) and read here, so a bad file is one
    line naming the option. Without --heightmap-cell-m the heightmap spans the arena (``arena_size_m``
    of the preset or --set); with it, the arena is (side - 1) x M unless --set arena_size_m is given.
    """
    import numpy as np

    from stereopath.envs.config import FIELD_RULES, preset
    from stereopath.envs.stereo_path_env import UGV_FOOTPRINT_RADIUS_M
    from stereopath.envs.terrain import from_heightmap
    from stereopath.envs.terrain_dem import load_elevation, load_texture

    out = dict(overrides)

    def read(loader: Any, path: str, option: str) -> Any:
        """The file read by ``loader``; its ValueError (naming the option) as a UsageError."""
        try:
            return loader(path, option)
        except ValueError as err:
            raise UsageError(str(err)) from None

    def put(option: str, field: str, value: Any) -> None:
        if field in out:
            raise UsageError(f"{option}: sets the config field {field}, which --set gives too; give it once")
        out[field] = value

    heightmap = getattr(args, "heightmap", None)
    if heightmap is None:
        for option, value in (("--heightmap-cell-m", args.heightmap_cell_m), ("--heightmap-texture",
                                                                              args.heightmap_texture)):
            if value is not None:
                raise UsageError(f"{option}: needs --heightmap FILE")
    else:
        path = str(heightmap.expanduser().resolve())

        def number(field: str) -> float | None:  # a --set value the read needs (a bad one: the config names it)
            v = out.get(field)
            return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else None

        hm = read(lambda p, o: load_elevation(p, o, number("heightmap_nodata"), number("heightmap_scale_m"),
                                              "heightmap_scale_m"), path, "--heightmap")
        put("--heightmap", "heightmap_path", path)
        side = hm.shape[0]
        if hm.shape[0] != hm.shape[1] or side < 8:  # before a cell size is derived from it (and blamed)
            which = "" if ":" not in str(heightmap) and not path.lower().endswith(".npz") else \
                " (of an .npz: its first array, or FILE.npz:NAME)"
            raise UsageError(f"--heightmap {heightmap}: the heights are {hm.shape[0]} x {hm.shape[1]}{which}; a "
                             "heightmap is square with sides >= 8 samples")
        lo, hi = FIELD_RULES["heightmap_cell_m"].bounds(preset(difficulty))
        arena_lo, arena_hi = FIELD_RULES["arena_size_m"].bounds(preset(difficulty))
        if args.heightmap_cell_m is not None:
            cell = float(args.heightmap_cell_m)
            if not (math.isfinite(cell) and lo <= cell <= hi):
                raise UsageError(f"--heightmap-cell-m {args.heightmap_cell_m}: out of range; allowed [{lo:g}, {hi:g}] "
                                 "m (config field heightmap_cell_m)")
            put("--heightmap-cell-m", "heightmap_cell_m", cell)
            if "arena_size_m" not in out:
                span = (side - 1) * cell
                if not arena_lo <= span <= arena_hi:
                    raise UsageError(f"--heightmap-cell-m {cell:g}: the heightmap's {side} samples a side then span "
                                     f"{span:g} m, but the arena (arena_size_m) allows [{arena_lo:g}, {arena_hi:g}] m")
                out["arena_size_m"] = float(span)
        elif "heightmap_cell_m" not in out:
            try:
                arena = float(out.get("arena_size_m", preset(difficulty).arena_size_m))
            except (TypeError, ValueError) as err:
                raise UsageError(f"--set arena_size_m: {err}") from None
            cell = arena / max(side - 1, 1)
            if not lo <= cell <= hi:
                raise UsageError(f"--heightmap {heightmap}: {side} samples a side over the arena of {arena:g} m "
                                 f"(arena_size_m) make cells of {cell:g} m; allowed [{lo:g}, {hi:g}] m: give "
                                 "--heightmap-cell-m M, or --set arena_size_m")
            out["heightmap_cell_m"] = cell
        if args.heightmap_texture is not None:
            tex = str(args.heightmap_texture.expanduser().resolve())
            read(load_texture, tex, "--heightmap-texture")
            put("--heightmap-texture", "heightmap_texture_path", tex)
        keys = ("heightmap_path", "heightmap_cell_m", "arena_size_m", "heightmap_texture_path", "heightmap_datum_m",
                "altitude_m", "heightmap_scale_m", "heightmap_nodata", "goal_radius_m")
        try:  # the map against the arena and the drone, and a route on it: one line naming the option
            cfg = preset(difficulty, **{k: out[k] for k in keys if k in out})
            from_heightmap(cfg, np.random.default_rng(0), UGV_FOOTPRINT_RADIUS_M)
        except (TypeError, ValueError) as err:
            raise UsageError(f"--heightmap {heightmap}: {err}") from None
    if args.dem is not None:
        dem = str(args.dem.expanduser().resolve())
        nodata = out.get("heightmap_nodata")
        nodata = float(nodata) if isinstance(nodata, (int, float)) and not isinstance(nodata, bool) else None
        read(lambda p, o: load_elevation(p, o, nodata), dem, "--dem")
        put("--dem", "dem_path", dem)
        if args.terrain not in (None, "dem"):
            raise UsageError(f"--dem: goes with --terrain dem, not --terrain {args.terrain}")
        if "terrain" not in out:
            out["terrain"] = "dem"
    if args.terrain == "dem" and "dem_path" not in out:
        raise UsageError("--terrain dem: needs --dem FILE (or --set dem_path=FILE)")
    if args.terrain is not None:
        if out.get("terrain") != args.terrain or "terrain" in overrides:
            put("--terrain", "terrain", args.terrain)
    return out


def parse_overrides(items: list[str], option: str = "--set") -> dict[str, Any]:
    """``["image_noise_std=4", "n_hills=[1,2]"]`` -> ``{"image_noise_std": 4, "n_hills": (1, 2)}``.

    Values are JSON (lists become tuples); text that is not JSON stays a string, for the config to
    judge. A malformed item or a field given twice raises :class:`UsageError`.
    """
    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        key = key.strip()
        if not sep or not key:
            raise UsageError(f"{option} expects FIELD=VALUE (e.g. image_noise_std=4), got {item!r}")
        if key in out:
            raise UsageError(f"{option} {key}: given twice; give each field once")
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
        if isinstance(out[key], list):
            out[key] = tuple(out[key])
    return out


def validate_plugins(command: str, planners: list[str], controller: str | None) -> None:
    """Resolve (import) the planner and controller specs before any episode starts, with the current
    directory importable as ``python -m`` has it. A bad spec is a user error: one line on stderr
    naming the option and the value, then exit status 2."""
    from stereopath.control.registry import controller_accepts_seed, resolve_controller
    from stereopath.planning.registry import planner_accepts_seed, resolve_planner
    from stereopath.plugins import PluginError, ensure_cwd_importable

    ensure_cwd_importable()
    # (option, spec, resolve, what, method, positional arguments, keywords) of each plug-in, as the agent builds it
    checks = [(f"--planner{'s' if command == 'bench' else ''}", p, resolve_planner, "planner", "plan", 0,
               planner_accepts_seed) for p in planners]
    if controller is not None:
        checks.append(("--controller", controller, resolve_controller, "controller", "step", 2,
                       controller_accepts_seed))
    for option, spec, resolve, what, method, n_args, accepts_seed in checks:
        try:
            factory = resolve(spec)
            keywords = {"seed": 0} if accepts_seed(spec) else {}
        except PluginError as err:
            raise UsageError(f"{option}: {err}") from None
        problem = _factory_problem(factory, what, method, n_args, keywords)
        if problem:
            protocol = "planning.problem.Planner" if what == "planner" else "control.protocol.Controller"
            raise UsageError(f"{option} {spec}: {problem}; a {what} is a class (or factory) with a {method}() "
                             f"method (see stereopath.{protocol})")


def _factory_problem(factory: Any, what: str, method: str, n_args: int, keywords: dict[str, Any]) -> str | None:
    """Why ``factory`` cannot build a plug-in the way the agent calls it (``n_args`` positional arguments,
    then ``keywords``), judged without calling it: a class without ``method``, or a signature that does not
    take the call. None when it looks right or cannot be told (no signature: judged when the episode builds it)."""
    import inspect

    if inspect.isclass(factory) and not callable(getattr(factory, method, None)):
        return f"names the class {factory.__name__}, which has no {method}() method"
    try:
        sig = inspect.signature(factory)
    except (TypeError, ValueError):
        return None
    try:
        sig.bind(*([None] * n_args), **keywords)
    except TypeError as err:
        name = getattr(factory, "__qualname__", type(factory).__name__)
        call = ", ".join(["trajectory", "limits"][:n_args] + [f"{k}=..." for k in keywords])
        return f"{name}{sig} cannot be called as {what}({call}) ({err})"
    return None


#: config fields that are only valid together (checked as one group in the one-field-at-a-time pass)
_FIELDS_TOGETHER = (("heightmap_path", "heightmap_cell_m", "heightmap_texture_path", "heightmap_datum_m",
                     "arena_size_m"), ("terrain", "dem_path"))


def check_overrides(difficulty: str, overrides: dict[str, Any], option: str = "--set") -> None:
    """Validate env config overrides against the preset: together first; if that fails, one field at a
    time (to name the field), then together.

    Every problem is a :class:`UsageError` naming the field and what it accepts: an unknown field
    (with the list of fields), ``difficulty`` (chosen with --difficulty), a value the config rejects
    (the config's own message, which names the field, the value and the allowed kind and range:
    ``envs.config.FIELD_RULES``), prefixed with the option.
    """
    from stereopath.envs.config import DIFFICULTIES, StereoPathConfig, preset

    fields = {f.name: f for f in dataclasses.fields(StereoPathConfig)}
    if "difficulty" not in overrides and set(overrides) <= set(fields):
        try:  # valid together: fields that need each other (e.g. image_width_px and image_height_px) pass
            preset(difficulty, **overrides)
            return
        except (TypeError, ValueError):
            pass  # find the field to name below
    for key, value in overrides.items():
        if key == "difficulty":
            raise UsageError(f"{option} difficulty: the scene preset is not a field to override; choose it with "
                             f"--difficulty (one of {', '.join(DIFFICULTIES)})")
        if key not in fields:
            close = difflib.get_close_matches(key, list(fields), n=1)
            hint = f"; did you mean {close[0]}?" if close else ""
            raise UsageError(f"{option} {key}: not a field of the env config{hint} fields: "
                             + ", ".join(n for n in fields if n != "difficulty"))
        group = next((g for g in _FIELDS_TOGETHER if key in g), ())  # fields that need each other
        together = {k: overrides[k] for k in group if k in overrides}
        try:
            preset(difficulty, **{**together, key: value})
        except (TypeError, ValueError) as err:
            raise UsageError(f"{option} {key}: {err}") from None
    try:
        preset(difficulty, **overrides)
    except (TypeError, ValueError) as err:  # a constraint between fields
        given = ", ".join(f"{k}={v!r}" for k, v in overrides.items())
        raise UsageError(f"{option} {given}: {err}") from None


def check_scene(seed: int, difficulty: str, overrides: dict[str, Any], option: str = "--seed") -> None:
    """Build the scene ``reset(seed=seed)`` builds (the env's generator on the env's seeding, without
    PyBullet) and turn a config that cannot give one (no feasible scene in the generator's tries, e.g.
    default obstacles in a 3 m arena; a heightmap with no route) into a UsageError naming the fields,
    before any output exists. The env's own episode is unaffected (its generator has its own state)."""
    from gymnasium.utils import seeding

    from stereopath.envs.config import preset
    from stereopath.envs.stereo_path_env import UGV_FOOTPRINT_RADIUS_M
    from stereopath.envs.terrain import InfeasibleScene, generate

    rng, _ = seeding.np_random(int(seed))
    try:
        generate(preset(difficulty, **overrides), rng, UGV_FOOTPRINT_RADIUS_M)
    except (InfeasibleScene, ValueError) as err:
        raise UsageError(f"{option} {seed}: {err}") from None


@user_errors_exit_2("episode")
def run(args: argparse.Namespace) -> int:
    from stereopath import episode

    overrides = terrain_overrides(args, parse_overrides(args.overrides), args.difficulty)
    check_overrides(args.difficulty, overrides)
    check_scene(args.seed, args.difficulty, overrides)
    created = not args.out.exists()
    # episode.mp4 too without --video: an earlier run's video would otherwise stay beside this run's files
    out = prepare_out_dir(args.out, files=OUTPUT_FILES + ("episode.mp4",), force=args.force)

    validate_plugins("episode", [args.planner], args.controller)

    def progress(frac: float, text: str) -> None:
        bar = "#" * int(30 * min(frac, 1.0))
        sys.stderr.write(f"\r[{bar:<30s}] {text}   ")
        sys.stderr.flush()

    sys.stderr.write(f"episode seed={args.seed} planner={args.planner} controller={args.controller} "
                     f"map={args.map_kind} difficulty={args.difficulty}: perceiving and planning...\n")
    from stereopath.envs.terrain import InfeasibleScene
    from stereopath.plugins import PluginError

    try:
        metrics, rec = episode.run_episode(args.seed, args.planner, args.map_kind, args.difficulty,
                                           env_kwargs=overrides, video=args.video, progress=progress,
                                           controller=args.controller)
    except (InfeasibleScene, PluginError) as err:  # the config asks for more than fits, or the plug-in built
        # something that is not one (judged only when built): a user error, no results
        sys.stderr.write("\r")
        if created:
            with contextlib.suppress(OSError):
                out.rmdir()  # only if still empty
        option = f"--seed {args.seed}" if isinstance(err, InfeasibleScene) else "--planner/--controller"
        raise UsageError(f"{option}: {err}") from None
    sys.stderr.write("\n")
    paths = episode.write_outputs(metrics, rec, out, video=args.video)
    keys = ("success", "reached_goal", "reason", "time_s", "path_length_m", "optimal_length_m", "barn_score",
            "collisions", "physical_events", "perception_s", "planning_s", "tracking_rmse_m", "localization_rmse_m",
            "wall_s")
    for k in keys:
        v = metrics[k]
        print(f"{k:22s} {v:.4f}" if isinstance(v, float) else f"{k:22s} {v}")
    for p in paths:
        print(f"wrote {p}")
    return 0
