"""Typed failures of perception.

Perception separates two kinds of failure:

* bad *inputs* (mismatched image sizes, wrong dtype, empty images, a calibration with a
  non-positive focal length or baseline) raise :class:`ValueError` naming the problem;
* things perception could not *find* (no marker, no goal circle, too few valid disparities) are
  results, not crashes: :func:`stereopath.perception.perceive` records them in the scene model's status, and
  the accessors :meth:`perception.SceneModel.require_start` / ``require_goal`` /
  ``require_stereo`` raise the typed exceptions below with the recorded reason.
"""

from __future__ import annotations


class PerceptionError(RuntimeError):
    """Base class of the things perception could not find; ``reason`` says why."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


class MarkerNotFoundError(PerceptionError):
    """The UGV's ArUco marker (the start) was not detected."""


class GoalNotFoundError(PerceptionError):
    """No circle of the goal's colour and radius band was detected."""


class InsufficientDisparityError(PerceptionError):
    """Too few pixels of the arena got a valid disparity for a height map."""
