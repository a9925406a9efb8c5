"""The ``natural`` terrain family: seeded multi-octave relief with features at the UGV's limits.

Noise method: fractional Brownian motion (fBm) as a sum of octaves of lattice value noise (random
values on a coarse lattice, bicubically interpolated; each octave doubles the frequency and scales
the amplitude by a persistence factor), and "ridged" noise ``(1 - |n|)^2`` for crests (their kink
rounded at the UGV's scale, :data:`RIDGE_ROUNDING`), after
F. K. Musgrave, C. E. Kolb and R. S. Mace, "The synthesis and rendering of eroded fractal terrains",
SIGGRAPH 1989, and Musgrave's chapters in D. S. Ebert et al., *Texturing and Modeling: A Procedural
Approach* (3rd ed., 2003), ch. 16 (fBm and ridged multifractal terrain). Lattice noise is Perlin's
idea (K. Perlin, "An image synthesizer", SIGGRAPH 1985); value noise is its simplest form.

Every draw comes from the ``rng`` passed in (the env's ``np_random``); nothing else is random. The
scene, on the ``terrain_cell_m`` grid over ``arena_size_m``:

- **large-scale relief**: fBm (5 octaves, base wavelength ~ the arena, persistence 0.5) plus ridges
  (ridged noise) and 1-2 valleys carved along random curves; this relief is scaled so that its span
  (max - min) equals a draw from ``terrain_relief_m``;
- **plateaus ending in cliffs**: 1-2 blobs raised by 0.25-0.5 x the relief (at least 3x the
  climbable step), their edge a one-cell cliff, each with a ramp up to its top on one side;
- **ramps**: the plateau ramps and 2-3 truncated cones ("mounds") whose flanks have a planar slope
  drawn in [limit - 6, limit + 6] deg (``ugv_climbable_slope_deg``), so slopes fall on both sides of
  the climbable limit;
- **ditches**: 1-3 straight trenches 0.12-0.34 m wide (narrower than the UGV's 0.40 m chassis is long)
  and 0.08-0.25 m deep;
- **rough patches**: 1-2 discs of piecewise-constant blocks (2-3 cells) whose steps are drawn in
  [0.5, 1.5] x ``ugv_climbable_step_m``;
- **rocks and walls**: :class:`~stereopath.envs.terrain.BoxObstacle` boxes, counts from ``n_blocks``
  / ``n_walls``, sizes from ``block_size_m`` / ``wall_length_m`` / ``block_height_m``.

The ``mixed`` family is this relief with the blobs family's hills and pits on it (:func:`add_blobs`:
``n_hills``, ``n_pits``, ``relief_radius_m``, ``hill_height_m``, ``pit_depth_m``, ``flank_slope_deg``),
placed before the boxes, start and goal, so both kinds of relief obstacle -- a near-limit feature and a
steep blob -- share one scene with the rocks and walls.

The counts and ranges above are the config's defaults of ``n_valleys``, ``n_plateaus``, ``n_mounds``,
``n_ditches``, ``n_rough_patches``, ``near_limit_band_deg`` (the +-6 deg), ``ditch_width_m``,
``ditch_depth_m`` and ``rough_step_scale``, drawn per episode. The median height is z = 0 (the drone
flies ``altitude_m`` above it). The kind map is ``classify_heightmap`` of the heights (the one truth
rule for relief) plus BOX under the boxes. The blob family's hill and pit fields apply to ``mixed`` only
and its ``ground_relief_m`` and ``p_*_on_line`` to neither: set here, they must stay at their defaults
(``config.FAMILY_FIELDS``).

:func:`place_scene` (shared with the ``dem`` family) places boxes, start, goal and distractors on a
height grid and checks feasibility: start and goal in one 8-connected component of the UGV centre's
free space (``free_space_cspace``: the truth's ground cells, boxes and the edge eroded by the footprint
radius plus margin), start-goal distance from ``start_goal_separation_m``. ``Terrain.kind_shape`` is the
former geometric map (slope or step above the limit, plus the boxes).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from stereopath.envs.config import StereoPathConfig
from stereopath.envs.terrain import (
    BOX,
    DISTRACTOR_RGB,
    GOAL_RGB,
    GROUND,
    BoxObstacle,
    Disc,
    InfeasibleScene,
    Relief,
    Terrain,
    _box_radius,
    _make_box,
    _make_relief,
    _randint,
    _rect_mask,
    _uniform,
    classify_heightmap,
    classify_truth,
    earth_texture_replaced,
    free_space_cspace,
    make_texture,
)

#: tries of a whole scene before ``generate_natural`` gives up
MAX_TRIES = 100


# --- noise ---------------------------------------------------------------------------------------------
def value_noise(rng: np.random.Generator, n: int, lattice: int) -> np.ndarray:
    """(n, n) lattice value noise: standard normal values on a (lattice + 3)^2 lattice, bicubic in between."""
    small = rng.standard_normal((lattice + 3, lattice + 3)).astype(np.float32)
    big = cv2.resize(small, (n + 2 * (n // lattice + 1), n + 2 * (n // lattice + 1)), interpolation=cv2.INTER_CUBIC)
    o = n // lattice + 1  # crop the interior: the resize's border cells are extrapolated
    return big[o:o + n, o:o + n].astype(np.float64)


def fbm(rng: np.random.Generator, n: int, base_lattice: int, octaves: int, persistence: float) -> np.ndarray:
    """Fractional Brownian motion: octaves of value noise, frequency x2 and amplitude x ``persistence``."""
    out = np.zeros((n, n))
    amp = 1.0
    for k in range(octaves):
        out += amp * value_noise(rng, n, base_lattice * 2 ** k)
        amp *= persistence
    return out


def _segment_distance(xs: np.ndarray, ys: np.ndarray, a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distance [m] of grid points to segment ab and the position t in [0, 1] along it."""
    d = b - a
    t = np.clip(((xs - a[0]) * d[0] + (ys - a[1]) * d[1]) / float(d @ d), 0.0, 1.0)
    return np.hypot(xs - (a[0] + t * d[0]), ys - (a[1] + t * d[1])), t


# --- the relief ----------------------------------------------------------------------------------------
#: half-length [m] of the rounded foot and brow of a ramp or mound: its curvature radius is
#: 2 FILLET_M / tan(slope) (~2 m at 21 deg), so the climbable-slope limit, not the nose's approach
#: angle (~11.7 deg at a sharp crease, see stereopath.vehicle), decides whether the UGV climbs it
FILLET_M = 0.4


def _run_and_blend(tan_slope: float, height_m: float, fillet_m: float) -> tuple[float, float]:
    """A ramp's horizontal run [m] and its blends' half-length [m] (at most a quarter of the run)."""
    run = height_m / tan_slope
    return run, min(fillet_m, 0.25 * run)


def filleted_rise(x_m: np.ndarray, tan_slope: float, height_m: float, fillet_m: float = FILLET_M) -> np.ndarray:
    """The height of a planar ramp ``clip(tan_slope * x, 0, height)`` with its foot (x = 0) and brow
    (x = height / tan_slope) rounded by parabolic blends of half-length ``fillet_m`` (C1: slope and
    height continuous; ``fillet_m`` shrinks to a quarter of a short ramp's run)."""
    run, b = _run_and_blend(tan_slope, height_m, fillet_m)
    x = np.asarray(x_m, dtype=float)
    out = np.clip(tan_slope * x, 0.0, height_m)
    if b <= 0:
        return out
    foot = np.abs(x) <= b
    out[foot] = tan_slope * (x[foot] + b) ** 2 / (4 * b)
    brow = np.abs(x - run) <= b
    out[brow] = height_m - tan_slope * (run - x[brow] + b) ** 2 / (4 * b)
    return out


def planar_part(x_m: np.ndarray, tan_slope: float, height_m: float, fillet_m: float = FILLET_M) -> np.ndarray:
    """Where :func:`filleted_rise` is the plain plane (between the rounded foot and brow)."""
    run, b = _run_and_blend(tan_slope, height_m, fillet_m)
    x = np.asarray(x_m, dtype=float)
    return (x > b) & (x < run - b)


#: rounding of the ridged noise's crest, in units of the noise (:func:`smooth_abs`): ``(1 - |n|)^2`` has a
#: kink wherever n crosses 0, a crest line one cell wide that the vehicle rule fails (the nose's approach
#: check) and no stereo map resolves -- on natural relief without its local features, 0.4-2.9 % of the arena
#: (10 seeds), thin lines across it that every route had to cross. Rounded at 0.2, 0-0.1 %.
RIDGE_ROUNDING = 0.2


def smooth_abs(x: np.ndarray, rounding: float) -> np.ndarray:
    """``|x|`` with its kink at 0 rounded: ``sqrt(x^2 + r^2) - r`` (0 at 0, C-infinity, |x| - r far from 0)."""
    return np.sqrt(x * x + rounding * rounding) - rounding


#: rounding [m] of a valley's bend: its axis is two joined segments, and the distance to the nearer one
#: kinks along the bend's bisector, a crease line in the valley's flank (:func:`smooth_min`)
VALLEY_BEND_ROUNDING_M = 0.4


def smooth_min(a: np.ndarray, b: np.ndarray, k: float) -> np.ndarray:
    """``min(a, b)`` with its kink where a = b rounded over ``|a - b| < k`` (the polynomial smooth minimum:
    a quadratic blend, C1, at most k / 4 below the minimum, equal to it where |a - b| >= k)."""
    h = np.clip(0.5 + 0.5 * (b - a) / k, 0.0, 1.0)
    return b * (1.0 - h) + a * h - k * h * (1.0 - h)


def natural_heights(cfg: StereoPathConfig, rng: np.random.Generator,
                    features: dict[str, list] | None = None) -> np.ndarray:
    """One natural relief [m] on the (n, n) grid (median 0; see the module doc).

    ``features``: a dict that, when given, receives what was drawn, for tests and figures:
    ``"ditch"`` (mask, width [m], depth [m]), ``"ramp"`` / ``"mound"`` (mask of the sloped part, a
    ramp's without its rims, slope [deg]), ``"rough"`` (mask, block side [cells]), ``"plateau"`` (mask
    of the top, height [m]), ``"valley"`` (distance [m] of every cell to the valley's axis, half-width
    [m]), ``"large"`` (the large-scale relief alone, before the local features).
    """
    rec: dict[str, list] = features if features is not None else {}
    for key in ("ditch", "ramp", "mound", "rough", "plateau", "valley"):
        rec.setdefault(key, [])
    half = cfg.arena_size_m / 2.0
    cell = cfg.terrain_cell_m
    n = int(round(cfg.arena_size_m / cell)) + 1
    coords = -half + cell * np.arange(n)
    xs, ys = np.meshgrid(coords, coords)
    step_lim = cfg.ugv_climbable_step_m
    lattice = max(2, int(round(cfg.arena_size_m / 5.0)))  # base wavelength ~ 5 m
    lim_deg, band_deg = cfg.ugv_climbable_slope_deg, cfg.near_limit_band_deg

    # large-scale relief: fBm + ridges + valleys, scaled to the drawn span
    base = fbm(rng, n, lattice, 4, 0.45)
    ridged = (1.0 - smooth_abs(value_noise(rng, n, lattice) / 1.5, RIDGE_ROUNDING).clip(0, 1)) ** 2
    big = base / (np.ptp(base) + 1e-12) + float(rng.uniform(0.3, 0.6)) * ridged
    for _ in range(_randint(rng, cfg.n_valleys)):  # valleys along random curves (two joined segments)
        p = rng.uniform(-half, half, size=(3, 2))
        width = float(rng.uniform(0.8, 1.6))
        # the distance to the nearer segment, its kink along the bend's bisector rounded (a crease there too)
        d = smooth_min(_segment_distance(xs, ys, p[0], p[1])[0], _segment_distance(xs, ys, p[1], p[2])[0],
                       VALLEY_BEND_ROUNDING_M)
        # a smooth (C1) profile: the slope is zero on the axis and at the rim, so the valley meets the
        # ground without a crease (a clipped parabola left a crease at the rim that the body check reads
        # as a line the UGV's nose cannot cross, invisible in a stereo map)
        big -= float(rng.uniform(0.3, 0.6)) * np.clip(1.0 - (d / width) ** 2, 0.0, 1.0) ** 2
        rec["valley"].append((d, width))
    relief = _uniform(rng, cfg.terrain_relief_m)
    h = big * (relief / (np.ptp(big) + 1e-12))
    rec["large"] = [h.copy()]

    # plateaus ending in cliffs, each with a ramp up to its top
    for _ in range(_randint(rng, cfg.n_plateaus)):
        c = rng.uniform(-half + 1.5, half - 1.5, size=2)
        radius = float(rng.uniform(0.7, 1.3))
        wobble = 0.25 * radius * value_noise(rng, n, 3)
        r = np.hypot(xs - c[0], ys - c[1])
        top = max(3.0 * step_lim, float(rng.uniform(0.25, 0.5)) * relief)
        inside = r + wobble < radius
        theta = float(rng.uniform(-math.pi, math.pi))
        u = np.array([math.cos(theta), math.sin(theta)])
        slope_deg = float(rng.uniform(lim_deg - band_deg, lim_deg + band_deg))
        slope = math.radians(slope_deg)
        length = top / math.tan(slope)
        along = (xs - c[0]) * u[0] + (ys - c[1]) * u[1]  # from the centre towards the ramp
        across = np.abs(-(xs - c[0]) * u[1] + (ys - c[1]) * u[0])
        ramp_w = float(rng.uniform(0.7, 1.1))
        rise = filleted_rise(top / math.tan(slope) - (along - radius * 0.8), math.tan(slope), top)
        ramp = (across < ramp_w / 2) & (along > 0) & (along < radius * 0.8 + length)
        lift = np.where(inside, top, 0.0)
        lift = np.maximum(lift, np.where(ramp, rise, 0.0))
        h = h + lift
        rec["plateau"].append((inside, top))
        planar = planar_part(top / math.tan(slope) - (along - radius * 0.8), math.tan(slope), top)
        sloped = (ramp & ~inside & planar).astype(np.uint8)
        rec["ramp"].append((cv2.erode(sloped, np.ones((5, 5), np.uint8)).astype(bool), slope_deg))  # no rims

    # mounds: truncated cones with planar flanks near the climbable slope
    for _ in range(_randint(rng, cfg.n_mounds)):
        c = rng.uniform(-half + 1.0, half - 1.0, size=2)
        slope_deg = float(rng.uniform(lim_deg - band_deg, lim_deg + band_deg))
        slope = math.radians(slope_deg)
        height = float(rng.uniform(0.15, 0.35))
        radius = height / math.tan(slope) + float(rng.uniform(0.1, 0.4))
        r = np.hypot(xs - c[0], ys - c[1])
        h = h + filleted_rise(radius - r, math.tan(slope), height)
        rec["mound"].append((planar_part(radius - r, math.tan(slope), height), slope_deg))

    # ditches narrower than the UGV is long
    for _ in range(_randint(rng, cfg.n_ditches)):
        a = rng.uniform(-half + 0.5, half - 0.5, size=2)
        theta = float(rng.uniform(-math.pi, math.pi))
        b = a + float(rng.uniform(1.5, 3.5)) * np.array([math.cos(theta), math.sin(theta)])
        width = _uniform(rng, cfg.ditch_width_m)
        d, _t = _segment_distance(xs, ys, a, b)
        depth = _uniform(rng, cfg.ditch_depth_m)
        h = h - depth * (d <= width / 2)
        rec["ditch"].append((d <= width / 2, width, depth))

    # rough patches: piecewise-constant blocks with steps near the climbable step
    for _ in range(_randint(rng, cfg.n_rough_patches)):
        c = rng.uniform(-half + 1.0, half - 1.0, size=2)
        radius = float(rng.uniform(0.5, 0.9))
        block = _randint(rng, (2, 3))
        nb = n // block + 1
        levels = rng.integers(0, 2, size=(nb, nb)).astype(float)
        levels *= step_lim * rng.uniform(*cfg.rough_step_scale, size=(nb, nb))  # up by ~the step, or not
        patch = np.repeat(np.repeat(levels, block, axis=0), block, axis=1)[:n, :n]
        inside = np.hypot(xs - c[0], ys - c[1]) < radius
        h = h + np.where(inside, patch, 0.0)
        rec["rough"].append((inside, block))
    return h - np.median(h)


# --- placement shared with the dem family ---------------------------------------------------------------
def place_scene(cfg: StereoPathConfig, rng: np.random.Generator, heights: np.ndarray,
                footprint_radius_m: float) -> Terrain | None:
    """Boxes, start, goal and distractors on ``heights`` (median 0); ``None`` if infeasible (redraw)."""
    half = cfg.arena_size_m / 2.0
    cell = cfg.terrain_cell_m
    n = heights.shape[0]
    coords = -half + cell * np.arange(n)
    xs, ys = np.meshgrid(coords, coords)
    truth = classify_truth(heights, cell, cfg.ugv_climbable_slope_deg, cfg.ugv_climbable_step_m)
    relief_kind = truth.kind
    # the truth is a C-space map of the UGV's centre: its relief cells hold the body already (no second
    # erosion); boxes and the arena's edge keep the footprint radius (free_space_cspace)
    free = free_space_cspace(relief_kind, cell, footprint_radius_m)
    _, labels = cv2.connectedComponents(free.astype(np.uint8), connectivity=8)
    inner = int(math.ceil((0.9 + footprint_radius_m) / cell))  # start and goal as far from the edge as blobs'
    core = np.zeros_like(free)
    core[inner:n - inner, inner:n - inner] = free[inner:n - inner, inner:n - inner]
    free_idx = np.argwhere(core)
    if len(free_idx) < 2:
        return None

    def to_xy(rc: np.ndarray) -> np.ndarray:
        return np.array([-half + rc[1] * cell, -half + rc[0] * cell])

    # start and goal: free cells of one component, their distance drawn from start_goal_separation_m
    start = goal = None
    for _ in range(20):
        a = free_idx[rng.integers(len(free_idx))]
        sep = _uniform(rng, cfg.start_goal_separation_m)
        same = free_idx[labels[free_idx[:, 0], free_idx[:, 1]] == labels[tuple(a)]]
        dist = np.hypot(*(to_xy(same.T) - to_xy(a)[:, None]))
        ok = np.abs(dist - sep) <= 0.5
        if np.any(ok):
            cand = same[ok]
            b = cand[rng.integers(len(cand))]
            start, goal = to_xy(a), to_xy(b)
            break
    if start is None or goal is None:
        return None
    start_yaw = float(rng.uniform(-math.pi, math.pi))

    # rocks and walls, away from start and goal, on ground that varies < 0.1 m under them
    n_blocks, n_walls = _randint(rng, cfg.n_blocks), _randint(rng, cfg.n_walls)
    keepout = footprint_radius_m + cfg.goal_radius_m + 0.5
    boxes: list[BoxObstacle] = []
    kind = relief_kind.copy()
    for what in ["block"] * n_blocks + ["wall"] * n_walls:
        for _ in range(40):
            center = rng.uniform(-half + 0.8, half - 0.8, size=2)
            box = _make_box(cfg, rng, center, what == "wall")
            rad = _box_radius(box)
            if min(np.linalg.norm(center - start), np.linalg.norm(center - goal)) < keepout + rad:
                continue
            if any(np.linalg.norm(center - np.array(o.center_xy_m)) < rad + _box_radius(o) + 0.15 for o in boxes):
                continue
            under = _rect_mask(xs, ys, box)
            if not np.any(under) or np.ptp(heights[under]) > 0.1:
                continue
            boxes.append(box)
            kind[under] = BOX
            break
    free = free_space_cspace(kind, cell, footprint_radius_m)
    rc = np.rint((np.stack([start, goal]) + half) / cell).astype(int)[:, ::-1]
    _, labels = cv2.connectedComponents(free.astype(np.uint8), connectivity=8)
    if not (free[tuple(rc[0])] and free[tuple(rc[1])] and labels[tuple(rc[0])] == labels[tuple(rc[1])]):
        return None
    t = Terrain(heights, kind, cell, (-half, -half), (float(start[0]), float(start[1])), start_yaw,
                (float(goal[0]), float(goal[1])), cfg.goal_radius_m, np.zeros((1, 1, 3), np.uint8), boxes, [], [],
                free, requested_counts={"block": n_blocks, "wall": n_walls})
    t.set_truth(truth, kind == BOX)
    # the former geometric map (slope / step above the limit) with the boxes, to compare against
    t.kind_shape = classify_heightmap(heights, cell, cfg.ugv_climbable_slope_deg, cfg.ugv_climbable_step_m,
                                      vehicle=False)
    t.kind_shape[kind == BOX] = BOX

    # distractors on ground cells, away from goal, start and each other (as the blobs family)
    for i in range(cfg.n_distractors):
        for _ in range(50):
            c = rng.uniform(-half + 0.8, half - 0.8, size=2)
            radius = cfg.goal_radius_m if i % 2 == 0 else 0.4 * cfg.goal_radius_m
            rgb = DISTRACTOR_RGB if i % 2 == 0 else GOAL_RGB
            if np.linalg.norm(c - goal) < 1.5 or np.linalg.norm(c - start) < 1.0:
                continue
            rr = t.world_to_cell(c[None])[0]
            pad = int(math.ceil((radius + 0.1) / cell))
            r0, c0 = max(rr[0] - pad, 0), max(rr[1] - pad, 0)
            if np.any(kind[r0:rr[0] + pad + 1, c0:rr[1] + pad + 1] != GROUND):
                continue
            if any(np.hypot(c[0] - d.center_xy_m[0], c[1] - d.center_xy_m[1]) < 1.0 for d in t.distractors):
                continue
            t.distractors.append(Disc((float(c[0]), float(c[1])), radius, rgb))
            break
    t.texture_rgb = make_texture(rng, cfg.texture_px, draws_only=earth_texture_replaced(cfg))
    return t


def add_blobs(cfg: StereoPathConfig, rng: np.random.Generator, heights: np.ndarray
              ) -> tuple[list[Relief], dict[str, int]]:
    """The ``mixed`` family's blobs: ``n_hills`` hills and ``n_pits`` pits of the blobs family (radius,
    height or depth and flank slope from its fields) added onto ``heights`` in place, each anywhere its
    disc keeps 0.15 m from the others' and 0.1 m from the arena's edge (40 tries each; one that does
    not fit is left out, as in the blobs family). Returns them and the counts drawn."""
    half = cfg.arena_size_m / 2.0
    n = heights.shape[0]
    coords = -half + cfg.terrain_cell_m * np.arange(n)
    xs, ys = np.meshgrid(coords, coords)
    reliefs: list[Relief] = []
    requested = {"hill": _randint(rng, cfg.n_hills), "pit": _randint(rng, cfg.n_pits)}
    for what in ["hill"] * requested["hill"] + ["pit"] * requested["pit"]:
        for _ in range(40):
            centre = rng.uniform(-half + 0.8, half - 0.8, size=2)
            rel = _make_relief(cfg, rng, centre, what == "hill")
            if np.any(np.abs(centre) > half - rel.radius_m - 0.1):
                continue
            if any(math.dist(rel.center_xy_m, o.center_xy_m) < rel.radius_m + o.radius_m + 0.15 for o in reliefs):
                continue
            r = np.hypot(xs - centre[0], ys - centre[1])
            heights += rel.height_m * np.clip((rel.radius_m - r) / rel.flank_width_m, 0.0, 1.0)
            reliefs.append(rel)
            break
    return reliefs, requested


def generate_natural(cfg: StereoPathConfig, rng: np.random.Generator, footprint_radius_m: float) -> Terrain:
    """A feasible natural (or ``mixed``: natural with the blobs' hills and pits, :func:`add_blobs`) scene
    (see the module doc); redrawn with the same ``rng`` when infeasible."""
    for _ in range(MAX_TRIES):
        heights = natural_heights(cfg, rng)
        reliefs: list[Relief] = []
        requested: dict[str, int] = {}
        if cfg.terrain == "mixed":
            reliefs, requested = add_blobs(cfg, rng, heights)
            heights -= np.median(heights)
        t = place_scene(cfg, rng, heights, footprint_radius_m)
        if t is not None:
            t.reliefs = reliefs
            t.requested_counts.update(requested)
            return t
    raise InfeasibleScene(
        f"no feasible natural scene in {MAX_TRIES} attempts (start and goal in one free component of the "
        f"footprint-eroded free space): lower terrain_relief_m={cfg.terrain_relief_m}, n_blocks={cfg.n_blocks}, "
        f"n_walls={cfg.n_walls} or start_goal_separation_m={cfg.start_goal_separation_m}, or enlarge arena_size_m")
