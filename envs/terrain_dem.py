"""The ``dem`` terrain family: windows of a real digital elevation model, and the elevation-file readers.

``load_elevation(path, field)`` reads a 2-D height array from ``.npy``, ``.npz`` (its only array, or the
one named ``path.npz:NAME``; with several and no name, the first in the archive's order) or any image
OpenCV reads with ``IMREAD_UNCHANGED | IMREAD_ANYDEPTH`` (GeoTIFF, 16-bit PNG, ...; one channel). The
values are heights as given (a GeoTIFF in metres stays in metres) times ``scale_m`` when given. Integer
samples (an 8- or 16-bit PNG's grey levels, an integer ``.npy``) are not metres: where the caller names
a scale field (a user heightmap: ``heightmap_scale_m``, metres per level) they need it, or the read is
refused naming the field (a DEM is rescaled to ``terrain_relief_m`` anyway, so its unit does not matter).
Missing samples (**nodata**) are refused, naming how many and the value: the value of a GeoTIFF's
``GDAL_NODATA`` tag (42113, read from the file's first directory; OpenCV does not expose it), the
``nodata`` argument (config field ``heightmap_nodata``), and the common sentinels
:data:`NODATA_SENTINELS` (never a real height); StereoPath does not guess heights to fill them. Files are
read once per (absolute path, modification time, size, nodata, scale) and cached (read-only arrays), so
the config's checks and every reset of a sweep share one read. A missing, unreadable or non-2-D file
raises ``ValueError`` naming the config field; what OpenCV and libpng print to stderr while reading
is captured and folded into that message.

``generate_dem(cfg, rng, footprint_radius_m)`` builds one scene, every draw from ``rng``:

1. a square window of the DEM: side ``s`` DEM samples drawn in ``dem_window_samples`` (default 8-48; cut
   to ``min(dem side / sqrt 2, grid side)``), centre uniform where the window fits at every rotation,
   rotation uniform in [0, 2 pi), a mirror flip with probability 1/2 (so 8 symmetries and all angles
   between occur). Why at most 48 samples by default: the shipped DEM has ~90 m samples; rescaled to a
   0.3-0.6 m span over the 10 m arena, a 160-sample window is exaggerated 4-6x vertically and puts a
   sample every 0.06 m, so the DEM's sample-to-sample noise (1 m integer heights, 90 m footprints) turns
   into V-valleys narrower than the UGV: measured on 10 windows each (the vehicle rule, 21 deg), 0.2 %
   of the arena untraversable at 20 samples, 2.5 % at 40, 6 % at 60, 31 % at 161 (nearly all of it the
   nose's approach check in those V-creases). With at most 48 samples, one sample spans >= 0.21 m
   (half the chassis), so the arena shows landforms, not the DEM's noise. Wider windows stay available
   (the ladder's rough levels, or a user who wants them);
2. resampled to the terrain grid (``terrain_cell_m``, ``arena_size_m``) by **bilinear interpolation**
   at the grid points mapped into the DEM (:func:`window_source_points` then :func:`bilinear`), then
   **area-averaged over one DEM sample's footprint** (the odd box of cells nearest one sample's width).
   Why bilinear: the window is never wider than the grid has samples, so every grid cell is at most
   one DEM sample wide and there is nothing to average down; bilinear is continuous (no steps at DEM
   sample borders that the vehicle rule would read as 4 cm steps) and does not overshoot (bicubic
   made 32-61 % more untraversable cells on the same windows: its overshoot sharpens the valleys). Why
   the box after it: bilinear is planar within a sample and creased along the sample lines, and a
   concave crease of ~12 deg stops the UGV's nose; the creases are the resampling's, not the
   landscape's. The box average of the bilinear surface is the DEM's quadratic B-spline: smooth, no
   overshoot. Measured on 12 windows each at 48 samples: untraversable share 2.9 % -> 2.2 %,
   connected obstacle specks 25 -> 11 per window.
3. heights rescaled to a span drawn from ``terrain_relief_m`` (max - min over the grid equals the
   draw) and shifted so that the grid's median is z = 0 (the drone flies ``altitude_m`` above it);
4. rocks and walls (``n_blocks``, ``n_walls``), start, goal and distractors placed as for the
   ``natural`` family (:func:`stereopath.envs.terrain_natural.place_scene`), with the same
   feasibility guarantee; an infeasible draw is redrawn with the same ``rng``.
"""

from __future__ import annotations

import math
import os
import struct
from dataclasses import dataclass

import cv2
import numpy as np

from stereopath.envs.config import StereoPathConfig
from stereopath.envs.terrain import InfeasibleScene, Terrain, _uniform

#: a DEM must have at least this many samples per side; a window at least MIN_WINDOW samples
MIN_DEM_SIDE = 16
MIN_WINDOW = 8
#: tries of a whole scene (window + placement) before ``generate_dem`` gives up
MAX_TRIES = 100

#: heights that mark missing samples in common DEM products (SRTM/GDAL int16, ESRI, float32's lowest), never a
#: real height; always refused as nodata
NODATA_SENTINELS = (-32768.0, -32767.0, -9999.0, float(np.finfo(np.float32).min))
#: the TIFF tag GDAL writes a raster's nodata value in (ASCII)
GDAL_NODATA_TAG = 42113

_CACHE: dict[tuple[object, ...], np.ndarray] = {}
_CACHE_MAX = 16


def tiff_nodata(path: str) -> float | None:
    """The nodata value of a (Geo)TIFF's ``GDAL_NODATA`` tag in its first directory, or None (no tag, not
    a TIFF, or unreadable). Classic and BigTIFF, either byte order."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(16)
            order = {b"II": "<", b"MM": ">"}.get(head[:2])
            if order is None or len(head) < 8:
                return None
            magic = struct.unpack(order + "H", head[2:4])[0]
            big = magic == 43
            if magic not in (42, 43):
                return None
            offset = struct.unpack(order + "Q", head[8:16])[0] if big else struct.unpack(order + "I", head[4:8])[0]
            fh.seek(offset)
            count_fmt, entry_fmt, entry_size, inline = ("Q", "HHQQ", 20, 8) if big else ("H", "HHII", 12, 4)
            n = struct.unpack(order + count_fmt, fh.read(struct.calcsize(count_fmt)))[0]
            if n > 4096:
                return None
            table = fh.read(n * entry_size)
            for i in range(n):
                tag, kind, count, value = struct.unpack(order + entry_fmt, table[i * entry_size:(i + 1) * entry_size])
                if tag != GDAL_NODATA_TAG or kind != 2:  # 2: ASCII
                    continue
                if count <= inline:
                    raw = table[i * entry_size + entry_size - inline:][:count]
                else:
                    fh.seek(value)
                    raw = fh.read(min(count, 256))
                text = raw.split(b"\0", 1)[0].decode("ascii", errors="replace").strip()
                return float(text) if text else None
    except (OSError, struct.error, ValueError):
        return None
    return None


def check_nodata(heights: np.ndarray, what: str, nodata: float | None = None, tag: float | None = None) -> None:
    """ValueError naming ``what`` when ``heights`` holds nodata: samples equal to ``tag`` (a GeoTIFF's
    GDAL_NODATA), ``nodata`` (field heightmap_nodata) or one of :data:`NODATA_SENTINELS`."""
    marks = [(v, src) for v, src in ((tag, "the GeoTIFF's GDAL_NODATA tag"), (nodata, "heightmap_nodata"))
             if v is not None and math.isfinite(v)]
    marks += [(v, "a common nodata value") for v in NODATA_SENTINELS]
    if not np.issubdtype(heights.dtype, np.number) or heights.size == 0:
        return
    for value, source in marks:
        n = int(np.count_nonzero(heights == value))
        if n:
            raise ValueError(f"{what}: {n} of {heights.size} samples are {value:g} ({source}), i.e. missing "
                             "heights (nodata), not terrain; fill them in the file first (e.g. with the neighbours' "
                             "heights): StereoPath does not guess heights")


def to_metres(raw: np.ndarray, what: str, scale_m: float | None, scale_field: str | None) -> np.ndarray:
    """``raw`` heights as a new float64 array [m]: times ``scale_m`` when given. Integer samples need a
    scale where ``scale_field`` names one (ValueError naming it); a float map is taken as metres."""
    if np.issubdtype(raw.dtype, np.integer) and scale_field is not None and scale_m is None:
        raise ValueError(f"{what}: holds integer heights (dtype {raw.dtype}, e.g. a PNG's grey levels), not metres: "
                         f"give {scale_field}, the metres per level (allowed (0, 100])")
    out = np.array(raw, dtype=np.float64)
    if scale_m is not None:
        out *= float(scale_m)
    return out


def _split_npz_name(path: str) -> tuple[str, str | None]:
    head, sep, name = path.rpartition(":")
    if sep and head.lower().endswith(".npz") and name and os.sep not in name:
        return head, name
    return path, None


def _read(path: str, field: str, texture: bool, nodata: float | None = None, scale_m: float | None = None,
          scale_field: str | None = None) -> np.ndarray:
    from stereopath.outputs import captured_stderr, with_captured

    file_path, npz_name = _split_npz_name(path)
    p = os.path.abspath(os.path.expanduser(file_path))
    try:
        st = os.stat(p)
    except OSError as err:
        raise ValueError(f"{field}={path!r}: cannot read the file ({err.strerror or err})") from None
    key = (p + (":" + npz_name if npz_name else ""), st.st_mtime_ns, st.st_size, "tex" if texture else "h",
           nodata, scale_m, scale_field)
    hit = _CACHE.get(key)
    if hit is not None:
        return hit
    ext = os.path.splitext(p)[1].lower()
    if not texture and ext in (".npy", ".npz"):
        try:
            loaded = np.load(p, allow_pickle=False)
        except Exception as err:  # a corrupt or foreign file: the message names the field
            raise ValueError(f"{field}={path!r}: not a readable {ext} file ({type(err).__name__}: {err})") from None
        if ext == ".npz":
            with loaded:
                names = list(loaded.files)
                if not names:
                    raise ValueError(f"{field}={path!r}: the .npz archive holds no array")
                if npz_name is not None and npz_name not in names:
                    raise ValueError(f"{field}={path!r}: no array {npz_name!r} in the archive (have {names})")
                arr = np.asarray(loaded[npz_name or names[0]])
        else:
            arr = np.asarray(loaded)
    else:
        flags = cv2.IMREAD_COLOR if texture else (cv2.IMREAD_UNCHANGED | cv2.IMREAD_ANYDEPTH)
        level = cv2.utils.logging.getLogLevel()  # GeoTIFF tags libtiff does not know are warnings, not errors
        cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_ERROR)
        try:
            with captured_stderr() as said:  # libpng's and libtiff's own lines: folded into the message
                img = cv2.imread(p, flags)
        finally:
            cv2.utils.logging.setLogLevel(level)
        if img is None:
            what = "an image OpenCV reads" if texture else ".npy, .npz or an image OpenCV reads (GeoTIFF, PNG)"
            raise ValueError(with_captured(f"{field}={path!r}: OpenCV cannot read the file; allowed: {what}", said))
        arr = cv2.cvtColor(img, cv2.COLOR_BGR2RGB) if texture else img
    if texture:
        arr = np.ascontiguousarray(arr, dtype=np.uint8)
    else:
        numeric = np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating)
        if arr.ndim != 2 or not numeric:
            raise ValueError(f"{field}={path!r}: must hold one 2-D array of heights (got shape {arr.shape}, dtype "
                             f"{arr.dtype}; an image must have one channel)")
        tag = tiff_nodata(p) if ext in (".tif", ".tiff") else None
        check_nodata(arr, f"{field}={path!r}", nodata, tag)
        arr = to_metres(arr, f"{field}={path!r}", scale_m, scale_field)
    arr.setflags(write=False)
    if len(_CACHE) >= _CACHE_MAX:
        _CACHE.pop(next(iter(_CACHE)))
    _CACHE[key] = arr
    return arr


def load_elevation(path: str, field: str = "dem_path", nodata: float | None = None, scale_m: float | None = None,
                   scale_field: str | None = None) -> np.ndarray:
    """A read-only float64 (rows, cols) height array [m] from ``path`` (see the module doc); cached.

    ``nodata``: a value that marks missing samples (refused, as the GeoTIFF tag's and the sentinels);
    ``scale_m``: metres per unit of the file's heights; ``scale_field``: the config field of the scale,
    which integer samples then need (None: integers are taken as they are, a DEM's case)."""
    return _read(path, field, False, nodata, scale_m, scale_field)


def load_texture(path: str, field: str = "heightmap_texture_path") -> np.ndarray:
    """A read-only (H, W, 3) uint8 RGB image from ``path`` (any image OpenCV reads); cached."""
    return _read(path, field, texture=True)


@dataclass(frozen=True)
class DemWindow:
    """Where one scene's grid lies in the DEM: centre (row, col) [DEM samples], side [DEM samples],
    rotation [rad] and a mirror flip of the grid's columns before the rotation."""

    center_rc: tuple[float, float]
    side: float
    angle_rad: float
    flip: bool


def draw_window(rng: np.random.Generator, dem_shape: tuple[int, int], grid_n: int,
                side_range: tuple[float, float] = (float(MIN_WINDOW), math.inf)) -> DemWindow:
    """A random window (side, centre, rotation, flip) that lies inside the DEM at its rotation; the side
    is drawn in ``side_range`` [DEM samples] cut to what fits (the DEM at any rotation, the grid's samples)."""
    rows, cols = dem_shape
    hi = min((min(rows, cols) - 1.0) / math.sqrt(2.0), float(grid_n - 1), float(side_range[1]))
    lo = min(max(float(side_range[0]), float(MIN_WINDOW)), hi)
    side = float(rng.uniform(lo, max(hi, lo)))
    r = side / math.sqrt(2.0)  # half diagonal: the window fits at any rotation
    cr = float(rng.uniform(r, rows - 1 - r))
    cc = float(rng.uniform(r, cols - 1 - r))
    angle = float(rng.uniform(0.0, 2.0 * math.pi))
    flip = bool(rng.random() < 0.5)
    return DemWindow((cr, cc), side, angle, flip)


def window_source_points(win: DemWindow, grid_n: int) -> tuple[np.ndarray, np.ndarray]:
    """DEM (row, col) coordinates [fractional samples] of the grid's (grid_n, grid_n) points."""
    t = (np.arange(grid_n) / (grid_n - 1) - 0.5) * win.side  # grid offsets from the centre [DEM samples]
    u, v = np.meshgrid(t, t)  # u along grid columns (x), v along grid rows (y)
    if win.flip:
        u = -u
    c, s = math.cos(win.angle_rad), math.sin(win.angle_rad)
    src_c = win.center_rc[1] + c * u - s * v
    src_r = win.center_rc[0] + s * u + c * v
    return src_r, src_c


def bilinear(dem: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """Bilinear interpolation of ``dem`` at fractional (row, col) points (inside the array)."""
    r0 = np.clip(np.floor(rows).astype(np.int64), 0, dem.shape[0] - 2)
    c0 = np.clip(np.floor(cols).astype(np.int64), 0, dem.shape[1] - 2)
    tr, tc = rows - r0, cols - c0
    return ((1 - tr) * ((1 - tc) * dem[r0, c0] + tc * dem[r0, c0 + 1])
            + tr * ((1 - tc) * dem[r0 + 1, c0] + tc * dem[r0 + 1, c0 + 1]))


def rescale_relief(h: np.ndarray, relief_m: float) -> np.ndarray:
    """``h`` scaled to span ``relief_m`` (max - min) with its median at 0 (a flat window stays flat)."""
    lo, hi = float(h.min()), float(h.max())
    out = (h - lo) * (relief_m / (hi - lo)) if hi > lo else np.zeros_like(h)
    return out - np.median(out)


def dem_heights(dem: np.ndarray, rng: np.random.Generator, grid_n: int, relief_m: float,
                side_range: tuple[float, float] = (float(MIN_WINDOW), math.inf)) -> tuple[np.ndarray, DemWindow]:
    """One window's heights [m] on a (grid_n, grid_n) grid and the window drawn."""
    win = draw_window(rng, dem.shape, grid_n, side_range)  # type: ignore[arg-type]
    src_r, src_c = window_source_points(win, grid_n)
    h = bilinear(dem, src_r, src_c)
    k = 2 * int(math.floor((grid_n - 1) / win.side / 2)) + 1  # the odd box nearest one DEM sample [cells]
    if k > 1:  # area average over one sample's footprint: the bilinear surface's creases rounded off
        h = cv2.blur(h, (k, k), borderType=cv2.BORDER_REFLECT)
    return rescale_relief(h, relief_m), win


def generate_dem(cfg: StereoPathConfig, rng: np.random.Generator, footprint_radius_m: float) -> Terrain:
    """A feasible scene cut from the DEM ``cfg.dem_path`` (see the module doc)."""
    from stereopath.envs.terrain_natural import place_scene

    dem = load_elevation(cfg.dem_path, "dem_path", cfg.heightmap_nodata)  # type: ignore[arg-type]
    n = int(round(cfg.arena_size_m / cfg.terrain_cell_m)) + 1
    for _ in range(MAX_TRIES):
        heights, _win = dem_heights(dem, rng, n, _uniform(rng, cfg.terrain_relief_m), cfg.dem_window_samples)
        t = place_scene(cfg, rng, heights, footprint_radius_m)
        if t is not None:
            return t
    raise InfeasibleScene(
        f"no feasible DEM window in {MAX_TRIES} attempts (start and goal in one free component of the "
        f"footprint-eroded free space): lower terrain_relief_m={cfg.terrain_relief_m}, n_blocks={cfg.n_blocks}, "
        f"n_walls={cfg.n_walls} or start_goal_separation_m={cfg.start_goal_separation_m}, or use a smoother dem_path")
