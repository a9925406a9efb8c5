"""The env's contract under hostile input (issue 12): determinism across resets, honest success,
no step after the end, no crash on accepted configs, no silent caps, validated and copied inputs.

README "Guarantees" names the test of each promise.
"""

from __future__ import annotations

import csv
import ctypes
import dataclasses
import math
import resource
import subprocess
import sys
import tempfile
import textwrap

import gymnasium as gym
import numpy as np
import pytest
from compare import assert_same
from hypothesis import given, settings
from hypothesis import strategies as st

import stereopath  # noqa: F401  (registers StereoPath-v0)
from stereopath import bench
from stereopath.envs.config import FIELD_RULES, MAX_HEIGHTFIELD_SAMPLES, StereoPathConfig
from stereopath.envs.scoring import Scorer
from stereopath.envs.stereo_path_env import StereoPathEnv
from stereopath.envs.terrain import HILL
from stereopath.episode import METRIC_FIELDS

SMALL = dict(image_width_px=320, image_height_px=320, tracking_roi_px=128)


# --- item 1: reset(seed) does not depend on the history; no leak ------------------------------------
def test_reset_after_another_seed_renders_what_a_fresh_env_renders():
    used, fresh = gym.make("StereoPath-v0", **SMALL), gym.make("StereoPath-v0", **SMALL)
    used.reset(seed=1)
    o_used, _ = used.reset(seed=5)
    o_fresh, _ = fresh.reset(seed=5)
    for key in ("left", "right", "tracking"):
        assert np.array_equal(o_used[key], o_fresh[key]), key
    used.close()
    fresh.close()


def _rss_mb() -> float:
    trim = getattr(ctypes.CDLL(None), "malloc_trim", None)  # glibc: return freed heap to the OS, so
    if trim is not None:  # what RSS still counts is memory held, not memory cached by malloc
        trim(0)
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize() / 2**20


def test_100_resets_after_warm_up_grow_rss_by_less_than_20_mb():
    # tiny images and a small, coarse arena keep the 100 resets cheap (0.2 s each under load); the ground
    # texture keeps its default 512 px (0.4 MB a reset when PyBullet keeps it)
    env = gym.make("StereoPath-v0", image_width_px=128, image_height_px=128, tracking_roi_px=64, difficulty="easy",
                   arena_size_m=6.0, terrain_cell_m=0.125, start_goal_separation_m=(3.0, 4.0), n_distractors=0)
    for s in range(5):
        env.reset(seed=s)
    base = _rss_mb()
    for s in range(5, 105):
        env.reset(seed=s)
    growth = _rss_mb() - base
    env.close()
    assert growth < 20.0, f"RSS grew by {growth:.1f} MB over 100 resets"


# --- item 9 (texture files) --------------------------------------------------------------------------
def test_an_env_never_closed_leaves_no_texture_files(tmp_path, monkeypatch):
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    env = gym.make("StereoPath-v0", **SMALL)
    env.reset(seed=0)
    env.step(np.array([0.3, 0.0]))
    env.reset(seed=1)
    assert list(tmp_path.iterdir()) == []  # textures are deleted once PyBullet loaded them
    env.close()


# --- item 2: success = goal reached without collision -----------------------------------------------
def _goal_run(mark_hill: bool):
    """Put the UGV 0.9 m before the goal on a free straight line and drive in; optionally mark the
    ground under its start as hill in the truth's kind map (a collision on the first step)."""
    env = gym.make("StereoPath-v0", **SMALL)
    for seed in range(20):
        env.reset(seed=seed)
        gt = env.unwrapped.ground_truth()
        g = np.array(gt.goal_xy_m)
        for ang in np.linspace(-np.pi, np.pi, 12, endpoint=False):
            d = np.array([np.cos(ang), np.sin(ang)])
            seg = g[None] + np.linspace(0.0, 0.9, 12)[:, None] * d[None]
            rc = gt.world_to_cell(seg)
            if np.all(np.abs(seg) < 4.3) and np.all(gt.free_for_ugv[rc[:, 0], rc[:, 1]]):
                start = g + 0.9 * d
                env.reset(seed=seed, options={"ugv_pose": (start[0], start[1], ang + np.pi)})
                if mark_hill:
                    gt = env.unwrapped.ground_truth()
                    r, c = gt.world_to_cell(start[None])[0]
                    gt.kind[r - 2:r + 3, c - 2:c + 3] = HILL
                    gt.heading_ok[r - 2:r + 3, c - 2:c + 3] = 0  # fails at every heading
                infos, rewards = [], []
                for _ in range(80):
                    _, rew, term, trunc, info = env.step(np.array([0.6, 0.0]))
                    infos.append(info)
                    rewards.append(rew)
                    if term or trunc:
                        return env, infos, rewards
                raise AssertionError("the goal was not reached in 4 s")
    raise AssertionError("no free straight approach to the goal in 20 seeds")


def test_reaching_the_goal_after_a_collision_is_not_a_success_but_pays_the_bonus():
    env, infos, _ = _goal_run(mark_hill=True)
    last = infos[-1]
    score = last["score"]
    assert last["termination"] == "goal_reached"
    assert score["collisions"]["hill"] >= 1
    assert score["reached_goal"] is True and score["success"] is False
    assert score["barn_score"] == 0.0
    assert last["reward_success"] == env.unwrapped.config.reward_success_bonus
    assert infos[0]["reward_collision"] == -env.unwrapped.config.reward_collision_penalty
    env.close()


def test_a_clean_run_to_the_goal_is_a_success_and_collisions_do_not_end_episodes():
    env, infos, _ = _goal_run(mark_hill=False)
    score = infos[-1]["score"]
    assert score["reached_goal"] is True and score["success"] is True and score["barn_score"] > 0
    assert score["collisions"] == {"pit": 0, "hill": 0, "box": 0}
    env.close()
    env, infos, _ = _goal_run(mark_hill=True)
    assert infos[0]["score"]["collisions"]["hill"] == 1 and infos[0]["termination"] is None
    env.close()


def test_scorer_success_needs_no_collision_of_any_kind():
    env = gym.make("StereoPath-v0", **SMALL)
    env.reset(seed=0)
    gt = env.unwrapped.ground_truth()
    for kind in ("pit", "hill", "box"):
        sc = Scorer(gt, 1.0, 0.29)
        sc.start(*gt.start_xy_m)
        sc.score.collisions[kind] = 1
        sc.finish(True, "goal_reached")
        assert (sc.score.reached_goal, sc.score.success, sc.score.barn_score) == (True, False, 0.0), kind
    env.close()


def test_metrics_and_csv_carry_reached_goal_and_old_csvs_are_refused(tmp_path):
    assert METRIC_FIELDS.index("reached_goal") == METRIC_FIELDS.index("success") + 1
    assert "reached_goal" in bench.csv_fields()
    old = [f for f in bench.csv_fields() if f not in ("reached_goal", "obstacles_requested", "obstacles_placed")]
    path = tmp_path / bench.CSV_NAME
    with open(path, "w", newline="") as fh:
        csv.writer(fh, lineterminator="\n").writerow(old)
        csv.writer(fh, lineterminator="\n").writerow(["0", "astar", "image", "default", "True"] + [""] * (len(old) - 5))
    jobs = [bench.Job(0, "astar", "image", "default", "{}")]
    with pytest.raises(ValueError, match=r"older StereoPath.*'success' ignored collisions.*--out"):
        bench.run_sweep(jobs, tmp_path, episode_fn="test_bench:fake_episode", workers=0)
    assert len(bench.read_rows(path)) == 1  # nothing ran, nothing was appended


# --- item 3: no step after the end ---------------------------------------------------------------------
def test_step_after_termination_or_truncation_raises_reset_needed():
    env, infos, _ = _goal_run(mark_hill=False)
    score_before = env.unwrapped._scorer.score.as_dict()
    pose_before = env.unwrapped.sim.ugv_pose()
    with pytest.raises(gym.error.ResetNeeded):
        env.step(np.array([0.6, 0.0]))
    with pytest.raises(gym.error.ResetNeeded):  # the env itself too, without the wrappers
        env.unwrapped.step(np.array([0.6, 0.0]))
    # the refused steps changed nothing: no time, path or bonus added, the UGV did not move
    assert env.unwrapped._scorer.score.as_dict() == score_before == infos[-1]["score"]
    assert np.array_equal(env.unwrapped.sim.ugv_pose(), pose_before)
    env.close()
    env = gym.make("StereoPath-v0", max_episode_steps=3, **SMALL)
    env.reset(seed=0)
    flags = [env.step(np.zeros(2))[3] for _ in range(3)]
    assert flags == [False, False, True]
    with pytest.raises(gym.error.ResetNeeded):
        env.step(np.zeros(2))
    env.reset(seed=0)
    env.step(np.zeros(2))  # a reset starts a new episode
    env.close()
    bare = StereoPathEnv(**SMALL)
    with pytest.raises(gym.error.ResetNeeded):
        bare.step(np.zeros(2))
    bare.close()


# --- item 4: accepted configs do not crash PyBullet ----------------------------------------------------
def test_heightfields_beyond_pybullets_limit_are_refused_before_pybullet():
    with pytest.raises(ValueError, match=rf"terrain_cell_m.*{MAX_HEIGHTFIELD_SAMPLES}"):
        StereoPathConfig(arena_size_m=40.0, terrain_cell_m=0.02, altitude_m=40.0)
    with pytest.raises(ValueError, match=rf"heightmap.*{MAX_HEIGHTFIELD_SAMPLES}"):
        StereoPathConfig(heightmap=np.zeros((2001, 2001)), heightmap_cell_m=0.02, arena_size_m=40.0,
                         altitude_m=40.0)


def test_the_largest_accepted_heightfield_loads_in_a_subprocess():
    # 1414 x 1414 samples (just under the limit), run apart so that a crash is a failure, not the end of the run
    code = textwrap.dedent("""
        import numpy as np, pybullet
        from stereopath.envs.sim import Sim
        from stereopath.envs.terrain import Terrain
        n = 1414
        h = np.random.default_rng(0).uniform(0, 0.5, (n, n))
        t = Terrain(h, np.zeros((n, n), np.uint8), 0.02, (-14.13, -14.13), (0.0, 0.0), 0.0, (1.0, 1.0), 0.35,
                    np.zeros((64, 64, 3), np.uint8))
        sim = Sim(240)
        sim.reset_world()
        sim.load_terrain(t)
        sim.step(2)
        print("loaded", n * n)
    """)
    assert 1414 * 1414 <= MAX_HEIGHTFIELD_SAMPLES
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and "loaded" in out.stdout, (out.returncode, out.stderr[-500:])


# --- item 5: obstacle counts are not silently capped ------------------------------------------------
def test_obstacles_that_found_no_room_are_reported():
    env = gym.make("StereoPath-v0", n_hills=(12, 12), n_pits=(12, 12), n_blocks=(12, 12), n_walls=(12, 12), **SMALL)
    _, info = env.reset(seed=0)
    counts = info["obstacles"]
    gt = env.unwrapped.ground_truth()
    assert {k: v["requested"] for k, v in counts.items()} == {"hill": 12, "pit": 12, "block": 12, "wall": 12}
    placed = sum(v["placed"] for v in counts.values())
    assert placed == len(gt.reliefs) + len(gt.boxes) < 48
    assert counts["wall"]["placed"] == sum(b.kind == "wall" for b in gt.boxes)
    assert {"obstacles_requested", "obstacles_placed"} <= set(METRIC_FIELDS)
    env.close()


# --- item 8: every config field, from dataclasses.fields -------------------------------------------------
def _violations(name: str):
    """(value, why) pairs that must raise ValueError naming ``name``."""
    rule = FIELD_RULES[name]
    default = StereoPathConfig()
    out = [("abc", "a string")]
    if rule.kind in ("float", "int", "opt_float"):
        lo, hi = rule.bounds(default)
        out += [(True, "a bool"), (math.nan, "NaN"), (math.inf, "inf"), (-math.inf, "-inf")]
        step = 1 if rule.kind == "int" else max(1e-6, 1e-6 * abs(hi - lo))
        out += [(lo - step, "below the lower bound"), (hi + step, "above the upper bound")]
        if rule.kind == "int":
            out.append((float(lo + 1), "a float for an integer"))
        if rule.lo_open:
            out.append((lo, "at the open lower bound"))
    elif rule.kind in ("pair", "int_pair"):
        lo, hi = rule.bounds(default)
        step = 1 if rule.kind == "int_pair" else 1e-6 * max(1.0, abs(hi))
        out += [((lo - step, hi), "min below the lower bound"), ((lo, hi + step), "max above the upper bound"),
                ((hi, lo), "min above max"), ((math.nan, hi), "NaN"), ((lo, math.inf), "inf"), ((lo,), "one value"),
                ((True, True), "bools"), (("a", "b"), "strings"), (lo, "a scalar")]
        if rule.kind == "int_pair":
            out.append(((float(lo), float(hi)), "floats for integers"))
    elif rule.kind == "choice":
        out += [(None, "None"), (True, "a bool"), (1.5, "a float")]
    elif rule.kind == "bool":
        out += [(1, "an int"), ("True", "a string of a bool")]
    elif rule.kind == "array":
        out += [([[0.0] * 8] * 8, "a list")]
    return out


def test_every_config_field_has_a_rule():
    names = [f.name for f in dataclasses.fields(StereoPathConfig)]
    assert sorted(names) == sorted(FIELD_RULES), "a field without a validation rule (or a rule without a field)"


@pytest.mark.parametrize("name", [f.name for f in dataclasses.fields(StereoPathConfig)])
def test_each_bad_value_of_each_field_is_a_value_error_naming_it(name):
    for value, why in _violations(name):
        kwargs = {name: value}
        if FIELD_RULES[name].kind == "array" and name != "heightmap":
            kwargs["heightmap"] = np.zeros((161, 161))
            kwargs["heightmap_cell_m"] = 0.0625
        with pytest.raises(ValueError, match=name) as err:
            StereoPathConfig(**kwargs)
        assert name in str(err.value).split("=")[0] or str(err.value).startswith(name), (why, str(err.value))


def test_config_types_pairs_and_blame():
    with pytest.raises(ValueError, match=r"^baseline_m='abc' must be a number in \[0.05, 5\]"):
        StereoPathConfig(baseline_m="abc")
    with pytest.raises(ValueError, match="^baseline_m=True"):
        StereoPathConfig(baseline_m=True)
    cfg = StereoPathConfig(n_hills=[1, 3], relief_radius_m=np.array([0.5, 0.9]))
    assert cfg.n_hills == (1, 3) and cfg.relief_radius_m == (0.5, 0.9)
    assert type(cfg.relief_radius_m[0]) is float
    assert hash(cfg) == hash(StereoPathConfig(n_hills=(1, 3), relief_radius_m=(0.5, 0.9)))
    with pytest.raises(ValueError, match="^control_hz=0 is out of range"):
        StereoPathConfig(control_hz=0)
    with pytest.raises(ValueError, match=r"start_goal_separation_m.*arena_size_m=3\.0"):
        StereoPathConfig(arena_size_m=3.0)


# --- item 10: the heightmap is validated and copied at construction ----------------------------------
def test_heightmap_is_validated_and_copied_at_construction():
    h = np.zeros((41, 41))
    h[10:15, 10:15] = 0.5
    cfg_kw = dict(heightmap=h, heightmap_cell_m=0.1, arena_size_m=4.0, **SMALL)
    env = gym.make("StereoPath-v0", **cfg_kw)  # a 4 m arena: start_goal_separation_m does not apply
    h[:] = np.nan  # the caller's array changes after make: the env's copy does not
    _, info = env.reset(seed=0)
    gt = env.unwrapped.ground_truth()
    assert np.all(np.isfinite(gt.heights_m)) and gt.heights_m.max() == 0.5
    assert info["obstacles"] == {}
    env.close()
    bad = [(dict(heightmap=np.full((41, 41), np.nan)), "finite"),
           (dict(heightmap=np.zeros((41, 40))), "square"),
           (dict(heightmap=np.zeros((41, 41), np.int64)), "heightmap_scale_m"),  # integers need a scale (issue 26)
           (dict(heightmap=np.zeros(41)), "2-D"),
           (dict(heightmap=np.zeros((41, 41)), arena_size_m=10.0), r"spans 4\.000 m.*arena_size_m=4")]
    for kw, what in bad:
        kwargs = {**cfg_kw, **kw}
        with pytest.raises(ValueError, match=f"heightmap.*{what}|{what}.*heightmap"):
            StereoPathConfig(**kwargs)


# --- the property: reset(seed=s) after any history equals a fresh env's reset(seed=s) -------------------
_REFERENCE: dict[tuple[int, bool], list] = {}
_ACTIONS = [np.array([0.6, 0.3]), np.array([-0.2, 0.9]), np.array([0.8, -0.5])]


def _stream(env, seed: int, pose: bool) -> list:
    options = {"ugv_pose": (0.5, -0.5, 1.0)} if pose else None
    obs, info = env.reset(seed=seed, options=options)
    out = [obs, info]
    for a in _ACTIONS:
        out.append(env.step(a))
    return out


def _reference(seed: int, pose: bool) -> list:
    if (seed, pose) not in _REFERENCE:
        fresh = gym.make("StereoPath-v0", **SMALL)
        _REFERENCE[(seed, pose)] = _stream(fresh, seed, pose)
        fresh.close()
    return _REFERENCE[(seed, pose)]


_history = st.lists(
    st.tuples(st.integers(0, 50), st.booleans(), st.integers(0, 4),
              st.lists(st.tuples(st.floats(-1, 1), st.floats(-1, 1)), min_size=4, max_size=4)),
    min_size=0, max_size=3)


@settings(max_examples=12, deadline=None)
@given(history=_history, seed=st.integers(0, 2), pose=st.booleans())
def test_reset_seed_after_any_history_gives_a_fresh_envs_stream(history, seed, pose):
    env = gym.make("StereoPath-v0", **SMALL)
    try:
        for hseed, hpose, n_steps, actions in history:
            options = {"ugv_pose": (-0.5, 0.5, -2.0)} if hpose else None
            env.reset(seed=hseed, options=options)
            for a in actions[:n_steps]:
                if any(env.step(np.array(a, np.float32))[2:4]):
                    break
        assert_same(_stream(env, seed, pose), _reference(seed, pose), "stream")
    finally:
        env.close()


def test_the_property_covers_real_histories():
    """The property above is not vacuous: a history does change the env's state before the reset."""
    env = gym.make("StereoPath-v0", **SMALL)
    env.reset(seed=7)
    env.step(_ACTIONS[0])
    assert not np.array_equal(env.reset(seed=0)[0]["left"], env.reset(seed=1)[0]["left"])
    env.close()
