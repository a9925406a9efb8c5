"""Process-level settings that perception's speed depends on: the allocator, OpenCV's and BLAS's threads.

All three are process-wide, so none is applied when perception is called as a library: each is
off in ``PerceptionConfig``'s defaults and applied only when the caller opts in
(:data:`~stereopath.perception.config.PROCESS_TUNING` switches all three on; the closed-loop agent,
and so ``stereopath episode`` and ``stereopath bench``, opt in, as do the perception CLI and the
speed benchmarks, which print both settings side by side). Each says what it changes.

Keeping freed memory mapped (:func:`retain_freed_memory`): glibc's ``mallopt`` thresholds, set
once per process.

Perception allocates several image-sized arrays per call (numpy, OpenCV and numba temporaries,
0.5 to 2.5 MB each). glibc serves blocks above its mmap threshold (128 kB at start) by mapping
them and returns them to the kernel when they are freed, and trims the top of its heaps beyond
the trim threshold; the next call then maps the memory again and faults it in page by page. In a
process that ran only perception (the ``stereopath perceive`` command, the unit tests) that was
about 6000 page faults per ``perceive`` on the default 800x800 pair, 10 to 25 ms of system time
on the 2-core machine, and with two threads in one process every unmap also shoots down the
other core's TLB. Raising the mmap and trim thresholds keeps freed blocks in the heap for the
next call (M. Kerrisk, ``mallopt(3)``, Linux man-pages: M_MMAP_THRESHOLD, M_TRIM_THRESHOLD): the
faults fell to a handful and the wall time by 10 to 13 %. glibc also raises its thresholds by
itself after large blocks are freed -- in a process that ran the simulator first (the env, the
benchmark) they had already risen and this setting changes little
(``benchmarks/perception_speed.py --compare-runtime`` prints both settings side by side).

The cost is that the process keeps its peak heap instead of giving memory back between calls
(for perception, some tens of MB), and it cannot be undone for the rest of the process. So it is
applied only when a caller asks for it (``PerceptionConfig.retain_freed_memory``, off by default)
and only on glibc; elsewhere :func:`retain_freed_memory` does nothing and says so.

OpenCV's threads (:func:`opencv_threads`): ``perceive`` runs its own two threads. OpenCV's pool
(two threads on two cores by default) then adds a third and a fourth thread that compete with them
and wait actively between the many small parallel calls (filters, morphology, colour
conversions). In a process that ran only perception, alternating runs took 60-77 ms per call
with one OpenCV thread against 68-87 ms with OpenCV's default (about 10 %, and less CPU time); in
the benchmark's process the difference stayed within this machine's noise. So OpenCV is set to
``PerceptionConfig.opencv_threads`` (opt-in: 1 in ``PROCESS_TUNING``, ``None`` = untouched by
default) while ``perceive`` runs and restored afterwards;
concurrent calls share one setting (the first sets it, the last restores it). OpenCV's results do
not depend on its thread count (SGBM's 3-way mode included: checked for 1 to 8 threads, and
``tests/test_perception_exact.py`` compares whole scene models).

numpy's BLAS threads (:func:`blas_threads`): the same reasoning for OpenBLAS, whose pool threads
spin after the small matrix products of the geometry (rays, plane fits, the marker's alignment).
In a perception-only process, alternating runs took 85-92 ms with one BLAS thread against
94-102 ms with OpenBLAS's default, with less CPU time; in the benchmark's process the difference
stayed within the noise. It is set through ``threadpoolctl`` (every BLAS library loaded in the
process when perception first asks: numpy's, scipy's and OpenCV's own OpenBLAS builds, or MKL, BLIS;
each one's count saved and restored separately); without one, nothing is changed. One BLAS thread
also makes the products independent of the machine's core count.
"""

from __future__ import annotations

import ctypes
import platform
import threading
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, contextmanager, nullcontext
from typing import Any

import cv2
import numpy as np
from threadpoolctl import ThreadpoolController

M_TRIM_THRESHOLD = -1  # glibc's mallopt parameter numbers (malloc.h)
M_MMAP_THRESHOLD = -3
MMAP_THRESHOLD_BYTES = 32 << 20  # blocks up to 32 MiB come from the heap (glibc's own dynamic maximum)
TRIM_THRESHOLD_BYTES = 512 << 20  # the heap's top is given back only beyond 512 MiB free

_lock = threading.Lock()
_state: dict[str, bool | str] = {}


def retain_freed_memory() -> tuple[bool, str]:
    """Apply the thresholds once per process; returns (applied, why). Safe to call repeatedly."""
    with _lock:
        if "applied" not in _state:
            applied, why = _apply()
            _state["applied"], _state["why"] = applied, why
        return bool(_state["applied"]), str(_state["why"])


def _apply() -> tuple[bool, str]:
    if platform.system() != "Linux" or platform.libc_ver()[0] != "glibc":
        return False, f"not glibc ({platform.system()} {platform.libc_ver()[0] or 'unknown libc'}): left alone"
    try:
        libc = ctypes.CDLL(None)
        mallopt = libc.mallopt
    except (OSError, AttributeError) as err:
        return False, f"mallopt not available: {err}"
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    mallopt.restype = ctypes.c_int
    ok = mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES) == 1 and mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES) == 1
    if not ok:
        return False, "mallopt refused the thresholds"
    return True, f"M_MMAP_THRESHOLD={MMAP_THRESHOLD_BYTES} B, M_TRIM_THRESHOLD={TRIM_THRESHOLD_BYTES} B"


class _ScopedCount:
    """A process-wide thread count, set while at least one block asks for it and restored when the
    last such block ends (concurrent ``perceive`` calls share one setting).

    ``get`` reads the count, ``set_`` sets it; ``save``/``restore`` (default: ``get``/``set_``) keep
    and give back the state before the first block, for settings made of several counts."""

    def __init__(self, get: Callable[[], int], set_: Callable[[int], None],
                 save: Callable[[], Any] | None = None, restore: Callable[[Any], None] | None = None) -> None:
        self._get, self._set = get, set_
        self._save = save or get
        self._restore = restore or set_
        self._lock = threading.Lock()
        self._users = 0
        self._saved: Any = None

    @contextmanager
    def limit(self, n: int | None) -> Iterator[None]:
        if n is None:
            yield
            return
        with self._lock:
            if self._users == 0:
                self._saved = self._save()
                if self._get() != n:
                    self._set(n)
            self._users += 1
        try:
            yield
        finally:
            with self._lock:
                self._users -= 1
                if self._users == 0:
                    self._restore(self._saved)


_OPENCV = _ScopedCount(cv2.getNumThreads, cv2.setNumThreads)


def opencv_threads(n: int | None) -> AbstractContextManager[None]:
    """OpenCV's thread count set to ``n`` inside the block (``None``: left as it is)."""
    return _OPENCV.limit(n)


_blas: _ScopedCount | None = None
_blas_why = ""
_blas_lock = threading.Lock()


def _find_blas() -> tuple[_ScopedCount | None, str]:
    """The BLAS libraries loaded in this process, through threadpoolctl (found once, at first use)."""
    libs = ThreadpoolController().select(user_api="blas").lib_controllers
    if not libs:
        return None, "threadpoolctl found no BLAS library in this process: BLAS threads left alone"

    def get() -> int:
        return max(lib.get_num_threads() for lib in libs)

    def set_(n: int) -> None:
        for lib in libs:
            lib.set_num_threads(n)

    def save() -> list[int]:
        return [lib.get_num_threads() for lib in libs]

    def restore(counts: list[int]) -> None:
        for lib, n in zip(libs, counts, strict=True):
            if lib.get_num_threads() != n:
                lib.set_num_threads(n)

    names = ", ".join(f"{lib.internal_api} {lib.version} ({lib.filepath.rsplit('/', 1)[-1]})" for lib in libs)
    return _ScopedCount(get, set_, save, restore), f"threadpoolctl: {names}"


def _blas_controller() -> _ScopedCount | None:
    global _blas, _blas_why
    with _blas_lock:
        if not _blas_why:
            np.zeros(1) @ np.zeros(1)  # numpy maps its BLAS on import; this makes sure it is loaded
            _blas, _blas_why = _find_blas()
        return _blas


def blas_threads(n: int | None) -> AbstractContextManager[None]:
    """numpy's BLAS thread count set to ``n`` inside the block (``None``, or no OpenBLAS: left alone)."""
    if n is None:
        return nullcontext()
    blas = _blas_controller()
    return blas.limit(n) if blas is not None else nullcontext()


def blas_threads_info() -> str:
    """Which setter :func:`blas_threads` uses, or why there is none."""
    _blas_controller()
    return _blas_why
