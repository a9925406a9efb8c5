"""The PyBullet world of one env: the only module of ``envs`` that talks to pybullet.

:class:`Sim` owns one ``BulletClient`` (DIRECT, no GUI) at a time, a new one for every episode (see
:meth:`Sim.reset_world`), so two envs in one process, or two episodes of one env, never share state:
every call goes through ``self.client``, which passes its own client id. Bodies are looked up
by name (``sim.body("ugv")``); named getters (``ugv_pose()``, ``wheel_speeds_radps()``) read the
physics; ``render(camera)`` draws a :class:`~stereopath.envs.cameras.PinholeCamera` with TinyRenderer.
"""

from __future__ import annotations

import ctypes
import math
import os
import sys
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from importlib import resources
from pathlib import Path

import cv2
import numpy as np
import pybullet
from pybullet_utils import bullet_client

from stereopath.envs.cameras import PinholeCamera
from stereopath.envs.terrain import BOX_RGB, GOAL_RGB, Terrain

WHEEL_RADIUS_M = 0.07
WHEEL_TRACK_M = 0.37
BASE_HEIGHT_M = 0.10  # base_link origin above the ground when resting
MARKER_TOP_Z_M = 0.062 + 0.0005  # top quad above base_link origin
MARKER_SIDE_M = 0.27  # black square of the ArUco marker on the 0.32 m white quad
MARKER_QUAD_M = 0.32
WHEEL_MAX_TORQUE_NM = 12.0


@contextmanager
def _c_stdout_discarded() -> Iterator[None]:
    """Discard what C code writes to the process's stdout inside the block.

    pybullet's ``connect`` prints ``argv[0]=`` with C stdio on every call -- one line per env on the
    user's terminal or in their logs. Python's own ``sys.stdout`` is flushed first and C's buffers
    before the descriptor is restored, so nothing else is lost or reordered. Where stdout has no
    descriptor (some embedded or captured setups) nothing is redirected.
    """
    try:
        fd = sys.__stdout__.fileno() if sys.__stdout__ is not None else -1
    except (AttributeError, OSError, ValueError):
        fd = -1
    if fd < 0 or os.name != "posix":
        yield
        return
    sys.stdout.flush()
    libc = ctypes.CDLL(None)
    saved = os.dup(fd)
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), fd)
        yield
    finally:
        libc.fflush(None)
        os.dup2(saved, fd)
        os.close(saved)


def _connect(gui_size_px: tuple[int, int] | None = None) -> bullet_client.BulletClient:
    """A new DIRECT (headless) PyBullet client, its connect banner kept off stdout; with
    ``gui_size_px=(width, height)`` PyBullet's GUI window of that size instead."""
    with _c_stdout_discarded():
        if gui_size_px is None:
            return bullet_client.BulletClient(connection_mode=pybullet.DIRECT)
        w, h = gui_size_px
        try:
            client = bullet_client.BulletClient(connection_mode=pybullet.GUI,
                                                options=f"--width={int(w)} --height={int(h)}")
        except pybullet.error as err:
            raise RuntimeError(f"could not open PyBullet's GUI ({err}); PyBullet allows one GUI client "
                               "per process: close the other human-mode env first") from err
        client.configureDebugVisualizer(pybullet.COV_ENABLE_GUI, 0)
        return client


class Sim:
    """One physics world, one client at a time (a new one per episode). ``close()`` is idempotent."""

    def __init__(self, physics_hz: int, gui_size_px: tuple[int, int] | None = None) -> None:
        """``gui_size_px=(width, height)`` opens PyBullet's GUI window of that size instead of the
        headless DIRECT client (PyBullet allows one GUI client per process)."""
        self.gui = gui_size_px is not None
        self.client = _connect(gui_size_px)
        self._built = False  # a world was built on this client (the next reset_world reconnects)
        self.physics_hz = physics_hz
        self._bodies: dict[str, int] = {}
        self._joints: dict[str, int] = {}
        self._closed = False
        self._marker_rgb: np.ndarray | None = None
        self._marker_id: int | None = None

    # --- world building ------------------------------------------------------------------------
    def reset_world(self) -> None:
        """An empty world: a new physics client for every episode after the first.

        PyBullet's renderer keeps every texture it loaded for the life of the client, keyed by file
        name, and ``resetSimulation`` does not clear it: reloading a rewritten ``ground.png`` gave
        the first episode's pixels again (``reset(seed)`` depended on the history), and a new name per
        episode grew the cache by ~0.4 MB per reset. A fresh client per episode (~10 ms) starts with
        an empty cache and frees the previous one: nothing of an episode survives into the next.
        The GUI keeps its client (its window); its textures never share a name (each is written in
        a directory of its own, see ``_load_texture``), so it renders the right scene but its cache grows.
        """
        if self._closed:
            raise RuntimeError("the simulation is closed")
        if self._built and not self.gui:
            self.client.disconnect()
            self.client = _connect()
        self._built = True
        c = self.client
        c.resetSimulation()
        c.setGravity(0, 0, -9.81)
        c.setTimeStep(1.0 / self.physics_hz)
        c.setPhysicsEngineParameter(numSolverIterations=10, deterministicOverlappingPairs=1)
        self._bodies.clear()
        self._joints.clear()

    def body(self, name: str) -> int:
        try:
            return self._bodies[name]
        except KeyError:
            raise KeyError(f"no body named {name!r}; have {sorted(self._bodies)}") from None

    def body_names(self) -> list[str]:
        return sorted(self._bodies)

    def load_terrain(self, terrain: Terrain) -> None:
        c = self.client
        h = np.ascontiguousarray(terrain.heights_m, dtype=np.float64)
        rows, cols = h.shape
        cell = terrain.cell_size_m
        zmid = 0.5 * (float(h.min()) + float(h.max()))
        shape = c.createCollisionShape(
            shapeType=pybullet.GEOM_HEIGHTFIELD, meshScale=[cell, cell, 1.0],
            heightfieldData=h.reshape(-1).tolist(), numHeightfieldRows=cols, numHeightfieldColumns=rows,
        )
        # the heightfield's own visual mesh carries the texture once across the whole field (planar
        # UVs), so one texture covers ground, hills and pits alike
        size_x, size_y = (cols - 1) * cell, (rows - 1) * cell
        center = (terrain.origin_m[0] + size_x / 2, terrain.origin_m[1] + size_y / 2, zmid)
        body = c.createMultiBody(0, shape, basePosition=center)
        # the heightfield maps the texture rotated by 180 deg (row 0 south, column 0 east); rotate it so
        # that texture row 0 lies north (+y, the image top) and column 0 west, as the drone sees it
        tex = self._load_texture("ground.png", terrain.texture_rgb[::-1, ::-1])
        c.changeVisualShape(body, -1, textureUniqueId=tex, rgbaColor=[1, 1, 1, 1])
        c.changeDynamics(body, -1, lateralFriction=1.0)
        self._bodies["terrain"] = body
        for i, box in enumerate(terrain.boxes):
            half = [box.size_xy_m[0] / 2, box.size_xy_m[1] / 2, box.height_m / 2]
            col = c.createCollisionShape(pybullet.GEOM_BOX, halfExtents=half)
            rgba = [ch / 255.0 for ch in BOX_RGB] + [1.0]
            vis = c.createVisualShape(pybullet.GEOM_BOX, halfExtents=half, rgbaColor=rgba)
            ground = float(terrain.height_at(np.array(box.center_xy_m)[None])[0])
            pos = [box.center_xy_m[0], box.center_xy_m[1], ground + box.height_m / 2 - 0.01]
            orn = c.getQuaternionFromEuler([0, 0, box.yaw_rad])
            self._bodies[f"box_{i}"] = c.createMultiBody(0, col, vis, basePosition=pos, baseOrientation=orn)
        discs = [("goal", terrain.goal_xy_m, terrain.goal_radius_m, GOAL_RGB)]
        discs += [(f"distractor_{i}", d.center_xy_m, d.radius_m, d.rgb) for i, d in enumerate(terrain.distractors)]
        for name, xy, radius, rgb in discs:
            ground = float(terrain.height_at(np.array(xy)[None])[0])
            vis = c.createVisualShape(pybullet.GEOM_CYLINDER, radius=radius, length=0.004,
                                      rgbaColor=[ch / 255.0 for ch in rgb] + [1.0])
            self._bodies[name] = c.createMultiBody(0, -1, vis, basePosition=[xy[0], xy[1], ground + 0.003])

    def load_drone(self, position_m: np.ndarray) -> None:
        """A visual quadrotor hovering just above the stereo rig (outside the cameras' near plane)."""
        c = self.client
        vis = c.createVisualShape(pybullet.GEOM_BOX, halfExtents=[0.6, 0.08, 0.03], rgbaColor=[0.1, 0.1, 0.1, 1])
        pos = np.asarray(position_m, float) + np.array([0, 0, 0.6])
        self._bodies["drone"] = c.createMultiBody(0, -1, vis, basePosition=pos.tolist())

    def _load_texture(self, name: str, rgb: np.ndarray) -> int:
        """Load ``rgb`` ((H, W, 3) uint8) as a texture of this client; no file is left behind.

        PyBullet loads textures only from files: the PNG lives in a ``stereopath_*`` temporary
        directory only between its write and ``loadTexture`` (PyBullet keeps the pixels), so an env
        that is never closed, or a killed process, leaves nothing in the temporary directory (at most
        this one file if killed in between).
        """
        rgb = np.ascontiguousarray(rgb, dtype=np.uint8)
        with tempfile.TemporaryDirectory(prefix="stereopath_") as tmp:
            path = Path(tmp) / name
            cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, 1])
            return self.client.loadTexture(str(path))

    def _marker_texture(self, marker_id: int) -> np.ndarray:
        if self._marker_rgb is None or self._marker_id != marker_id:
            img = marker_quad_image(marker_id)
            # the quad's v axis runs along the UGV's +y and texture row 0 is sampled at v = 1, so the
            # marker reads upright from above when the UGV's yaw is 0
            self._marker_rgb, self._marker_id = np.repeat(img[:, :, None], 3, axis=2), marker_id
        return self._marker_rgb

    def load_ugv(self, xy_m: tuple[float, float], yaw_rad: float, ground_z_m: float, marker_id: int) -> None:
        c = self.client
        with resources.as_file(resources.files("stereopath.assets")) as assets_dir:
            urdf = Path(assets_dir) / "ugv.urdf"
            ugv = c.loadURDF(str(urdf), basePosition=[xy_m[0], xy_m[1], ground_z_m + BASE_HEIGHT_M + 0.005],
                             baseOrientation=c.getQuaternionFromEuler([0, 0, yaw_rad]),
                             flags=pybullet.URDF_USE_INERTIA_FROM_FILE)
        self._bodies["ugv"] = ugv
        for j in range(c.getNumJoints(ugv)):
            info = c.getJointInfo(ugv, j)
            self._joints[info[1].decode()] = j
            link_name = info[12].decode()
            self._joints["link:" + link_name] = j
        for wheel in ("left_wheel_joint", "right_wheel_joint"):
            c.setJointMotorControl2(ugv, self._joints[wheel], pybullet.VELOCITY_CONTROL, targetVelocity=0.0,
                                    force=WHEEL_MAX_TORQUE_NM)
            c.changeDynamics(ugv, self._joints[wheel], lateralFriction=1.0, rollingFriction=0.0)
        c.changeDynamics(ugv, self._joints["link:caster"], lateralFriction=0.0, rollingFriction=0.0,
                         spinningFriction=0.0)
        tex = self._load_texture("marker.png", self._marker_texture(marker_id))
        c.changeVisualShape(ugv, self._joints["link:marker_top"], textureUniqueId=tex, rgbaColor=[1, 1, 1, 1])

    # --- named getters and actuators -----------------------------------------------------------
    def ugv_pose(self) -> np.ndarray:
        """(x, y, z, roll, pitch, yaw) of the UGV's base_link frame (the chassis centre) [m, rad].

        PyBullet reports the base's centre of mass; the URDF puts it 4 cm behind the chassis centre,
        so the link frame is recovered with the inertial offset.
        """
        ugv = self.body("ugv")
        pos, orn = self.client.getBasePositionAndOrientation(ugv)
        rot = np.array(self.client.getMatrixFromQuaternion(orn), dtype=float).reshape(3, 3)
        com_offset = np.asarray(self.client.getDynamicsInfo(ugv, -1)[3], dtype=float)
        link = np.asarray(pos, dtype=float) - rot @ com_offset
        rpy = self.client.getEulerFromQuaternion(orn)
        return np.array([*link, *rpy], dtype=float)

    def ugv_rotation(self) -> np.ndarray:
        _, orn = self.client.getBasePositionAndOrientation(self.body("ugv"))
        return np.array(self.client.getMatrixFromQuaternion(orn), dtype=float).reshape(3, 3)

    def ugv_base_velocity(self) -> tuple[np.ndarray, np.ndarray]:
        """Linear [m/s] and angular [rad/s] velocity of the UGV base in the world frame."""
        lin, ang = self.client.getBaseVelocity(self.body("ugv"))
        return np.asarray(lin, dtype=float), np.asarray(ang, dtype=float)

    def wheel_speeds_radps(self) -> tuple[float, float]:
        ugv = self.body("ugv")
        left = self.client.getJointState(ugv, self._joints["left_wheel_joint"])[1]
        right = self.client.getJointState(ugv, self._joints["right_wheel_joint"])[1]
        return float(left), float(right)

    def set_wheel_speeds_radps(self, left: float, right: float) -> None:
        ugv = self.body("ugv")
        for joint, target in (("left_wheel_joint", left), ("right_wheel_joint", right)):
            self.client.setJointMotorControl2(ugv, self._joints[joint], pybullet.VELOCITY_CONTROL,
                                              targetVelocity=target, force=WHEEL_MAX_TORQUE_NM)

    def step(self, n: int = 1) -> None:
        for _ in range(n):
            self.client.stepSimulation()

    def touching(self, a: str, b: str) -> bool:
        return len(self.client.getContactPoints(self.body(a), self.body(b))) > 0

    def render(self, camera: PinholeCamera) -> np.ndarray:
        """RGB uint8 image (H, W, 3) with flat (ambient-only) lighting and no shadows."""
        w, h, rgba, _, _ = self.client.getCameraImage(
            camera.width_px, camera.height_px, viewMatrix=camera.view_matrix_gl(),
            projectionMatrix=camera.projection_matrix_gl(), renderer=pybullet.ER_TINY_RENDERER,
            flags=pybullet.ER_NO_SEGMENTATION_MASK, shadow=0, lightAmbientCoeff=1.0,
            lightDiffuseCoeff=0.0, lightSpecularCoeff=0.0,
        )
        img = np.asarray(rgba, dtype=np.uint8).reshape(h, w, 4)
        return np.ascontiguousarray(img[:, :, :3])

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self.client.disconnect()
        except pybullet.error:
            pass


def marker_quad_image(marker_id: int, px_per_cell: int = 16) -> np.ndarray:
    """The UGV's top quad as a grey image: the ArUco DICT_4X4_50 marker (``MARKER_SIDE_M``) centred on
    white (``MARKER_QUAD_M``), ``px_per_cell`` pixels per marker cell (4x4 bits + a 1-cell border)."""
    side = 6 * px_per_cell
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    marker = cv2.aruco.generateImageMarker(dictionary, marker_id, side)
    quad = int(round(side * MARKER_QUAD_M / MARKER_SIDE_M))
    img = np.full((quad, quad), 255, np.uint8)
    o = (quad - side) // 2
    img[o:o + side, o:o + side] = marker
    return img


def wheel_targets(v_mps: float, omega_radps: float) -> tuple[float, float]:
    """Wheel angular velocities [rad/s] (left, right) for body velocity (v, omega)."""
    left = (v_mps - omega_radps * WHEEL_TRACK_M / 2) / WHEEL_RADIUS_M
    right = (v_mps + omega_radps * WHEEL_TRACK_M / 2) / WHEEL_RADIUS_M
    return left, right


def body_velocity(left_radps: float, right_radps: float) -> tuple[float, float]:
    """Body (v [m/s], omega [rad/s]) from wheel angular velocities."""
    v = WHEEL_RADIUS_M * (left_radps + right_radps) / 2
    omega = WHEEL_RADIUS_M * (right_radps - left_radps) / WHEEL_TRACK_M
    return v, omega


def yaw_of(rotation: np.ndarray) -> float:
    return math.atan2(rotation[1, 0], rotation[0, 0])
