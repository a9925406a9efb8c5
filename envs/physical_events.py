"""Physical events of a drive, measured in PyBullet every physics step: stall, tip, wheel loss, body contact.

One detector for the env's scoring (``StereoPathEnv.step`` feeds it every physics substep) and for
``benchmarks/truth_vs_physics.py``'s scripted drives. It reads only what the simulation measures (the
caller queries :class:`~stereopath.envs.sim.Sim`; this module does not import pybullet) and the
commanded speed. The criteria:

- **stall**: over the last :data:`STALL_WINDOW_S` the commanded forward travel (the integral of
  ``|v_cmd|``) was at least :data:`STALL_COMMANDED_M` and the body made less than :data:`STALL_MIN_M`
  of progress. Progress is the body's travel along its own heading, signed by the command's
  direction (sliding back while commanded forward is negative progress), integrated step by step
  from the base's position; a caller with a path coordinate of its own (the benchmark's progress
  along its straight line) passes it as ``progress_m`` instead. Turning in place or standing still
  commands no forward travel, so it never stalls. For the benchmark's constant 0.3 m/s drive the
  commanded travel over the window is 0.6 m >= 0.2 m, so the rule is the benchmark's: less than
  0.10 m of progress in 2.0 s. (The benchmark's "3x the nominal time used" stays in the benchmark.)
- **tip**: the body's up axis more than :data:`TIP_DEG` from vertical.
- **wheel_loss**: a driven wheel without a contact point on the terrain (distance <= :data:`CONTACT_M`)
  for :data:`WHEEL_LOSS_S` in a row.
- **body_contact**: the chassis (base link -1) touching the terrain (a contact point <= :data:`CONTACT_M`:
  high-centring, a nose or tail strike) for :data:`BODY_CONTACT_S` in a row.

A duration criterion holds once ``steps * dt >= duration``: 60 steps for 0.25 s and 24 for 0.1 s at 240 Hz.
Each event kind is *active* while its criterion holds; an event counts once per **entry** (the step
it becomes active, a rising edge, as collisions count), so a UGV stuck for 10 s is one stall, and it
counts again after the criterion has cleared (progress resumed or the command stopped; tilt back
within the limit; the wheel or chassis contact state changed back).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence

import numpy as np

STALL_WINDOW_S = 2.0  # [s] the stall's sliding window
STALL_MIN_M = 0.10  # [m] less progress than this over the window is a stall ...
STALL_COMMANDED_M = 0.20  # [m] ... when the commanded forward travel over the window is at least this
TIP_DEG = 40.0  # [deg] the body's up axis further than this from vertical is a tip
WHEEL_LOSS_S = 0.25  # [s] a driven wheel without terrain contact this long in a row
BODY_CONTACT_S = 0.1  # [s] the chassis touching the terrain this long in a row
CONTACT_M = 0.001  # [m] a contact point at most this far apart is a touch (PyBullet reports points up to
#                    its contact threshold apart)

#: the event kinds, in the order of ``Score.physical_events`` / ``info["score"]["physical_events"]``
EVENT_KINDS = ("stall", "tip", "wheel_loss", "body_contact")


def no_events() -> dict[str, int]:
    """Zero entries of every kind."""
    return dict.fromkeys(EVENT_KINDS, 0)


def _steps_for(duration_s: float, dt_s: float) -> int:
    """The least number of steps n >= 1 with ``n * dt_s >= duration_s`` (in floating point, as a running
    count times the step compares)."""
    n = max(1, math.ceil(duration_s / dt_s))
    while n > 1 and (n - 1) * dt_s >= duration_s:
        n -= 1
    while n * dt_s < duration_s:
        n += 1
    return n


class PhysicalEventDetector:
    """Fed once per physics step; counts the entries of each event kind (:data:`EVENT_KINDS`).

    ``counts`` holds the entries so far, ``active`` which criteria hold at the last step, ``max_tilt_deg``
    the largest tilt seen. :meth:`update` returns the kinds entered at that step.
    """

    def __init__(self, dt_s: float) -> None:
        if not (dt_s > 0 and math.isfinite(dt_s)):
            raise ValueError(f"dt_s={dt_s!r} must be a positive time step [s]")
        self.dt_s = float(dt_s)
        self._window = int(round(STALL_WINDOW_S / self.dt_s))  # steps of the stall window
        self.counts = no_events()
        self.active = dict.fromkeys(EVENT_KINDS, False)
        self.max_tilt_deg = 0.0
        self.tilt_deg = 0.0
        self.steps = 0
        # the stall's history: (progress [m], commanded travel [m]) at the last window + 1 steps
        self._hist: deque[tuple[float, float]] = deque(maxlen=self._window + 1)
        self._progress_m = 0.0
        self._commanded_m = 0.0
        self._last_xy: tuple[float, float] | None = None
        self._wheel_off: list[int] = []
        self._body_on = 0
        self._any_active = False
        # the duration criteria in steps: the least n with n * dt >= the duration
        self._wheel_loss_steps = _steps_for(WHEEL_LOSS_S, self.dt_s)
        self._body_contact_steps = _steps_for(BODY_CONTACT_S, self.dt_s)

    def update(self, position_m: Sequence[float], rotation: Sequence[float] | np.ndarray,
               wheel_contacts: Sequence[bool], chassis_contact: bool, v_cmd_mps: float,
               progress_m: float | None = None) -> tuple[str, ...]:
        """One physics step's measurements; returns the event kinds entered at this step.

        ``position_m``: the base's (x, y[, z]) [m]; ``rotation``: its 3x3 rotation (body to world;
        an array or the 9 entries row by row); ``wheel_contacts``: per driven wheel, a terrain contact
        point <= :data:`CONTACT_M`; ``chassis_contact``: the chassis link likewise; ``v_cmd_mps``: the
        commanded linear speed [m/s] during the step; ``progress_m``: the caller's own path coordinate
        [m] for the stall (None: the body's signed travel along its heading, see the module doc).
        """
        r = rotation.ravel().tolist() if isinstance(rotation, np.ndarray) else rotation
        if len(r) != 9:
            raise ValueError("rotation must be 3x3 (or its 9 entries row by row)")
        v = float(v_cmd_mps)
        self.steps += 1
        # tilt: the angle between the body's z axis (third column) and the world's z
        up = r[8]
        tilt = math.degrees(math.acos(up if -1.0 <= up <= 1.0 else math.copysign(1.0, up)))
        self.tilt_deg = tilt
        if tilt > self.max_tilt_deg:
            self.max_tilt_deg = tilt
        tip = tilt > TIP_DEG
        # wheels: consecutive steps without terrain contact, per wheel
        off = self._wheel_off
        if len(off) != len(wheel_contacts):
            off[:] = [0] * len(wheel_contacts)
        for i, on in enumerate(wheel_contacts):
            off[i] = 0 if on else off[i] + 1
        wheel_loss = bool(off) and max(off) >= self._wheel_loss_steps
        self._body_on = self._body_on + 1 if chassis_contact else 0
        body = self._body_on >= self._body_contact_steps
        # stall: progress and commanded travel over the last window
        if progress_m is None:
            x, y = position_m[0], position_m[1]
            last = self._last_xy
            if last is not None and v != 0.0:
                hx, hy = r[0], r[3]  # the body's x axis (heading) in the world's xy
                norm = math.hypot(hx, hy)
                if norm > 1e-9:
                    step = ((x - last[0]) * hx + (y - last[1]) * hy) / norm
                    self._progress_m += step if v > 0 else -step
            self._last_xy = (x, y)
            prog = self._progress_m
        else:
            prog = float(progress_m)
        self._commanded_m += abs(v) * self.dt_s
        hist = self._hist
        hist.append((prog, self._commanded_m))
        stall = False
        if len(hist) > self._window:
            p0, c0 = hist[0]
            stall = prog - p0 < STALL_MIN_M and self._commanded_m - c0 >= STALL_COMMANDED_M - 1e-9
        if not (stall or tip or wheel_loss or body or self._any_active):
            return ()
        new = []
        active = self.active
        for kind, now in (("stall", stall), ("tip", tip), ("wheel_loss", wheel_loss), ("body_contact", body)):
            if now and not active[kind]:
                self.counts[kind] += 1
                new.append(kind)
            active[kind] = now
        self._any_active = stall or tip or wheel_loss or body
        return tuple(new)

    @property
    def any_event(self) -> bool:
        """At least one entry of any kind so far."""
        return any(v > 0 for v in self.counts.values())


__all__ = ["BODY_CONTACT_S", "CONTACT_M", "EVENT_KINDS", "STALL_COMMANDED_M", "STALL_MIN_M", "STALL_WINDOW_S",
           "TIP_DEG", "WHEEL_LOSS_S", "PhysicalEventDetector", "no_events"]
