"""``stereopath episode``: one headless episode, its metrics and its pictures."""

from __future__ import annotations

import argparse
import dataclasses
import difflib
import json
import sys
from pathlib import Path
from typing import Any

from stereopath.cli import UsageError, non_negative_int, prepare_out_dir, user_errors_exit_2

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
    p.add_argument("--out", type=Path, required=True, help="output directory (created if missing)")
    p.add_argument("--video", action="store_true", help="also write DIR/episode.mp4 (top view with the trail)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="FIELD=VALUE",
                   help="override an env config field, e.g. --set image_noise_std=4 (repeatable; JSON values)")
    p.set_defaults(func=run)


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
            raise UsageError(f"{option}: {err}") from None


def check_overrides(difficulty: str, overrides: dict[str, Any], option: str = "--set") -> None:
    """Validate env config overrides against the preset, one field at a time, then together.

    Every problem is a :class:`UsageError` naming the field and what it accepts: an unknown field
    (with the list of fields), ``difficulty`` (chosen with --difficulty), a value the config rejects
    (the config's own message, which names the field, the value and the allowed kind and range:
    ``envs.config.FIELD_RULES``), prefixed with the option.
    """
    from stereopath.envs.config import DIFFICULTIES, StereoPathConfig, preset

    fields = {f.name: f for f in dataclasses.fields(StereoPathConfig)}
    for key, value in overrides.items():
        if key == "difficulty":
            raise UsageError(f"{option} difficulty: the scene preset is not a field to override; choose it with "
                             f"--difficulty (one of {', '.join(DIFFICULTIES)})")
        if key not in fields:
            close = difflib.get_close_matches(key, list(fields), n=1)
            hint = f"; did you mean {close[0]}?" if close else ""
            raise UsageError(f"{option} {key}: not a field of the env config{hint} fields: "
                             + ", ".join(n for n in fields if n != "difficulty"))
        try:
            preset(difficulty, **{key: value})
        except (TypeError, ValueError) as err:
            raise UsageError(f"{option} {key}: {err}") from None
    try:
        preset(difficulty, **overrides)
    except (TypeError, ValueError) as err:  # a constraint between fields
        given = ", ".join(f"{k}={v!r}" for k, v in overrides.items())
        raise UsageError(f"{option} {given}: {err}") from None


@user_errors_exit_2("episode")
def run(args: argparse.Namespace) -> int:
    from stereopath import episode

    overrides = parse_overrides(args.overrides)
    check_overrides(args.difficulty, overrides)
    out = prepare_out_dir(args.out, files=OUTPUT_FILES + (("episode.mp4",) if args.video else ()))

    validate_plugins("episode", [args.planner], args.controller)

    def progress(frac: float, text: str) -> None:
        bar = "#" * int(30 * min(frac, 1.0))
        sys.stderr.write(f"\r[{bar:<30s}] {text}   ")
        sys.stderr.flush()

    sys.stderr.write(f"episode seed={args.seed} planner={args.planner} controller={args.controller} "
                     f"map={args.map_kind} difficulty={args.difficulty}: perceiving and planning...\n")
    metrics, rec = episode.run_episode(args.seed, args.planner, args.map_kind, args.difficulty,
                                       env_kwargs=overrides, video=args.video, progress=progress,
                                       controller=args.controller)
    sys.stderr.write("\n")
    paths = episode.write_outputs(metrics, rec, out, video=args.video)
    keys = ("success", "reached_goal", "reason", "time_s", "path_length_m", "optimal_length_m", "barn_score",
            "collisions", "perception_s", "planning_s", "tracking_rmse_m", "localization_rmse_m", "wall_s")
    for k in keys:
        v = metrics[k]
        print(f"{k:22s} {v:.4f}" if isinstance(v, float) else f"{k:22s} {v}")
    for p in paths:
        print(f"wrote {p}")
    return 0
