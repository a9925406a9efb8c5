"""``stereopath bench``: a sweep of headless episodes, resumable, with a summary and plots."""

from __future__ import annotations

import argparse
import json
import math
import shlex
import signal
import sys
import time
from pathlib import Path
from typing import Any, TextIO

from stereopath.cli import UsageError, out_dir_arg, prepare_out_dir, user_errors_exit_2

DEFAULT_PLANNERS = "image_based,astar,prm"
DEFAULT_MAPS = "stereo,image"
DEFAULT_SEEDS = "0-9"
PAPER_PLANNERS = "prm,astar,image_based"
PAPER_MAPS = "stereo"
PAPER_SEEDS = "0-9"

#: ``--robustness``: the settings swept one at a time (the preset's value is the shared base point)
ROBUSTNESS: dict[str, tuple[float, ...]] = {
    "image_noise_std": (0.0, 4.0, 8.0, 16.0),
    "baseline_error_m": (0.0, 0.02, 0.05, 0.1),
    "camera_jitter_m": (0.0, 0.005, 0.01, 0.02),
    "camera_jitter_deg": (0.0, 0.1, 0.25, 0.5),
    "altitude_m": (10.0, 12.0, 15.0, 20.0),
}


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "bench", help="run a sweep of episodes (planners x maps x seeds) into DIR/episodes.csv, summary.md, *.png",
        description="Run every combination of planners x maps x seeds (x difficulties x settings) as headless "
        "episodes over a process pool, appending each finished episode to DIR/episodes.csv at once; the same "
        "command again resumes (finished combinations are skipped). Then write DIR/summary.md (95% intervals) "
        "and DIR/*.png. --paper runs the paper's four scenes and prints its Tables I-IV beside ours.",
    )
    p.add_argument("--planners", default=None,
                   help=f"comma-separated planners (default {DEFAULT_PLANNERS}; 'all' = every available one, "
                   "OMPL ones included when installed, and entry points of group stereopath.planners): names, "
                   "entry points or module:Class (the current directory is importable)")
    p.add_argument("--controller", default="pure_pursuit", metavar="CONTROLLER",
                   help="path tracker of every episode: pure_pursuit (regulated pure pursuit, default), an entry "
                   "point of group stereopath.controllers, or module:Class")
    p.add_argument("--maps", default=None, help=f"comma-separated maps: stereo, image (default {DEFAULT_MAPS})")
    p.add_argument("--seeds", default=None,
                   help=f"seeds, e.g. 0-49 or 0,3,7-9 (default {DEFAULT_SEEDS}; at most 100000 seeds and 100000 "
                   "episodes per command: run a bigger sweep in parts into the same --out)")
    p.add_argument("--difficulty", default=None,
                   help="scene preset, or a comma-separated list of them in ladder order (default: default); "
                   "with two or more, the report adds ladder_success.png, ladder_barn.png and a ladder table")
    p.add_argument("--ladder", action="store_true",
                   help="the difficulty ladder's levels (stereopath.envs.ladder.LADDER_LEVELS) as --difficulty")
    p.add_argument("--workers", type=int, default=None,
                   help="parallel worker processes (default: all cores); 0 = run serially in this process")
    p.add_argument("--backend", default="local", help="local (a process pool, default) or ray")
    p.add_argument("--ray-address", default=None, help="with --backend ray: the cluster's address for "
                   "ray.init(address=...); default: start a local Ray instance")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="FIELD=VALUE",
                   help="override an env config field for the whole sweep (repeatable; JSON values)")
    p.add_argument("--sweep-param", action="append", default=[], metavar="FIELD=V1,V2,...",
                   help="also run the sweep at each value of one env field, the others at the base settings "
                   "(repeatable: one field at a time); gives robustness curves")
    p.add_argument("--robustness", action="store_true",
                   help="sweep " + "; ".join(f"{k}={','.join(str(v) for v in vs)}" for k, vs in ROBUSTNESS.items()))
    p.add_argument("--paper", action="store_true",
                   help=f"the paper's scenes paper_scene1..4 with {PAPER_PLANNERS} on the {PAPER_MAPS} map "
                   f"(seeds {PAPER_SEEDS} unless --seeds); prints the comparison with its Tables I-IV")
    p.add_argument("--out", type=out_dir_arg, required=True,
                   help="output directory (created if missing). An existing one is resumed, so bench has no --force: "
                   "episodes.csv only gains rows (its error rows are rerun unless --keep-errors), while sweep.json, "
                   "summary.md and the plots are rebuilt from it, each listed as 'replaced FILE' at the end")
    p.add_argument("--figure-seeds", type=int, default=3,
                   help="draw the paths of all planners for this many seeds (default 3; 0 = none)")
    p.add_argument("--keep-errors", action="store_true",
                   help="keep the CSV's error rows (an episode that raised or whose worker died) instead of running "
                   "them again (the default reruns them)")
    p.add_argument("--report-only", action="store_true", help="only rewrite summary.md and the plots from the CSV")
    p.add_argument("--no-paths", action="store_true", help="do not save per-episode paths (DIR/paths/*.npz)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--episode-fn", default=None, metavar="MODULE:FUNCTION",
                   help="run this function instead of stereopath.episode:run_episode (same signature; for tests "
                   "and custom runners)")
    from stereopath.episode_cmd import add_terrain_options

    add_terrain_options(p)
    p.set_defaults(func=run, _parser=p)


# --- input ------------------------------------------------------------------------------------------
def _given(value: str | None, default: str) -> str:
    """An option's text, or ``default`` when the option is absent. An option given empty (``--seeds ""``)
    stays empty, and is refused by its parser: only an absent option means the default."""
    return default if value is None else value


def _split(text: str) -> list[str]:
    return list(dict.fromkeys(x.strip() for x in text.split(",") if x.strip()))


def _json_value(text: str) -> Any:
    try:
        v = json.loads(text)
    except json.JSONDecodeError:
        return text
    return tuple(v) if isinstance(v, list) else v


def parse_sweep_params(items: list[str]) -> dict[str, list[Any]]:
    """``["image_noise_std=0,4,8"]`` -> ``{"image_noise_std": [0, 4, 8]}``; bad text, or a field given
    twice (the rule of ``--set``: each field once), raises ValueError."""
    out: dict[str, list[Any]] = {}
    for item in items:
        field, sep, values = item.partition("=")
        field = field.strip()
        if not sep or not field or not values.strip():
            raise ValueError(f"--sweep-param expects FIELD=V1,V2,..., got {item!r}")
        if field in out:
            raise ValueError(f"--sweep-param {field}: given twice; give each field once, with all its values "
                             f"({field}=V1,V2,...)")
        out[field] = [_json_value(v.strip()) for v in values.split(",") if v.strip()]
    return out


class ProgressBar:
    """A one-line progress bar with the time left, on a stream (stderr)."""

    def __init__(self, stream: TextIO = sys.stderr, width: int = 28, min_interval_s: float = 5.0) -> None:
        self.stream = stream
        self.width = width
        self.tty = bool(getattr(stream, "isatty", lambda: False)())
        self.min_interval_s = min_interval_s
        self._last = -math.inf

    @staticmethod
    def _clock(s: float) -> str:
        if not math.isfinite(s):
            return "--:--"
        s = int(round(s))
        return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60}:{s % 60:02d}"

    def __call__(self, st: Any) -> None:
        frac = st.done / st.total if st.total else 1.0
        bar = "#" * int(round(self.width * frac))
        text = (f"bench [{bar:<{self.width}s}] {st.done}/{st.total} ({100 * frac:3.0f}%) failed {st.failed}"
                + (f", skipped {st.skipped} done before" if st.skipped else "")
                + f" | {self._clock(st.elapsed_s)} elapsed, ETA {self._clock(st.eta_s)}")
        finished = st.done == st.total
        if self.tty:
            self.stream.write("\r" + text + ("\n" if finished else ""))
        elif finished or st.done == 0 or time.monotonic() - self._last >= self.min_interval_s:
            self._last = time.monotonic()
            self.stream.write(text + "\n")
        self.stream.flush()


# --- the command --------------------------------------------------------------------------------------
@user_errors_exit_2("bench")
def run(args: argparse.Namespace) -> int:
    from stereopath import bench, report

    parser: argparse.ArgumentParser = args._parser
    out: Path = args.out
    if args.report_only:
        if not out.is_dir():
            raise UsageError(f"--out {out}: not a directory; --report-only reads DIR/{bench.CSV_NAME} of an "
                             "earlier sweep")
        prepare_out_dir(out, files=("summary.md",), owned=_owned(out))
        before = _names(out)
        try:
            files = report.write_report(out, figure_seeds=args.figure_seeds, paper=args.paper)
        except ValueError as err:
            parser.error(f"--report-only: {err}")
        _print_files(files, before)
        if args.paper:
            print((out / "paper.md").read_text())
        return 0

    spec = _build(args, parser)
    jobs = spec.pop("jobs")
    import_paths = spec.pop("import_paths")  # machine-specific: not for sweep.json
    prepare_out_dir(out, files=(bench.CSV_NAME, report.SWEEP_SPEC, "summary.md"), owned=_owned(out))
    problem = bench.csv_columns_problem(out / bench.CSV_NAME)
    if problem:
        raise UsageError(f"--out {out}: {problem}")
    before = _names(out)  # the files this run replaces are named as such at the end
    previous = report.read_spec(out)
    _merge_spec(previous, spec)
    from stereopath.outputs import write_text

    write_text(out / report.SWEEP_SPEC, json.dumps(previous, indent=2), root=out)
    sys.stderr.write(f"bench: {len(jobs)} episodes ({len(spec['planners'])} planners x {len(spec['maps'])} maps x "
                     f"{len(spec['seeds'])} seeds x {len(spec['difficulties'])} difficulties x "
                     f"{spec['n_settings']} settings) -> {out / bench.CSV_NAME}\n")
    progress = None if args.quiet else ProgressBar(sys.stderr)
    try:
        result = bench.run_sweep(jobs, out, episode_fn=args.episode_fn, workers=args.workers, backend=args.backend,
                                 ray_address=args.ray_address, save_paths=not args.no_paths,
                                 keep_errors=args.keep_errors, import_paths=import_paths, progress=progress)
    except KeyboardInterrupt:
        sys.stderr.write(f"\nbench: interrupted; every finished episode is in {out / bench.CSV_NAME}. "
                         "Run the same command again to resume.\n")
        return 130
    except bench.SweepTerminated as term:
        sys.stderr.write(f"\nbench: terminated ({signal.Signals(term.signum).name}); the workers are stopped and "
                         f"every finished episode is in {out / bench.CSV_NAME}. Run the same command again to "
                         "resume.\n")
        return 128 + term.signum
    except (ValueError, RuntimeError) as err:
        sys.stderr.write(f"bench: error: {err}\n")
        return 1
    sys.stderr.write(f"bench: ran {result.ran} episodes ({result.failed} failed), skipped {result.skipped} "
                     f"already done, in {result.elapsed_s:.1f} s\n")
    files = report.write_report(out, figure_seeds=args.figure_seeds, paper=args.paper)
    _print_table(report.load_rows(out / bench.CSV_NAME))
    _print_files([out / report.SWEEP_SPEC, *files], before)
    if args.paper:
        print()
        print((out / "paper.md").read_text())
    n_err = bench.count_errors(out / bench.CSV_NAME)
    if n_err:  # the exit status tells the truth: error rows are not results
        sys.stderr.write(f"bench: {n_err} episode(s) in {out / bench.CSV_NAME} ended in an error (see the "
                         "\"Failed episodes\" section of summary.md); exit status 1. Fix the cause and run the "
                         "same command again: error rows are rerun (unless --keep-errors).\n")
        return 1
    return 0


def _build(args: argparse.Namespace, parser: argparse.ArgumentParser) -> dict[str, Any]:
    from stereopath import bench
    from stereopath.envs.config import DIFFICULTIES, preset
    from stereopath.episode import MAP_CHOICES
    from stereopath.episode_cmd import check_overrides, parse_overrides, terrain_overrides, validate_plugins
    from stereopath.planning.registry import available_planners
    from stereopath.plugins import ensure_cwd_importable

    if args.backend not in bench.BACKENDS:
        parser.error(f"--backend: {args.backend!r} is not one of {', '.join(bench.BACKENDS)}")
    if args.workers is not None and args.workers < 0:
        parser.error(f"--workers: {args.workers} must be >= 0 (0 = no pool)")
    if args.figure_seeds < 0:
        parser.error(f"--figure-seeds: {args.figure_seeds} must be >= 0")
    known = available_planners()
    planners_text = _given(args.planners, PAPER_PLANNERS if args.paper else DEFAULT_PLANNERS)
    planners = list(known) if planners_text.strip() == "all" else _split(planners_text)
    if not planners:
        parser.error("--planners: no planner given")
    cwd = ensure_cwd_importable()  # module:Class and --episode-fn modules in the current directory
    if args.episode_fn is None:  # a custom episode function reads the planner names its own way
        validate_plugins("bench", planners, args.controller)
    else:
        try:
            bench.resolve_episode_fn(args.episode_fn)
        except Exception as err:  # a module that fails to import: a user error, before any episode
            msg = " ".join(f"{type(err).__name__}: {err}".split())
            sys.stderr.write(f"stereopath bench: error: --episode-fn: {args.episode_fn!r} failed to load: {msg}\n")
            raise SystemExit(2) from None
    _check_one_controller(args.out, args.controller)
    maps = _split(_given(args.maps, PAPER_MAPS if args.paper else DEFAULT_MAPS))
    bad = [m for m in maps if m not in MAP_CHOICES]
    if bad or not maps:
        parser.error(f"--maps: {', '.join(bad) or 'none given'}; choose from {', '.join(MAP_CHOICES)}")
    try:
        seeds = bench.parse_seeds(_given(args.seeds, PAPER_SEEDS if args.paper else DEFAULT_SEEDS),
                                  max_seeds=bench.MAX_SEEDS)
    except ValueError as err:
        parser.error(str(err))
    if args.ladder:
        from stereopath.envs.ladder import LADDER_LEVELS

        if args.paper or args.difficulty is not None:
            raise UsageError("--ladder runs the ladder's levels; do not give --paper or --difficulty with it")
        if not LADDER_LEVELS:
            raise UsageError("--ladder: the ladder's levels are not defined yet (stereopath.envs.ladder.LADDER_LEVELS "
                             "is empty); compare presets meanwhile with --difficulty A,B,C (e.g. easy,default,hard)")
        difficulties = list(LADDER_LEVELS)
    elif args.paper:
        if args.difficulty is not None:
            parser.error("--paper runs paper_scene1..4; do not give --difficulty with it")
        difficulties = ["paper_scene1", "paper_scene2", "paper_scene3", "paper_scene4"]
    else:
        difficulties = _split(_given(args.difficulty, "default"))
        bad = [d for d in difficulties if d not in DIFFICULTIES]
        if bad or not difficulties:
            parser.error(f"--difficulty: {', '.join(bad) or 'none given'}; choose from {', '.join(DIFFICULTIES)}")
    base = terrain_overrides(args, parse_overrides(args.overrides), difficulties[0])
    try:
        sweep = parse_sweep_params(args.sweep_param)
    except ValueError as err:
        parser.error(str(err))
    if args.robustness:
        for field, values in ROBUSTNESS.items():
            if field in sweep:  # one rule for repeated options: each field once
                parser.error(f"--sweep-param {field}: --robustness sweeps it too "
                             f"({','.join(str(v) for v in values)}); give it once")
            sweep[field] = list(values)
    jobs: list[Any] = []
    base_settings: dict[str, str] = {}
    curves: dict[str, dict[str, list[list[Any]]]] = {}
    all_settings: set[str] = set()
    for difficulty in difficulties:
        check_overrides(difficulty, base, "--set")
        try:
            canon = bench.canonical_settings(difficulty, base)
        except (TypeError, ValueError) as err:
            parser.error(f"--set: {err}")
        base_settings[difficulty] = canon
        variants = [base]
        for field, values in sweep.items():
            for v in values:
                check_overrides(difficulty, {**base, field: v}, "--sweep-param")
            base_value = getattr(preset(difficulty, **base), field)
            values = list(values) + ([base_value] if isinstance(base_value, (int, float)) else [])
            for v in values:
                s = {**base, field: v}
                try:
                    c = bench.canonical_settings(difficulty, s)
                except (TypeError, ValueError) as err:
                    parser.error(f"--sweep-param {field}={v}: {err}")
                curve = curves.setdefault(field, {}).setdefault(difficulty, [])
                if c not in [pt[1] for pt in curve]:
                    curve.append([v, c])
                variants.append(s)
        n_jobs = len(jobs) + len(planners) * len(maps) * len(seeds) * len(variants)
        if n_jobs > bench.MAX_JOBS:
            parser.error(f"the sweep has {n_jobs} or more episodes (planners x maps x seeds x difficulties x "
                         f"settings); at most {bench.MAX_JOBS} in one command (run it in parts into the same --out)")
        if args.episode_fn is None:  # a config that yields no scene at all: one line now, not N error rows
            from stereopath.episode_cmd import check_scene

            for s in {json.dumps(v, sort_keys=True, default=str): v for v in variants}.values():
                check_scene(seeds[0], difficulty, s, "--seeds: seed")
        d_jobs = bench.make_jobs(planners, maps, seeds, [difficulty], variants, controller=args.controller)
        all_settings.update(j.settings for j in d_jobs)
        jobs += d_jobs
    command = _command_line(args, planners, maps, difficulties)
    return {"jobs": jobs, "planners": planners, "maps": maps, "seeds": seeds, "difficulties": difficulties,
            "base_settings": base_settings, "curves": curves, "n_settings": len(all_settings), "command": command,
            "machine": _machine(args), "code_version": _code_version(), "controller": args.controller,
            "import_paths": [cwd]}


def _check_one_controller(out: Path, controller: str) -> None:
    """One controller per output directory: the summary groups rows by planner and map, so rows of
    another controller in DIR would be mixed into this sweep's figures. A user error (exit 2)."""
    from stereopath import bench

    present = {r.get("controller") or bench.DEFAULT_CONTROLLER for r in bench.read_rows(out / bench.CSV_NAME)}
    other = sorted(present - {controller})
    if other:
        sys.stderr.write(f"stereopath bench: error: --controller: {out / bench.CSV_NAME} holds episodes of the "
                         f"controller {', '.join(other)}, not {controller}; use another --out\n")
        raise SystemExit(2)


def _machine(args: argparse.Namespace) -> str:
    import os
    import platform

    workers = args.workers if args.workers is not None else os.cpu_count()
    return (f"{platform.system()} {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}, "
            f"{workers} workers ({args.backend})")


#: what does not count as code in ``_code_version``'s dirty check: the committed results a sweep rewrites
#: (``docs/``) and the prose
_NOT_CODE = (":(top,exclude)docs", ":(top,exclude,glob)**/*.md")


def _code_version(where: Path | None = None) -> str:
    """The commit of the checkout holding ``where`` (default: this package), ``git describe --always``,
    with ``-dirty`` when a tracked file outside ``docs/`` and the Markdown files differs from it: a
    sweep that rewrites its own committed results under ``docs/results`` runs unchanged code
    (read-only; "unknown" outside a git checkout)."""
    import subprocess

    here = Path(__file__).resolve().parent if where is None else Path(where)
    try:
        desc = subprocess.run(["git", "describe", "--always"], cwd=here, capture_output=True, text=True, timeout=10)
        status = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", ":(top)", *_NOT_CODE],
                                cwd=here, capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    name = desc.stdout.strip()
    if desc.returncode != 0 or not name:
        return "unknown"
    return name + ("-dirty" if status.returncode != 0 or status.stdout.strip() else "")


def _command_line(args: argparse.Namespace, planners: list[str], maps: list[str], difficulties: list[str]) -> str:
    """The command, spelled out with its defaults (for sweep.json and summary.md)."""
    parts = ["stereopath", "bench"]
    if args.paper:
        parts.append("--paper")
    parts += ["--planners", ",".join(planners), "--maps", ",".join(maps),
              "--seeds", _given(args.seeds, PAPER_SEEDS if args.paper else DEFAULT_SEEDS)]
    if args.ladder:
        parts.append("--ladder")
    elif not args.paper:
        parts += ["--difficulty", ",".join(difficulties)]
    for item in args.overrides:
        parts += ["--set", item]
    for option in ("heightmap", "heightmap_cell_m", "heightmap_texture", "terrain", "dem"):
        if getattr(args, option, None) is not None:
            parts += ["--" + option.replace("_", "-"), str(getattr(args, option))]
    for item in args.sweep_param:
        parts += ["--sweep-param", item]
    if args.robustness:
        parts.append("--robustness")
    if args.backend != "local":
        parts += ["--backend", args.backend]
    if args.controller != "pure_pursuit":
        parts += ["--controller", args.controller]
    if args.episode_fn:
        parts += ["--episode-fn", args.episode_fn]
    parts += ["--out", str(args.out)]
    return " ".join(shlex.quote(p) for p in parts)


def _merge_spec(previous: dict[str, Any], spec: dict[str, Any]) -> None:
    """sweep.json: the last command, and the union of the robustness curves run into this DIR."""
    curves = previous.get("curves", {})
    for field, per_d in spec["curves"].items():
        for d, points in per_d.items():
            have = curves.setdefault(field, {}).setdefault(d, [])
            for pt in points:
                if pt not in have:
                    have.append(pt)
            have.sort(key=lambda pt: float(pt[0]) if isinstance(pt[0], (int, float)) else math.inf)
    previous.update({k: v for k, v in spec.items() if k != "curves"})
    previous["curves"] = curves


def _print_table(rows: list[dict[str, Any]]) -> None:
    from stereopath import report

    print(f"{'difficulty':14s} {'planner':18s} {'map':7s} {'n':>4s} {'success':>18s} {'any collision':>18s} "
          f"{'planning [s]':>26s}  settings")
    for key, g in report.groups(rows).items():
        st = report.group_stats(g)
        print(f"{key[0]:14s} {key[2]:18s} {key[3]:7s} {len(g):4d} {st['success'].cell(2):>18s} "
              f"{st['any_collision'].cell(2):>18s} {st['planning_s'].cell(4):>26s}  {report.settings_label(key[1])}")


def _owned(out: Path) -> list[str]:
    """What a sweep writes in ``out`` besides its three files: the lock, its folders, and the report's files
    (those there now: their names depend on the sweep)."""
    report_files = [n for n in _names(out) if n.endswith((".png", ".md", ".json", ".csv"))]
    return ["paper.md", ".bench.lock", "paths", "scenes", ".running", *sorted(report_files)]


def _names(out: Path) -> set[str]:
    """The names in ``out`` now (to tell the files a run replaces from those it writes new)."""
    return {p.name for p in out.iterdir()} if out.is_dir() else set()


def _print_files(files: list[Path], before: set[str] | None = None) -> None:
    """``wrote FILE`` for a new file, ``replaced FILE`` for one an earlier run in DIR had written."""
    for f in files:
        print(f"{'replaced' if f.name in (before or set()) else 'wrote'} {f}")
