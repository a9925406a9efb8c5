"""``stereopath bench`` on real closed-loop episodes: 2 planners x 2 seeds (~3-8 s an episode).

One pooled sweep (the module fixture) is the reference; a second sweep of the same combinations is
killed (SIGKILL, with its workers) after its first row and resumed: it must end with the same rows,
timing columns aside, and no duplicates.
"""

from __future__ import annotations

import csv
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from stereopath import bench, report
from stereopath.episode import METRIC_FIELDS

PLANNERS = ["image_based", "astar"]
SEEDS = [0, 1]


def _modulo_timing(rows: list[dict[str, str]]) -> list[tuple]:
    keep = [f for f in bench.csv_fields() if f not in bench.TIMING_FIELDS]
    return sorted(tuple(r[f] for f in keep) for r in rows)


@pytest.fixture(scope="module")
def real_sweep(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, bench.SweepResult]:
    out = tmp_path_factory.mktemp("real")
    jobs = bench.make_jobs(PLANNERS, ["stereo"], SEEDS, ["default"])
    result = bench.run_sweep(jobs, out, workers=2)
    report.write_report(out, figure_seeds=1)
    return out, result


def test_small_real_sweep_writes_csv_and_summary(real_sweep: tuple[Path, bench.SweepResult]) -> None:
    out, result = real_sweep
    with open(out / bench.CSV_NAME, newline="") as fh:
        reader = csv.DictReader(fh)
        header = tuple(reader.fieldnames or ())
        rows = list(reader)
    assert header == tuple(dict.fromkeys(tuple(METRIC_FIELDS) + bench.EXTRA_FIELDS))
    assert (result.ran, len(rows)) == (4, 4)
    assert {(int(r["seed"]), r["planner"]) for r in rows} == {(s, p) for s in SEEDS for p in PLANNERS}
    for r in rows:
        assert r["error"] == "", r["error"]
        assert r["success"] in ("True", "False") and r["reason"]
        assert float(r["optimal_length_m"]) > 5.0  # start and goal are 6.5-8.5 m apart
        assert float(r["perception_s"]) > 0 and float(r["wall_s"]) > 0
        if r["success"] == "True":
            # the optimal is an 8-connected grid route (<= 8% long) and the goal counts within its radius
            assert int(r["steps"]) > 0 and float(r["path_length_m"]) > 0.8 * float(r["optimal_length_m"]) - 0.4
    # same scene for both planners of a seed: the truth's optimal length agrees
    by_seed: dict[str, set[str]] = {}
    for r in rows:
        by_seed.setdefault(r["seed"], set()).add(r["optimal_length_m"])
    assert all(len(v) == 1 for v in by_seed.values())
    text = (out / "summary.md").read_text()
    for p in PLANNERS:
        assert f"| {p} | stereo | 2 |" in text
    assert (out / "bars_default.png").exists()
    assert (out / "paths_default_base_seed0.png").stat().st_size > 50_000
    assert bench.paths_file(out, bench.Job(0, "astar", "stereo", "default")).exists()


def test_killed_real_sweep_resumes_to_the_same_rows(real_sweep: tuple[Path, bench.SweepResult],
                                                   tmp_path: Path) -> None:
    ref, _ = real_sweep
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "stereopath.cli", "bench", "--planners", ",".join(PLANNERS), "--maps", "stereo",
           "--seeds", "0-1", "--workers", "2", "--out", str(out), "--figure-seeds", "0"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    csv_path = out / bench.CSV_NAME
    try:
        t0 = time.monotonic()
        while not (csv_path.exists() and len(csv_path.read_text().splitlines()) >= 2):
            assert time.monotonic() - t0 < 90, "no row after 90 s"
            assert proc.poll() is None, "the sweep ended before it could be killed"
            time.sleep(0.05)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    kept = bench.read_rows(csv_path)
    assert 1 <= len(kept) < 4
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stderr[-2000:]
    rows = bench.read_rows(csv_path)
    assert len(rows) == 4 and len({bench.row_key(r) for r in rows}) == 4
    assert _modulo_timing(rows) == _modulo_timing(bench.read_rows(ref / bench.CSV_NAME))


def test_a_planner_that_raises_is_a_failed_row(tmp_path: Path) -> None:
    jobs = [bench.Job(0, "no_such_planner", "stereo", "default")]
    result = bench.run_sweep(jobs, tmp_path, workers=0)
    (row,) = bench.read_rows(tmp_path / bench.CSV_NAME)
    assert result.failed == 1
    assert row["success"] == "False"
    # PluginError is a ValueError; raised where specs are resolved (stereopath/plugins.py)
    assert row["reason"].startswith("error: PluginError: unknown planner 'no_such_planner'")
    assert "plugins.py" in row["error"]
    assert math.isfinite(float(row["job_wall_s"]))
