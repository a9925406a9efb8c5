"""What produced a result: the package version, the code's commit, the config away from its preset, the
terrain's source and numba's compile time (issue 26 item 5). metrics.json and every sweep row carry them
(:data:`stereopath.episode.PROVENANCE_FIELDS`).

Cheap and never failing: the commit is asked of git once per process (``"unknown"`` outside a git
checkout of this package, or without git); a terrain file is hashed once per (path, size, mtime).
Nothing runs on import.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import os
import subprocess
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

UNKNOWN = "unknown"
#: the keys of :func:`provenance` (metrics.json and the sweep rows add ``compile_s``)
KEYS = ("stereopath_version", "code_commit", "config_overrides", "terrain_family", "terrain_file", "terrain_sha256")
HASH_HEX = 12  # hex digits of a sha256 kept in a row


def package_version() -> str:
    """The installed stereopath version (``"0+unknown"`` for a never-installed source tree)."""
    from stereopath import __version__

    return __version__


@functools.lru_cache(maxsize=1)
def code_commit() -> str:
    """``git describe --always --dirty --abbrev=12`` of the package's own source tree, or ``"unknown"``.

    Computed once per process (two ``git`` calls, ~10 ms); see :func:`_describe`.
    """
    return _describe(Path(__file__).resolve().parents[1])


def _describe(root: Path) -> str:
    """``git describe`` of ``root`` when it holds a ``pyproject.toml`` and is the top of a git work tree
    (a checkout of this project, e.g. an editable install), so an installed wheel inside some other
    repository does not report that repository's commit; any failure (no git, not a repository, no
    commit yet, a timeout) is ``"unknown"``."""
    if not (root / "pyproject.toml").is_file() or not (root / ".git").exists():
        return UNKNOWN
    env = {**os.environ, "GIT_OPTIONAL_LOCKS": "0"}  # a status query must not take the index lock
    try:
        top = subprocess.run(["git", "-C", str(root), "rev-parse", "--show-toplevel"], capture_output=True,
                             text=True, timeout=5, env=env)
        if top.returncode != 0 or Path(top.stdout.strip()).resolve() != root.resolve():
            return UNKNOWN
        done = subprocess.run(["git", "-C", str(root), "describe", "--always", "--dirty", "--abbrev=12"],
                              capture_output=True, text=True, timeout=5, env=env)
    except (OSError, subprocess.SubprocessError):
        return UNKNOWN
    text = done.stdout.strip()
    return text if done.returncode == 0 and text else UNKNOWN


def _json_value(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return {"array": list(value.shape), "sha256": array_hash(value)}
    if isinstance(value, tuple):
        return [_json_value(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def config_overrides(cfg: Any, ignore: Sequence[str] = ()) -> dict[str, Any]:
    """The fields of ``cfg`` (a StereoPathConfig) whose values differ from its difficulty's preset, less
    the fields named in ``ignore`` (a runner's own settings that do not change the run).

    The reference is what :func:`~stereopath.envs.config.preset` gives for ``cfg.difficulty``, with the
    preset's own fields dropped as ``preset`` drops them for this terrain family or a user heightmap
    (those are then at the dataclass default). Arrays (a heightmap given as one) appear as their shape
    and content hash.
    """
    from stereopath.envs.config import FAMILY_FIELDS, HEIGHTMAP_UNUSED, preset

    ref = preset(cfg.difficulty)
    defaults = {f.name: f.default for f in dataclasses.fields(cfg)}
    user_map = cfg.heightmap is not None or cfg.heightmap_path is not None
    out: dict[str, Any] = {}
    for f in dataclasses.fields(cfg):
        name = f.name
        if name in ignore:
            continue
        dropped = cfg.terrain not in FAMILY_FIELDS.get(name, (cfg.terrain,)) or (user_map and name in HEIGHTMAP_UNUSED)
        reference = defaults[name] if dropped else getattr(ref, name)
        value = getattr(cfg, name)
        if isinstance(value, np.ndarray) or isinstance(reference, np.ndarray):
            same = isinstance(value, np.ndarray) and isinstance(reference, np.ndarray) and np.array_equal(value,
                                                                                                           reference)
        else:
            same = value == reference
        if not same:
            out[name] = _json_value(value)
    return out


def config_overrides_json(cfg: Any, ignore: Sequence[str] = ()) -> str:
    """:func:`config_overrides` as compact JSON with sorted keys (``"{}"``: the preset itself)."""
    return json.dumps(config_overrides(cfg, ignore), sort_keys=True, separators=(",", ":"))


def array_hash(a: np.ndarray) -> str:
    """The first :data:`HASH_HEX` hex digits of the sha256 of an array's dtype, shape and bytes."""
    a = np.ascontiguousarray(a)
    h = hashlib.sha256(f"{a.dtype.str}{a.shape}".encode())
    h.update(a.tobytes())
    return h.hexdigest()[:HASH_HEX]


@functools.lru_cache(maxsize=64)
def _file_hash_cached(path: str, size: int, mtime_ns: int) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()[:HASH_HEX]


def file_hash(path: str | os.PathLike) -> str:
    """The first :data:`HASH_HEX` hex digits of the sha256 of a file's bytes (``"unknown"`` if unreadable)."""
    try:
        st = os.stat(path)
        return _file_hash_cached(os.fspath(path), st.st_size, st.st_mtime_ns)
    except OSError:
        return UNKNOWN


def terrain_source(cfg: Any) -> dict[str, str]:
    """``{"terrain_family", "terrain_file", "terrain_sha256"}`` of a config.

    family: the generator (``cfg.terrain``: blobs, natural, dem, mixed) or ``"heightmap"`` for a user
    heightmap; file: the DEM's or heightmap file's name (no directory; ``""`` for a generated scene or
    an array); sha256: the file's content hash, or the array's (:func:`array_hash`) for a heightmap
    given as an array, ``""`` for a generated scene.
    """
    if cfg.heightmap_path is not None:
        return {"terrain_family": "heightmap", "terrain_file": Path(cfg.heightmap_path).name,
                "terrain_sha256": file_hash(cfg.heightmap_path)}
    if cfg.heightmap is not None:
        return {"terrain_family": "heightmap", "terrain_file": "", "terrain_sha256": array_hash(cfg.heightmap)}
    if cfg.terrain == "dem" and cfg.dem_path is not None:
        return {"terrain_family": "dem", "terrain_file": Path(cfg.dem_path).name,
                "terrain_sha256": file_hash(cfg.dem_path)}
    return {"terrain_family": str(cfg.terrain), "terrain_file": "", "terrain_sha256": ""}


def provenance(cfg: Any, ignore: Sequence[str] = ()) -> dict[str, str]:
    """The provenance fields (:data:`KEYS`) of a run with config ``cfg``; ``ignore``: see
    :func:`config_overrides` (``compile_s`` is the agent's to measure)."""
    return {"stereopath_version": package_version(), "code_commit": code_commit(),
            "config_overrides": config_overrides_json(cfg, ignore), **terrain_source(cfg)}


class CompileClock:
    """Seconds spent in numba's compiler (JIT compiles and loading kernels from its cache) inside a block.

    ``with CompileClock() as clock: ...; clock.seconds``: numba broadcasts ``"numba:compiler_lock"``
    around every compile and every cache load (``numba.core.event``); the clock listens only while the
    block runs and counts wall time while any thread is inside (nested compiles, and a thread waiting
    for the lock while another compiles, count once). A stage's own time is its wall time minus the
    growth of :attr:`seconds` during it.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._depth = 0
        self._t0 = 0.0
        self._done_s = 0.0
        self._scope: Any = None

    @property
    def seconds(self) -> float:
        """Compile time counted so far [s] (a compile still running counts up to now)."""
        with self._lock:
            running = time.perf_counter() - self._t0 if self._depth > 0 else 0.0
            return self._done_s + running

    def _start(self) -> None:
        with self._lock:
            if self._depth == 0:
                self._t0 = time.perf_counter()
            self._depth += 1

    def _end(self) -> None:
        with self._lock:
            if self._depth == 0:  # an end whose start came before the block: not ours
                return
            self._depth -= 1
            if self._depth == 0:
                self._done_s += time.perf_counter() - self._t0

    def __enter__(self) -> CompileClock:
        try:
            from numba.core import event
        except ImportError:  # no numba: nothing compiles, the clock stays at 0
            return self
        clock = self

        class _Listener(event.Listener):
            def on_start(self, ev: Any) -> None:
                clock._start()

            def on_end(self, ev: Any) -> None:
                clock._end()

        self._scope = event.install_listener("numba:compiler_lock", _Listener())
        self._scope.__enter__()
        return self

    def __exit__(self, *exc: Any) -> None:
        if self._scope is not None:
            self._scope.__exit__(*exc)
            self._scope = None
