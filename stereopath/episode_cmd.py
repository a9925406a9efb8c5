"""``stereopath episode``: one headless episode, its metrics and its pictures."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    from stereopath.envs.config import DIFFICULTIES
    from stereopath.planning.registry import available_planners

    p = subparsers.add_parser(
        "episode", help="run one headless episode and write metrics.json, overlay.png, trajectory.png",
        description="Run one closed-loop episode of StereoPath-v0 (perception -> planner -> ruckig -> EKF + "
        "pure pursuit) and write DIR/metrics.json, DIR/overlay.png (the paper's Figs. 6-9 style: corners, "
        "segment endpoints, plan, smoothed trajectory, driven trace) and DIR/trajectory.png (speed and heading).",
    )
    p.add_argument("--seed", type=int, required=True, help="episode seed (reset(seed=...)); same seed, same run")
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
    p.add_argument("--out", type=Path, required=True, help="output directory (created if missing)")
    p.add_argument("--video", action="store_true", help="also write DIR/episode.mp4 (top view with the trail)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="FIELD=VALUE",
                   help="override an env config field, e.g. --set image_noise_std=4 (repeatable; JSON values)")
    p.set_defaults(func=run)


def parse_overrides(items: list[str]) -> dict:
    out = {}
    for item in items:
        if "=" not in item:
            raise SystemExit(f"--set expects FIELD=VALUE, got {item!r}")
        key, value = item.split("=", 1)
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
    from stereopath.control.registry import resolve_controller
    from stereopath.planning.registry import resolve_planner
    from stereopath.plugins import PluginError, ensure_cwd_importable

    ensure_cwd_importable()
    checks = [(f"--planner{'s' if command == 'bench' else ''}", p, resolve_planner) for p in planners]
    if controller is not None:
        checks.append(("--controller", controller, resolve_controller))
    for option, spec, resolve in checks:
        try:
            resolve(spec)
        except PluginError as err:
            sys.stderr.write(f"stereopath {command}: error: {option}: {err}\n")
            raise SystemExit(2) from None


def run(args: argparse.Namespace) -> int:
    from stereopath.episode import run_episode, write_outputs

    validate_plugins("episode", [args.planner], args.controller)

    def progress(frac: float, text: str) -> None:
        bar = "#" * int(30 * min(frac, 1.0))
        sys.stderr.write(f"\r[{bar:<30s}] {text}   ")
        sys.stderr.flush()

    sys.stderr.write(f"episode seed={args.seed} planner={args.planner} controller={args.controller} "
                     f"map={args.map_kind} difficulty={args.difficulty}: perceiving and planning...\n")
    metrics, rec = run_episode(args.seed, args.planner, args.map_kind, args.difficulty,
                               env_kwargs=parse_overrides(args.overrides), video=args.video, progress=progress,
                               controller=args.controller)
    sys.stderr.write("\n")
    paths = write_outputs(metrics, rec, args.out, video=args.video)
    keys = ("success", "reason", "time_s", "path_length_m", "optimal_length_m", "barn_score", "collisions",
            "perception_s", "planning_s", "tracking_rmse_m", "localization_rmse_m", "wall_s")
    for k in keys:
        v = metrics[k]
        print(f"{k:22s} {v:.4f}" if isinstance(v, float) else f"{k:22s} {v}")
    for p in paths:
        print(f"wrote {p}")
    return 0
