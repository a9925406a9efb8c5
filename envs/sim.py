"""The PyBullet world of one env: the only module of ``envs`` that talks to pybullet.

:class:`Sim` owns one ``BulletClient`` (DIRECT, no GUI) at a time, a new one for every episode (see
:meth:`Sim.reset_world`), so two envs in one process, or two episodes of one env, never share state:
every call goes through ``self.client``, which passes its own client id. Bodies are looked up
by name (``sim.body("ugv")``); named getters (``ugv_pose()``, ``wheel_speeds_radps()``,
``ugv_position_rotation()``, ``ugv_terrain_contacts()``, ``ugv_tilt_deg()``) read the physics;
``render(camera)`` draws a :class:`~stereopath.envs.cameras.PinholeCamera` with TinyRenderer.
"""

from __future__ import annotations

import ctypes
import math
import os
import sys
import tempfile
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from importlib import resources
from pathlib import Path

import cv2
import numpy as np
import pybullet
from pybullet_utils import bullet_client

from stereopath.envs.cameras import PinholeCamera, rotation_xyz
from stereopath.envs.physical_events import CONTACT_M
from stereopath.envs.terrain import BOX_RGB, GOAL_RGB, Terrain
from stereopath.envs.textures import bake_sun_shadows

WHEEL_RADIUS_M = 0.07
WHEEL_TRACK_M = 0.37
BASE_HEIGHT_M = 0.10  # base_link origin above the ground when resting
MARKER_TOP_Z_M = 0.062 + 0.0005  # top quad above base_link origin
MARKER_SIDE_M = 0.27  # black square of the ArUco marker on the 0.32 m white quad
MARKER_QUAD_M = 0.32
WHEEL_MAX_TORQUE_NM = 12.0
#: where the UGV rests on the ground, in its base_link frame [m]: below the two wheel spheres
#: (r = 0.07 m at y = +-0.185, z = -0.03) and the caster sphere (r = 0.035 m at x = -0.15, z = -0.065)
UGV_CONTACTS_XY_M = np.array([[0.0, 0.185], [0.0, -0.185], [-0.15, 0.0]])
DISC_LIFT_M = 0.004  # a draped disc's surface above the terrain's own surface [m]
SETTLE_MAX_S = 1.0  # the spawn's settling runs at most this long [s of simulated time]
SETTLE_SPEED_MPS = 0.015  # at rest: base speed below this [m/s] (the wheel motors creep, see Sim.settle_ugv) ...
SETTLE_RATE_RADPS = 0.01  # ... and angular rate below this [rad/s] ...
SETTLE_QUIET_STEPS = 12  # ... for this many consecutive physics steps
#: PyBullet's constraint-solver iterations per physics step: 50, not PyBullet's 10, so the wheel motors
#: hold the UGV at zero command on a slope (creep 1 mm/s instead of 16 mm/s at 15 deg; benchmarks/creep.py)
SOLVER_ITERATIONS = 50


def draped_disc_mesh(terrain: Terrain, center_xy_m: tuple[float, float], radius_m: float,
                     lift_m: float = DISC_LIFT_M) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A disc that follows the ground: (vertices (N, 3) relative to (x, y, 0), triangle indices, normals).

    Rings of vertices (spacing at most half a terrain cell and radius / 6, 64 around) at the terrain's
    bilinear height plus a lift: ``lift_m`` plus the largest bilinear "twist" |h00 - h01 - h10 + h11| / 2
    of the cells under the disc. Where the heightfield's two triangles of a cell and the bilinear
    surface differ (never on a plane), the disc still lies above both, so no slope or bump buries any
    of it. Triangles wind counter-clockwise seen from above.
    """
    cx, cy = float(center_xy_m[0]), float(center_xy_m[1])
    cell = terrain.cell_size_m
    n_rings = max(2, int(math.ceil(radius_m / min(0.5 * cell, radius_m / 6.0))))
    n_seg = 64
    rr = radius_m * np.arange(1, n_rings + 1) / n_rings
    ang = 2.0 * math.pi * np.arange(n_seg) / n_seg
    ring_xy = np.stack([np.outer(rr, np.cos(ang)).ravel(), np.outer(rr, np.sin(ang)).ravel()], axis=1)
    local_xy = np.vstack([[0.0, 0.0], ring_xy])
    world_xy = local_xy + np.array([cx, cy])
    h = terrain.heights_m
    rc = terrain.world_to_cell(np.array([[cx, cy]]))[0]
    pad = int(math.ceil(radius_m / cell)) + 1
    r0, r1 = max(rc[0] - pad, 0), min(rc[0] + pad + 1, h.shape[0])
    c0, c1 = max(rc[1] - pad, 0), min(rc[1] + pad + 1, h.shape[1])
    win = h[r0:r1, c0:c1]
    twist = 0.0
    if win.shape[0] > 1 and win.shape[1] > 1:
        twist = float(np.max(np.abs(win[:-1, :-1] - win[:-1, 1:] - win[1:, :-1] + win[1:, 1:]))) / 2.0
    z = terrain.height_at(world_xy) + lift_m + twist
    vertices = np.column_stack([local_xy, z])
    # normals from the terrain's gradient (central differences over a cell), for the sun's shading
    d = 0.5 * cell
    gx = (terrain.height_at(world_xy + [d, 0.0]) - terrain.height_at(world_xy - [d, 0.0])) / (2 * d)
    gy = (terrain.height_at(world_xy + [0.0, d]) - terrain.height_at(world_xy - [0.0, d])) / (2 * d)
    normals = np.column_stack([-gx, -gy, np.ones_like(gx)])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    tris = [(0, 1 + j, 1 + (j + 1) % n_seg) for j in range(n_seg)]  # the centre fan
    for i in range(n_rings - 1):  # quads between ring i and ring i + 1
        a0, b0 = 1 + i * n_seg, 1 + (i + 1) * n_seg
        for j in range(n_seg):
            k = (j + 1) % n_seg
            tris.append((a0 + j, b0 + j, b0 + k))
            tris.append((a0 + j, b0 + k, a0 + k))
    return vertices, np.asarray(tris, dtype=np.int64).ravel(), normals


def settled_pose_on_terrain(terrain: Terrain, xy_m: tuple[float, float], yaw_rad: float,
                            lift_m: float = 0.001) -> tuple[np.ndarray, tuple[float, float, float]]:
    """Base-link position [m] and (roll, pitch, yaw) [rad] of the UGV standing on the terrain at ``xy_m``.

    The plane through the terrain's heights under the two wheels and the caster
    (:data:`UGV_CONTACTS_XY_M` at the heading ``yaw_rad``; twice, the second time at the tilted pose's
    xy) is the body's ground: its normal is the body's z axis and the base sits ``BASE_HEIGHT_M`` along
    it above the plane, ``lift_m`` higher (physics then settles it, :meth:`Sim.settle_ugv`).
    """
    x, y = float(xy_m[0]), float(xy_m[1])
    roll = pitch = 0.0
    for _ in range(2):
        rot = rotation_xyz(roll, pitch, yaw_rad)
        pts = np.column_stack([UGV_CONTACTS_XY_M, np.full(3, -BASE_HEIGHT_M)]) @ rot.T
        pts_xy = pts[:, :2] + np.array([x, y])
        p = np.column_stack([pts_xy, terrain.height_at(pts_xy)])
        n = np.cross(p[1] - p[0], p[2] - p[0])
        n = n / np.linalg.norm(n) * (1.0 if n[2] > 0 else -1.0)
        # roll and pitch of R = Rz(yaw) Ry(pitch) Rx(roll) whose third column is n
        cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
        m = np.array([cy * n[0] + sy * n[1], -sy * n[0] + cy * n[1], n[2]])
        pitch = math.atan2(m[0], m[2])
        roll = math.asin(float(np.clip(-m[1], -1.0, 1.0)))
    foot = np.array([x, y]) - BASE_HEIGHT_M * n[:2]  # the plane's point below the base along n
    z_plane = p[0, 2] - (n[0] * (foot[0] - p[0, 0]) + n[1] * (foot[1] - p[0, 1])) / n[2]
    pos = np.array([x, y, z_plane + (BASE_HEIGHT_M + lift_m) * n[2]])
    return pos, (roll, pitch, yaw_rad)


class _MeshArguments:
    """The Python lists handed to ``createVisualShape(GEOM_MESH, vertices=..., indices=..., normals=...)``,
    kept for the life of the process and overwritten in place for every mesh.

    PyBullet (3.2.7) keeps two references to every sequence it reads a mesh from -- the vertex, index
    and normal lists and each vertex's and normal's own ``[x, y, z]`` row -- and never releases them
    (``sys.getrefcount`` of each grows by 2 per call; the numbers inside are not kept). Fresh lists per
    mesh therefore live for ever: about 0.4 MB per draped disc of the default scene, 1.1 MB per reset
    with the goal and two distractors (issue 26; ``benchmarks/soak.py``). Handing over the same list
    objects every time makes those references cost nothing, and PyBullet reads the same numbers, so
    the meshes (and the pixels) are unchanged. One instance per process (:data:`_MESH_ARGUMENTS`),
    its lock held from filling the lists until PyBullet has read them (envs in several threads).
    """

    def __init__(self) -> None:
        self.lock = threading.Lock()
        self.vertices: list[list[float]] = []
        self.normals: list[list[float]] = []
        self.indices: list[int] = []
        self._vertex_rows: list[list[float]] = []  # the rows, reused (each row's object never changes)
        self._normal_rows: list[list[float]] = []

    def fill(self, vertices: np.ndarray, indices: np.ndarray, normals: np.ndarray) -> None:
        """Overwrite the lists with this mesh ((N, 3) vertices and normals, flat triangle indices);
        call with :attr:`lock` held."""
        n = len(vertices)
        for rows in (self._vertex_rows, self._normal_rows):
            rows.extend([0.0, 0.0, 0.0] for _ in range(n - len(rows)))
        for rows, values, out in ((self._vertex_rows, vertices, self.vertices),
                                  (self._normal_rows, normals, self.normals)):
            for row, xyz in zip(rows[:n], values.tolist(), strict=True):
                row[:] = xyz
            out[:] = rows[:n]
        self.indices[:] = indices.tolist()


_MESH_ARGUMENTS = _MeshArguments()


def create_mesh_visual(client: bullet_client.BulletClient, vertices: np.ndarray, indices: np.ndarray,
                       normals: np.ndarray, rgba: list[float]) -> int:
    """``client.createVisualShape(GEOM_MESH, ...)`` of this mesh without PyBullet's per-call leak of the
    Python lists it is given (see :class:`_MeshArguments`); returns the visual shape id."""
    if vertices.ndim != 2 or vertices.shape[1] != 3 or normals.shape != vertices.shape:
        raise ValueError(f"vertices {vertices.shape} and normals {normals.shape} must both be (N, 3)")
    args = _MESH_ARGUMENTS
    with args.lock:
        args.fill(vertices, indices, normals)
        return client.createVisualShape(pybullet.GEOM_MESH, vertices=args.vertices, indices=args.indices,
                                        normals=args.normals, rgbaColor=rgba)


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

    def __init__(self, physics_hz: int, gui_size_px: tuple[int, int] | None = None,
                 solver_iterations: int | None = None) -> None:
        """``gui_size_px=(width, height)`` opens PyBullet's GUI window of that size instead of the
        headless DIRECT client (PyBullet allows one GUI client per process). ``solver_iterations``:
        PyBullet's ``numSolverIterations``, None = the module's ``SOLVER_ITERATIONS`` at construction
        (``benchmarks/creep.py`` measures its cost and the creep)."""
        if solver_iterations is None:
            solver_iterations = SOLVER_ITERATIONS
        if not (isinstance(solver_iterations, int) and 1 <= solver_iterations <= 500):
            raise ValueError(f"solver_iterations={solver_iterations!r} must be an integer in [1, 500]")
        self.solver_iterations = solver_iterations
        self.gui = gui_size_px is not None
        self.client = _connect(gui_size_px)
        self._built = False  # a world was built on this client (the next reset_world reconnects)
        self.physics_hz = physics_hz
        self._bodies: dict[str, int] = {}
        self._joints: dict[str, int] = {}
        self._closed = False
        self._marker_rgb: np.ndarray | None = None
        self._marker_id: int | None = None
        self._sun: dict | None = None  # getCameraImage's light keywords; None = flat light
        self._sun_angles: tuple[float, float, float] = (90.0, 0.0, 1.0)  # (elevation, azimuth [deg], ambient)
        self._com_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)  # the UGV base's CoM in base_link [m]
        self._bind_queries()

    def set_sun(self, elevation_deg: float | None, azimuth_deg: float = 135.0, ambient: float = 0.45) -> None:
        """The light of every later :meth:`render`: None = flat light (ambient only, no shadows, as
        the paper's scenes); else a sun ``elevation_deg`` above the horizon at compass azimuth
        ``azimuth_deg`` (0 = north = +y, 90 = east = +x) with shading and shadows (TinyRenderer's
        shadow map), ``ambient`` the unlit share and ``1 - ambient`` the diffuse share of a face
        square to the sun. PyBullet's ``lightDirection`` points from the scene towards the light.

        Cast shadows are baked into the ground texture when the terrain is loaded
        (:func:`~stereopath.envs.textures.bake_sun_shadows`, so call this before :meth:`load_terrain`):
        TinyRenderer's own shadow map (``shadow=1``, PyBullet 3.2.7) was measured to darken everything
        inside the light's frustum uniformly by 13 % and to cast no shadow beside a 1 m box (a flat
        plane and a box, sun at 45 deg), so it stays off. The renderer shades every face by its normal."""
        if elevation_deg is None:
            self._sun = None
            return
        self._sun_angles = (float(elevation_deg), float(azimuth_deg), float(ambient))
        el, az = math.radians(elevation_deg), math.radians(azimuth_deg)
        to_sun = [math.cos(el) * math.sin(az), math.cos(el) * math.cos(az), math.sin(el)]
        self._sun = {"lightDirection": to_sun, "shadow": 0, "lightAmbientCoeff": float(ambient),
                     "lightDiffuseCoeff": float(1.0 - ambient), "lightSpecularCoeff": 0.0,
                     "lightColor": [1.0, 1.0, 1.0], "lightDistance": 50.0}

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
        self._bind_queries()
        c.resetSimulation()
        c.setGravity(0, 0, -9.81)
        c.setTimeStep(1.0 / self.physics_hz)
        c.setPhysicsEngineParameter(numSolverIterations=self.solver_iterations, deterministicOverlappingPairs=1)
        self._bodies.clear()
        self._joints.clear()

    def _bind_queries(self) -> None:
        """The per-physics-step queries bound to the current client once (each ``self.client.<name>``
        builds a new partial: a few microseconds, at every one of 240 steps a second)."""
        c = self.client
        self._queries = (c.getContactPoints, c.getBasePositionAndOrientation, c.getMatrixFromQuaternion,
                         c.getJointStates, c.stepSimulation)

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
        look = terrain.texture_rgb
        if self._sun is not None:  # the sun's cast shadows, baked into the ground texture (see set_sun)
            look = bake_sun_shadows(look, terrain, *self._sun_angles)
        tex = self._load_texture("ground.png", look[::-1, ::-1])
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
            vertices, indices, normals = draped_disc_mesh(terrain, xy, radius)
            vis = create_mesh_visual(c, vertices, indices, normals, [ch / 255.0 for ch in rgb] + [1.0])
            self._bodies[name] = c.createMultiBody(0, -1, vis, basePosition=[xy[0], xy[1], 0.0])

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

    def load_ugv(self, xy_m: tuple[float, float], yaw_rad: float, ground_z_m: float, marker_id: int,
                 terrain: Terrain | None = None) -> None:
        """The UGV at ``xy_m`` heading ``yaw_rad``: level, ``BASE_HEIGHT_M`` + 5 mm above ``ground_z_m``; or,
        given ``terrain``, standing on it (:func:`settled_pose_on_terrain`: roll, pitch and height from
        the ground under its wheels; ``ground_z_m`` is then unused). :meth:`settle_ugv` brings it to rest."""
        c = self.client
        if terrain is not None:
            pos, rpy = settled_pose_on_terrain(terrain, xy_m, yaw_rad)
        else:
            pos, rpy = np.array([xy_m[0], xy_m[1], ground_z_m + BASE_HEIGHT_M + 0.005]), (0.0, 0.0, yaw_rad)
        with resources.as_file(resources.files("stereopath.assets")) as assets_dir:
            urdf = Path(assets_dir) / "ugv.urdf"
            ugv = c.loadURDF(str(urdf), basePosition=pos.tolist(), baseOrientation=c.getQuaternionFromEuler(rpy),
                             flags=pybullet.URDF_USE_INERTIA_FROM_FILE)
        self._bodies["ugv"] = ugv
        com = c.getDynamicsInfo(ugv, -1)[3]
        self._com_offset = (float(com[0]), float(com[1]), float(com[2]))  # the base's CoM in base_link [m]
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

    def settle_ugv(self, max_s: float = SETTLE_MAX_S) -> tuple[int, bool]:
        """Physics steps (wheels held at zero speed) until the UGV is at rest, at most ``max_s`` [s].

        At rest: base speed below ``SETTLE_SPEED_MPS`` and angular rate below ``SETTLE_RATE_RADPS`` for
        ``SETTLE_QUIET_STEPS`` consecutive steps (and at least twice that many steps in all). Returns
        (physics steps taken, at rest).

        The speed bound is above the creep of PyBullet's velocity motors on a slope: with the wheels
        held at zero speed (12 N m) and ``numSolverIterations=10`` the UGV crept downhill at about
        9 mm/s on 8 deg, 16 mm/s on 14.9 deg and 20 mm/s on 20 deg; at :data:`SOLVER_ITERATIONS` = 50
        0.5, 0.9 and 1.2 mm/s (``benchmarks/creep.py``: physics steps cost ~1.9x, env steps ~1.15x).
        """
        ugv = self.body("ugv")
        quiet = 0
        n_max = max(1, int(round(max_s * self.physics_hz)))
        for n in range(1, n_max + 1):
            self.client.stepSimulation()
            lin, ang = self.client.getBaseVelocity(ugv)
            still = math.hypot(*lin) < SETTLE_SPEED_MPS and math.hypot(*ang) < SETTLE_RATE_RADPS
            quiet = quiet + 1 if still else 0
            if quiet >= SETTLE_QUIET_STEPS and n >= 2 * SETTLE_QUIET_STEPS:
                return n, True
        return n_max, False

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

    def ugv_position_rotation(self) -> tuple[tuple[float, float, float], tuple[float, ...]]:
        """The base_link frame's origin [m] and rotation (body to world, its 9 entries row by row): what
        :meth:`ugv_pose` reads, as plain floats, cheap enough for every physics step."""
        q = self._queries
        pos, orn = q[1](self.body("ugv"))
        r = q[2](orn)
        o = self._com_offset
        link = (pos[0] - (r[0] * o[0] + r[1] * o[1] + r[2] * o[2]),
                pos[1] - (r[3] * o[0] + r[4] * o[1] + r[5] * o[2]),
                pos[2] - (r[6] * o[0] + r[7] * o[1] + r[8] * o[2]))
        return link, tuple(r)

    def ugv_tilt_deg(self) -> float:
        """The angle between the UGV body's up axis and the vertical [deg]."""
        r = self.client.getMatrixFromQuaternion(self.client.getBasePositionAndOrientation(self.body("ugv"))[1])
        return math.degrees(math.acos(min(1.0, max(-1.0, r[8]))))

    def ugv_terrain_contacts(self, max_distance_m: float = CONTACT_M) -> tuple[tuple[bool, bool], bool]:
        """((left wheel, right wheel), chassis): whether that link of the UGV (the chassis is the base,
        link -1) has a contact point with the terrain body at most ``max_distance_m`` apart [m]. PyBullet
        reports points up to its contact threshold apart, so a listed point alone is not a touch. One
        query of the last physics step's contacts (boxes are other bodies and do not count)."""
        on = {p[3] for p in self._queries[0](self._bodies["ugv"], self._bodies["terrain"]) if p[8] <= max_distance_m}
        return (self._joints["left_wheel_joint"] in on, self._joints["right_wheel_joint"] in on), -1 in on

    def ugv_base_velocity(self) -> tuple[np.ndarray, np.ndarray]:
        """Linear [m/s] and angular [rad/s] velocity of the UGV base in the world frame."""
        lin, ang = self.client.getBaseVelocity(self.body("ugv"))
        return np.asarray(lin, dtype=float), np.asarray(ang, dtype=float)

    def wheel_speeds_radps(self) -> tuple[float, float]:
        left, right = self._queries[3](self.body("ugv"), (self._joints["left_wheel_joint"],
                                                          self._joints["right_wheel_joint"]))
        return float(left[1]), float(right[1])

    def set_wheel_speeds_radps(self, left: float, right: float) -> None:
        ugv = self.body("ugv")
        for joint, target in (("left_wheel_joint", left), ("right_wheel_joint", right)):
            self.client.setJointMotorControl2(ugv, self._joints[joint], pybullet.VELOCITY_CONTROL,
                                              targetVelocity=target, force=WHEEL_MAX_TORQUE_NM)

    def step(self, n: int = 1) -> None:
        step = self._queries[4]
        for _ in range(n):
            step()

    def touching(self, a: str, b: str) -> bool:
        return len(self.client.getContactPoints(self.body(a), self.body(b))) > 0

    def render(self, camera: PinholeCamera) -> np.ndarray:
        """RGB uint8 image (H, W, 3): flat (ambient-only) light without shadows, or the sun of :meth:`set_sun`."""
        light = self._sun if self._sun is not None else {"shadow": 0, "lightAmbientCoeff": 1.0,
                                                         "lightDiffuseCoeff": 0.0, "lightSpecularCoeff": 0.0}
        w, h, rgba, _, _ = self.client.getCameraImage(
            camera.width_px, camera.height_px, viewMatrix=camera.view_matrix_gl(),
            projectionMatrix=camera.projection_matrix_gl(), renderer=pybullet.ER_TINY_RENDERER,
            flags=pybullet.ER_NO_SEGMENTATION_MASK, **light,
        )
        img = np.asarray(rgba, dtype=np.uint8).reshape(h, w, 4)
        return np.ascontiguousarray(img[:, :, :3])

    def id_counts(self) -> dict[str, int]:
        """What this client holds, for leak checks (``benchmarks/soak.py``): bodies, ``body_id_gap``
        (largest body id + 1 - bodies: 0 while ids stay dense), visual shapes (``getVisualShapeData``
        entries over all bodies) and those beyond one per body, collision shapes (per link; the
        heightfield, which PyBullet does not report, left out), the largest texture id and the client id."""
        c = self.client
        n = c.getNumBodies()
        ids = [c.getBodyUniqueId(i) for i in range(n)]
        terrain = self._bodies.get("terrain")
        vis = col = 0
        tex = -1
        for b in ids:
            data = c.getVisualShapeData(b, flags=pybullet.VISUAL_SHAPE_DATA_TEXTURE_UNIQUE_IDS)
            vis += len(data)
            tex = max([tex] + [int(d[-1]) for d in data])
            if b != terrain:  # getCollisionShapeData warns on stderr for a heightfield
                for link in range(-1, c.getNumJoints(b)):
                    col += len(c.getCollisionShapeData(b, link))
        return {"bodies": n, "body_id_gap": max(ids, default=-1) + 1 - n, "visual_shapes": vis,
                "visual_shapes_per_body_extra": vis - n, "collision_shapes": col, "max_texture_id": tex,
                "client_id": int(c._client)}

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
