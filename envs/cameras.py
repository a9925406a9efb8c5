"""Pinhole cameras of the drone's stereo rig.

Conventions (docs/CONVENTIONS.md): OpenCV camera frame (x right, y down, z along the optical axis),
pixel centres at integer coordinates. The rig looks straight down; image columns grow with world +x
and rows with world -y. The OpenGL matrices that PyBullet's renderer wants are derived from K and the
camera pose, so the images PyBullet renders obey exactly the K handed to perception.

Reference: R. Hartley and A. Zisserman, *Multiple View Geometry in Computer Vision*, 2nd ed., ch. 6
(the finite projective camera); the OpenGL projection from intrinsics follows the usual derivation
of normalised device coordinates from pixel coordinates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: rotation from the OpenCV camera frame to the world for a camera looking straight down, image top = +y
R_WORLD_FROM_NADIR_CAM = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]])


def rotation_xyz(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """Rotation matrix R = Rz(yaw) @ Ry(pitch) @ Rx(roll)."""
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


@dataclass(frozen=True)
class PinholeCamera:
    """A pinhole camera: intrinsics, image size and camera-to-world pose (OpenCV camera frame)."""

    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float
    width_px: int
    height_px: int
    pose_world: np.ndarray  # 4x4 camera-to-world
    near_m: float = 0.5
    far_m: float = 100.0

    @property
    def K(self) -> np.ndarray:  # noqa: N802 (the conventional name)
        return np.array([[self.fx_px, 0.0, self.cx_px], [0.0, self.fy_px, self.cy_px], [0.0, 0.0, 1.0]])

    @property
    def position_m(self) -> np.ndarray:
        return self.pose_world[:3, 3].copy()

    def crop(self, u0_px: int, v0_px: int, width_px: int, height_px: int) -> PinholeCamera:
        """The camera that sees only the window [u0, u0+w) x [v0, v0+h) of this camera's sensor."""
        return PinholeCamera(self.fx_px, self.fy_px, self.cx_px - u0_px, self.cy_px - v0_px, width_px,
                             height_px, self.pose_world, self.near_m, self.far_m)

    # --- OpenGL matrices for pybullet.getCameraImage (column-major flattened) --------------------
    def view_matrix_gl(self) -> list[float]:
        """World-to-eye matrix, where the OpenGL eye frame is the camera frame with y and z negated."""
        t_we = self.pose_world @ np.diag([1.0, -1.0, -1.0, 1.0])
        view = np.linalg.inv(t_we)
        return view.T.reshape(-1).tolist()

    def projection_matrix_gl(self) -> list[float]:
        """Projection matching K exactly for PyBullet's TinyRenderer.

        TinyRenderer samples pixel (i, j) of its bottom-up framebuffer at the continuous point (i, j),
        not at the pixel centre, and returns the rows top-down. So an image pixel (u, v) sees
        x_ndc = 2 u / W - 1 and y_ndc = 1 - 2 (v + 1) / H (measured: the other convention put every
        rendered point half a pixel right and up of where K projects it).
        """
        w, h, n, f = self.width_px, self.height_px, self.near_m, self.far_m
        p = np.zeros((4, 4))
        p[0, 0] = 2.0 * self.fx_px / w
        p[0, 2] = 1.0 - 2.0 * self.cx_px / w
        p[1, 1] = 2.0 * self.fy_px / h
        p[1, 2] = 2.0 * (self.cy_px + 1.0) / h - 1.0
        p[2, 2] = -(f + n) / (f - n)
        p[2, 3] = -2.0 * f * n / (f - n)
        p[3, 2] = -1.0
        return p.T.reshape(-1).tolist()

    # --- geometry ---------------------------------------------------------------------------------
    def project(self, points_world: np.ndarray) -> np.ndarray:
        """Pixel coordinates (N, 2) of world points (N, 3); points behind the camera give NaN."""
        pts = np.atleast_2d(np.asarray(points_world, dtype=float))
        r, t = self.pose_world[:3, :3], self.pose_world[:3, 3]
        pc = (pts - t) @ r  # world -> camera: R^T (p - t)
        z = pc[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = self.cx_px + self.fx_px * pc[:, 0] / z
            v = self.cy_px + self.fy_px * pc[:, 1] / z
        out = np.stack([u, v], axis=1)
        out[z <= 0] = np.nan
        return out

    def depth_to_world(self, u_px: np.ndarray, v_px: np.ndarray, depth_m: np.ndarray) -> np.ndarray:
        """World points (..., 3) of pixels (u, v) at optical-axis depth z."""
        xc = (np.asarray(u_px, float) - self.cx_px) / self.fx_px * depth_m
        yc = (np.asarray(v_px, float) - self.cy_px) / self.fy_px * depth_m
        pc = np.stack([xc, yc, np.asarray(depth_m, float) * np.ones_like(xc)], axis=-1)
        return pc @ self.pose_world[:3, :3].T + self.pose_world[:3, 3]


def nadir_camera(position_m: np.ndarray, fov_deg: float, width_px: int, height_px: int,
                 rotation_error: np.ndarray | None = None) -> PinholeCamera:
    """A camera at ``position_m`` looking straight down (vertical FOV ``fov_deg``), square pixels."""
    fy = (height_px / 2.0) / math.tan(math.radians(fov_deg) / 2.0)
    pose = np.eye(4)
    rot = R_WORLD_FROM_NADIR_CAM if rotation_error is None else rotation_error @ R_WORLD_FROM_NADIR_CAM
    pose[:3, :3] = rot
    pose[:3, 3] = np.asarray(position_m, dtype=float)
    return PinholeCamera(fy, fy, (width_px - 1) / 2.0, (height_px - 1) / 2.0, width_px, height_px, pose)


@dataclass(frozen=True)
class StereoRig:
    """Left/right nadir cameras, horizontal baseline along world x (left at -B/2)."""

    left: PinholeCamera
    right: PinholeCamera
    baseline_m: float

    def calibration(self) -> dict:
        """The calibration handed to perception (``info["calibration"]``); plain numbers and arrays."""
        k = self.left.K
        return {
            "K": k,
            "fx": float(k[0, 0]), "fy": float(k[1, 1]), "cx": float(k[0, 2]), "cy": float(k[1, 2]),
            "baseline_m": float(self.baseline_m),
            "image_size": (int(self.left.width_px), int(self.left.height_px)),
            "camera_height_m": float(self.left.pose_world[2, 3]),
            "left_pose": self.left.pose_world.copy(),
            "right_pose": self.right.pose_world.copy(),
        }


def make_rig(center_m: np.ndarray, baseline_m: float, fov_deg: float, width_px: int, height_px: int) -> StereoRig:
    c = np.asarray(center_m, dtype=float)
    off = np.array([baseline_m / 2.0, 0.0, 0.0])
    return StereoRig(nadir_camera(c - off, fov_deg, width_px, height_px),
                     nadir_camera(c + off, fov_deg, width_px, height_px), baseline_m)
