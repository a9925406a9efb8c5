"""StereoPath-v0: the Gymnasium contract, determinism, isolation, memory and scoring on built cases."""

from __future__ import annotations

import ast
import math
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from compare import assert_same
from gymnasium.utils.env_checker import check_env

import stereopath.envs as envs
from stereopath.envs.config import DIFFICULTIES, StereoPathConfig, preset
from stereopath.envs.terrain import BOX, GROUND, HILL, PIT

ROOT = Path(__file__).resolve().parents[1]
SMALL = dict(image_width_px=320, image_height_px=320, tracking_roi_px=128)


def test_registration_is_idempotent_and_both_ids_work():
    envs.register()
    envs.register()
    for env_id in ("StereoPath-v0", "stereopath:StereoPath-v0"):
        env = gym.make(env_id, **SMALL)
        assert env.spec.max_episode_steps == envs.MAX_EPISODE_STEPS
        env.close()


def test_check_env_passes_without_warnings():
    env = gym.make("StereoPath-v0").unwrapped
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)
    env.close()
    messages = [str(w.message) for w in caught if "pybullet" not in str(w.filename)]
    assert messages == []


def test_config_validation_names_field_and_range():
    with pytest.raises(ValueError, match=r"baseline_m=-1.*allowed"):
        gym.make("StereoPath-v0", baseline_m=-1.0)
    with pytest.raises(ValueError, match="altitude_m"):
        StereoPathConfig(altitude_m=1.0)
    with pytest.raises(ValueError, match="n_hills"):
        StereoPathConfig(n_hills=(3, 1))
    with pytest.raises(TypeError):
        gym.make("StereoPath-v0", baseline=1.0)  # a typo is not swallowed
    with pytest.raises(ValueError, match="difficulty"):
        preset("impossible")
    for name in DIFFICULTIES:
        assert preset(name).difficulty == name


def test_two_instances_same_seed_identical_50_steps_and_seeds_differ():
    e1, e2 = gym.make("StereoPath-v0", **SMALL), gym.make("StereoPath-v0", **SMALL)
    o1, i1 = e1.reset(seed=7)
    o2, i2 = e2.reset(seed=7)
    assert_same(o1, o2)
    assert_same(i1, i2, "info")
    rng = np.random.default_rng(0)
    for _ in range(50):
        a = rng.uniform(-1, 1, 2).astype(np.float32)
        r1, r2 = e1.step(a), e2.step(a)
        assert_same(r1[0], r2[0])
        assert r1[1:4] == r2[1:4]
        assert_same(r1[4], r2[4], "info")
    h7 = e1.unwrapped.ground_truth().heights_m.copy()
    e1.reset(seed=8)
    assert not np.array_equal(h7, e1.unwrapped.ground_truth().heights_m)
    e1.close()
    e2.close()


def test_two_envs_do_not_interfere_and_close_is_idempotent():
    solo = gym.make("StereoPath-v0", **SMALL)
    solo.reset(seed=3)
    solo_obs = [solo.step(np.array([0.6, 0.2]))[0] for _ in range(20)]
    solo.close()
    a, b = gym.make("StereoPath-v0", **SMALL), gym.make("StereoPath-v0", **SMALL)
    a.reset(seed=3)
    b.reset(seed=4)
    for k in range(20):
        oa = a.step(np.array([0.6, 0.2]))[0]
        b.step(np.array([-0.5, 0.8]))
        assert_same(oa, solo_obs[k])
    a.close()
    a.close()
    b.close()
    b.close()


# the reset memory bound (< 20 MB over 100 resets) is tests/test_contract_env.py's


def _pybullet_calls(tree: ast.AST, module_names: set[str]) -> list[int]:
    bad = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute):
            v = node.func.value
            if isinstance(v, ast.Name) and v.id in module_names:
                bad.append(node.lineno)
    return bad


def test_every_pybullet_call_goes_through_the_env_client():
    offenders = {}
    for path in ROOT.glob("*/**/*.py"):
        if any(part in {"tests", "build", ".git"} or part.startswith(".") for part in path.relative_to(ROOT).parts):
            continue
        tree = ast.parse(path.read_text())
        names = set()
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names |= {a.asname or a.name for a in node.names if a.name == "pybullet"}
            elif isinstance(node, ast.ImportFrom) and node.module == "pybullet":
                offenders[str(path)] = ["from pybullet import ..."]
        bad = _pybullet_calls(tree, names)
        if bad:
            offenders[str(path)] = bad
        if names and path.relative_to(ROOT).as_posix() != "envs/sim.py":
            offenders.setdefault(str(path), []).append("imports pybullet outside envs/sim.py")
    assert offenders == {}


def test_observation_holds_no_ground_truth_by_default_and_privileged_is_opt_in():
    env = gym.make("StereoPath-v0", **SMALL)
    obs, info = env.reset(seed=1)
    assert set(obs) == {"left", "right", "tracking", "tracking_origin_px", "tracking_time_s", "odometry", "time_s"}
    cal = info["calibration"]
    assert cal["fx"] > 0 and cal["baseline_m"] == 1.0 and cal["K"].shape == (3, 3)
    env.close()
    env = gym.make("StereoPath-v0", privileged=True, **SMALL)
    obs, _ = env.reset(seed=1)
    gt = env.unwrapped.ground_truth()
    assert np.allclose(obs["ugv_pose"][:2], gt.ugv_pose[:2], atol=1e-4)
    assert np.allclose(obs["goal_xy"], gt.goal_xy_m)
    env.close()


def test_action_validation_and_saturation():
    env = gym.make("StereoPath-v0", **SMALL)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan, 0.0]))
    with pytest.raises(ValueError, match="shape"):
        env.step(np.array([0.1, 0.0, 0.0]))
    _, _, _, _, info = env.step(np.array([5.0, 0.0]))
    assert info["action_saturated"] is True
    _, _, _, _, info = env.step(np.array([0.5, 0.0]))
    assert info["action_saturated"] is False
    env.close()


def test_generated_scenes_meet_the_straight_line_statistics_and_margins():
    """Default difficulty: the straight start-goal line crosses an obstacle in >= 80% of seeds and a
    hill or pit in >= 50%; every scene is feasible and obstacle flanks/heights keep their margins."""
    from stereopath.envs.terrain import connected, generate

    cfg = preset("default")
    n, any_obst, relief = 100, 0, 0
    for seed in range(n):
        t = generate(cfg, np.random.default_rng(seed), envs.UGV_FOOTPRINT_RADIUS_M)
        s, g = np.array(t.start_xy_m), np.array(t.goal_xy_m)
        line = s[None] + np.linspace(0, 1, 400)[:, None] * (g - s)[None]
        kinds = t.kind_at(line)
        any_obst += bool(np.any(kinds != GROUND))
        relief += bool(np.any((kinds == HILL) | (kinds == PIT)))
        rc = t.world_to_cell(np.stack([s, g]))
        assert connected(t.free_for_ugv, tuple(rc[0]), tuple(rc[1]))
        for rel in t.reliefs:
            assert abs(rel.height_m) >= cfg.obstacle_min_relief_m - 1e-9
            assert math.degrees(math.atan(abs(rel.height_m) / rel.flank_width_m)) >= cfg.obstacle_min_flank_deg
        # the ground outside the features' discs (a hill's plateau or a pit's floor is ground of the truth too,
        # wherever it lies, but not the undulating ground plane these margins are about)
        plain = (t.kind == GROUND) & (t.kind_shape == GROUND)
        assert np.ptp(t.heights_m[plain]) <= 2 * cfg.ground_relief_m + 1e-9
        gy, gx = np.gradient(np.where(plain, t.heights_m, 0.0), t.cell_size_m)
        assert math.degrees(math.atan(np.max(np.hypot(gx, gy)[plain]))) < cfg.ugv_climbable_slope_deg
    assert any_obst / n >= 0.8, any_obst
    assert relief / n >= 0.5, relief


def test_user_heightmap_is_classified_by_slope_and_step():
    n, cell = 129, 0.0625
    h = np.zeros((n, n))
    h[40:60, 40:60] = 0.5  # a 0.5 m block: a step far above the climbable 4 cm
    yy, xx = np.mgrid[0:n, 0:n]
    h -= 0.6 * ((xx - 95) ** 2 + (yy - 95) ** 2 < 10**2)  # a pit
    env = gym.make("StereoPath-v0", heightmap=h, heightmap_cell_m=cell, arena_size_m=(n - 1) * cell,
                   altitude_m=10.0, **SMALL)
    env.reset(seed=0)
    gt = env.unwrapped.ground_truth()
    # the block's edge and the pit's rim fail at every heading; the block's 1.2 m top and the pit's floor are
    # flat ground (ground wherever it lies); far from both, ground
    assert gt.kind[50, 40] == HILL and gt.kind[95, 85] == PIT and gt.kind[10, 10] == GROUND
    assert gt.kind[50, 50] == GROUND and gt.kind[95, 95] == GROUND
    assert np.allclose(gt.heights_m, h)
    env.close()
    with pytest.raises(ValueError, match="heightmap_cell_m"):
        StereoPathConfig(heightmap=h)


def _drive(env, action, steps):
    info = {}
    for _ in range(steps):
        _, _, term, trunc, info = env.step(np.asarray(action))
        if term or trunc:
            break
    return info


def _find_scene(kind_code):
    """A seed whose scene holds an obstacle of that kind with free ground 1.6 m in front of it."""
    for seed in range(50):
        env = gym.make("StereoPath-v0", **SMALL)
        env.reset(seed=seed)
        gt = env.unwrapped.ground_truth()
        targets = ([(np.array(r.center_xy_m), r.radius_m) for r in gt.reliefs
                    if (r.height_m < 0) == (kind_code == PIT)] if kind_code != BOX else
                   [(np.array(b.center_xy_m), 0.5 * min(b.size_xy_m)) for b in gt.boxes])
        for c, r in targets:
            for ang in np.linspace(-np.pi, np.pi, 16, endpoint=False):
                d = np.array([np.cos(ang), np.sin(ang)])
                p = c + d * (r + 1.0)
                seg = p[None] + np.linspace(0, 0.6, 10)[:, None] * d[None]
                if np.all(np.abs(seg) < 4.3) and np.all(gt.kind_at(seg) == GROUND):
                    rc = gt.world_to_cell(seg)
                    if np.all(gt.free_for_ugv[rc[:, 0], rc[:, 1]]):
                        return env, seed, p, ang + np.pi
        env.close()
    raise AssertionError("no suitable scene in 50 seeds")


def test_driving_into_a_pit_counts_an_entry_and_terminates():
    env, seed, p, yaw = _find_scene(PIT)
    env.reset(seed=seed, options={"ugv_pose": (p[0], p[1], yaw)})
    info = _drive(env, [0.6, 0.0], 200)
    assert info["score"]["collisions"]["pit"] == 1
    # it ends in the pit: stuck on its floor below the rim, or on its back (the approach the search finds
    # since the truth is heading-aware runs down the steepest flank and the UGV overturns there)
    assert info["termination"] in ("trapped_in_pit", "tipped_over")
    assert info["score"]["success"] is False
    env.close()


def test_driving_into_a_box_counts_a_contact():
    env, seed, p, yaw = _find_scene(BOX)
    env.reset(seed=seed, options={"ugv_pose": (p[0], p[1], yaw)})
    info = _drive(env, [0.6, 0.0], 80)
    assert info["score"]["collisions"]["box"] == 1
    assert info["score"]["collisions"]["pit"] == 0
    env.close()


def test_a_clean_drive_counts_nothing():
    env = gym.make("StereoPath-v0", **SMALL)
    for seed in range(30):
        env.reset(seed=seed)
        gt = env.unwrapped.ground_truth()
        s = np.array(gt.start_xy_m)
        yaw = gt.start_yaw_rad
        seg = s[None] + np.linspace(0, 1.6, 30)[:, None] * np.array([np.cos(yaw), np.sin(yaw)])[None]
        rc = gt.world_to_cell(seg)
        inside = np.all((rc >= 0) & (rc < gt.kind.shape[0]))
        if inside and np.all(gt.free_for_ugv[rc[:, 0], rc[:, 1]]):
            break
    else:
        raise AssertionError("no clean straight drive found")
    info = _drive(env, [0.5, 0.0], 40)  # 2 s at 0.5 m/s = 1 m
    assert info["score"]["collisions"] == {"pit": 0, "hill": 0, "box": 0}
    assert info["termination"] is None
    assert 0.85 <= info["score"]["path_length_m"] <= 1.1
    env.close()


def test_render_rgb_array_shows_a_top_view():
    env = gym.make("StereoPath-v0", render_mode="rgb_array", **SMALL)
    env.reset(seed=0)
    env.step(np.array([0.5, 0.0]))
    img = env.render()
    assert img.shape == (400, 400, 3) and img.dtype == np.uint8 and img.std() > 5
    env.close()


def test_goal_circle_and_marker_sizes_at_the_default_altitude():
    """The goal's pixel radius lies in the paper's Rmin..Rmax = 10..40 px; the marker has >= 2.5 px/cell."""
    env = gym.make("StereoPath-v0")
    _, info = env.reset(seed=0)
    cal, ugv = info["calibration"], info["ugv"]
    depth_m = cal["camera_height_m"]
    radius_px = ugv["goal_radius_m"] * cal["fx"] / depth_m
    assert 10.0 <= radius_px <= 40.0
    marker_cell_px = ugv["marker_side_m"] / 6 * cal["fx"] / (depth_m - ugv["marker_height_m"])
    assert marker_cell_px >= 2.5
    # the whole arena is in view of both cameras
    from stereopath.envs.cameras import PinholeCamera

    half = ugv["arena_size_m"] / 2
    corners = np.array([[x, y, 0.0] for x in (-half, half) for y in (-half, half)])
    for pose in (cal["left_pose"], cal["right_pose"]):
        k = cal["K"]
        cam = PinholeCamera(k[0, 0], k[1, 1], k[0, 2], k[1, 2], *cal["image_size"], pose)
        uv = cam.project(corners)
        assert np.all((uv >= 0) & (uv <= np.array(cal["image_size"]) - 1))
    env.close()


def test_creating_an_env_prints_nothing(capfd: pytest.CaptureFixture[str]) -> None:
    """pybullet's connect prints ``argv[0]=`` from C; the sim keeps it off the user's stdout, and
    Python output written around it still arrives, in order."""
    capfd.readouterr()
    print("before")
    env = gym.make("StereoPath-v0", **SMALL)
    print("after")
    try:
        env.reset(seed=0)
    finally:
        env.close()
    out = capfd.readouterr().out
    assert "argv[0]" not in out
    assert out.index("before") < out.index("after")
