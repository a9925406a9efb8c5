"""The UGV's geometry and the vehicle-aware traversability rule (pure numpy / OpenCV, no pybullet).

:data:`UGV` holds the numbers of ``assets/ugv.urdf`` (a test parses the URDF and checks them): the one
vehicle spec. The env (its footprint, ``info["ugv"]``), the truth, the scoring, perception's vehicle
map (``UGVSpec``'s defaults) and the planners' inflation (``footprint_radius_m``) derive from it, and
:class:`VehicleCapability` holds the limits (the env builds it from ``ugv_climbable_slope_deg`` and
``ugv_climbable_step_m``; perception from the same two numbers in ``info["ugv"]``).
:func:`traversable_by_heading` answers, per cell of a height grid and per heading, *can the UGV stand and
drive with its centre on this cell, heading this way?* It is used twice: by the env on the TRUE heights
(the truth scoring reads) and, if perception wants, on PERCEIVED heights (the robot's own spec is not
ground truth). :func:`traversable` is its heading-free summary (every heading passes).

The rule (``VehicleCapability`` holds its limits), for the UGV centred on a cell at each heading
(``n_headings``, 16 by default, 22.5 deg apart; heading and reverse heading differ because the caster sits
behind the axle):

1. **Contacts.** The two wheels (spheres of radius ``wheel_radius_m`` at body (0, +-half track)) and
   the caster (body (-caster_x, 0)) rest on the terrain: a wheel's contact height is the highest of
   the terrain under it lowered by the sphere's profile (a grey dilation over the wheel's disc); the
   caster's is the terrain under it. The three contacts give the contact plane.
2. **Slope** (``SLOPE``): the plane's tilt exceeds the slope envelope at the direction of travel relative
   to the plane's uphill direction (:data:`SLOPE_ENVELOPE_DEG`, measured in PyBullet: 23.7 deg straight up,
   29.4 across, 20.8 straight down, interpolated between; scaled by ``climbable_slope_deg``).
3. **Step** (``STEP``): under a wheel or the caster the terrain jumps by more than ``climbable_step_m``
   between neighbouring cells (largest 4-neighbour difference over the contact's disc).
4. **Roughness** (``ROUGH``): a wheel is perched: held up by a bump or edge within its radius by
   more than ``climbable_step_m`` above the ground under its centre (terrain jagged at the wheel's scale).
5. **Body** (``APPROACH`` / ``BELLY`` / ``DEPARTURE``): the terrain under the chassis rectangle rises
   above the chassis underside (``ground_clearance_m`` above the contact plane): in front of the
   axle (nose: the approach angle), between axle and caster (high-centring on a ridge or a ditch edge)
   or behind the caster (departure angle).

**Resolution.** The step and roughness checks compare neighbouring samples, so on a coarse grid a slope
would read as a step (a 10 deg ramp on 0.25 m cells rises 4.4 cm a cell). A grid coarser than
:data:`RULE_CELL_M` is therefore refined first, bilinearly between its nodes as PyBullet's heightfield is
linear between them (:func:`resample_to_rule_cell`), and the rule runs on the refined surface: the
verdict on a surface does not depend on how finely it was sampled (the env gives PyBullet the refined
grid of a user's coarse heightmap too, ``envs.terrain.from_heightmap``).

The body checks make the map a configuration-space map of the UGV's centre: an obstacle's
untraversable area reaches out by up to the chassis' half-length (the nose meets a wall 0.20 m ahead of
the centre).

Approach angle: the nose overhangs the axle by 0.20 m at 0.04 m clearance, so driving from flat ground
onto a plane ramp the nose meets the ramp when the ramp is steeper than :func:`approach_angle_deg`
(~11.7 deg with the wheel's profile): where a ramp starts with a sharp crease the body check binds
first, with a gradual transition (curvature radius >~ 1 m) the slope envelope binds. The limits were
checked against PyBullet drive by drive (``benchmarks/truth_vs_physics.py``, README "Vehicle-aware truth").
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

SLOPE, STEP, ROUGH, APPROACH, BELLY, DEPARTURE = 1, 2, 4, 8, 16, 32
REASON_NAMES = {SLOPE: "slope", STEP: "step", ROUGH: "roughness", APPROACH: "approach", BELLY: "high-centring",
                DEPARTURE: "departure"}


@dataclass(frozen=True)
class UGVGeometry:
    """The UGV's numbers as in ``assets/ugv.urdf`` (base_link = chassis centre) [m]."""

    chassis_length_m: float = 0.40
    chassis_width_m: float = 0.32
    chassis_height_m: float = 0.12
    base_height_m: float = 0.10  # base_link above flat ground at rest
    wheel_radius_m: float = 0.07
    wheel_y_m: float = 0.185  # |y| of the wheel centres (track 0.37 m)
    wheel_z_m: float = -0.03  # wheel centres below base_link
    caster_x_m: float = -0.15
    caster_z_m: float = -0.065
    caster_radius_m: float = 0.035
    wheel_width_m: float = 0.04  # the wheels' visual cylinder length (their collision shape is a sphere)

    @property
    def footprint_length_m(self) -> float:
        """The UGV's plan-view length: the chassis (0.40 m)."""
        return self.chassis_length_m

    @property
    def footprint_width_m(self) -> float:
        """The UGV's plan-view width: across the wheels' outer faces (0.41 m)."""
        return max(self.chassis_width_m, 2 * self.wheel_y_m + self.wheel_width_m)

    @property
    def footprint_radius_m(self) -> float:
        """The footprint's circumscribed radius, rounded up to the cm (0.29 m): the planners' inflation, the
        env's clearance from boxes and the arena's edge."""
        return math.ceil(100 * math.hypot(self.footprint_length_m / 2, self.footprint_width_m / 2) - 1e-9) / 100

    @property
    def ground_clearance_m(self) -> float:
        """Chassis underside above flat ground at rest (0.04 m)."""
        return self.base_height_m - self.chassis_height_m / 2

    @property
    def front_overhang_m(self) -> float:
        """Nose ahead of the wheel contacts (0.20 m)."""
        return self.chassis_length_m / 2

    @property
    def rear_overhang_m(self) -> float:
        """Tail behind the caster contact (0.05 m)."""
        return self.chassis_length_m / 2 + self.caster_x_m


UGV = UGVGeometry()


def approach_angle_deg(g: UGVGeometry = UGV) -> float:
    """Steepest ramp the nose clears from flat ground: the line through the nose's lower edge
    tangent to the wheel circle [deg] (~11.7 deg); the plain ``atan(clearance / overhang)`` is 11.3 deg."""
    # a line through the nose edge (px, pz) at angle t is tangent to the wheel circle (centre (0, r)) when
    # px sin t + (r - pz) cos t = r
    px, dz, r = g.front_overhang_m, g.wheel_radius_m - g.ground_clearance_m, g.wheel_radius_m
    return math.degrees(math.asin(r / math.hypot(px, dz)) - math.atan2(dz, px))


def departure_angle_deg(g: UGVGeometry = UGV) -> float:
    """Steepest ramp the tail clears behind the caster: atan(clearance / rear overhang) [deg] (~38.7 deg)."""
    return math.degrees(math.atan2(g.ground_clearance_m, g.rear_overhang_m))


#: The slope envelope measured in PyBullet (``benchmarks/slope_envelope.py``): the steepest slope [deg] the
#: UGV drives on without stall, tip, wheel-contact loss or body contact, by the direction of travel relative
#: to the uphill direction (0 = straight up, 90 = across, 180 = straight down), at 22.5 deg steps (the
#: vehicle is left-right symmetric: -phi = phi). Each value is the lower of two measurements, bisected to
#: 0.07 deg with the validation benchmark's own drive (0.3 m/s, 240 Hz, the env's motors and friction):
#: arriving from flat ground over a smooth 0.4 m ramp, and starting from rest on a plane (which binds in
#: most directions: the wheels must break away on the slope). Downhill binds (the centre of mass, 4 cm
#: behind the axle, passes ahead of it near atan(0.04 / 0.10) and the nose drops onto the ground); uphill
#: the wheels lose traction as the load moves onto the frictionless caster; on diagonals uphill the wheels
#: must hold the cross-slope pull too; across, the UGV holds on up to ~29 deg.
SLOPE_ENVELOPE_PHI_DEG = (0.0, 22.5, 45.0, 67.5, 90.0, 112.5, 135.0, 157.5, 180.0)
SLOPE_ENVELOPE_DEG = (23.72, 21.49, 21.63, 24.03, 29.40, 31.88, 27.09, 22.10, 20.81)
#: the nominal climbable slope the envelope was measured at (``ugv_climbable_slope_deg``'s default); another
#: value scales every direction's limit alike: tan(limit) * tan(value) / tan(this)
ENVELOPE_NOMINAL_DEG = 21.0
#: the rule's coarsest cell [m]: a grid coarser than this is refined (bilinear, by an integer factor, its
#: nodes kept) before the rule runs, so that a slope sampled on a coarse grid is not read as a step
RULE_CELL_M = 0.0625
#: headings of the truth (and default of the rule): 16, 22.5 deg apart, yaw from +x towards +y
N_TRUTH_HEADINGS = 16


@dataclass(frozen=True)
class VehicleCapability:
    """Limits of the rule (defaults: see README "Vehicle-aware truth" for their derivation).

    ``climbable_slope_deg`` is the vehicle's nominal slope rating; the rule's slope limit per direction of
    travel is the measured envelope (:data:`SLOPE_ENVELOPE_DEG`) scaled by it (:meth:`slope_limit_tan`), so
    one number moves pitch (up and down) and roll alike. ``n_headings`` evenly spaced headings.
    """

    climbable_slope_deg: float = ENVELOPE_NOMINAL_DEG  # nominal rating; the envelope is scaled by it
    climbable_step_m: float = 0.04  # largest neighbour-to-neighbour jump under a wheel / the caster
    ground_clearance_m: float = UGV.ground_clearance_m  # chassis underside over the contact plane (0.04 m)
    n_headings: int = N_TRUTH_HEADINGS

    def __post_init__(self) -> None:
        for name, lo, hi in (("climbable_slope_deg", 1.0, 60.0), ("climbable_step_m", 0.0, 0.5),
                             ("ground_clearance_m", 0.0, 0.5)):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and lo <= v <= hi):
                raise ValueError(f"{name}={v!r} must be a number in [{lo}, {hi}]")
        if not (isinstance(self.n_headings, int) and 1 <= self.n_headings <= 64):
            raise ValueError(f"n_headings={self.n_headings!r} must be an integer in [1, 64]")

    def slope_limit_tan(self) -> tuple[np.ndarray, np.ndarray]:
        """(phi [rad], tan of the slope limit) at the envelope's directions, scaled by ``climbable_slope_deg``."""
        scale = math.tan(math.radians(self.climbable_slope_deg)) / math.tan(math.radians(ENVELOPE_NOMINAL_DEG))
        return (np.radians(SLOPE_ENVELOPE_PHI_DEG),
                np.tan(np.radians(SLOPE_ENVELOPE_DEG)) * scale)

    def slope_limit_deg(self, phi_deg: float) -> float:
        """The slope limit [deg] for travel at ``phi_deg`` from the uphill direction (0 up, 180 down)."""
        phis, tans = self.slope_limit_tan()
        phi = abs(math.remainder(math.radians(phi_deg), 2 * math.pi))
        return math.degrees(math.atan(float(np.interp(phi, phis, tans))))

    @property
    def climbable_roll_deg(self) -> float:
        """Across the slope (phi = 90 deg) [deg]."""
        return self.slope_limit_deg(90.0)

    @property
    def worst_slope_deg(self) -> float:
        """The smallest limit over all directions (downhill) [deg]: a slope below it is climbable at every heading."""
        return float(np.degrees(np.arctan(np.min(self.slope_limit_tan()[1]))))


def heading_index(yaw_rad: float | np.ndarray, n_headings: int = N_TRUTH_HEADINGS) -> np.ndarray | int:
    """The truth heading nearest to ``yaw_rad`` (index k of k * 2 pi / n_headings)."""
    k = np.rint(np.asarray(yaw_rad, dtype=float) / (2 * math.pi / n_headings)).astype(int) % n_headings
    return int(k) if np.ndim(k) == 0 else k


def _shift(a: np.ndarray, dx_cells: float, dy_cells: float, nearest: bool = False) -> np.ndarray:
    """``out[r, c] = a(r + dy, c + dx)``, bilinear (or nearest), edges replicated."""
    m = np.float32([[1, 0, dx_cells], [0, 1, dy_cells]])
    interp = cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR
    return cv2.warpAffine(a, m, (a.shape[1], a.shape[0]), flags=interp | cv2.WARP_INVERSE_MAP,
                          borderMode=cv2.BORDER_REPLICATE)


def _sphere_dilate(h: np.ndarray, cell_m: float, radius_m: float) -> np.ndarray:
    """Height of a sphere's lowest point resting on ``h`` at each cell (grey dilation by its profile).

    The profile is taken at every grid node within the radius (the terrain's peaks lie on its nodes) and
    on rings between them (8 radii x 16 directions, bilinear: PyBullet's surface between the nodes), so
    that on a slope the contact, ``radius * sin(slope)`` off the centre, is found at any cell size."""
    n = int(math.floor(radius_m / cell_m))
    out = h.copy()
    offsets = [(float(dc), float(dr)) for dr in range(-n, n + 1) for dc in range(-n, n + 1)
               if (dr or dc) and math.hypot(dr, dc) * cell_m <= radius_m]
    offsets += [(d * math.cos(t) / cell_m, d * math.sin(t) / cell_m)
                for d in (radius_m * i / 8 for i in range(1, 9)) for t in (2 * math.pi * j / 16 for j in range(16))]
    for dc, dr in offsets:
        d = math.hypot(dr, dc) * cell_m
        drop = radius_m - math.sqrt(max(radius_m ** 2 - d ** 2, 0.0))
        out = np.maximum(out, _shift(h, dc, dr) - np.float32(drop))
    return out


def step_map(h: np.ndarray) -> np.ndarray:
    """Largest absolute height difference of a cell to its 4-neighbours [m]."""
    s = np.zeros_like(h)
    dr = np.abs(np.diff(h, axis=0))
    dc = np.abs(np.diff(h, axis=1))
    s[:-1, :] = np.maximum(s[:-1, :], dr)
    s[1:, :] = np.maximum(s[1:, :], dr)
    s[:, :-1] = np.maximum(s[:, :-1], dc)
    s[:, 1:] = np.maximum(s[:, 1:], dc)
    return s


def resample_to_rule_cell(heights_m: np.ndarray, cell_size_m: float) -> tuple[np.ndarray, float, int]:
    """``(heights, cell, k)``: the grid refined by the integer factor ``k = ceil(cell / RULE_CELL_M)``
    (bilinear between the nodes, every node kept: node (r, c) becomes (k r, k c)), or itself when ``k = 1``.

    PyBullet's heightfield is linear between its nodes; so is this refinement, so a ramp stays a ramp
    (no 4 cm "step" from one coarse cell of slope)."""
    h = np.asarray(heights_m, dtype=float)
    k = max(1, int(math.ceil(cell_size_m / RULE_CELL_M - 1e-9)))
    if k == 1:
        return h, float(cell_size_m), 1
    rows, cols = h.shape
    fr, fc = np.arange((rows - 1) * k + 1) / k, np.arange((cols - 1) * k + 1) / k
    r0 = np.minimum(fr.astype(int), rows - 2)
    c0 = np.minimum(fc.astype(int), cols - 2)
    tr, tc = (fr - r0)[:, None], (fc - c0)[None, :]
    a, b = h[r0][:, c0], h[r0][:, c0 + 1]
    c, d = h[r0 + 1][:, c0], h[r0 + 1][:, c0 + 1]
    return (1 - tr) * ((1 - tc) * a + tc * b) + tr * ((1 - tc) * c + tc * d), float(cell_size_m) / k, k


def traversable_by_heading(heights_m: np.ndarray, cell_size_m: float, capability: VehicleCapability | None = None,
                           geometry: UGVGeometry = UGV,
                           headings_rad: Sequence[float] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Per cell and heading: can the UGV centred there, heading that way, stand and drive? (module doc).

    ``heights_m``: (rows, cols) finite heights [m], row ~ +y, col ~ +x; ``cell_size_m`` in [0.005, 1.0].
    Headings: the capability's ``n_headings`` evenly spaced yaws (k * 2 pi / n, from +x towards +y), or
    ``headings_rad`` (at most 32). Returns ``(ok_bits, reasons)``: ``ok_bits`` uint32 (rows, cols), bit k
    set where the rule passes at heading k; ``reasons`` uint8 bit mask of the failed checks OR-ed over
    the headings. A grid coarser than :data:`RULE_CELL_M` is refined first (:func:`resample_to_rule_cell`)
    and the rule runs on the refined surface, each node keeping its own verdict (so a map and its bilinear
    refinements get the same verdicts at its nodes); the grid is extended by edge replication where the
    footprint leaves it.
    """
    cap = capability if capability is not None else VehicleCapability()
    h = np.asarray(heights_m)
    if h.ndim != 2 or h.shape[0] < 2 or h.shape[1] < 2:
        raise ValueError(f"heights_m must be a 2-D array of at least 2 x 2, got shape {h.shape}")
    if not np.all(np.isfinite(h)):
        raise ValueError("heights_m must be finite everywhere (fill unknown cells before calling traversable)")
    if not (isinstance(cell_size_m, (int, float)) and math.isfinite(cell_size_m) and 0.005 <= cell_size_m <= 1.0):
        raise ValueError(f"cell_size_m={cell_size_m!r} must be a number in [0.005, 1.0]")
    heads = ([2 * math.pi * k / cap.n_headings for k in range(cap.n_headings)] if headings_rad is None
             else [float(t) for t in headings_rad])
    if not 1 <= len(heads) <= 32:
        raise ValueError(f"headings_rad must hold 1 to 32 headings, got {len(heads)}")
    fine, cell, k = resample_to_rule_cell(h, float(cell_size_m))
    ok_bits, reasons = _rule(fine, cell, cap, geometry, heads)
    return np.ascontiguousarray(ok_bits[::k, ::k]), np.ascontiguousarray(reasons[::k, ::k])


def traversable(heights_m: np.ndarray, cell_size_m: float, capability: VehicleCapability | None = None,
                geometry: UGVGeometry = UGV,
                headings_rad: Sequence[float] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Per cell: can the UGV centred there stand and drive at EVERY heading? (the heading-free verdict of
    :func:`traversable_by_heading`, same arguments). Returns ``(ok, reasons)``: ``ok`` bool (rows, cols);
    ``reasons`` uint8 bit mask of the failed checks (0 where ok), OR-ed over headings."""
    cap = capability if capability is not None else VehicleCapability()
    n = cap.n_headings if headings_rad is None else len(headings_rad)
    ok_bits, reasons = traversable_by_heading(heights_m, cell_size_m, cap, geometry, headings_rad)
    return ok_bits == np.uint32((1 << n) - 1), reasons


def _rule(h: np.ndarray, cell: float, cap: VehicleCapability, g: UGVGeometry,
          heads: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """The rule on a grid at the rule's cell: (ok bits per heading, reasons OR-ed)."""
    ref = float(np.median(h))
    h32 = (h - ref).astype(np.float32)  # float32 relative heights: cv2's fast path, mm-exact here
    wheel_h = _sphere_dilate(h32, cell, g.wheel_radius_m)
    caster_h = _sphere_dilate(h32, cell, g.caster_radius_m)
    perched = wheel_h - h32  # a wheel held up by a bump or edge above the ground under its centre
    step = step_map(h32)
    wheel_step = cv2.dilate(step, cv2.getStructuringElement(
        cv2.MORPH_ELLIPSE, (2 * int(g.wheel_radius_m / 2 / cell) + 1,) * 2))
    env_phi, env_tan = cap.slope_limit_tan()
    env_phi32, env_tan32 = env_phi.astype(np.float32), env_tan.astype(np.float32)
    # chassis sample points in the body frame, half a cell apart along x (the body's centre line and both
    # sides), each taking the grid node nearest to it: the terrain's peaks lie on its nodes (PyBullet's
    # heightfield is linear between them), so every node under the body is tested. The node taken lies
    # up to half a cell beyond a sample, so the end samples stop half a cell short of nose and tail:
    # the body reaches its true length, the centre anywhere in its cell (the sweep of a cell's poses)
    reach = g.chassis_length_m / 2 - 0.5 * cell
    xs = np.linspace(-reach, reach, int(math.ceil(2 * reach / (0.5 * cell))) + 1)
    reasons = np.zeros(h.shape, np.uint8)
    ok_bits = np.zeros(h.shape, np.uint32)
    rows, cols = h.shape
    pad = int(math.ceil(math.hypot(g.chassis_length_m / 2, g.wheel_y_m + g.wheel_radius_m) / cell)) + 2
    pads = {id(a_): cv2.copyMakeBorder(a_, pad, pad, pad, pad, cv2.BORDER_REPLICATE)
            for a_ in (h32, caster_h, wheel_step, step, perched)}
    a, b = g.wheel_y_m, -g.caster_x_m
    for bit, th in enumerate(heads):
        c, s = math.cos(th), math.sin(th)

        def at(src: np.ndarray, bx: float, by: float, nearest: bool = False, c: float = c,
               s: float = s) -> np.ndarray:
            dx, dy = (c * bx - s * by) / cell, (s * bx + c * by) / cell
            if not nearest:
                return _shift(src, dx, dy)
            # the nearest node: a view into the edge-padded copy (no resampling)
            padded = pads[id(src)]
            r0, c0 = pad + int(math.floor(dy + 0.5)), pad + int(math.floor(dx + 0.5))
            return padded[r0:r0 + rows, c0:c0 + cols]

        zl, zr, zc = at(wheel_h, 0.0, a), at(wheel_h, 0.0, -a), at(caster_h, -b, 0.0)
        zm = 0.5 * (zl + zr)
        gx = (zm - zc) / b  # plane slope along body x (> 0: nose up, travelling uphill)
        gy = (zl - zr) / (2 * a)  # along body y
        bad = np.zeros(h.shape, np.uint8)
        # the contact plane's tilt against the measured envelope at the direction of travel relative to
        # its uphill direction (0 = up, pi = down; the vehicle is left-right symmetric). Its pitch takes the
        # wheel's profile at the caster's place too: on a slope a sphere's lowest point lies r (1/cos - 1)
        # above the plane, so spheres of two radii would tilt a plane by ~1 deg at 21 deg; with one radius
        # the plane's slope is the terrain's (the envelope is in the terrain's slope)
        gx_plane = (zm - at(wheel_h, -b, 0.0)) / b
        tilt = np.hypot(gx_plane, gy)
        phi = np.arctan2(np.abs(gy), gx_plane)
        bad[tilt > np.interp(phi, env_phi32, env_tan32)] |= SLOPE
        # the body checks also with the caster on the grid node nearest to it: a caster riding a crest
        # between this cell's pose and the next tips the nose down (the caster is 2.4 cells behind)
        zc_node = np.maximum(zc, at(caster_h, -b, 0.0, True))
        gx_node = (zm - zc_node) / b
        st = np.maximum(at(wheel_step, 0.0, a, True), at(wheel_step, 0.0, -a, True))
        st = np.maximum(st, at(step, -b, 0.0, True))
        bad[st > cap.climbable_step_m] |= STEP
        half_w = g.chassis_width_m / 2
        worst = {APPROACH: None, BELLY: None, DEPARTURE: None}  # highest terrain over the underside per zone
        for bx in xs:
            hi = None
            for by in (-half_w, 0.0, half_w):
                # the node taken and its true place in the body frame: the plane is evaluated there
                ox = math.floor((c * bx - s * by) / cell + 0.5) * cell
                oy = math.floor((s * bx + c * by) / cell + 0.5) * cell
                nx, ny = np.float32(c * ox + s * oy), np.float32(-s * ox + c * oy)
                r = at(h32, bx, by, True) - gy * ny - np.minimum(gx * nx, gx_node * nx)
                hi = r if hi is None else np.maximum(hi, r)
            code = APPROACH if bx > 0.25 * cell else (DEPARTURE if bx < -b - 1e-9 else BELLY)
            worst[code] = hi if worst[code] is None else np.maximum(worst[code], hi)
        for code, hi in worst.items():
            if hi is not None:
                bad[hi - zm > cap.ground_clearance_m] |= code
        perch = np.maximum(at(perched, 0.0, a, True), at(perched, 0.0, -a, True))
        bad[perch > cap.climbable_step_m] |= ROUGH
        reasons |= bad
        ok_bits[bad == 0] |= np.uint32(1 << bit)
    return ok_bits, reasons


def reason_counts(reasons: np.ndarray) -> dict[str, int]:
    """Cells failing each check (a cell may fail several)."""
    return {name: int(np.count_nonzero(reasons & bit)) for bit, name in REASON_NAMES.items()}


__all__ = ["APPROACH", "BELLY", "DEPARTURE", "ENVELOPE_NOMINAL_DEG", "N_TRUTH_HEADINGS", "REASON_NAMES", "ROUGH",
           "RULE_CELL_M", "SLOPE", "SLOPE_ENVELOPE_DEG", "SLOPE_ENVELOPE_PHI_DEG", "STEP", "UGV", "UGVGeometry",
           "VehicleCapability", "approach_angle_deg", "departure_angle_deg", "heading_index", "reason_counts",
           "resample_to_rule_cell", "step_map", "traversable", "traversable_by_heading"]
