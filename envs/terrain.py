"""Procedural terrain: flat ground, hills and pits with steep flanks, blocks and walls.

``generate(config, rng, footprint_radius_m)`` returns a :class:`Terrain` holding the ground truth of
one scene: the height grid [m], a kind map (0 ground, 1 hill, 2 pit, 3 box), the start pose and goal,
the box list, the goal distractors and the procedural ground texture. Every random draw comes from
the ``rng`` passed in (the env's ``np_random``).

Margins that keep "traversable" and "obstacle" unambiguous (see :class:`~stereopath.envs.config.StereoPathConfig`):
hill/pit flanks are linear ramps at least ``obstacle_min_flank_deg`` steep (2x the UGV's climbable
slope) and hills/pits at least ``obstacle_min_relief_m`` high/deep (5x the climbable step), while the
ground's undulation stays below ``ground_relief_m`` (<= half the climbable step) with slopes under 1 deg.

The kind map is the vehicle-aware truth (:func:`classify_heightmap`, ``envs/truth.py``, the rule in
``stereopath/vehicle.py``: a configuration-space map of the UGV's centre); ``Terrain.kind_shape`` keeps
the geometric map (the features' discs). Feasibility is checked on the geometric map at generation
(so a seed's scene is what it was), and the free space is also ground of the truth: start and goal
lie in the free space of the obstacle mask eroded by the UGV footprint radius (plus a 5 cm margin),
in one 8-connected component.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from stereopath.envs.config import StereoPathConfig
from stereopath.envs.truth import CONDITIONAL, VehicleTruth, shape_kind_map, vehicle_truth
from stereopath.vehicle import VehicleCapability, heading_index, resample_to_rule_cell

GROUND, HILL, PIT, BOX = 0, 1, 2, 3
KIND_NAMES = {GROUND: "ground", HILL: "hill", PIT: "pit", BOX: "box", CONDITIONAL: "conditional"}

BOX_RGB = (40, 75, 215)
GOAL_RGB = (255, 215, 0)
DISTRACTOR_RGB = (215, 40, 200)
FEASIBILITY_MARGIN_M = 0.05


@dataclass(frozen=True)
class BoxObstacle:
    center_xy_m: tuple[float, float]
    size_xy_m: tuple[float, float]  # (length along its yaw, width)
    yaw_rad: float
    height_m: float
    kind: str  # "block" or "wall"


@dataclass(frozen=True)
class Relief:
    center_xy_m: tuple[float, float]
    radius_m: float
    height_m: float  # > 0 hill, < 0 pit
    flank_width_m: float


@dataclass(frozen=True)
class Disc:
    center_xy_m: tuple[float, float]
    radius_m: float
    rgb: tuple[int, int, int]


@dataclass
class Terrain:
    """Ground truth of one scene (read by the env's scoring, evaluation code and tests only)."""

    heights_m: np.ndarray  # (rows, cols) float64, row ~ y, col ~ x
    kind: np.ndarray  # (rows, cols) uint8
    cell_size_m: float
    origin_m: tuple[float, float]  # world xy of the centre of cell [0, 0]
    start_xy_m: tuple[float, float]
    start_yaw_rad: float
    goal_xy_m: tuple[float, float]
    goal_radius_m: float
    texture_rgb: np.ndarray  # (T, T, 3) uint8
    boxes: list[BoxObstacle] = field(default_factory=list)
    reliefs: list[Relief] = field(default_factory=list)
    distractors: list[Disc] = field(default_factory=list)
    free_for_ugv: np.ndarray | None = None  # bool: obstacle-free at the UGV footprint (+ margin)
    ugv_pose: np.ndarray | None = None  # (x, y, z, roll, pitch, yaw), filled in by the env's ground_truth()
    #: obstacles the generator drew per kind (hill, pit, block, wall); empty for a user heightmap
    requested_counts: dict[str, int] = field(default_factory=dict)
    #: the former geometric kind map (blobs: the features' discs; heightmaps: slope/step > limit), kept to
    #: compare against; ``kind`` is the vehicle-aware truth (envs/truth.py) that scoring reads
    kind_shape: np.ndarray | None = None
    #: the heading-aware truth (``envs/truth.py``): bit k set where the UGV centred on the cell at heading
    #: k * 2 pi / n_headings passes the vehicle rule (0 on boxes); ``kind`` summarises it (GROUND: every
    #: heading passes, HILL / PIT: none, CONDITIONAL: some)
    heading_ok: np.ndarray | None = None
    #: per cell: a failing cell's collision counts as a hill (True) or a pit (False)
    hill_side: np.ndarray | None = None
    n_headings: int = 16

    def set_truth(self, truth: VehicleTruth, box_mask: np.ndarray | None = None) -> None:
        """Take the heading-aware truth of the heights; ``box_mask`` cells become BOX (no heading passes)."""
        kind = truth.kind.copy()
        ok = truth.heading_ok.copy()
        if box_mask is not None:
            kind[box_mask] = BOX
            ok[box_mask] = 0
        self.kind, self.heading_ok, self.hill_side, self.n_headings = kind, ok, truth.hill, truth.n_headings

    def fails_at(self, xy_m: np.ndarray, yaw_rad: np.ndarray | float) -> np.ndarray:
        """Per world point and yaw: does the truth fail there at the nearest of its headings? (outside the
        grid: True, the arena's edge; boxes: True). Scoring reads this."""
        rc = self.world_to_cell(xy_m)
        rows, cols = self.kind.shape
        inside = (rc[:, 0] >= 0) & (rc[:, 0] < rows) & (rc[:, 1] >= 0) & (rc[:, 1] < cols)
        out = np.ones(len(rc), bool)
        if self.heading_ok is None:  # a Terrain built by hand: the kind map alone (every heading alike)
            out[inside] = self.kind[rc[inside, 0], rc[inside, 1]] != GROUND
            return out
        k = np.broadcast_to(np.asarray(heading_index(yaw_rad, self.n_headings)), (len(rc),))[inside]
        bits = self.heading_ok[rc[inside, 0], rc[inside, 1]]
        out[inside] = ((bits >> k.astype(np.uint32)) & 1) == 0
        return out

    def placed_counts(self) -> dict[str, int]:
        """Obstacles in the scene per kind (hill, pit, block, wall)."""
        return {"hill": sum(r.height_m > 0 for r in self.reliefs), "pit": sum(r.height_m < 0 for r in self.reliefs),
                "block": sum(b.kind == "block" for b in self.boxes), "wall": sum(b.kind == "wall" for b in self.boxes)}

    def obstacle_counts(self) -> dict[str, dict[str, int]]:
        """``{kind: {"requested": n, "placed": m}}`` of a generated scene ({} for a user heightmap).

        The generator draws each count from its config range, then places the features at random
        where they keep clear of each other, of start and goal; one that finds no room in its tries
        is left out, so ``placed`` may be below ``requested`` in a crowded arena. The shortfall is
        reported here (and in ``info["obstacles"]`` and the episode's metrics), never hidden.
        """
        placed = self.placed_counts()
        return {k: {"requested": int(n), "placed": int(placed[k])} for k, n in self.requested_counts.items()}

    @property
    def shape(self) -> tuple[int, int]:
        return self.heights_m.shape  # type: ignore[return-value]

    @property
    def size_m(self) -> tuple[float, float]:
        rows, cols = self.heights_m.shape
        return ((cols - 1) * self.cell_size_m, (rows - 1) * self.cell_size_m)

    def world_to_cell(self, xy_m: np.ndarray) -> np.ndarray:
        """(N, 2) world xy -> (N, 2) integer (row, col), not clipped."""
        xy = np.atleast_2d(np.asarray(xy_m, dtype=float))
        col = np.rint((xy[:, 0] - self.origin_m[0]) / self.cell_size_m).astype(int)
        row = np.rint((xy[:, 1] - self.origin_m[1]) / self.cell_size_m).astype(int)
        return np.stack([row, col], axis=1)

    def kind_at(self, xy_m: np.ndarray) -> np.ndarray:
        """Kind codes at world points; points outside the grid are reported as BOX (arena edge)."""
        rc = self.world_to_cell(xy_m)
        rows, cols = self.kind.shape
        inside = (rc[:, 0] >= 0) & (rc[:, 0] < rows) & (rc[:, 1] >= 0) & (rc[:, 1] < cols)
        out = np.full(len(rc), BOX, dtype=np.uint8)
        out[inside] = self.kind[rc[inside, 0], rc[inside, 1]]
        return out

    def height_at(self, xy_m: np.ndarray) -> np.ndarray:
        """Bilinear height [m] at world points (clamped to the grid's edge)."""
        xy = np.atleast_2d(np.asarray(xy_m, dtype=float))
        fc = (xy[:, 0] - self.origin_m[0]) / self.cell_size_m
        fr = (xy[:, 1] - self.origin_m[1]) / self.cell_size_m
        rows, cols = self.heights_m.shape
        fc = np.clip(fc, 0, cols - 1.000001)
        fr = np.clip(fr, 0, rows - 1.000001)
        c0, r0 = np.floor(fc).astype(int), np.floor(fr).astype(int)
        tc, tr = fc - c0, fr - r0
        h = self.heights_m
        return ((1 - tr) * ((1 - tc) * h[r0, c0] + tc * h[r0, c0 + 1])
                + tr * ((1 - tc) * h[r0 + 1, c0] + tc * h[r0 + 1, c0 + 1]))

    def obstacle_mask(self) -> np.ndarray:
        return self.kind != GROUND


# ------------------------------------------------------------------------------------------------
def make_texture(rng: np.random.Generator, size_px: int, *, draws_only: bool = False) -> np.ndarray:
    """Procedural earth-tone texture: multi-octave value noise, low saturation, strong local contrast.

    ``draws_only``: take the same draws from ``rng`` but skip the image (25-40 ms) and return a
    (1, 1, 3) placeholder -- for a scene whose ``ground_texture`` replaces this one, so the
    generator's stream (and every later draw of the episode) is the same as when it was drawn.
    """
    if draws_only:
        for scale in (3, 6, 12, 24, 64):
            n = size_px // scale + 3
            rng.standard_normal((n, n))
            if scale >= 24:
                rng.standard_normal((n, n))
        return np.zeros((1, 1, 3), np.uint8)
    acc = np.zeros((size_px, size_px), np.float32)
    tint = np.zeros_like(acc)
    for scale, amp in ((3, 1.0), (6, 0.9), (12, 0.7), (24, 0.5), (64, 0.4)):
        n = size_px // scale + 3
        small = rng.standard_normal((n, n)).astype(np.float32)
        acc += amp * cv2.resize(small, (size_px, size_px), interpolation=cv2.INTER_CUBIC)
        if scale >= 24:
            small2 = rng.standard_normal((n, n)).astype(np.float32)
            tint += cv2.resize(small2, (size_px, size_px), interpolation=cv2.INTER_CUBIC)
    lo, hi = np.percentile(acc, [1, 99])
    val = np.clip((acc - lo) / (hi - lo), 0.0, 1.0)
    t = np.clip(0.5 + 0.25 * tint / (np.abs(tint).max() + 1e-9), 0.0, 1.0)
    dark = np.array([60, 52, 42], np.float32)
    light_a = np.array([196, 178, 142], np.float32)  # sand
    light_b = np.array([150, 160, 120], np.float32)  # dry grass
    light = light_a[None, None, :] * t[..., None] + light_b[None, None, :] * (1 - t[..., None])
    rgb = dark[None, None, :] + (light - dark[None, None, :]) * val[..., None]
    return np.clip(rgb, 0, 255).astype(np.uint8)


def _rect_mask(xs: np.ndarray, ys: np.ndarray, box: BoxObstacle, pad_m: float = 0.0) -> np.ndarray:
    c, s = math.cos(box.yaw_rad), math.sin(box.yaw_rad)
    dx, dy = xs - box.center_xy_m[0], ys - box.center_xy_m[1]
    lx = c * dx + s * dy
    ly = -s * dx + c * dy
    return (np.abs(lx) <= box.size_xy_m[0] / 2 + pad_m) & (np.abs(ly) <= box.size_xy_m[1] / 2 + pad_m)


def _box_radius(box: BoxObstacle) -> float:
    return 0.5 * math.hypot(*box.size_xy_m)


def free_space_for_footprint(kind: np.ndarray, cell_size_m: float, footprint_radius_m: float) -> np.ndarray:
    """Cells whose centre is farther than footprint radius (+ margin) from any obstacle or the arena edge."""
    free = (kind == GROUND).astype(np.uint8)
    free[0, :] = free[-1, :] = free[:, 0] = free[:, -1] = 0
    dist_cells = cv2.distanceTransform(free, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    return dist_cells * cell_size_m > footprint_radius_m + FEASIBILITY_MARGIN_M


def free_space_cspace(kind: np.ndarray, cell_size_m: float, footprint_radius_m: float) -> np.ndarray:
    """Where the UGV's centre may be on a vehicle-aware (configuration-space) kind map.

    Hill and pit cells of the truth already hold the body (the rule tests the UGV's footprint centred
    on each cell), so they are excluded as they are, without a second erosion; boxes are geometric
    obstacles (their cells are the box's own ground plan) and the arena's edge is a wall, so the
    centre keeps the footprint radius (+ margin) from them, as :func:`free_space_for_footprint`.
    """
    return (kind == GROUND) & box_clearance(kind, cell_size_m, footprint_radius_m)


def box_clearance(kind: np.ndarray, cell_size_m: float, footprint_radius_m: float) -> np.ndarray:
    """Cells whose centre keeps the footprint radius (+ margin) from every box and the arena's edge."""
    clear = kind != BOX
    clear[0, :] = clear[-1, :] = clear[:, 0] = clear[:, -1] = False
    dist_cells = cv2.distanceTransform(clear.astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
    return dist_cells * cell_size_m > footprint_radius_m + FEASIBILITY_MARGIN_M


def connected(free: np.ndarray, a_rc: tuple[int, int], b_rc: tuple[int, int]) -> bool:
    rows, cols = free.shape
    for r, c in (a_rc, b_rc):
        if not (0 <= r < rows and 0 <= c < cols and free[r, c]):
            return False
    _, labels = cv2.connectedComponents(free.astype(np.uint8), connectivity=8)
    return bool(labels[a_rc] == labels[b_rc])


def _uniform(rng: np.random.Generator, rng_pair: tuple[float, float]) -> float:
    return float(rng.uniform(rng_pair[0], rng_pair[1])) if rng_pair[1] > rng_pair[0] else float(rng_pair[0])


def _randint(rng: np.random.Generator, pair: tuple[int, int]) -> int:
    return int(rng.integers(pair[0], pair[1] + 1))


class _Placer:
    """Keeps the placed features' discs apart and away from start and goal."""

    def __init__(self, half_m: float, start: np.ndarray, goal: np.ndarray, keepout_m: float):
        self.half = half_m
        self.discs: list[tuple[np.ndarray, float]] = [(start, keepout_m), (goal, keepout_m)]

    def fits(self, center: np.ndarray, radius: float, gap_m: float = 0.15) -> bool:
        if np.any(np.abs(center) > self.half - radius - 0.1):
            return False
        return all(np.linalg.norm(center - c) >= radius + r + gap_m for c, r in self.discs)

    def add(self, center: np.ndarray, radius: float) -> None:
        self.discs.append((center, radius))


def _make_relief(cfg: StereoPathConfig, rng: np.random.Generator, center: np.ndarray, is_hill: bool) -> Relief:
    radius = _uniform(rng, cfg.relief_radius_m)
    mag = _uniform(rng, cfg.hill_height_m if is_hill else cfg.pit_depth_m)
    slope = math.radians(_uniform(rng, cfg.flank_slope_deg))
    flank = min(mag / math.tan(slope), 0.6 * radius)  # never shallower than the sampled slope
    return Relief((float(center[0]), float(center[1])), radius, mag if is_hill else -mag, flank)


def _make_box(cfg: StereoPathConfig, rng: np.random.Generator, center: np.ndarray, wall: bool,
              yaw: float | None = None) -> BoxObstacle:
    if wall:
        size = (_uniform(rng, cfg.wall_length_m), cfg.wall_thickness_m)
    else:
        size = (_uniform(rng, cfg.block_size_m), _uniform(rng, cfg.block_size_m))
    yaw_rad = float(rng.uniform(-math.pi, math.pi)) if yaw is None else yaw
    return BoxObstacle((float(center[0]), float(center[1])), size, yaw_rad, _uniform(rng, cfg.block_height_m),
                       "wall" if wall else "block")


def _try_generate(cfg: StereoPathConfig, rng: np.random.Generator, footprint_radius_m: float) -> Terrain | None:
    half = cfg.arena_size_m / 2.0
    cell = cfg.terrain_cell_m
    n = int(round(cfg.arena_size_m / cell)) + 1
    coords = -half + cell * np.arange(n)
    xs, ys = np.meshgrid(coords, coords)  # xs[row, col] = x(col), ys[row, col] = y(row)

    # start and goal -------------------------------------------------------------------------------
    edge = 0.9 + footprint_radius_m
    for _ in range(200):
        theta = rng.uniform(-math.pi, math.pi)
        sep = _uniform(rng, cfg.start_goal_separation_m)
        mid = rng.uniform(-1.5, 1.5, size=2)
        d = np.array([math.cos(theta), math.sin(theta)])
        start, goal = mid - 0.5 * sep * d, mid + 0.5 * sep * d
        if np.all(np.abs(start) <= half - edge) and np.all(np.abs(goal) <= half - edge):
            break
    else:
        return None
    start_yaw = float(rng.uniform(-math.pi, math.pi))
    line_dir = (goal - start) / np.linalg.norm(goal - start)
    normal = np.array([-line_dir[1], line_dir[0]])
    keepout = footprint_radius_m + cfg.goal_radius_m + 0.5
    placer = _Placer(half, start, goal, keepout)

    n_hills, n_pits = _randint(rng, cfg.n_hills), _randint(rng, cfg.n_pits)
    n_blocks, n_walls = _randint(rng, cfg.n_blocks), _randint(rng, cfg.n_walls)
    requested = {"hill": n_hills, "pit": n_pits, "block": n_blocks, "wall": n_walls}
    reliefs: list[Relief] = []
    boxes: list[BoxObstacle] = []

    # features deliberately across the straight start-goal line -------------------------------------
    if n_hills + n_pits > 0 and rng.random() < cfg.p_relief_on_line:
        is_hill = bool(n_hills > 0 and (n_pits == 0 or rng.random() < 0.5))
        for _ in range(20):
            t = rng.uniform(0.3, 0.7)
            center = start + t * (goal - start)
            rel = _make_relief(cfg, rng, center + normal * rng.uniform(-0.3, 0.3) * cfg.relief_radius_m[0],
                               is_hill)
            c = np.array(rel.center_xy_m)
            if placer.fits(c, rel.radius_m):
                placer.add(c, rel.radius_m)
                reliefs.append(rel)
                if is_hill:
                    n_hills -= 1
                else:
                    n_pits -= 1
                break
    if n_blocks + n_walls > 0 and rng.random() < cfg.p_box_on_line:
        wall = bool(n_walls > 0 and (n_blocks == 0 or rng.random() < 0.5))
        for _ in range(20):
            t = rng.uniform(0.25, 0.75)
            center = start + t * (goal - start) + normal * rng.uniform(-0.2, 0.2)
            yaw = math.atan2(normal[1], normal[0]) + rng.uniform(-0.4, 0.4)
            box = _make_box(cfg, rng, center, wall, yaw)
            if placer.fits(np.array(box.center_xy_m), _box_radius(box)):
                placer.add(np.array(box.center_xy_m), _box_radius(box))
                boxes.append(box)
                if wall:
                    n_walls -= 1
                else:
                    n_blocks -= 1
                break

    # the rest anywhere ----------------------------------------------------------------------------
    todo = ["hill"] * n_hills + ["pit"] * n_pits + ["block"] * n_blocks + ["wall"] * n_walls
    for what in todo:
        for _ in range(40):
            center = rng.uniform(-half + 0.8, half - 0.8, size=2)
            if what in ("hill", "pit"):
                rel = _make_relief(cfg, rng, center, what == "hill")
                if placer.fits(center, rel.radius_m):
                    placer.add(center, rel.radius_m)
                    reliefs.append(rel)
                    break
            else:
                box = _make_box(cfg, rng, center, what == "wall")
                if placer.fits(center, _box_radius(box)):
                    placer.add(center, _box_radius(box))
                    boxes.append(box)
                    break

    # heights and kinds ------------------------------------------------------------------------------
    heights = np.zeros((n, n))
    k1, k2 = rng.uniform(0.3, 0.8, size=2), rng.uniform(0, 2 * math.pi, size=2)
    heights += cfg.ground_relief_m * 0.5 * (np.sin(k1[0] * xs + k2[0]) + np.sin(k1[1] * ys + k2[1]))
    kind = np.zeros((n, n), np.uint8)
    for rel in reliefs:
        r = np.hypot(xs - rel.center_xy_m[0], ys - rel.center_xy_m[1])
        ramp = np.clip((rel.radius_m - r) / rel.flank_width_m, 0.0, 1.0)
        heights += rel.height_m * ramp
        kind[r < rel.radius_m] = HILL if rel.height_m > 0 else PIT
    for box in boxes:
        kind[_rect_mask(xs, ys, box)] = BOX

    free = free_space_for_footprint(kind, cell, footprint_radius_m)
    t = Terrain(heights, kind, cell, (-half, -half), (float(start[0]), float(start[1])), start_yaw,
                (float(goal[0]), float(goal[1])), cfg.goal_radius_m, np.zeros((1, 1, 3), np.uint8),
                boxes, reliefs, [], free, requested_counts=requested, kind_shape=kind)
    rc = t.world_to_cell(np.stack([start, goal]))
    if not connected(free, tuple(rc[0]), tuple(rc[1])):
        return None
    # the truth is vehicle-aware; the feasibility check above keeps the geometric map (the scene drawn
    # for a seed is unchanged) and the free space is also ground of the truth
    t.set_truth(classify_truth(heights, cell, cfg.ugv_climbable_slope_deg, cfg.ugv_climbable_step_m), kind == BOX)
    # the centre's free space on the truth: relief cells as they are (they hold the body), boxes eroded
    t.free_for_ugv = free_space_cspace(t.kind, cell, footprint_radius_m)
    if not connected(t.free_for_ugv, tuple(rc[0]), tuple(rc[1])):
        return None

    # goal distractors on free ground, away from the goal ------------------------------------------------
    distractors: list[Disc] = []
    for i in range(cfg.n_distractors):
        for _ in range(50):
            c = rng.uniform(-half + 0.8, half - 0.8, size=2)
            if i % 2 == 0:  # same radius, another colour
                disc = Disc((float(c[0]), float(c[1])), cfg.goal_radius_m, DISTRACTOR_RGB)
            else:  # goal colour, a radius outside the goal detector's band (too small)
                disc = Disc((float(c[0]), float(c[1])), 0.4 * cfg.goal_radius_m, GOAL_RGB)
            if np.linalg.norm(c - goal) < 1.5 or np.linalg.norm(c - start) < 1.0:
                continue
            rr = t.world_to_cell(c[None])[0]
            pad = int(math.ceil((disc.radius_m + 0.1) / cell))
            r0, c0 = max(rr[0] - pad, 0), max(rr[1] - pad, 0)
            if np.any(kind[r0:rr[0] + pad + 1, c0:rr[1] + pad + 1] != GROUND):
                continue
            if any(np.hypot(c[0] - d.center_xy_m[0], c[1] - d.center_xy_m[1]) < 1.0 for d in distractors):
                continue
            distractors.append(disc)
            break
    t.distractors = distractors
    t.texture_rgb = make_texture(rng, cfg.texture_px, draws_only=earth_texture_replaced(cfg))
    return t


class InfeasibleScene(RuntimeError):
    """No feasible scene for the config in the generator's tries: the config asks for more than fits
    (too many or too large obstacles for ``arena_size_m``). A user error of the config, not a bug: the
    command line prints it as one line with exit status 2."""


def earth_texture_replaced(cfg: StereoPathConfig) -> bool:
    """Whether ``cfg.ground_texture`` replaces the earth texture (:func:`generate` then draws the look
    after the scene; a user's ``heightmap_texture`` array is never replaced)."""
    return cfg.ground_texture != "earth" and cfg.heightmap_texture is None


def generate(cfg: StereoPathConfig, rng: np.random.Generator, footprint_radius_m: float) -> Terrain:
    """A feasible random scene of the family ``cfg.terrain`` (blobs here; natural and dem in their modules),
    or a user heightmap (``cfg.heightmap`` / ``cfg.heightmap_path``) classified by slope and step; its
    texture is ``cfg.ground_texture`` (another look is drawn after the scene from the same generator,
    so the scene itself, and the earth texture's pixels, do not depend on the look)."""
    t = _generate_scene(cfg, rng, footprint_radius_m)
    assert t.heading_ok is not None, "every family sets the heading-aware truth (Terrain.set_truth)"
    if earth_texture_replaced(cfg):
        from stereopath.envs.textures import ground_texture

        t.texture_rgb = ground_texture(cfg.ground_texture, rng, cfg.texture_px)
    return t


def _generate_scene(cfg: StereoPathConfig, rng: np.random.Generator, footprint_radius_m: float) -> Terrain:
    if cfg.heightmap is not None or cfg.heightmap_path is not None:
        return from_heightmap(cfg, rng, footprint_radius_m)
    if cfg.terrain in ("natural", "mixed"):  # the other families (their own modules; README "Terrain families")
        from stereopath.envs.terrain_natural import generate_natural

        return generate_natural(cfg, rng, footprint_radius_m)
    if cfg.terrain == "dem":
        from stereopath.envs.terrain_dem import generate_dem

        return generate_dem(cfg, rng, footprint_radius_m)
    for _ in range(100):
        t = _try_generate(cfg, rng, footprint_radius_m)
        if t is not None:
            return t
    raise InfeasibleScene(
        f"no feasible scene in 100 attempts: the configuration packs too many obstacles into the arena "
        f"(arena_size_m={cfg.arena_size_m}, n_hills={cfg.n_hills}, n_pits={cfg.n_pits}, n_blocks={cfg.n_blocks}, "
        f"n_walls={cfg.n_walls}, relief_radius_m={cfg.relief_radius_m}, start_goal_separation_m="
        f"{cfg.start_goal_separation_m}): lower the counts or sizes, or enlarge arena_size_m"
    )


def vehicle_capability(climbable_slope_deg: float, climbable_step_m: float) -> VehicleCapability:
    """The truth's vehicle limits from the config's two fields (the rest from the URDF's geometry): the
    slope field scales the measured envelope (pitch up and down, roll) alike (``stereopath.vehicle``)."""
    return VehicleCapability(climbable_slope_deg=float(climbable_slope_deg), climbable_step_m=float(climbable_step_m))


def classify_truth(heights_m: np.ndarray, cell_size_m: float, climbable_slope_deg: float,
                   climbable_step_m: float) -> VehicleTruth:
    """The heading-aware truth of a height grid (:func:`stereopath.envs.truth.vehicle_truth`): the one rule
    every family's truth goes through, at this climbable slope and step."""
    return vehicle_truth(heights_m, cell_size_m, vehicle_capability(climbable_slope_deg, climbable_step_m))


def classify_heightmap(heights_m: np.ndarray, cell_size_m: float, climbable_slope_deg: float,
                       climbable_step_m: float, *, vehicle: bool = True) -> np.ndarray:
    """Kind map (0 ground, 1 hill, 2 pit, 4 conditional) of a height grid.

    ``vehicle=True`` (the truth): the kind map of :func:`classify_truth`. ``vehicle=False``: the former
    slope/step rule (:func:`stereopath.envs.truth.shape_kind_map`), kept as ``Terrain.kind_shape``.
    """
    if not vehicle:
        return shape_kind_map(heights_m, cell_size_m, climbable_slope_deg, climbable_step_m)
    return classify_truth(heights_m, cell_size_m, climbable_slope_deg, climbable_step_m).kind


def from_heightmap(cfg: StereoPathConfig, rng: np.random.Generator, footprint_radius_m: float) -> Terrain:
    # shape, finiteness, size and span were validated (and the array copied) by the config. Heights are
    # taken relative to the datum: heightmap_datum_m, or the map's median when None (so a map shifted by
    # any constant, a DEM at 300 m, gives the same scene); the drone flies altitude_m above that z = 0.
    if cfg.heightmap_path is not None:
        from stereopath.envs.terrain_dem import load_elevation

        raw = load_elevation(cfg.heightmap_path, "heightmap_path", cfg.heightmap_nodata, cfg.heightmap_scale_m,
                             "heightmap_scale_m")
    else:
        from stereopath.envs.terrain_dem import to_metres

        raw = to_metres(np.asarray(cfg.heightmap), "heightmap", cfg.heightmap_scale_m, None)
    datum = float(np.median(raw)) if cfg.heightmap_datum_m is None else float(cfg.heightmap_datum_m)
    # a map coarser than the rule's cell is refined, bilinearly between its nodes (as PyBullet's heightfield is
    # linear between them), and the env (truth and PyBullet alike) uses the refined grid: the verdict on the
    # surface does not depend on how finely the user sampled it (README "Vehicle-aware truth")
    hm, cell, _ = resample_to_rule_cell(raw - datum, float(cfg.heightmap_cell_m))  # type: ignore[arg-type]
    size = (hm.shape[0] - 1) * cell
    truth = classify_truth(hm, cell, cfg.ugv_climbable_slope_deg, cfg.ugv_climbable_step_m)
    kind = truth.kind
    shape = classify_heightmap(hm, cell, cfg.ugv_climbable_slope_deg, cfg.ugv_climbable_step_m, vehicle=False)
    free = free_space_cspace(kind, cell, footprint_radius_m)  # the truth is a C-space map: no second erosion
    half = size / 2.0
    t = Terrain(hm - 0.0, kind, cell, (-half, -half), (0.0, 0.0), 0.0, (0.0, 0.0), cfg.goal_radius_m,
                np.zeros((1, 1, 3), np.uint8), free_for_ugv=free, kind_shape=shape)
    t.set_truth(truth)
    free_idx = np.argwhere(free)
    if len(free_idx) < 2:
        raise ValueError("heightmap leaves no free ground for the UGV footprint")
    _, labels = cv2.connectedComponents(free.astype(np.uint8), connectivity=8)
    for _ in range(500):
        a, b = free_idx[rng.integers(len(free_idx), size=2)]
        pa = np.array([t.origin_m[0] + a[1] * cell, t.origin_m[1] + a[0] * cell])
        pb = np.array([t.origin_m[0] + b[1] * cell, t.origin_m[1] + b[0] * cell])
        if labels[tuple(a)] == labels[tuple(b)] and np.linalg.norm(pa - pb) >= 0.5 * size:
            t.start_xy_m, t.goal_xy_m = (float(pa[0]), float(pa[1])), (float(pb[0]), float(pb[1]))
            t.start_yaw_rad = float(rng.uniform(-math.pi, math.pi))
            break
    else:
        raise ValueError("heightmap has no pair of connected free cells at least half the arena apart")
    if cfg.heightmap_texture is not None:
        t.texture_rgb = np.ascontiguousarray(cfg.heightmap_texture)
    elif cfg.heightmap_texture_path is not None:
        from stereopath.envs.terrain_dem import load_texture

        t.texture_rgb = np.ascontiguousarray(load_texture(cfg.heightmap_texture_path, "heightmap_texture_path"))
    else:
        t.texture_rgb = make_texture(rng, cfg.texture_px, draws_only=earth_texture_replaced(cfg))
    return t
