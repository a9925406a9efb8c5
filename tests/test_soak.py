"""The soak in small (issue 26 item 1): 300 resets with distractors hold memory, descriptors, threads and ids.

``benchmarks/soak.py`` (same code) runs the full budget: 10,000 resets, RSS growth <= 50 MB after the
first 100. This test runs 300 resets of the default difficulty (two distractor discs and the goal disc,
the survey pair in the observation) on a small scene -- 128 px images, a 6 m arena at 0.125 m cells, a
128 px ground texture -- so that a reset costs about 0.1 s and the test about 15-45 s on a shared
2-core machine.

Budget scaling: the full budget is 50 MB over 9,900 resets (5 KB a reset); scaled linearly to the 200
resets measured here that is 1 MB, inside what RSS drifts by without any leak (malloc arenas, the
allocator's fragmentation: 0.1-0.2 MB over 40 resets measured after the fix, more under load), so the
test allows 10 MB over the 200 resets (50 KB a reset). That still catches the leak issue 26 found: at
this scene size PyBullet's kept mesh lists cost about 0.55 MB a reset (22 MB over 40 resets before the
fix in ``envs/sim.py``), 110 MB over 200; a slower leak is the full soak's to find.
"""

from __future__ import annotations

import gc
import importlib.util
from pathlib import Path

import numpy as np
import pybullet
from pybullet_utils import bullet_client

from stereopath.envs.sim import create_mesh_visual

ROOT = Path(__file__).resolve().parents[1]
SMALL_SCENE = dict(image_width_px=128, image_height_px=128, tracking_roi_px=64, arena_size_m=6.0,
                   terrain_cell_m=0.125, start_goal_separation_m=(3.0, 4.0), texture_px=128)
RESETS, WARMUP = 300, 100
RSS_BUDGET_MB = 10.0  # over the RESETS - WARMUP resets after the warm-up; see the module docstring


def _soak():
    spec = importlib.util.spec_from_file_location("soak", ROOT / "benchmarks" / "soak.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_300_resets_with_distractors_hold_memory_fds_threads_and_ids():
    soak = _soak()
    phase = soak.soak_resets(SMALL_SCENE, RESETS, WARMUP)
    assert phase["pybullet_last"]["bodies"] >= 6  # terrain, goal, 2 distractors, UGV, drone (+ boxes): discs on
    assert phase["rss_growth_after_warmup_mb"] <= RSS_BUDGET_MB, phase["samples"]
    assert phase["fds_end"] <= phase["fds_after_warmup"]
    assert phase["threads_end"] <= phase["threads_after_warmup"]
    assert soak.no_id_accumulation(phase), (phase["pybullet_max_warmup"], phase["pybullet_max"])


def _disc_mesh() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    ang = np.linspace(0.0, 2.0 * np.pi, 64, endpoint=False)
    rings = [np.c_[r * np.cos(ang), r * np.sin(ang), np.full(64, 0.01 + 0.05 * r)] for r in (0.1, 0.2)]
    vertices = np.vstack([[0.0, 0.0, 0.01], *rings])
    tris = [(0, 1 + j, 1 + (j + 1) % 64) for j in range(64)]
    tris += [t for j in range(64) for t in ((1 + j, 65 + j, 65 + (j + 1) % 64),
                                              (1 + j, 65 + (j + 1) % 64, 1 + (j + 1) % 64))]
    normals = np.tile([0.0, 0.0, 1.0], (len(vertices), 1))
    return vertices, np.asarray(tris, np.int64).ravel(), normals


def test_mesh_visuals_render_as_plain_create_visual_shape():
    """The reused lists hand PyBullet the same mesh: a disc rendered both ways gives the same pixels."""
    vertices, indices, normals = _disc_mesh()
    images = []
    for reused in (False, True):
        client = bullet_client.BulletClient(connection_mode=pybullet.DIRECT)
        try:
            rgba = [1.0, 0.8, 0.0, 1.0]
            if reused:
                create_mesh_visual(client, vertices + 1.0, indices, normals, rgba)  # other values first
                vis = create_mesh_visual(client, vertices, indices, normals, rgba)
            else:
                vis = client.createVisualShape(pybullet.GEOM_MESH, vertices=vertices.tolist(),
                                               indices=indices.tolist(), normals=normals.tolist(), rgbaColor=rgba)
            client.createMultiBody(0, -1, vis)
            view = client.computeViewMatrix([0.0, 0.0, 1.0], [0.0, 0.0, 0.0], [0.0, 1.0, 0.0])
            proj = client.computeProjectionMatrixFOV(40.0, 1.0, 0.1, 10.0)
            _, _, rgb, _, _ = client.getCameraImage(64, 64, view, proj, renderer=pybullet.ER_TINY_RENDERER)
            images.append(np.asarray(rgb, np.uint8).reshape(64, 64, 4))
        finally:
            client.disconnect()
    assert ((images[0][:, :, 0] > 200) & (images[0][:, :, 2] < 100)).sum() > 500  # the yellow disc is in view
    assert np.array_equal(images[0], images[1])


def test_mesh_visuals_keep_no_python_objects_alive():
    """The cause of the leak, pinned: PyBullet keeps references to the lists a mesh is read from, so
    ``create_mesh_visual`` hands it the same lists every time; 50 meshes of 129 vertices leave the count
    of live Python containers where it was (fresh lists would leave ~260 per mesh behind)."""
    client = bullet_client.BulletClient(connection_mode=pybullet.DIRECT)
    try:
        vertices, indices, normals = _disc_mesh()
        create_mesh_visual(client, vertices, indices, normals, [1.0, 1.0, 0.0, 1.0])  # the lists' first fill
        gc.collect()
        before = len(gc.get_objects())
        for k in range(50):
            create_mesh_visual(client, vertices + 0.001 * k, indices, normals, [1.0, 1.0, 0.0, 1.0])
        gc.collect()
        assert len(gc.get_objects()) - before < 20
    finally:
        client.disconnect()
