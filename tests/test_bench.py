"""The sweep machinery of ``stereopath bench`` with a fake, fast episode function.

The fake (``fake_episode``) is deterministic in its arguments; planner names steer it: ``boom``
raises, ``die`` kills its worker process, ``slow`` sleeps ``FAKE_SLEEP_S`` seconds (default 0.3).
Real episodes: tests/test_bench_real.py.
"""

from __future__ import annotations

import csv
import math
import os
import signal
import subprocess
import sys
import time
import zlib
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from stereopath import bench, report
from stereopath.cli import main

TESTS_DIR = Path(__file__).resolve().parent
FAKE = "test_bench:fake_episode"  # importable in spawned workers: TESTS_DIR is on their sys.path


def fake_episode(seed: int, planner: str, map_kind: str, difficulty: str, env_kwargs: dict | None = None,
                 **_: object) -> tuple[dict, SimpleNamespace]:
    if planner == "boom":
        raise RuntimeError(f"planner boom exploded on seed {seed}")
    if planner == "die" and seed == 1:
        os._exit(3)
    if planner == "slow":
        time.sleep(float(os.environ.get("FAKE_SLEEP_S", "0.3")))
    rng = np.random.default_rng([seed, zlib.crc32(f"{planner}/{map_kind}/{difficulty}/{env_kwargs}".encode())])
    noise = float((env_kwargs or {}).get("image_noise_std", 0.0))
    success = bool(rng.random() > 0.3 + 0.02 * noise)
    pit = int(rng.random() < 0.2 + 0.02 * noise)
    opt = 7.0 + rng.random()
    length = opt * (1.05 + 0.2 * rng.random())
    metrics = {
        "seed": seed, "planner": planner, "map": map_kind, "difficulty": difficulty, "success": success,
        "reason": "goal_reached" if success else "collision: pit", "time_s": 10 + 5 * rng.random(),
        "path_length_m": length, "optimal_length_m": opt, "barn_score": 0.5 * success * opt / length,
        "collisions": {"pit": pit, "hill": 0, "box": 0},
        "collisions_pit": pit, "collisions_hill": 0, "collisions_box": int(rng.random() < 0.1),
        "perception_s": 0.5 + 0.01 * rng.random() + 1e-6 * time.perf_counter() % 1e-3,
        "planning_s": 0.1 * rng.random(), "smoothing_s": 0.01, "tracking_rmse_m": 0.05 * rng.random(),
        "tracking_max_m": 0.1, "localization_rmse_m": 0.03, "heading_rmse_deg": 1.5, "steps": 300 + seed,
        "wall_s": time.perf_counter() % 1.0,
    }
    t = np.linspace(0.0, 1.0, 20)[:, None]
    path = np.array([-3.0, -3.0]) + t * np.array([6.0, 6.0])
    agent = SimpleNamespace(plan=SimpleNamespace(success=True, waypoints_m=path[::5]),
                            trajectory=SimpleNamespace(pos_m=path), start_pose=np.array([-3.0, -3.0, 0.0]),
                            goal_xy=np.array([3.0, 3.0]))
    return metrics, SimpleNamespace(agent=agent, true_xy=[p for p in path])


def _rows(out: Path) -> list[dict[str, str]]:
    return bench.read_rows(out / bench.CSV_NAME)


def _modulo_timing(rows: list[dict[str, str]]) -> list[tuple]:
    keep = [f for f in bench.csv_fields() if f not in bench.TIMING_FIELDS]
    return sorted(tuple(r[f] for f in keep) for r in rows)


# --- parsing and settings --------------------------------------------------------------------------
def test_parse_seeds() -> None:
    assert bench.parse_seeds("0-3,7, 5") == [0, 1, 2, 3, 5, 7]
    assert bench.parse_seeds("4") == [4]
    for bad in ("", "a-3", "5-2", "1,x", "-1"):
        with pytest.raises(ValueError, match="--seeds"):
            bench.parse_seeds(bad)


def test_canonical_settings_drop_defaults_and_validate() -> None:
    assert bench.canonical_settings("default", {}) == "{}"
    assert bench.canonical_settings("default", {"image_noise_std": 0}) == "{}"
    assert bench.canonical_settings("default", {"image_noise_std": 4}) == '{"image_noise_std":4.0}'
    assert bench.canonical_settings("default", {"image_noise_std": 4.0, "altitude_m": 15}) == \
        '{"altitude_m":15.0,"image_noise_std":4.0}'
    # paper_scene4's own jitter is its default: 0 is a real override there
    assert bench.canonical_settings("paper_scene4", {"camera_jitter_m": 0.0}) == '{"camera_jitter_m":0.0}'
    with pytest.raises(TypeError, match="no_such_field"):
        bench.canonical_settings("default", {"no_such_field": 1})
    with pytest.raises(ValueError, match="image_noise_std"):
        bench.canonical_settings("default", {"image_noise_std": -1})


def test_make_jobs_is_seed_major_and_deduplicated() -> None:
    jobs = bench.make_jobs(["a", "b", "a"], ["stereo"], [1, 0, 1], ["default"], [{}, {"image_noise_std": 0}])
    assert [(j.seed, j.planner) for j in jobs] == [(1, "a"), (1, "b"), (0, "a"), (0, "b")]
    assert len({j.key for j in jobs}) == len(jobs)


def test_wilson_and_bootstrap_intervals() -> None:
    s = report.wilson_interval(5, 10)
    assert s.value == 0.5 and s.lo == pytest.approx(0.2366, abs=1e-4) and s.hi == pytest.approx(0.7634, abs=1e-4)
    z = report.wilson_interval(0, 10)
    assert z.lo == 0.0 and z.hi == pytest.approx(0.2775, abs=1e-4)
    assert math.isnan(report.wilson_interval(0, 0).value)
    v = np.random.default_rng(1).normal(3.0, 1.0, 200)
    b = report.bootstrap_mean(v)
    assert b.lo < v.mean() < b.hi and b.n == 200
    half = 1.96 * v.std(ddof=1) / math.sqrt(len(v))  # close to the normal-theory interval for n = 200
    assert b.hi - b.lo == pytest.approx(2 * half, rel=0.15)
    assert report.bootstrap_mean(v) == b  # deterministic
    assert report.bootstrap_mean([2.0]) == report.Stat(2.0, 2.0, 2.0, 1)
    assert report.bootstrap_mean([math.nan]).n == 0


# --- the sweep ------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def pooled_sweep(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, bench.SweepResult, list]:
    out = tmp_path_factory.mktemp("pooled")
    jobs = bench.make_jobs(["image_based", "astar", "boom"], ["stereo", "image"], [0, 1, 2], ["default"])
    seen: list = []
    result = bench.run_sweep(jobs, out, episode_fn=FAKE, workers=2, progress=lambda st: seen.append(
        (st.done, st.total, st.failed, st.eta_s)))
    report.write_report(out, figure_seeds=0)
    return out, result, seen


def test_pool_sweep_writes_every_row_once_with_documented_columns(pooled_sweep) -> None:
    out, result, _ = pooled_sweep
    with open(out / bench.CSV_NAME, newline="") as fh:
        header = next(csv.reader(fh))
    from stereopath.episode import METRIC_FIELDS

    assert tuple(header[: len(METRIC_FIELDS)]) == tuple(METRIC_FIELDS)
    assert set(bench.EXTRA_FIELDS) <= set(header)
    rows = _rows(out)
    assert len(rows) == 18 == result.total == result.ran
    assert len({bench.row_key(r) for r in rows}) == 18
    assert result.failed == 6


def test_raising_episode_is_a_failed_row_and_the_sweep_goes_on(pooled_sweep) -> None:
    out, _, _ = pooled_sweep
    rows = _rows(out)
    failed = [r for r in rows if r["planner"] == "boom"]
    assert len(failed) == 6
    for r in failed:
        assert r["success"] == "False"
        assert r["reason"].startswith("error: RuntimeError: planner boom exploded on seed")
        assert "RuntimeError" in r["error"] and "test_bench.py" in r["error"]
    good = [r for r in rows if r["planner"] != "boom"]
    assert all(r["error"] == "" for r in good)
    assert all(r["reason"] in ("goal_reached", "collision: pit") for r in good)


def test_progress_counts_up_with_an_eta(pooled_sweep) -> None:
    _, _, seen = pooled_sweep
    assert seen[0][0] == 0 and math.isnan(seen[0][3])
    assert [s[0] for s in seen] == list(range(19))
    assert all(s[1] == 18 for s in seen)
    assert seen[-1][2] == 6 and seen[-1][3] == 0.0
    assert all(s[3] >= 0 for s in seen[1:])


def test_summary_has_every_group_and_intervals(pooled_sweep) -> None:
    out, _, _ = pooled_sweep
    text = (out / "summary.md").read_text()
    assert "Wilson" in text and "bootstrap" in text
    for planner in ("image_based", "astar", "boom"):
        for m in ("stereo", "image"):
            assert f"| {planner} | {m} | 3 |" in text
    boom = next(line for line in text.splitlines() if line.startswith("| boom | stereo | 3 |"))
    assert "0.00 [0.00, 0.56]" in boom  # 0 of 3 successes, Wilson interval
    assert "## Failed episodes (errors)" in text
    assert (out / "bars_default.png").stat().st_size > 10_000


def test_paths_are_saved_per_episode(pooled_sweep) -> None:
    out, _, _ = pooled_sweep
    f = bench.paths_file(out, bench.Job(2, "astar", "image", "default"))
    with np.load(f) as z:
        assert z["plan_m"].shape == (4, 2) and z["driven_m"].shape == (20, 2)
        np.testing.assert_allclose(z["goal_m"], [3.0, 3.0])
    assert not bench.paths_file(out, bench.Job(2, "boom", "image", "default")).exists()


def test_resume_skips_done_rows_and_rows_are_deterministic(pooled_sweep, tmp_path: Path) -> None:
    out, _, _ = pooled_sweep
    jobs = bench.make_jobs(["image_based", "astar", "boom"], ["stereo", "image"], [0, 1, 2], ["default"])
    # first a part (in this process), then everything (pooled): the rest only runs
    first = bench.run_sweep(jobs[:5], tmp_path, episode_fn=fake_episode, workers=0)
    assert first.ran == 5
    second = bench.run_sweep(jobs, tmp_path, episode_fn=FAKE, workers=2, keep_errors=True)
    assert (second.skipped, second.ran) == (5, 13)
    third = bench.run_sweep(jobs, tmp_path, episode_fn=FAKE, workers=2, keep_errors=True)
    assert (third.skipped, third.ran) == (18, 0)
    rows = _rows(tmp_path)
    assert len(rows) == 18 and len({bench.row_key(r) for r in rows}) == 18
    # the same rows as the uninterrupted pooled run, timing columns aside
    assert _modulo_timing(rows) == _modulo_timing(_rows(out))
    # ... and the timing columns are the only ones that differ
    a = {bench.row_key(r): r for r in rows}
    b = {bench.row_key(r): r for r in _rows(out)}
    differing = {f for k in a for f in bench.csv_fields() if a[k][f] != b[k][f]}
    assert differing and differing <= set(bench.TIMING_FIELDS)


def test_rerun_retries_only_error_rows_unless_kept(tmp_path: Path) -> None:
    jobs = bench.make_jobs(["astar", "boom"], ["stereo"], [0, 1], ["default"])
    bench.run_sweep(jobs, tmp_path, episode_fn=fake_episode, workers=0)
    kept = bench.run_sweep(jobs, tmp_path, episode_fn=fake_episode, workers=0, keep_errors=True)
    assert (kept.skipped, kept.ran, kept.failed) == (4, 0, 0)
    again = bench.run_sweep(jobs, tmp_path, episode_fn=fake_episode, workers=0)
    assert (again.skipped, again.ran, again.failed) == (2, 2, 2)
    assert len(_rows(tmp_path)) == 4


def test_torn_last_line_is_dropped_and_rerun(tmp_path: Path) -> None:
    jobs = bench.make_jobs(["astar"], ["stereo"], [0, 1, 2], ["default"])
    bench.run_sweep(jobs, tmp_path, episode_fn=fake_episode, workers=0)
    csv_path = tmp_path / bench.CSV_NAME
    data = csv_path.read_bytes()
    csv_path.write_bytes(data[: len(data) - 40])  # a kill in the middle of the last row
    again = bench.run_sweep(jobs, tmp_path, episode_fn=fake_episode, workers=0)
    assert again.ran == 1
    rows = _rows(tmp_path)
    assert sorted(int(r["seed"]) for r in rows) == [0, 1, 2]


def test_other_columns_refuse_to_append(tmp_path: Path) -> None:
    (tmp_path / bench.CSV_NAME).write_text("seed,planner\n0,astar\n")
    with pytest.raises(ValueError, match="another --out"):
        bench.run_sweep(bench.make_jobs(["astar"], ["stereo"], [0], ["default"]), tmp_path,
                        episode_fn=fake_episode, workers=0)


def test_a_dying_worker_becomes_a_failed_row(tmp_path: Path) -> None:
    jobs = bench.make_jobs(["astar", "die"], ["stereo"], [0, 1, 2], ["default"])
    result = bench.run_sweep(jobs, tmp_path, episode_fn=FAKE, workers=2)
    rows = {bench.row_key(r): r for r in _rows(tmp_path)}
    assert len(rows) == 6 and result.ran == 6
    dead = rows[bench.Job(1, "die", "stereo", "default").key]
    assert dead["success"] == "False" and dead["reason"].startswith("error: WorkerDied")
    others = [r for k, r in rows.items() if k != bench.Job(1, "die", "stereo", "default").key]
    assert all(r["error"] == "" for r in others)


# --- the command line ----------------------------------------------------------------------------------
def test_cli_rejects_bad_input_naming_the_option(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    cases = [
        (["--planners", "astar,nope"], "--planners"),
        (["--maps", "lidar"], "--maps"),
        (["--seeds", "3-1"], "--seeds"),
        (["--difficulty", "brutal"], "--difficulty"),
        (["--set", "no_such_field=1"], "--set"),
        (["--set", "image_noise_std=-3"], "--set"),
        (["--sweep-param", "image_noise_std"], "--sweep-param"),
        (["--sweep-param", "altitude_m=1,12"], "--sweep-param"),
        (["--backend", "dask"], "--backend"),
        (["--workers", "-2"], "--workers"),
    ]
    for extra, option in cases:
        try:  # argparse-level errors exit, the others return: status 2 either way
            code = main(["bench", "--out", str(tmp_path / "x"), *extra])
        except SystemExit as exc:
            code = exc.code
        assert code == 2
        assert option in capsys.readouterr().err, extra
    assert not (tmp_path / "x" / bench.CSV_NAME).exists()


def test_cli_sweep_param_writes_curves(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "rob"
    rc = main(["bench", "--episode-fn", FAKE, "--planners", "astar,image_based", "--maps", "stereo",
               "--seeds", "0-5", "--workers", "0", "--sweep-param", "image_noise_std=0,8,16", "--out", str(out),
               "--quiet", "--figure-seeds", "0"])
    assert rc == 0
    rows = _rows(out)
    assert len(rows) == 2 * 6 * 3  # the value 0 is the base settings, run once
    text = (out / "summary.md").read_text()
    assert "## Robustness" in text and "### `image_noise_std` (default)" in text
    assert (out / "robustness_image_noise_std_default.png").exists()
    assert "wrote" in capsys.readouterr().out


def _wait_rows(csv_path: Path, n: int, timeout_s: float) -> None:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        if csv_path.exists() and len(csv_path.read_text().splitlines()) >= n + 1:
            return
        time.sleep(0.05)
    raise AssertionError(f"no {n} rows in {csv_path} after {timeout_s} s")


def test_killed_sweep_keeps_rows_and_resumes_without_duplicates(tmp_path: Path) -> None:
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "stereopath.cli", "bench", "--episode-fn", FAKE, "--planners", "slow,astar",
           "--maps", "stereo,image", "--seeds", "0-3", "--workers", "2", "--out", str(out), "--figure-seeds", "0"]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(TESTS_DIR), os.environ.get("PYTHONPATH", "")]),
           "FAKE_SLEEP_S": "0.4"}
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    try:
        _wait_rows(out / bench.CSV_NAME, 1, 60)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the sweep and its workers, at once
        proc.wait()
    kept = _rows(out)
    assert 1 <= len(kept) < 16
    done = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert f"skipped {len(kept)} already done" in done.stderr
    rows = _rows(out)
    assert len(rows) == 16 and len({bench.row_key(r) for r in rows}) == 16
    assert "ETA" in done.stderr
    # the kept rows are unchanged
    after = {bench.row_key(r): r for r in rows}
    assert all(after[bench.row_key(r)] == r for r in kept)


def test_lock_refuses_a_second_writer(tmp_path: Path) -> None:
    with bench._Lock(tmp_path), pytest.raises(RuntimeError, match="another sweep"):
        bench.run_sweep(bench.make_jobs(["astar"], ["stereo"], [0], ["default"]), tmp_path,
                        episode_fn=fake_episode, workers=0)


# --- ray ---------------------------------------------------------------------------------------------------
def test_ray_backend_gives_the_same_rows(pooled_sweep, tmp_path: Path) -> None:
    ray = pytest.importorskip("ray", reason="ray is not installed (pip install 'stereopath[ray]')")
    out, _, _ = pooled_sweep
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False,
             runtime_env={"env_vars": {"PYTHONPATH": os.pathsep.join([str(TESTS_DIR), str(TESTS_DIR.parent)])}})
    try:
        jobs = bench.make_jobs(["image_based", "astar", "boom"], ["stereo", "image"], [0, 1, 2], ["default"])
        result = bench.run_sweep(jobs, tmp_path, episode_fn=FAKE, workers=2, backend="ray")
    finally:
        ray.shutdown()
    assert (result.ran, result.failed) == (18, 6)
    assert _modulo_timing(_rows(tmp_path)) == _modulo_timing(_rows(out))
    assert bench.paths_file(tmp_path, bench.Job(0, "astar", "stereo", "default")).exists()


def test_paper_mode_prints_the_tables_beside_ours(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "paper"
    rc = main(["bench", "--paper", "--episode-fn", FAKE, "--seeds", "0-2", "--workers", "0", "--out", str(out),
               "--quiet", "--figure-seeds", "0"])
    assert rc == 0
    printed = capsys.readouterr().out
    rows = report.load_rows(out / bench.CSV_NAME)
    assert {r["difficulty"] for r in rows} == set(report.PAPER_SCENES)
    assert {r["planner"] for r in rows} == {"prm", "astar", "image_based"} and {r["map"] for r in rows} == {"stereo"}
    assert len(rows) == 4 * 3 * 3
    for i, size in enumerate(report.PAPER_IMAGE_SIZES):
        assert f"## Scene {i + 1} (`paper_scene{i + 1}`, {size} px)" in printed
    ours = report.bootstrap_mean(r["planning_s"] for r in rows
                                 if r["difficulty"] == "paper_scene2" and r["planner"] == "astar").value
    line = next(ln for ln in printed.splitlines() if ln.startswith("| astar | stereo | 3 | 124.769130 |"))
    assert f"| {124.769130 / ours:.1f}x |" in line
    assert (out / "paper.md").read_text() in printed


def test_path_figure_over_the_drone_image(pooled_sweep) -> None:
    out, _, _ = pooled_sweep
    files = report.write_report(out, figure_seeds=1)
    fig = out / "paths_default_base_seed0.png"
    assert fig in files and fig.stat().st_size > 50_000
    with np.load(bench.scene_file(out, "default", "{}", 0)) as z:
        assert z["left"].shape == (800, 800, 3) and set(np.unique(z["kind"])) <= {0, 1, 2, 3, 4}


def test_code_version_counts_code_not_rewritten_results(tmp_path: Path) -> None:
    """A sweep rewriting its committed results (docs/) or prose (*.md) runs unchanged code: no "-dirty";
    a changed tracked code file is "-dirty"; outside a checkout, "unknown"."""
    import shutil

    from stereopath.bench_cmd import _code_version

    if shutil.which("git") is None:
        pytest.skip("git is not installed")
    assert _code_version(tmp_path) == "unknown"

    def git(*args: str) -> None:
        subprocess.run(["git", *args], cwd=tmp_path, check=True, capture_output=True)

    git("init", "-q")
    (tmp_path / "pkg").mkdir()
    (tmp_path / "docs" / "results").mkdir(parents=True)
    (tmp_path / "pkg" / "code.py").write_text("x = 1\n")
    (tmp_path / "docs" / "results" / "summary.md").write_text("old\n")
    (tmp_path / "README.md").write_text("old\n")
    git("add", "-A")
    git("-c", "user.name=t", "-c", "user.email=t@example.com", "commit", "-qm", "c")
    clean = _code_version(tmp_path / "pkg")
    assert clean and clean != "unknown" and not clean.endswith("-dirty")
    (tmp_path / "docs" / "results" / "summary.md").unlink()  # a sweep's rerun deletes and rewrites its results
    (tmp_path / "README.md").write_text("new\n")
    assert _code_version(tmp_path / "pkg") == clean
    (tmp_path / "pkg" / "code.py").write_text("x = 2\n")
    assert _code_version(tmp_path / "pkg") == clean + "-dirty"
