"""Gymnasium integration: registration without imports, rendering, RecordVideo, the survey option, the
JSON-safe spec, pickling, and the import weight of ``import stereopath``.

Tests marked ``smoke`` also run in CI against the installed (non-editable) wheel from outside the
repository (``.ci/run``), so they must not read files of the source tree.
"""

from __future__ import annotations

import copy
import json
import os
import pickle
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.envs.registration import EnvSpec
from gymnasium.utils.env_checker import check_env

import stereopath
from stereopath.envs.config import StereoPathConfig

SMALL = dict(image_width_px=320, image_height_px=320, tracking_roi_px=128)
ZERO = np.zeros(2, np.float32)


def _python(code: str, cwd: Path, timeout: float = 120.0, env: dict | None = None) -> str:
    """Run ``code`` in a fresh interpreter in ``cwd`` (outside the repository); its stdout."""
    out = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], cwd=cwd, capture_output=True, text=True,
                         timeout=timeout, env=env)
    assert out.returncode == 0, out.stderr[-3000:]
    return out.stdout


# --- registration and import weight ----------------------------------------------------------------------
@pytest.mark.smoke
def test_namespaced_id_makes_the_env_with_no_prior_import(tmp_path: Path) -> None:
    out = _python("""
        import sys
        import gymnasium as gym
        assert "stereopath" not in sys.modules
        env = gym.make("stereopath:StereoPath-v0", image_width_px=320, image_height_px=320, tracking_roi_px=128)
        obs, info = env.reset(seed=0)
        print(type(env.unwrapped).__module__, obs["left"].shape, env.spec.max_episode_steps)
        env.close()
    """, tmp_path)
    assert "stereopath.envs.stereo_path_env (320, 320, 3) 1200" in out


@pytest.mark.smoke
def test_import_stereopath_loads_neither_pybullet_nor_opencv(tmp_path: Path) -> None:
    out = _python("""
        import sys
        import gymnasium as gym
        import stereopath
        assert "StereoPath-v0" in gym.registry
        heavy = sorted(m for m in ("pybullet", "cv2", "pybullet_utils") if m in sys.modules)
        print("before", heavy)
        env = gym.make("StereoPath-v0", image_width_px=320, image_height_px=320, tracking_roi_px=128)
        print("after", sorted(m for m in ("pybullet", "cv2") if m in sys.modules))
        env.close()
    """, tmp_path)
    assert "before []" in out
    assert "after ['cv2', 'pybullet']" in out  # the test can fail: make does load them


# --- config fields ------------------------------------------------------------------------------------
@pytest.mark.smoke
@pytest.mark.parametrize(("field", "value", "match"), [
    ("survey_in_observation", 1, r"survey_in_observation=1 must be True or False"),
    ("render_width_px", 32, r"render_width_px=32 is out of range; allowed an integer in \[64, 2048\]"),
    ("render_height_px", 4096, r"render_height_px=4096 is out of range; allowed an integer in \[64, 2048\]"),
    ("render_width_px", 200.0, r"render_width_px=200.0 must be an integer in \[64, 2048\]"),
])
def test_new_fields_are_validated_with_name_and_range(field: str, value: object, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        StereoPathConfig(**{field: value})


# --- rendering ----------------------------------------------------------------------------------------
@pytest.mark.smoke
def test_render_size_options_and_render_fps_follow_the_config() -> None:
    env = gym.make("StereoPath-v0", render_mode="rgb_array", control_hz=10, render_width_px=160,
                   render_height_px=128, **SMALL)
    other = gym.make("StereoPath-v0", **SMALL)
    try:
        assert env.metadata["render_fps"] == 10 and env.unwrapped.metadata["render_fps"] == 10
        assert other.metadata["render_fps"] == 20  # per instance: the other env keeps its own
        assert type(env.unwrapped).metadata["render_fps"] == 20
        env.reset(seed=0)
        img = env.render()
        assert img.shape == (128, 160, 3) and img.dtype == np.uint8
        assert img.std() > 5.0  # a rendered scene, not a blank frame
    finally:
        env.close()
        other.close()


def test_human_mode_without_a_display_raises_a_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    if not sys.platform.startswith("linux"):
        pytest.skip("the display check applies to X11/Wayland")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(RuntimeError, match=r"render_mode='human'.*needs a display.*DISPLAY"):
        gym.make("StereoPath-v0", render_mode="human", **SMALL)
    env = gym.make("StereoPath-v0", **SMALL)
    try:  # an instance lists the modes this process can open (check_env tries each one)
        assert env.metadata["render_modes"] == ["rgb_array"]
        assert type(env.unwrapped).metadata["render_modes"] == ["human", "rgb_array"]
    finally:
        env.close()


@pytest.mark.skipif(shutil.which("xvfb-run") is None, reason="xvfb-run (a virtual X display) is not installed")
def test_human_mode_opens_pybullets_gui_on_a_display(tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    code = textwrap.dedent("""
        import gymnasium as gym, numpy as np, pybullet, stereopath
        env = gym.make("StereoPath-v0", render_mode="human", render_width_px=160, render_height_px=120,
                       image_width_px=160, image_height_px=160, tracking_roi_px=64, fov_deg=90.0)
        env.reset(seed=0)
        env.step(np.array([0.5, 0.0], np.float32))
        info = env.unwrapped.sim.client.getConnectionInfo()
        print("RESULT", info["connectionMethod"] == pybullet.GUI, env.render() is None,
              env.metadata["render_modes"] == ["human", "rgb_array"])
        try:
            gym.make("StereoPath-v0", render_mode="human", **dict(image_width_px=320, image_height_px=320,
                                                                   tracking_roi_px=128))
        except RuntimeError as err:
            print("SECOND", "one GUI client per process" in str(err))
        env.close()
        env.close()
    """)
    out = subprocess.run(["xvfb-run", "-a", sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                         text=True, timeout=180, env=env)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "RESULT True True True" in out.stdout
    assert "SECOND True" in out.stdout


@pytest.mark.smoke
def test_record_video_writes_a_video_at_the_control_rate(tmp_path: Path) -> None:
    pytest.importorskip("moviepy", reason="RecordVideo needs the 'video' extra (moviepy)")
    import imageio.v2 as imageio

    env = gym.make("StereoPath-v0", render_mode="rgb_array", control_hz=10, render_width_px=160,
                   render_height_px=160, **SMALL)
    folder = tmp_path / "videos"
    env = gym.wrappers.RecordVideo(env, str(folder), episode_trigger=lambda ep: True, disable_logger=True)
    env.reset(seed=0)
    for _ in range(9):
        env.step(np.array([0.5, 0.0], np.float32))
    assert len(env.recorded_frames) == 10  # the reset frame and one per step
    assert env.recorded_frames[0].shape == (160, 160, 3)
    env.close()
    videos = sorted(folder.glob("*.mp4"))
    assert len(videos) == 1
    reader = imageio.get_reader(videos[0], format="FFMPEG")  # imageio-ffmpeg: a core dependency
    try:
        assert float(reader.get_meta_data()["fps"]) == pytest.approx(10.0)
        # moviepy 2.2 was seen to write 9 of the 10 frames (its duration is frames / fps, the last one dropped)
        assert reader.count_frames() in (9, 10)
        assert reader.get_data(0).shape == (160, 160, 3)
    finally:
        reader.close()


# --- the survey pair out of the observation -------------------------------------------------------------
@pytest.mark.smoke
def test_survey_pair_moves_to_reset_info_and_the_rest_is_unchanged() -> None:
    full = gym.make("StereoPath-v0", **SMALL)
    lean = gym.make("StereoPath-v0", survey_in_observation=False, **SMALL)
    try:
        assert {"left", "right"} <= set(full.observation_space.spaces)
        assert not {"left", "right"} & set(lean.observation_space.spaces)
        o_full, i_full = full.reset(seed=4)
        o_lean, i_lean = lean.reset(seed=4)
        assert "survey" not in i_full
        np.testing.assert_array_equal(i_lean["survey"]["left"], o_full["left"])
        np.testing.assert_array_equal(i_lean["survey"]["right"], o_full["right"])
        assert set(o_lean) == set(o_full) - {"left", "right"}
        assert lean.observation_space.contains(o_lean)
        action = np.array([0.6, 0.3], np.float32)
        for _ in range(5):
            o_full, r_full, *_ = full.step(action)
            o_lean, r_lean, _, _, info = lean.step(action)
            assert "survey" not in info
            assert r_lean == r_full
            for key in o_lean:
                np.testing.assert_array_equal(o_lean[key], o_full[key])
        flat = gym.wrappers.FlattenObservation(lean)
        assert flat.observation_space.shape[0] == 128 * 128 * 3 + 2 + 1 + 2 + 1
    finally:
        full.close()
        lean.close()


def test_vector_env_example_runs_and_resets_on_its_own() -> None:
    import runpy

    example = runpy.run_path(str(Path(__file__).resolve().parents[1] / "docs" / "examples" / "vector_env.py"))
    out = example["run"](num_envs=2, steps=4, mode="async", max_episode_steps=2, **SMALL)
    assert out == {"survey_left": (2, 320, 320, 3), "tracking": (2, 128, 128, 3), "episodes_ended": 2}


def test_check_env_passes_without_the_survey_pair() -> None:
    env = gym.make("StereoPath-v0", survey_in_observation=False, **SMALL).unwrapped
    try:
        check_env(env, skip_render_check=True)
    finally:
        env.close()


# --- spec and pickling --------------------------------------------------------------------------------
@pytest.mark.smoke
def test_spec_to_json_with_a_heightmap_rebuilds_the_same_env() -> None:
    rng = np.random.default_rng(0)
    heights = np.zeros((81, 81))  # 80 cells of 0.125 m: the default 10 m arena
    heights[30:45, 40:55] = 0.5  # a box-shaped hill
    heights += 0.002 * rng.standard_normal(heights.shape)
    texture = rng.integers(0, 256, (64, 64, 3), dtype=np.uint8)
    env = gym.make("StereoPath-v0", heightmap=heights, heightmap_cell_m=0.125, heightmap_texture=texture, **SMALL)
    text = env.spec.to_json()
    assert isinstance(json.loads(text)["kwargs"]["heightmap"], list)
    again = gym.make(EnvSpec.from_json(text))
    try:
        a, b = env.unwrapped.config, again.unwrapped.config
        assert a == b
        np.testing.assert_array_equal(a.heightmap, b.heightmap)
        np.testing.assert_array_equal(a.heightmap_texture, b.heightmap_texture)
        assert b.heightmap.dtype == np.float64 and b.heightmap_texture.dtype == np.uint8
        o1, _ = env.reset(seed=2)
        o2, _ = again.reset(seed=2)
        np.testing.assert_array_equal(o1["left"], o2["left"])
    finally:
        env.close()
        again.close()


def test_spec_of_a_config_object_is_its_fields() -> None:
    cfg = StereoPathConfig(baseline_m=0.8, n_hills=(2, 2), **SMALL)
    env = gym.make("StereoPath-v0", config=cfg, tracking_hz=1.0)
    try:
        kwargs = json.loads(env.spec.to_json())["kwargs"]
        assert "config" not in kwargs and kwargs["baseline_m"] == 0.8 and kwargs["tracking_hz"] == 1.0
        again = gym.make(EnvSpec.from_json(env.spec.to_json()))
        assert again.unwrapped.config == env.unwrapped.config
        assert again.unwrapped.config.n_hills == (2, 2)  # a JSON list back to the pair's tuple
        again.close()
    finally:
        env.close()


def test_pickle_gives_the_env_as_constructed_with_its_generator() -> None:
    env = gym.make("StereoPath-v0", control_hz=10, **SMALL)
    try:
        env.reset(seed=5)
        for _ in range(3):
            env.step(np.array([0.5, 0.1], np.float32))
        clones = [pickle.loads(pickle.dumps(env)), copy.deepcopy(env)]
        try:
            for clone in clones:
                u = clone.unwrapped
                assert u.config == env.unwrapped.config and u.metadata["render_fps"] == 10
                assert clone.spec.to_json() == env.spec.to_json()
                with pytest.raises(gym.error.ResetNeeded, match="reset"):
                    u.step(ZERO)  # the episode in progress is not carried over (see the class doc)
            # the same generator state: the next unseeded reset builds the same scene
            o_env, _ = env.reset()
            for clone in clones:
                o_clone, _ = clone.reset()
                np.testing.assert_array_equal(o_clone["left"], o_env["left"])
                np.testing.assert_array_equal(o_clone["tracking"], o_env["tracking"])
        finally:
            for clone in clones:
                clone.close()
    finally:
        env.close()


def test_a_reset_renders_the_same_survey_whatever_the_env_did_before() -> None:
    """PyBullet caches textures by file name: a reused name once rendered the previous scene's ground."""
    used = gym.make("StereoPath-v0", **SMALL)
    fresh = gym.make("StereoPath-v0", **SMALL)
    try:
        used.reset(seed=5)
        o_used, _ = used.reset(seed=6)
        o_fresh, _ = fresh.reset(seed=6)
        np.testing.assert_array_equal(o_used["left"], o_fresh["left"])
        np.testing.assert_array_equal(o_used["right"], o_fresh["right"])
    finally:
        used.close()
        fresh.close()


# --- library hygiene: perception's process-wide settings are opt-in ------------------------------------------
def test_perception_as_a_library_leaves_the_process_alone_and_opt_in_applies(tmp_path: Path) -> None:
    out = _python("""
        import cv2, gymnasium as gym, stereopath
        from threadpoolctl import threadpool_info
        from stereopath.perception import PROCESS_TUNING, PerceptionConfig, perceive, runtime

        env = gym.make("StereoPath-v0")
        obs, info = env.reset(seed=0)
        env.close()
        cv2.setNumThreads(2)
        blas = lambda: [lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"]
        before = blas()
        cfg = PerceptionConfig.from_ugv_info(info["ugv"])
        assert (cfg.retain_freed_memory, cfg.opencv_threads, cfg.blas_threads) == (False, None, None)
        scene = perceive(obs["left"], obs["right"], info["calibration"], cfg)
        print("library", scene.start is not None, runtime._state == {}, runtime._blas_why == "",
              cv2.getNumThreads() == 2, blas() == before)
        tuned = PerceptionConfig.from_ugv_info(info["ugv"], **PROCESS_TUNING)
        with runtime.blas_threads(1), runtime.opencv_threads(1):
            inside = (cv2.getNumThreads(), set(blas()))
        scene = perceive(obs["left"], obs["right"], info["calibration"], tuned)
        print("opt-in", scene.start is not None, "applied" in runtime._state, inside == (1, {1}),
              cv2.getNumThreads() == 2, blas() == before, runtime.blas_threads_info().startswith("threadpoolctl"))
    """, tmp_path)
    assert "library True True True True True" in out
    assert "opt-in True True True True True True" in out


# --- the installed package ------------------------------------------------------------------------------
@pytest.mark.smoke
def test_version_is_the_distributions() -> None:
    from importlib.metadata import version

    assert stereopath.__version__ == version("stereopath")
    out = subprocess.run([sys.executable, "-m", "stereopath.cli", "--version"], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0 and out.stdout.strip() == f"stereopath {stereopath.__version__}"


@pytest.mark.smoke
def test_episode_command_runs_a_whole_episode(tmp_path: Path) -> None:
    """The README's first command, in a fresh process outside the repository."""
    exe = Path(sys.executable).with_name("stereopath")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "stereopath.cli"]
    out = subprocess.run(cmd + ["episode", "--seed", "0", "--out", str(tmp_path / "demo")], cwd=tmp_path,
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    metrics = json.loads((tmp_path / "demo" / "metrics.json").read_text())
    assert metrics["success"] is True and metrics["time_s"] > 1.0
    assert (tmp_path / "demo" / "overlay.png").stat().st_size > 10_000
