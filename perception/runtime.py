"""Process-level settings that perception's speed depends on: the allocator, OpenCV's and BLAS's threads.

Both are process-wide, so each is applied only when the config asks for it (on by default) and
each says what it changes.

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
(for perception, some tens of MB). The change is process-wide, so it is applied only when a
caller asks for it (``PerceptionConfig.retain_freed_memory``, on by default) and only on glibc;
elsewhere :func:`retain_freed_memory` does nothing and says so.

OpenCV's threads (:func:`opencv_threads`): ``perceive`` runs its own two threads. OpenCV's pool
(two threads on two cores by default) then adds a third and a fourth thread that compete with them
and wait actively between the many small parallel calls (filters, morphology, colour
conversions). In a process that ran only perception, alternating runs took 60-77 ms per call
with one OpenCV thread against 68-87 ms with OpenCV's default (about 10 %, and less CPU time); in
the benchmark's process the difference stayed within this machine's noise. So OpenCV is set to
``PerceptionConfig.opencv_threads`` (1 by default) while ``perceive`` runs and restored afterwards;
concurrent calls share one setting (the first sets it, the last restores it). OpenCV's results do
not depend on its thread count (SGBM's 3-way mode included: checked for 1 to 8 threads, and
``tests/test_perception_exact.py`` compares whole scene models).

numpy's BLAS threads (:func:`blas_threads`): the same reasoning for OpenBLAS, whose pool threads
spin after the small matrix products of the geometry (rays, plane fits, the marker's alignment).
In a perception-only process, alternating runs took 85-92 ms with one BLAS thread against
94-102 ms with OpenBLAS's default, with less CPU time; in the benchmark's process the difference
stayed within the noise. It is set through OpenBLAS's own setter, found among the loaded libraries
(numpy's wheels bundle OpenBLAS); without one, nothing is changed. One BLAS thread also makes the
products independent of the machine's core count.
"""

from __future__ import annotations

import ctypes
import platform
import threading
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, contextmanager, nullcontext

import cv2
import numpy as np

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
    last such block ends (concurrent ``perceive`` calls share one setting)."""

    def __init__(self, get: Callable[[], int], set_: Callable[[int], None]) -> None:
        self._get, self._set = get, set_
        self._lock = threading.Lock()
        self._users = 0
        self._saved = 0

    @contextmanager
    def limit(self, n: int | None) -> Iterator[None]:
        if n is None:
            yield
            return
        with self._lock:
            if self._users == 0:
                self._saved = self._get()
                if self._saved != n:
                    self._set(n)
            self._users += 1
        try:
            yield
        finally:
            with self._lock:
                self._users -= 1
                if self._users == 0 and self._get() != self._saved:
                    self._set(self._saved)


_OPENCV = _ScopedCount(cv2.getNumThreads, cv2.setNumThreads)


def opencv_threads(n: int | None) -> AbstractContextManager[None]:
    """OpenCV's thread count set to ``n`` inside the block (``None``: left as it is)."""
    return _OPENCV.limit(n)


# OpenBLAS (numpy's BLAS in its PyPI wheels) under the names its builds export
_OPENBLAS_SYMBOLS = (("scipy_openblas_get_num_threads64_", "scipy_openblas_set_num_threads64_"),
                     ("scipy_openblas_get_num_threads", "scipy_openblas_set_num_threads"),
                     ("openblas_get_num_threads64_", "openblas_set_num_threads64_"),
                     ("openblas_get_num_threads", "openblas_set_num_threads"))
_blas: _ScopedCount | None = None
_blas_why = ""
_blas_lock = threading.Lock()


def _find_openblas() -> tuple[_ScopedCount | None, str]:
    """numpy's OpenBLAS, looked up among the libraries mapped into this process (Linux)."""
    try:
        with open("/proc/self/maps") as f:
            paths = sorted({line.split()[-1] for line in f if "openblas" in line.lower() and "/" in line})
    except OSError as err:
        return None, f"cannot list the loaded libraries: {err}"
    for path in paths:
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        for get_name, set_name in _OPENBLAS_SYMBOLS:
            if hasattr(lib, get_name) and hasattr(lib, set_name):
                get_fn, set_fn = getattr(lib, get_name), getattr(lib, set_name)
                get_fn.restype, get_fn.argtypes = ctypes.c_int, ()
                set_fn.restype, set_fn.argtypes = None, (ctypes.c_int,)
                return _ScopedCount(get_fn, set_fn), f"{set_name} in {path}"
    return None, "no OpenBLAS with a thread-count setter is loaded: BLAS threads left alone"


def _blas_controller() -> _ScopedCount | None:
    global _blas, _blas_why
    with _blas_lock:
        if not _blas_why:
            np.zeros(1) @ np.zeros(1)  # numpy maps its BLAS on import; this makes sure it is loaded
            _blas, _blas_why = _find_openblas()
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
