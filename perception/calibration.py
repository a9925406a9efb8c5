"""The stereo calibration and the pixel <-> world transform of the left camera.

Pinhole model of Hartley & Zisserman, *Multiple View Geometry*, 2nd ed., ch. 6, with the OpenCV
camera frame (x right, y down, z along the optical axis) and the conventions of
docs/CONVENTIONS.md: a rectified pair whose right camera sits at +baseline along the left camera's
x axis, disparity d = u_left - u_right = f B / z.

The calibration is a plain dict (the env's ``info["calibration"]`` or the CLI's CALIB.json) with
``fx, fy, cx, cy`` (or ``K``), ``baseline_m`` and optionally ``image_size`` (W, H),
``camera_height_m``, ``left_pose`` (4x4 camera-to-world) and a disparity range
(``min_disparity``, ``num_disparities``) and ``doffs_px``. Without ``left_pose`` the left camera is taken
to look straight down from (-B/2, 0, camera_height_m), the env's rig. ``right_pose`` (the env's dict has
it) is accepted and not read: the rectified model puts the right camera at +baseline. Any other key is
refused, naming it (a misspelt ``baselin_m`` would otherwise be ignored), and so is a ``K`` given with
fx, fy, cx, cy that it contradicts (or a ``K`` with skew or a last row other than 0 0 1).

``doffs_px`` is Middlebury's principal-point offset cx_right - cx_left of the rectified pair (0 when
both share one principal point, as in the env, KITTI and OpenCV's ``CALIB_ZERO_DISPARITY``):
depth is z = f B / (d + doffs). Calibration files in other formats (Middlebury, KITTI, OpenCV
stereo YAML) are read by :mod:`stereopath.perception.calib_formats`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

#: the keys a calibration dict may have (:meth:`StereoCalibration.from_dict` refuses others)
CALIBRATION_KEYS = ("fx", "fy", "cx", "cy", "K", "baseline_m", "image_size", "camera_height_m", "left_pose",
                    "right_pose", "min_disparity", "num_disparities", "doffs_px")

#: camera-to-world rotation of a camera looking straight down with the image top towards +y
R_WORLD_FROM_NADIR = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])
R_WORLD_FROM_NADIR.setflags(write=False)


def _positive(cal: Mapping[str, Any], key: str) -> float:
    if isinstance(cal[key], bool):
        raise ValueError(f"calibration {key!r} must be a number, got {cal[key]!r}")
    try:
        value = float(cal[key])
    except (TypeError, ValueError):
        raise ValueError(f"calibration {key!r} must be a number, got {cal[key]!r}") from None
    if not math.isfinite(value) or value <= 0.0:
        raise ValueError(f"calibration {key!r} must be finite and > 0, got {value!r}")
    return value


def _finite(cal: Mapping[str, Any], key: str) -> float:
    if isinstance(cal[key], bool):
        raise ValueError(f"calibration {key!r} must be a number, got {cal[key]!r}")
    try:
        value = float(cal[key])
    except (TypeError, ValueError):
        raise ValueError(f"calibration {key!r} must be a number, got {cal[key]!r}") from None
    if not math.isfinite(value):
        raise ValueError(f"calibration {key!r} must be finite, got {value!r}")
    return value


def _is_int(value: Any) -> bool:
    """An integer (or an integral float), not a bool."""
    if isinstance(value, bool):
        return False
    if isinstance(value, (int, np.integer)):
        return True
    return isinstance(value, (float, np.floating)) and math.isfinite(value) and float(value).is_integer()


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))


def _matrix(cal: Mapping[str, Any], key: str) -> np.ndarray:
    try:
        return np.asarray(cal[key], dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"calibration {key!r} must be a matrix of numbers, got {cal[key]!r}") from None


@dataclass(frozen=True)
class StereoCalibration:
    """A validated rectified-stereo calibration (see the module docstring for the dict keys)."""

    fx: float
    fy: float
    cx: float
    cy: float
    baseline_m: float
    image_size: tuple[int, int] | None  # (W, H)
    camera_height_m: float | None
    left_pose: np.ndarray | None  # 4x4 camera-to-world of the left camera, as given
    min_disparity: int | None = None
    num_disparities: int | None = None
    doffs_px: float = 0.0  # principal-point offset cx_right - cx_left [px]: z = f B / (d + doffs)

    @classmethod
    def from_dict(cls, cal: Mapping[str, Any]) -> StereoCalibration:
        if not isinstance(cal, Mapping):
            raise ValueError(f"calibration must be a dict, got {type(cal).__name__}")
        unknown = [key for key in cal if key not in CALIBRATION_KEYS]
        if unknown:
            import difflib

            close = difflib.get_close_matches(str(unknown[0]), CALIBRATION_KEYS, n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ValueError(f"calibration key {unknown[0]!r} is not one the calibration reads{hint}; allowed: "
                             + ", ".join(CALIBRATION_KEYS))
        if "K" in cal:
            k = _matrix(cal, "K")
            if k.shape != (3, 3) or not np.all(np.isfinite(k)):
                raise ValueError(f"calibration 'K' must be a finite 3x3 matrix, got shape {k.shape}")
            if k[0, 1] != 0.0 or k[1, 0] != 0.0 or not np.array_equal(k[2], [0.0, 0.0, 1.0]):
                raise ValueError(f"calibration 'K'={k.tolist()}: must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] "
                                 "(no skew)")
            from_k = {"fx": k[0, 0], "fy": k[1, 1], "cx": k[0, 2], "cy": k[1, 2]}
            for key, value in from_k.items():  # given twice: they must agree (to rounding)
                if key in cal and _is_number(cal[key]) and not math.isclose(float(cal[key]), float(value),
                                                                            rel_tol=1e-9, abs_tol=1e-9):
                    raise ValueError(f"calibration {key!r}={cal[key]!r} contradicts 'K' (which has {key} = "
                                     f"{float(value)!r}); give one of them, or both alike")
            cal = {**from_k, **cal}
        missing = [k for k in ("fx", "fy", "cx", "cy", "baseline_m") if k not in cal]
        if missing:
            raise ValueError(f"calibration lacks {missing} (needs fx, fy, cx, cy or K, and baseline_m)")
        fx, fy = _positive(cal, "fx"), _positive(cal, "fy")
        cx, cy = _finite(cal, "cx"), _finite(cal, "cy")
        baseline = _positive(cal, "baseline_m")
        size = None
        if cal.get("image_size") is not None:
            s = cal["image_size"]
            if (not isinstance(s, (list, tuple)) or len(s) != 2
                    or not all(_is_int(v) and int(v) > 0 for v in s)):
                raise ValueError(f"calibration 'image_size' must be [W, H], two positive integers, got {s!r}")
            size = (int(s[0]), int(s[1]))
        height = _positive(cal, "camera_height_m") if cal.get("camera_height_m") is not None else None
        pose = None
        if cal.get("left_pose") is not None:
            pose = _matrix(cal, "left_pose")
            if pose.shape != (4, 4) or not np.all(np.isfinite(pose)):
                raise ValueError(f"calibration 'left_pose' must be a finite 4x4 matrix, got shape {pose.shape}")
            rot = pose[:3, :3]
            if not np.allclose(rot @ rot.T, np.eye(3), atol=1e-6):
                raise ValueError("calibration 'left_pose' rotation is not orthonormal")
        min_d = num_d = None
        for key in ("min_disparity", "num_disparities"):
            if cal.get(key) is not None and not _is_int(cal[key]):
                raise ValueError(f"calibration {key!r} must be an integer, got {cal[key]!r}")
        if cal.get("min_disparity") is not None:
            min_d = int(cal["min_disparity"])
        if cal.get("num_disparities") is not None:
            num_d = int(cal["num_disparities"])
            if num_d <= 0 or num_d % 16:
                raise ValueError(f"calibration 'num_disparities'={num_d} must be a positive multiple of 16")
        doffs = _finite(cal, "doffs_px") if cal.get("doffs_px") is not None else 0.0
        return cls(fx, fy, cx, cy, baseline, size, height, pose, min_d, num_d, doffs)

    @property
    def K(self) -> np.ndarray:  # noqa: N802 (the conventional name)
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy,
                               "baseline_m": self.baseline_m}
        if self.image_size is not None:
            out["image_size"] = list(self.image_size)
        if self.camera_height_m is not None:
            out["camera_height_m"] = self.camera_height_m
        if self.left_pose is not None:
            out["left_pose"] = self.left_pose.tolist()
        if self.min_disparity is not None:
            out["min_disparity"] = self.min_disparity
        if self.num_disparities is not None:
            out["num_disparities"] = self.num_disparities
        if self.doffs_px != 0.0:
            out["doffs_px"] = self.doffs_px
        return out


@dataclass(frozen=True)
class PixelWorldTransform:
    """Left-camera pixel <-> world metres.

    ``pose`` is the left camera's 4x4 camera-to-world transform (OpenCV camera frame). fx * baseline
    turns disparity into depth along the optical axis: z = fx B / (d + doffs_px).
    """

    fx: float
    fy: float
    cx: float
    cy: float
    baseline_m: float
    pose: np.ndarray
    doffs_px: float = 0.0  # see StereoCalibration.doffs_px

    @classmethod
    def from_calibration(cls, cal: StereoCalibration, camera_height_m: float) -> PixelWorldTransform:
        if cal.left_pose is not None:
            pose = cal.left_pose.copy()
        else:
            pose = np.eye(4)
            pose[:3, :3] = R_WORLD_FROM_NADIR
            pose[:3, 3] = (-cal.baseline_m / 2.0, 0.0, camera_height_m)
        return cls(cal.fx, cal.fy, cal.cx, cal.cy, cal.baseline_m, pose, cal.doffs_px)

    @property
    def rotation(self) -> np.ndarray:
        return self.pose[:3, :3]

    @property
    def position_m(self) -> np.ndarray:
        return self.pose[:3, 3]

    def depth_from_disparity(self, disparity_px: np.ndarray) -> np.ndarray:
        """z = fx B / (d + doffs) [m]; NaN where d + doffs is not a positive finite number."""
        d = np.asarray(disparity_px, dtype=np.float64) + self.doffs_px
        with np.errstate(divide="ignore", invalid="ignore"):
            z = self.fx * self.baseline_m / d
        return np.where(np.isfinite(d) & (d > 0), z, np.nan)

    def disparity_from_depth(self, depth_m: np.ndarray) -> np.ndarray:
        """d = fx B / z - doffs [px]."""
        return self.fx * self.baseline_m / np.asarray(depth_m, dtype=np.float64) - self.doffs_px

    def rays(self, uv_px: np.ndarray) -> np.ndarray:
        """World directions (N, 3) of pixels, scaled so that one unit is one metre of optical-axis depth."""
        uv = np.atleast_2d(np.asarray(uv_px, dtype=np.float64))
        rc = np.stack([(uv[:, 0] - self.cx) / self.fx, (uv[:, 1] - self.cy) / self.fy,
                       np.ones(len(uv))], axis=1)
        return rc @ self.rotation.T

    def pixel_to_world(self, uv_px: np.ndarray, depth_m: np.ndarray) -> np.ndarray:
        """World points (N, 3) of pixels (N, 2) at optical-axis depths (N,)."""
        rays = self.rays(uv_px)
        z = np.broadcast_to(np.asarray(depth_m, dtype=np.float64), (len(rays),))
        return rays * z[:, None] + self.position_m

    def pixel_to_plane(self, uv_px: np.ndarray, plane: tuple[float, float, float] | float = 0.0) -> np.ndarray:
        """World points (N, 3) where pixels' rays meet the surface Z = a + b x + c y (or Z = const).

        Rays parallel to the surface give NaN.
        """
        a, b, c = (float(plane), 0.0, 0.0) if np.isscalar(plane) else tuple(float(v) for v in plane)
        rays = self.rays(uv_px)
        p = self.position_m
        # solve p_z + t r_z = a + b (p_x + t r_x) + c (p_y + t r_y)
        denom = rays[:, 2] - b * rays[:, 0] - c * rays[:, 1]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (a + b * p[0] + c * p[1] - p[2]) / denom
        t = np.where((np.abs(denom) > 1e-12) & (t > 0), t, np.nan)
        return rays * t[:, None] + p

    def world_to_pixel(self, xyz_m: np.ndarray) -> np.ndarray:
        """Pixel coordinates (N, 2) of world points (N, 3); points behind the camera give NaN."""
        pts = np.atleast_2d(np.asarray(xyz_m, dtype=np.float64))
        pc = (pts - self.position_m) @ self.rotation
        z = pc[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = np.stack([self.cx + self.fx * pc[:, 0] / z, self.cy + self.fy * pc[:, 1] / z], axis=1)
        uv[z <= 0] = np.nan
        return uv

    def depth_of_world(self, xyz_m: np.ndarray) -> np.ndarray:
        """Optical-axis depth (N,) of world points."""
        pts = np.atleast_2d(np.asarray(xyz_m, dtype=np.float64))
        return ((pts - self.position_m) @ self.rotation)[:, 2]

    def ground_scale_m_per_px(self, ground_z_m: float = 0.0) -> float:
        """Metres on the ground per pixel at the image centre."""
        centre = self.pixel_to_plane(np.array([[self.cx, self.cy]]), ground_z_m)[0]
        depth = float(self.depth_of_world(centre[None])[0])
        return depth / self.fx

    def to_dict(self) -> dict[str, Any]:
        out = {"fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy, "baseline_m": self.baseline_m,
               "left_pose": self.pose.tolist()}
        if self.doffs_px != 0.0:
            out["doffs_px"] = self.doffs_px
        return out
