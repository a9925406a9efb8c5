"""Benchmark sweeps: many headless episodes in parallel, one CSV row per finished episode.

A sweep is a list of :class:`Job` (seed, planner, map, difficulty, env settings). :func:`run_sweep`
runs the jobs that ``DIR/episodes.csv`` does not hold yet, over a process pool (``spawn`` context,
so every PyBullet client is created inside its worker) or on Ray, and appends each finished
episode to the CSV at once (flushed and fsynced): an interrupted sweep keeps every finished row,
and running it again resumes. An episode that raises becomes a failed row (``success`` False,
``reason`` ``"error: ..."``, the message in ``error``); a worker process that dies (segfault, out of
memory) is retried once, then recorded the same way.

The episode function is injectable (``episode_fn``): a picklable callable or a ``"module:function"``
string with the signature of :func:`stereopath.episode.run_episode`; it returns
``(metrics, record)``. It gets ``controller=`` only for a job whose controller is not the default.
The record is optional: when it carries the plan and the driven trace, they are saved as
``DIR/paths/.../*.npz`` for the report's path figures.

Planners and controllers may be plug-ins (``"module:Class"``, see :mod:`stereopath.plugins`): the
directories in ``import_paths`` (the CLI passes the current directory) are put on ``sys.path`` in
every worker before the job runs (spawned pool workers also inherit the parent's ``sys.path``; Ray
workers need them passed). A rerun retries the error rows unless ``keep_errors``.

Rows depend only on the job (episodes are seeded), so the same command gives the same rows on any
run, apart from :data:`TIMING_FIELDS`. The CSV's row order follows completion; readers sort.
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import importlib
import io
import json
import math
import multiprocessing as mp
import os
import signal
import sys
import threading
import time
import traceback
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any

CSV_NAME = "episodes.csv"
#: columns a sweep adds to the episode's METRIC_FIELDS
EXTRA_FIELDS = ("settings", "controller", "error", "job_wall_s", "finished_at")
#: columns that measure compute or clock time: they differ between runs of the same job
TIMING_FIELDS = ("perception_s", "planning_s", "smoothing_s", "wall_s", "job_wall_s", "finished_at", "compile_s")
#: what identifies a row (resume skips a job whose key is already in the CSV)
KEY_FIELDS = ("seed", "planner", "map", "difficulty", "settings", "controller")
DEFAULT_EPISODE_FN = "stereopath.episode:run_episode"
#: the controller of a job that names none (rows of CSVs without a controller column are this one)
DEFAULT_CONTROLLER = "pure_pursuit"
BACKENDS = ("local", "ray")
#: Ray retries a task whose worker died this many times minus one, then it is a failed row
MAX_WORKER_DEATHS = 2
#: the most seeds, and the most episodes, one command takes (a bigger sweep: run it in parts into one DIR)
MAX_SEEDS = 100_000
MAX_JOBS = 100_000
#: seconds the workers get to end (close their envs) after SIGTERM before they are killed
WORKER_GRACE_S = 5.0

EpisodeFn = Callable[..., tuple[dict[str, Any], Any]]


# --- jobs -------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Job:
    """One episode of a sweep. ``settings`` is the canonical JSON of the env overrides; ``planner``
    and ``controller`` are specs (built-in names, entry points or ``module:Class``)."""

    seed: int
    planner: str
    map_kind: str
    difficulty: str
    settings: str = "{}"
    controller: str = DEFAULT_CONTROLLER

    @property
    def key(self) -> tuple[str, str, str, str, str, str]:
        return (str(int(self.seed)), self.planner, self.map_kind, self.difficulty, self.settings,
                self.controller or DEFAULT_CONTROLLER)

    def env_kwargs(self) -> dict[str, Any]:
        return {k: tuple(v) if isinstance(v, list) else v for k, v in json.loads(self.settings).items()}

    @property
    def slug(self) -> str:
        """A file-name-safe id of the job (used for its paths .npz)."""
        slug = f"seed{int(self.seed)}_{_safe(self.planner)}_{self.map_kind}"
        if (self.controller or DEFAULT_CONTROLLER) != DEFAULT_CONTROLLER:
            slug += f"_ctl-{_safe(self.controller)}"
        return slug


def _safe(spec: str) -> str:
    """A spec as a file-name part: ``mymod:MyPlanner`` -> ``mymod-MyPlanner`` (built-in names unchanged)."""
    return "".join(ch if ch.isalnum() or ch in "_.-" else "-" for ch in spec)


def settings_slug(settings: str) -> str:
    """``base`` for no overrides, else a short stable hash of the settings JSON."""
    if settings in ("", "{}"):
        return "base"
    return "s" + hashlib.sha1(settings.encode()).hexdigest()[:10]


def row_key(row: dict[str, Any]) -> tuple[str, str, str, str, str, str]:
    return (str(int(float(row["seed"]))), str(row["planner"]), str(row["map"]), str(row["difficulty"]),
            str(row.get("settings") or "{}"), str(row.get("controller") or DEFAULT_CONTROLLER))


def parse_seeds(text: str, max_seeds: int | None = None) -> list[int]:
    """``"0-49"``, ``"3"``, ``"0-4,10,20-22"`` -> sorted unique seeds; bad text raises ValueError.

    At most ``max_seeds`` (default :data:`MAX_SEEDS`) seeds: the count is taken from the ranges
    before any is expanded, so ``0-99999999`` is refused at once instead of filling the memory.
    """
    limit = MAX_SEEDS if max_seeds is None else int(max_seeds)
    ranges: list[tuple[int, int]] = []
    for part in str(text).split(","):
        part = part.strip()
        if not part:
            continue
        try:
            if "-" in part[1:]:
                lo_s, hi_s = part.split("-", 1) if not part.startswith("-") else ("", "")
                lo, hi = int(lo_s), int(hi_s)
                if lo > hi:
                    raise ValueError
            else:
                lo = hi = int(part)
        except ValueError:
            raise ValueError(f"--seeds: cannot read {part!r}; use e.g. 0-49 or 0,3,7-9 (integers >= 0)") from None
        ranges.append((lo, hi))
    if not ranges:
        raise ValueError("--seeds: no seed given; use e.g. 0-49")
    if min(lo for lo, _ in ranges) < 0:
        raise ValueError("--seeds: seeds must be integers >= 0")
    count, reach = 0, -1
    for lo, hi in sorted(ranges):  # the size of the union of the ranges
        if hi > reach:
            count += hi - max(lo, reach + 1) + 1
            reach = hi
    if count > limit:
        raise ValueError(f"--seeds {text}: {count} seeds; at most {limit} in one command (run the range in parts "
                         "into the same --out: each part adds its rows to the CSV)")
    seeds: set[int] = set()
    for lo, hi in ranges:
        seeds.update(range(lo, hi + 1))
    return sorted(seeds)


def canonical_settings(difficulty: str, settings: dict[str, Any] | None) -> str:
    """Validate env overrides against the preset and return their canonical JSON.

    Values equal to the preset's own are dropped (so ``image_noise_std=0`` and no override are one
    job), integers given for float fields become floats, pairs become lists. Unknown fields raise
    ``TypeError``, out-of-range values ``ValueError`` (both from the env's config, naming the field).
    """
    from stereopath.envs.config import preset

    settings = dict(settings or {})
    cfg = preset(difficulty, **settings)
    base = preset(difficulty)
    out: dict[str, Any] = {}
    for name in sorted(settings):
        value = getattr(cfg, name)
        default = getattr(base, name)
        if isinstance(default, float) and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if isinstance(value, tuple):
            value = list(value)
        if value == (list(default) if isinstance(default, tuple) else default):
            continue
        try:
            json.dumps(value)
        except TypeError:
            raise ValueError(f"{name}: a sweep setting must be a JSON value (number, string, bool, pair)") from None
        out[name] = value
    return json.dumps(out, sort_keys=True, separators=(",", ":"))


def make_jobs(planners: Sequence[str], maps: Sequence[str], seeds: Iterable[int], difficulties: Sequence[str],
              settings: Sequence[dict[str, Any]] = ({},), validate: bool = True,
              controller: str = DEFAULT_CONTROLLER) -> list[Job]:
    """Every combination, seed-major (so an interrupted sweep has whole seeds), without duplicates;
    every job with ``controller``."""
    seeds = list(seeds)
    jobs: list[Job] = []
    seen: set[tuple[str, ...]] = set()
    for difficulty in difficulties:
        canon = [canonical_settings(difficulty, s) if validate else json.dumps(s, sort_keys=True,
                                                                              separators=(",", ":"))
                 for s in settings]
        for s in dict.fromkeys(canon):
            for seed in seeds:
                for planner in planners:
                    for map_kind in maps:
                        job = Job(int(seed), planner, map_kind, difficulty, s, controller)
                        if job.key not in seen:
                            seen.add(job.key)
                            jobs.append(job)
    return jobs


# --- CSV --------------------------------------------------------------------------------------------
def csv_fields() -> tuple[str, ...]:
    """The columns of episodes.csv: the episode's METRIC_FIELDS, then :data:`EXTRA_FIELDS`."""
    from stereopath.episode import METRIC_FIELDS

    return tuple(dict.fromkeys(tuple(METRIC_FIELDS) + EXTRA_FIELDS))


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "True" if value else "False"
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ("nan" if math.isnan(value) else repr(value))
    if hasattr(value, "item") and not isinstance(value, (str, bytes)):  # numpy scalar
        return _cell(value.item())
    return str(value).replace("\r", " ").replace("\n", " | ")


def read_rows(csv_path: Path) -> list[dict[str, str]]:
    """The rows of an episodes.csv as dicts of strings (``[]`` when the file does not exist)."""
    csv_path = Path(csv_path)
    if not csv_path.exists():
        return []
    with open(csv_path, newline="") as fh:
        return list(csv.DictReader(fh))


def _migratable_without_controller(header: Sequence[str], fields: Sequence[str]) -> bool:
    """A CSV from before controllers were plug-ins: this version's columns but ``controller``."""
    return "controller" in fields and tuple(header) == tuple(f for f in fields if f != "controller")


def csv_columns_problem(path: Path, fields: Sequence[str] | None = None) -> str | None:
    """Why a sweep cannot append to the CSV at ``path`` (None: it can, or it does not exist yet).

    Read-only, so the command line can ask before any work. A CSV that lacks only the
    ``controller`` column can be appended to (it is migrated, filled with the default controller). One
    without the ``events_*`` columns is refused: its ``success`` predates the physical events.
    """
    path = Path(path)
    fields = tuple(csv_fields() if fields is None else fields)
    if not path.exists():
        return None
    if not path.is_file():
        return f"{path} is not a regular file; the sweep writes its rows there"
    with open(path, "rb") as fh:
        first = fh.readline()
    if not first.strip():
        return None
    header = next(csv.reader(io.StringIO(first.decode(errors="replace"))))
    if tuple(header) == fields or _migratable_without_controller(header, fields):
        return None
    if "reached_goal" in fields and "reached_goal" not in header:
        return (f"{path} was written by an older StereoPath whose 'success' ignored collisions "
                "(it has no 'reached_goal' column); its rows cannot be resumed or mixed with new ones: "
                "use another --out directory (or move the old CSV away)")
    if "events_stall" in fields and "events_stall" not in header:
        return (f"{path} was written by an older StereoPath without the physical event columns (events_stall, "
                "events_tip, events_wheel_loss, events_body_contact), whose 'success' did not require the absence "
                "of physical events; its rows cannot be resumed or mixed with new ones: use another --out "
                "directory (or move the old CSV away); `stereopath report` still reads it")
    return (f"{path} has the columns {header}, not this version's {list(fields)}; "
            "use another --out directory (or move the old CSV away)")


class CsvAppender:
    """Appends rows to episodes.csv, one write + flush + fsync per row; repairs a torn last line."""

    def __init__(self, path: Path, fields: Sequence[str]) -> None:
        self.path = Path(path)
        self.fields = tuple(fields)
        self._repair_and_check()
        new = not self.path.exists() or self.path.stat().st_size == 0
        self._fh = open(self.path, "a", newline="")  # noqa: SIM115 (kept open for the sweep)
        if new:
            self._write_line(self.fields)

    def _repair_and_check(self) -> None:
        if not self.path.exists():
            return
        data = self.path.read_bytes()
        if data and not data.endswith(b"\n"):  # a write cut by a kill: drop the torn row
            cut = data.rfind(b"\n") + 1
            with open(self.path, "r+b") as fh:
                fh.truncate(cut)
            data = data[:cut]
        if not data:
            return
        problem = csv_columns_problem(self.path, self.fields)
        if problem:
            raise ValueError(problem)
        header = next(csv.reader(io.StringIO(data.split(b"\n", 1)[0].decode())))
        if _migratable_without_controller(header, self.fields):
            _add_controller_column(self.path, self.fields)  # a CSV from before controllers were plug-ins

    def _write_line(self, values: Sequence[str]) -> None:
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerow(values)
        try:
            self._fh.write(buf.getvalue())
            self._fh.flush()
            os.fsync(self._fh.fileno())
        except OSError as err:  # a full disk: the row is torn (repaired on resume); say which file
            from stereopath.outputs import OutputError

            raise OutputError(f"cannot write {self.path}: {err.strerror or err}") from err

    def append(self, row: dict[str, Any]) -> None:
        self._write_line([_cell(row.get(f)) for f in self.fields])

    def close(self) -> None:
        self._fh.close()


def _add_controller_column(csv_path: Path, fields: Sequence[str]) -> None:
    """Rewrite (atomically) a CSV written before the ``controller`` column existed: its rows ran the
    default controller, so the column is filled with :data:`DEFAULT_CONTROLLER`."""
    rows = read_rows(csv_path)
    tmp = Path(str(csv_path) + ".tmp")
    with open(tmp, "w", newline="") as fh:
        writer = csv.writer(fh, lineterminator="\n")
        writer.writerow(fields)
        for r in rows:
            writer.writerow([DEFAULT_CONTROLLER if f == "controller" else r.get(f, "") for f in fields])
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, csv_path)


def count_errors(csv_path: Path) -> int:
    """How many rows of an episodes.csv are error rows (an episode that raised or whose worker died)."""
    return sum(1 for r in read_rows(csv_path) if r.get("error"))


def rewrite_without_failures(csv_path: Path) -> int:
    """Drop the failed (error) rows of a CSV, atomically; returns how many were dropped."""
    rows = read_rows(csv_path)
    if not rows:
        return 0
    keep = [r for r in rows if not r.get("error")]
    if len(keep) == len(rows):
        return 0
    with open(csv_path, newline="") as fh:
        header = next(csv.reader(fh))
    tmp = Path(str(csv_path) + ".tmp")
    with open(tmp, "w", newline="") as fh:
        writer = csv.writer(fh, lineterminator="\n")
        writer.writerow(header)
        for r in keep:
            writer.writerow([r.get(f, "") for f in header])
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, csv_path)
    return len(rows) - len(keep)


# --- the worker side -------------------------------------------------------------------------------
def resolve_episode_fn(fn: EpisodeFn | str | None) -> EpisodeFn:
    """A callable from a callable, a ``"module:function"`` string, or None (the real episode)."""
    if fn is None:
        fn = DEFAULT_EPISODE_FN
    if callable(fn):
        return fn
    if not isinstance(fn, str) or ":" not in fn:
        raise ValueError(f"episode function {fn!r} must be a callable or 'module:function'")
    module, _, attr = fn.partition(":")
    obj = getattr(importlib.import_module(module), attr, None)
    if not callable(obj):
        raise ValueError(f"episode function {fn!r}: {module} has no callable {attr!r}")
    return obj


def _error_text(exc: BaseException) -> str:
    frames = traceback.extract_tb(exc.__traceback__)
    where = f" [at {Path(frames[-1].filename).name}:{frames[-1].lineno} in {frames[-1].name}]" if frames else ""
    return f"{type(exc).__name__}: {exc}{where}"


def job_provenance(job: Job) -> dict[str, str]:
    """The provenance columns of a job's row (:func:`stereopath.provenance.provenance` of its config).

    For a row whose episode produced none (it failed, or an ``episode_fn`` that does not report them);
    where the job's config itself cannot be built, ``config_overrides`` is the job's settings and the
    terrain columns are empty."""
    from stereopath.envs.config import preset
    from stereopath.provenance import code_commit, package_version, provenance

    try:
        return provenance(preset(job.difficulty, **job.env_kwargs()))
    except Exception:  # the row's error says why the config is bad
        return {"stereopath_version": package_version(), "code_commit": code_commit(),
                "config_overrides": job.settings, "terrain_family": "", "terrain_file": "", "terrain_sha256": ""}


def failed_row(job: Job, message: str) -> dict[str, Any]:
    """The row of an episode that did not produce metrics."""
    short = message.split(" [at ", 1)[0]
    if len(short) > 300:
        short = short[:297] + "..."
    return {"success": False, "reached_goal": False, "reason": f"error: {short}", "error": message, "steps": 0}


def _as_xy(a: Any) -> Any:
    import numpy as np

    if a is None:
        return np.zeros((0, 2), np.float32)
    arr = np.asarray(a, dtype=np.float32)
    return arr.reshape(-1, arr.shape[-1])[:, :2] if arr.size else np.zeros((0, 2), np.float32)


def extract_paths(record: Any) -> dict[str, Any] | None:
    """The plan, the smoothed trajectory and the driven trace of a record (None if it has none)."""
    import numpy as np

    agent = getattr(record, "agent", None)
    if record is None or agent is None:
        return None
    plan = getattr(agent, "plan", None)
    traj = getattr(agent, "trajectory", None)
    start = getattr(agent, "start_pose", None)
    goal = getattr(agent, "goal_xy", None)
    plan_ok = plan is not None and bool(getattr(plan, "success", False))
    return {
        "plan_m": _as_xy(plan.waypoints_m if plan_ok else None),
        "trajectory_m": _as_xy(traj.pos_m if traj is not None else None),
        "driven_m": _as_xy(getattr(record, "true_xy", None) or None),
        "start_m": np.asarray(start if start is not None else [np.nan] * 3, dtype=np.float64),
        "goal_m": np.asarray(goal if goal is not None else [np.nan] * 2, dtype=np.float64),
    }


def execute_job(job: Job, episode_fn: EpisodeFn | str | None = None, want_paths: bool = True,
                import_paths: Sequence[str] | None = None) -> tuple[dict[str, Any], dict[str, Any] | None]:
    """Run one job (in a worker); never raises: an exception becomes a failed row.

    ``import_paths``: directories put on ``sys.path`` first (where plug-in modules live)."""
    from stereopath.plugins import add_import_paths

    t0 = time.perf_counter()
    paths = None
    try:
        add_import_paths(list(import_paths or ()))
        fn = resolve_episode_fn(episode_fn)
        controller = job.controller or DEFAULT_CONTROLLER
        extra = {} if controller == DEFAULT_CONTROLLER else {"controller": controller}
        metrics, record = fn(job.seed, job.planner, job.map_kind, job.difficulty, env_kwargs=job.env_kwargs(),
                             **extra)
        row = dict(metrics)
        row["error"] = ""
        if want_paths:
            paths = extract_paths(record)
    except Exception as exc:  # the sweep goes on; the row says what happened
        row = failed_row(job, _error_text(exc))
    row.update(seed=int(job.seed), planner=job.planner, map=job.map_kind, difficulty=job.difficulty,
               settings=job.settings, controller=job.controller or DEFAULT_CONTROLLER)
    from stereopath.provenance import KEYS

    if any(row.get(k) is None for k in KEYS):  # every row has them, also a failed one or another episode_fn's
        row.update({k: v for k, v in job_provenance(job).items() if row.get(k) is None})
    row["job_wall_s"] = time.perf_counter() - t0
    row["finished_at"] = time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime())
    return row, paths


def paths_file(out_dir: Path, job: Job) -> Path:
    return Path(out_dir) / "paths" / job.difficulty / settings_slug(job.settings) / f"{job.slug}.npz"


def _save_paths(out_dir: Path, job: Job, paths: dict[str, Any]) -> None:
    from stereopath.outputs import save_npz

    target = paths_file(out_dir, job)
    target.parent.mkdir(parents=True, exist_ok=True)
    save_npz(target, root=Path(out_dir), **paths)


# --- the sweep --------------------------------------------------------------------------------------
@dataclass
class SweepProgress:
    """What a progress callback receives after each finished episode (and once at the start)."""

    done: int  # episodes finished in this run
    total: int  # episodes to run in this run (skipped ones excluded)
    failed: int
    skipped: int  # already in the CSV
    elapsed_s: float

    @property
    def eta_s(self) -> float:
        """Time left, from the mean rate so far (NaN before the first episode finishes)."""
        if self.done == 0:
            return math.nan
        return self.elapsed_s / self.done * (self.total - self.done)


@dataclass
class SweepResult:
    csv_path: Path
    total: int  # jobs asked for
    skipped: int  # already present
    ran: int  # finished in this run
    failed: int  # of those, failed rows
    elapsed_s: float


class SweepTerminated(BaseException):
    """Raised in :func:`run_sweep`'s thread when the process gets SIGTERM (while a sweep runs in the
    main thread with the default SIGTERM disposition): the pool is shut down, its workers end,
    every finished row stays in the CSV. A BaseException, like KeyboardInterrupt, so that no
    ``except Exception`` turns it into a failed row."""

    def __init__(self, signum: int = signal.SIGTERM) -> None:
        super().__init__(f"terminated by signal {signal.Signals(signum).name}")
        self.signum = int(signum)


@contextlib.contextmanager
def _sigterm_raises() -> Iterator[None]:
    """While the block runs, SIGTERM raises :class:`SweepTerminated` (main thread, default handler only:
    a handler the caller installed is left alone)."""
    if threading.current_thread() is not threading.main_thread() or \
            signal.getsignal(signal.SIGTERM) is not signal.SIG_DFL:
        yield
        return

    def handler(signum: int, _frame: Any) -> None:
        raise SweepTerminated(signum)

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


class _Lock:
    """An exclusive lock on DIR, so two sweeps never append to one CSV at once."""

    def __init__(self, out_dir: Path) -> None:
        self.path = Path(out_dir) / ".bench.lock"
        self._fh: Any = None

    def __enter__(self) -> _Lock:
        # O_NOFOLLOW: a link planted as the lock file is refused, never truncated through
        flags = os.O_WRONLY | os.O_CREAT | os.O_TRUNC | getattr(os, "O_NOFOLLOW", 0)
        try:
            self._fh = os.fdopen(os.open(self.path, flags, 0o644), "w")
        except OSError as err:
            raise RuntimeError(f"cannot open the lock {self.path} ({err.strerror or err}); remove it if it is a "
                               "symbolic link") from None
        try:
            import fcntl
        except ImportError:  # not POSIX: no lock
            return self
        try:
            fcntl.flock(self._fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            self._fh.close()
            raise RuntimeError(f"another sweep is writing {self.path.parent} (lock {self.path}); "
                               "wait for it or use another --out") from None
        return self

    def __exit__(self, *exc: Any) -> None:
        self._fh.close()


def run_sweep(jobs: Sequence[Job], out_dir: Path | str, *, episode_fn: EpisodeFn | str | None = None,
              workers: int | None = None, backend: str = "local", ray_address: str | None = None,
              save_paths: bool = True, keep_errors: bool = False, import_paths: Sequence[str] | None = None,
              progress: Callable[[SweepProgress], None] | None = None) -> SweepResult:
    """Run the jobs not yet in ``out_dir/episodes.csv`` and append a row for each as it finishes.

    ``workers``: processes (local) or concurrent tasks (ray); None = all cores; 0 = run serially in
    this process (debugging). The CSV's error rows are dropped first so they run again, unless
    ``keep_errors``. ``import_paths``: directories every worker puts on ``sys.path`` (plug-ins).

    Process lifecycle (local pool): the workers die with this process, even when it is SIGKILLed
    (Linux: ``PR_SET_PDEATHSIG``; elsewhere a thread in each worker watches its parent), and with
    them the multiprocessing resource tracker (it ends when the last process holding its pipe
    does). SIGTERM (main thread, default disposition) and Ctrl-C shut the pool down: the workers
    get SIGTERM (they close their envs), :data:`WORKER_GRACE_S` later SIGKILL, then
    :class:`SweepTerminated` or KeyboardInterrupt propagates. Finished rows are in the CSV.
    The workers are started by the calling thread, which must outlive them (it does: this
    function returns only after the pool is shut down).
    """
    if backend not in BACKENDS:
        raise ValueError(f"--backend: {backend!r} is not one of {BACKENDS}")
    if workers is not None and (not isinstance(workers, int) or workers < 0):
        raise ValueError(f"--workers: {workers!r} must be an integer >= 0 (0 = no pool)")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    csv_path = out / CSV_NAME
    fields = csv_fields()
    t0 = time.perf_counter()
    with _Lock(out), _sigterm_raises():
        if not keep_errors:
            rewrite_without_failures(csv_path)
        appender = CsvAppender(csv_path, fields)
        try:
            present = {row_key(r) for r in read_rows(csv_path)}
            unique = list({j.key: j for j in jobs}.values())
            todo = [j for j in unique if j.key not in present]
            state = SweepProgress(0, len(todo), 0, len(unique) - len(todo), 0.0)
            if progress is not None:
                progress(state)

            def finish(job: Job, row: dict[str, Any], paths: dict[str, Any] | None) -> None:
                if job.key in present:  # never a second row for one combination
                    return
                present.add(job.key)
                if paths is not None and save_paths:  # a failed write ends the sweep (OutputError)
                    _save_paths(out, job, paths)
                appender.append(row)
                state.done += 1
                state.failed += bool(row.get("error"))
                state.elapsed_s = time.perf_counter() - t0
                if progress is not None:
                    progress(state)

            n = (os.cpu_count() or 1) if workers is None else workers
            paths_in = tuple(import_paths or ())
            if todo:
                if backend == "ray":
                    _run_ray(todo, episode_fn, max(1, n), ray_address, save_paths, finish, paths_in)
                elif n == 0:
                    for job in todo:
                        finish(job, *execute_job(job, episode_fn, save_paths, paths_in))
                else:
                    _run_pool(todo, episode_fn, min(n, len(todo)), save_paths, out / ".running", finish, paths_in)
        finally:
            appender.close()
    return SweepResult(csv_path, len(unique), state.skipped, state.done, state.failed, time.perf_counter() - t0)


def _quiet_worker() -> None:
    """Send the worker's C-level stdout (PyBullet's connect banner) to /dev/null, so the progress
    bar stays readable; stderr (tracebacks) is kept."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 1)
        os.close(devnull)
    except OSError:
        pass


_PR_SET_PDEATHSIG = 1  # <linux/prctl.h>


def _die_with_parent(parent_pid: int) -> None:
    """Make this (worker) process end when its parent does, however the parent ends.

    Linux: ``prctl(PR_SET_PDEATHSIG, SIGKILL)``, so the kernel kills the worker when the parent
    (strictly: the parent thread that started it) exits, even by SIGKILL, and even while the worker
    is inside C code. SIGKILL rather than SIGTERM because a Python handler would have to wait for
    the interpreter to run it. The parent may have died before the prctl: checked after it.
    Elsewhere: a daemon thread that polls the parent's pid twice a second.
    """
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            libc = ctypes.CDLL(None, use_errno=True)
            ok = libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0) == 0
        except (OSError, AttributeError):
            ok = False
        if ok:
            if os.getppid() != parent_pid:
                os._exit(1)
            return

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(0.5)
        os._exit(1)

    threading.Thread(target=watch, name="stereopath-parent-watch", daemon=True).start()


class _WorkerTerminated(SystemExit):
    """SIGTERM in a worker (the pool shutting down): unwinds the episode so its env is closed. A
    SystemExit, so that an idle worker (waiting for a job) just exits, without a traceback."""


def _worker_sigterm(signum: int, _frame: Any) -> None:
    raise _WorkerTerminated(128 + signum)


def _init_worker(parent_pid: int) -> None:
    """Pool initializer: quiet C stdout, die with the parent, leave Ctrl-C to the parent (it shuts
    the pool down), and turn SIGTERM into an exception that unwinds the running episode."""
    _die_with_parent(parent_pid)
    _quiet_worker()
    import_quietly("pybullet")
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _worker_sigterm)


def _pool_execute(job: Job, episode_fn: EpisodeFn | str | None, want_paths: bool, marker: str,
                  import_paths: tuple[str, ...] = ()) -> tuple[dict[str, Any], dict[str, Any] | None]:
    """:func:`execute_job` with a marker file that exists while the job runs (to find, when a
    worker process dies, which jobs were running)."""
    Path(marker).touch()
    try:
        return execute_job(job, episode_fn, want_paths, import_paths)
    except _WorkerTerminated:  # the episode's finally blocks (env.close) have run: end the process
        Path(marker).unlink(missing_ok=True)
        os._exit(128 + int(signal.SIGTERM))
    finally:
        Path(marker).unlink(missing_ok=True)


def _stop_pool(pool: ProcessPoolExecutor, grace_s: float = WORKER_GRACE_S) -> None:
    """Shut a pool down now: cancel what has not started, SIGTERM the workers (running episodes
    unwind and close their envs), SIGKILL those still alive ``grace_s`` later, and reap them all."""
    procs = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        if p.is_alive():
            p.terminate()
    deadline = time.monotonic() + grace_s
    for p in procs:
        p.join(max(0.0, deadline - time.monotonic()))
    for p in procs:
        if p.is_alive():
            p.kill()
            p.join(1.0)


def _run_pool(todo: list[Job], episode_fn: EpisodeFn | str | None, workers: int, want_paths: bool,
              marker_dir: Path, finish: Callable[[Job, dict[str, Any], dict[str, Any] | None], None],
              import_paths: tuple[str, ...] = ()) -> None:
    """A spawn-context process pool. When a worker process dies the pool breaks: the jobs that were
    running then are run again one at a time, each in a pool of its own; a job whose worker dies
    there too is a failed row; the rest of the sweep goes on in a new pool."""
    ctx = mp.get_context("spawn")
    marker_dir.mkdir(parents=True, exist_ok=True)
    order = {job.key: i for i, job in enumerate(todo)}
    finished: set[tuple[str, ...]] = set()

    def finish_once(job: Job, row: dict[str, Any], paths: dict[str, Any] | None) -> None:
        finished.add(job.key)
        finish(job, row, paths)

    def marker(job: Job) -> Path:
        return marker_dir / hashlib.sha1(repr(job.key).encode()).hexdigest()

    def run_round(batch: list[Job], n_workers: int) -> list[Job]:
        """Run a batch; returns the jobs that were running when the pool broke (empty if it did not)."""
        for stale in marker_dir.iterdir():
            stale.unlink(missing_ok=True)
        pool = ProcessPoolExecutor(max_workers=n_workers, mp_context=ctx, initializer=_init_worker,
                                   initargs=(os.getpid(),))
        futures: dict[Future, Job] = {
            pool.submit(_pool_execute, job, episode_fn, want_paths, str(marker(job)), import_paths): job
            for job in batch}
        left = {job.key for job in batch}
        broken = False
        try:
            waiting = set(futures)
            while waiting and not broken:
                done, waiting = wait(waiting, return_when=FIRST_COMPLETED)
                for fut in sorted(done, key=lambda f: order[futures[f].key]):
                    job = futures[fut]
                    try:
                        row, paths = fut.result()
                    except BrokenProcessPool:
                        broken = True
                        continue
                    except Exception as exc:  # e.g. the job or its result could not be pickled
                        row, paths = {**failed_row(job, _error_text(exc)), **_key_cols(job)}, None
                    left.discard(job.key)
                    finish_once(job, row, paths)
        except BaseException:  # SIGTERM (SweepTerminated), Ctrl-C, an error in finish(): no worker lives on
            _stop_pool(pool)
            raise
        pool.shutdown(wait=True, cancel_futures=True)
        if not broken:
            return []
        running = [job for job in batch if job.key in left and marker(job).exists()]
        if not running and len(left) == len(batch):
            raise RuntimeError("the worker processes die before running any episode; check that the episode "
                               "function and its imports load in a fresh (spawned) Python process")
        return running

    pending = list(todo)
    while pending:
        suspects = run_round(pending, min(workers, len(pending)))
        for job in suspects:
            if job.key not in finished and run_round([job], 1):
                msg = ("WorkerDied: the worker process running this episode died, twice (in the pool and "
                       "alone): segfault, out of memory or os._exit")
                finish_once(job, {**failed_row(job, msg), **_key_cols(job)}, None)
        pending = [job for job in pending if job.key not in finished]


def _key_cols(job: Job) -> dict[str, Any]:
    return {"seed": int(job.seed), "planner": job.planner, "map": job.map_kind, "difficulty": job.difficulty,
            "settings": job.settings, "controller": job.controller or DEFAULT_CONTROLLER,
            "finished_at": time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime())}


def _run_ray(todo: list[Job], episode_fn: EpisodeFn | str | None, workers: int, address: str | None,
             want_paths: bool, finish: Callable[[Job, dict[str, Any], dict[str, Any] | None], None],
             import_paths: tuple[str, ...] = ()) -> None:
    """The same jobs as Ray tasks (one CPU each, at most ``workers`` in flight). ``import_paths`` go
    with every task (a Ray worker does not inherit this process's ``sys.path``); on a remote cluster
    they must exist there too (or ship the plug-in with Ray's ``runtime_env``)."""
    try:
        import ray
    except ImportError:
        raise RuntimeError("--backend ray needs ray: pip install 'stereopath[ray]' (or pip install ray)") from None
    if not ray.is_initialized():
        if address:
            ray.init(address=address)
        else:
            ray.init(num_cpus=workers, include_dashboard=False)
    task = ray.remote(num_cpus=1, max_retries=MAX_WORKER_DEATHS - 1)(execute_job)
    queue = list(todo)
    in_flight: dict[Any, Job] = {}
    while queue or in_flight:
        while queue and len(in_flight) < workers:
            job = queue.pop(0)
            in_flight[task.remote(job, episode_fn, want_paths, import_paths)] = job
        ready, _ = ray.wait(list(in_flight), num_returns=1)
        for ref in ready:
            job = in_flight.pop(ref)
            try:
                row, paths = ray.get(ref)
            except Exception as exc:  # a crashed worker, or a task error outside execute_job
                row, paths = {**failed_row(job, _error_text(exc)), **_key_cols(job)}, None
            finish(job, row, paths)


# --- scenes for the path figures ---------------------------------------------------------------------
def scene_file(out_dir: Path, difficulty: str, settings: str, seed: int) -> Path:
    return Path(out_dir) / "scenes" / f"{difficulty}_{settings_slug(settings)}_seed{int(seed)}.npz"


def save_scene(out_dir: Path, difficulty: str, settings: str, seed: int) -> Path:
    """Reset the env on ``seed`` and keep what a path figure needs: the drone's left image, the
    left camera, and (evaluation only) the true kind grid. Returns the .npz path; kept if present."""
    target = scene_file(out_dir, difficulty, settings, seed)
    if target.exists():
        return target
    import gymnasium as gym
    import numpy as np

    import stereopath  # noqa: F401  (registers StereoPath-v0)

    kwargs = Job(seed, "", "", difficulty, settings).env_kwargs()
    with _c_output_silenced():  # PyBullet's connect banner
        env = gym.make("StereoPath-v0", difficulty=difficulty, **kwargs)
    try:
        with _c_output_silenced():
            obs, info = env.reset(seed=int(seed))
        cal = info["calibration"]
        truth = env.unwrapped.ground_truth()
        from stereopath.outputs import save_npz

        target.parent.mkdir(parents=True, exist_ok=True)
        save_npz(target, root=Path(out_dir), left=obs["left"], K=np.asarray(cal["K"], float),
                 image_size=np.asarray(cal["image_size"], int), left_pose=np.asarray(cal["left_pose"]),
                 kind=np.asarray(truth.kind, np.uint8), cell_size_m=float(truth.cell_size_m),
                 origin_m=np.asarray(truth.origin_m, float))
    finally:
        env.close()
    return target


@contextlib.contextmanager
def _c_output_silenced(fd: int = 1) -> Iterator[None]:
    """Point file descriptor ``fd`` (1: stdout) at /dev/null for the block (C libraries print there directly)."""
    try:
        (sys.stdout if fd == 1 else sys.stderr).flush()
        saved = os.dup(fd)
        devnull = os.open(os.devnull, os.O_WRONLY)
    except (OSError, ValueError, AttributeError):
        yield
        return
    try:
        os.dup2(devnull, fd)
        yield
    finally:
        os.dup2(saved, fd)
        os.close(saved)
        os.close(devnull)


def import_quietly(module: str) -> None:
    """Import ``module`` with the C-level stderr silenced (pybullet prints its build time there on
    import), so that a command's stderr holds only its own lines. An ImportError is left for the
    real import to report."""
    if module in sys.modules:
        return
    with _c_output_silenced(2):
        try:
            importlib.import_module(module)
        except ImportError:
            pass
