"""The UGV's geometry and the vehicle-aware traversability rule (pure numpy / OpenCV, no pybullet).

:data:`UGV` holds the numbers of ``assets/ugv.urdf`` (a test parses the URDF and checks them).
:func:`traversable` answers, per cell of a height grid, *can the UGV stand and drive with its centre
on this cell?* It is used twice: by the env on the TRUE heights (the kind map scoring reads) and, if
perception wants, on PERCEIVED heights (the robot's own spec is not ground truth).

The rule (``VehicleCapability`` holds its limits), for the UGV centred on a cell at each of
``n_headings`` headings (8 by default, 45 deg apart; heading and reverse heading differ because the
caster sits behind the axle):

1. **Contacts.** The two wheels (spheres of radius ``wheel_radius_m`` at body (0, +-half track)) and
   the caster (body (-caster_x, 0)) rest on the terrain: a wheel's contact height is the highest of
   the terrain under it lowered by the sphere's profile (a grey dilation over the wheel's disc); the
   caster's is the terrain under it. The three contacts give the contact plane.
2. **Slope** (``SLOPE``): the plane's pitch exceeds ``climbable_slope_deg`` (downhill the centre of mass
   passes ahead of the axle near atan(0.04 / 0.10) = 21.8 deg), its roll ``climbable_roll_deg`` (a cross
   slope slides and tips), or its tilt the larger of the two. At the worst heading a plane meets the
   slope limit, so for a plane the map equals today's ``slope > limit`` rule.
3. **Step** (``STEP``): under a wheel or the caster the terrain jumps by more than ``climbable_step_m``
   between neighbouring cells (largest 4-neighbour difference over the contact's disc).
4. **Roughness** (``ROUGH``): a wheel is perched: held up by a bump or edge within its radius by
   more than ``climbable_step_m`` above the ground under its centre (terrain jagged at the wheel's scale).
5. **Body** (``APPROACH`` / ``BELLY`` / ``DEPARTURE``): the terrain under the chassis rectangle rises
   above the chassis underside (``ground_clearance_m`` above the contact plane): in front of the
   axle (nose: the approach angle), between axle and caster (high-centring on a ridge or a ditch edge)
   or behind the caster (departure angle).

A cell is untraversable when the rule fails at ONE of the headings (the worst heading): the
planners are heading-free grid planners, and for a plain slope this is exactly today's rule. The
body checks make the map a configuration-space map of the UGV's centre: an obstacle's untraversable
area reaches out by up to the chassis' half-length (the nose meets a wall 0.20 m ahead of the centre).

Approach angle vs ``climbable_slope_deg``: the nose overhangs the axle by 0.20 m at 0.04 m clearance,
so driving from flat ground onto a plane ramp the nose meets the ramp when the ramp is steeper than
:func:`approach_angle_deg` (~11.7 deg with the wheel's profile). The 21 deg slope limit (the env passes
``ugv_climbable_slope_deg``) is the
limit on a plane; where a ramp starts with a sharp crease from flat ground the body check binds
first (cells at the foot of a 13 deg crease are ``APPROACH``), with a gradual transition (curvature
radius >~ 1 m) the traction limit binds. The limits' values were checked against PyBullet
(``benchmarks/truth_vs_physics.py``, README "Vehicle-aware truth").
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


@dataclass(frozen=True)
class VehicleCapability:
    """Limits of the rule (defaults: see README "Vehicle-aware truth" for their derivation)."""

    climbable_slope_deg: float = 21.0  # contact-plane tilt limit (measured: see README "Vehicle-aware truth")
    climbable_roll_deg: float = 21.0  # contact-plane roll limit across the heading (PyBullet holds ~21.5: cross slopes)
    climbable_step_m: float = 0.04  # largest neighbour-to-neighbour jump under a wheel / the caster
    ground_clearance_m: float = UGV.ground_clearance_m  # chassis underside over the contact plane (0.04 m)
    n_headings: int = 8

    def __post_init__(self) -> None:
        for name, lo, hi in (("climbable_slope_deg", 1.0, 60.0), ("climbable_roll_deg", 1.0, 60.0),
                             ("climbable_step_m", 0.0, 0.5),
                             ("ground_clearance_m", 0.0, 0.5)):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and lo <= v <= hi):
                raise ValueError(f"{name}={v!r} must be a number in [{lo}, {hi}]")
        if not (isinstance(self.n_headings, int) and 1 <= self.n_headings <= 64):
            raise ValueError(f"n_headings={self.n_headings!r} must be an integer in [1, 64]")


def _shift(a: np.ndarray, dx_cells: float, dy_cells: float, nearest: bool = False) -> np.ndarray:
    """``out[r, c] = a(r + dy, c + dx)``, bilinear (or nearest), edges replicated."""
    m = np.float32([[1, 0, dx_cells], [0, 1, dy_cells]])
    interp = cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR
    return cv2.warpAffine(a, m, (a.shape[1], a.shape[0]), flags=interp | cv2.WARP_INVERSE_MAP,
                          borderMode=cv2.BORDER_REPLICATE)


def _sphere_dilate(h: np.ndarray, cell_m: float, radius_m: float) -> np.ndarray:
    """Height of a sphere's lowest point resting on ``h`` at each cell (grey dilation by its profile)."""
    n = int(math.floor(radius_m / cell_m))
    out = h.copy()
    for dr in range(-n, n + 1):
        for dc in range(-n, n + 1):
            d = math.hypot(dr, dc) * cell_m
            if (dr == 0 and dc == 0) or d > radius_m:
                continue
            drop = radius_m - math.sqrt(radius_m ** 2 - d ** 2)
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


def traversable(heights_m: np.ndarray, cell_size_m: float, capability: VehicleCapability | None = None,
                geometry: UGVGeometry = UGV,
                headings_rad: Sequence[float] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Per cell: can the UGV centred there stand and drive at every heading? (see the module doc).

    ``heights_m``: (rows, cols) finite heights [m], row ~ +y, col ~ +x; ``cell_size_m`` > 0.
    Returns ``(ok, reasons)``: ``ok`` bool (rows, cols); ``reasons`` uint8 bit mask of the failed
    checks (``SLOPE | STEP | ROUGH | APPROACH | BELLY | DEPARTURE``, 0 where ok), OR-ed over headings.
    The grid is extended by edge replication where the footprint leaves it. ``headings_rad`` replaces
    the capability's ``n_headings`` evenly spaced headings (yaw from +x towards +y) by these.
    """
    cap = capability if capability is not None else VehicleCapability()
    h = np.asarray(heights_m)
    if h.ndim != 2 or h.shape[0] < 2 or h.shape[1] < 2:
        raise ValueError(f"heights_m must be a 2-D array of at least 2 x 2, got shape {h.shape}")
    if not np.all(np.isfinite(h)):
        raise ValueError("heights_m must be finite everywhere (fill unknown cells before calling traversable)")
    if not (isinstance(cell_size_m, (int, float)) and math.isfinite(cell_size_m) and 0.005 <= cell_size_m <= 1.0):
        raise ValueError(f"cell_size_m={cell_size_m!r} must be a number in [0.005, 1.0]")
    g = geometry
    cell = float(cell_size_m)
    ref = float(np.median(h))
    h32 = (h - ref).astype(np.float32)  # float32 relative heights: cv2's fast path, mm-exact here
    wheel_h = _sphere_dilate(h32, cell, g.wheel_radius_m)
    caster_h = _sphere_dilate(h32, cell, g.caster_radius_m)
    perched = wheel_h - h32  # a wheel held up by a bump or edge above the ground under its centre
    step = step_map(h32)
    wheel_step = cv2.dilate(step, cv2.getStructuringElement(
        cv2.MORPH_ELLIPSE, (2 * int(g.wheel_radius_m / 2 / cell) + 1,) * 2))
    tan_slope = math.tan(math.radians(cap.climbable_slope_deg))
    tan_roll = math.tan(math.radians(cap.climbable_roll_deg))
    # chassis sample points in the body frame, half a cell apart along x (the body's centre line and both
    # sides), each taking the grid node nearest to it: the terrain's peaks lie on its nodes (PyBullet's
    # heightfield is linear between them), so every node under the body is tested. The node taken lies
    # up to half a cell beyond a sample, so the end samples stop half a cell short of nose and tail:
    # the body reaches its true length, the centre anywhere in its cell (the sweep of a cell's poses)
    reach = g.chassis_length_m / 2 - 0.5 * cell
    xs = np.linspace(-reach, reach, int(math.ceil(2 * reach / (0.5 * cell))) + 1)
    reasons = np.zeros(h.shape, np.uint8)
    rows, cols = h.shape
    pad = int(math.ceil(math.hypot(g.chassis_length_m / 2, g.wheel_y_m + g.wheel_radius_m) / cell)) + 2
    pads = {id(a_): cv2.copyMakeBorder(a_, pad, pad, pad, pad, cv2.BORDER_REPLICATE)
            for a_ in (h32, caster_h, wheel_step, step, perched)}
    a, b = g.wheel_y_m, -g.caster_x_m
    heads = ([2 * math.pi * k / cap.n_headings for k in range(cap.n_headings)] if headings_rad is None
             else [float(t) for t in headings_rad])
    for th in heads:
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
        gx = (zm - zc) / b  # plane slope along body x
        gy = (zl - zr) / (2 * a)  # along body y
        bad = np.zeros(h.shape, np.uint8)
        # pitch (nose up or down) against the slope limit, roll against the roll limit, and the tilt
        # against the larger of the two: on a plane the worst heading meets the slope limit
        tilt = np.hypot(gx, gy)
        bad[(np.abs(gx) > tan_slope) | (np.abs(gy) > tan_roll) | (tilt > max(tan_slope, tan_roll))] |= SLOPE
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
    return reasons == 0, reasons


def reason_counts(reasons: np.ndarray) -> dict[str, int]:
    """Cells failing each check (a cell may fail several)."""
    return {name: int(np.count_nonzero(reasons & bit)) for bit, name in REASON_NAMES.items()}


__all__ = ["APPROACH", "BELLY", "DEPARTURE", "REASON_NAMES", "ROUGH", "SLOPE", "STEP", "UGV", "UGVGeometry",
           "VehicleCapability", "approach_angle_deg", "departure_angle_deg", "reason_counts", "step_map",
           "traversable"]
