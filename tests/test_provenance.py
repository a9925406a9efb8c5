"""Provenance in every result (issue 26 item 5): version, commit, config away from its preset, terrain
source, numba's compile time apart; ``stereopath --version`` without the simulation stack.

metrics.json of a real episode: tests/test_closed_loop.py::test_episode_command_writes_metrics_and_pictures.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import stereopath
from stereopath import bench, provenance
from stereopath.envs.config import preset
from stereopath.episode import METRIC_FIELDS, PROVENANCE_FIELDS

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("pybullet", "gymnasium", "numba", "numpy", "cv2", "matplotlib")


# --- commit ----------------------------------------------------------------------------------------
def test_code_commit_is_git_describe_of_this_checkout_or_unknown():
    commit = provenance.code_commit()
    git = shutil.which("git")
    if git is None or not (ROOT / ".git").exists():
        assert commit == "unknown"
        return
    want = subprocess.run([git, "-C", str(ROOT), "describe", "--always", "--dirty", "--abbrev=12"],
                          capture_output=True, text=True).stdout.strip()
    assert commit == want and len(commit) >= 12


def test_describe_outside_a_checkout_of_the_project_is_unknown(tmp_path, monkeypatch):
    assert provenance._describe(tmp_path) == "unknown"  # no pyproject, no .git
    (tmp_path / "pyproject.toml").write_text("[project]\nname = 'x'\n")
    assert provenance._describe(tmp_path) == "unknown"  # no .git
    git = shutil.which("git")
    if git is not None:
        subprocess.run([git, "init", "-q", str(tmp_path)], check=True)
        assert provenance._describe(tmp_path) == "unknown"  # a repository without a commit
        inner = tmp_path / "sub"
        inner.mkdir()
        (inner / "pyproject.toml").write_text("")
        (inner / ".git").write_text("gitdir: nowhere\n")
        assert provenance._describe(inner) == "unknown"  # not the top of its work tree
    monkeypatch.setenv("PATH", str(tmp_path / "no-git-here"))
    assert provenance._describe(ROOT) == "unknown"  # no git program at all


# --- config and terrain ------------------------------------------------------------------------------
def test_config_overrides_are_the_fields_away_from_the_preset():
    assert provenance.config_overrides_json(preset("default")) == "{}"
    assert provenance.config_overrides_json(preset("hard")) == "{}"  # the preset's own values are not overrides
    cfg = preset("default", privileged=True, n_distractors=0, start_goal_separation_m=(5.0, 6.0))
    assert json.loads(provenance.config_overrides_json(cfg)) == {
        "privileged": True, "n_distractors": 0, "start_goal_separation_m": [5.0, 6.0]}
    # the hard preset's blob fields are dropped for the natural family: only the family is an override
    assert provenance.config_overrides(preset("hard", terrain="natural")) == {"terrain": "natural"}
    assert provenance.config_overrides(preset("hard", n_hills=(1, 1))) == {"n_hills": [1, 1]}
    # a runner's own setting that does not change the run (run_episode's survey_in_observation=False)
    quiet = preset("default", survey_in_observation=False, privileged=True)
    assert provenance.config_overrides(quiet, ignore=("survey_in_observation",)) == {"privileged": True}


def test_terrain_source_names_the_family_the_file_and_its_hash(tmp_path):
    assert provenance.terrain_source(preset("default")) == {"terrain_family": "blobs", "terrain_file": "",
                                                            "terrain_sha256": ""}
    dem = np.random.default_rng(0).normal(0.0, 5.0, (80, 80))
    path = tmp_path / "my_dem.npy"
    np.save(path, dem)
    cfg = preset("default", terrain="dem", dem_path=str(path))
    want = hashlib.sha256(path.read_bytes()).hexdigest()[:12]
    assert provenance.terrain_source(cfg) == {"terrain_family": "dem", "terrain_file": "my_dem.npy",
                                              "terrain_sha256": want}
    hm = np.zeros((81, 81))
    hm[30:50, 30:50] = 0.3
    cfg = preset("default", heightmap=hm, heightmap_cell_m=0.125)
    src = provenance.terrain_source(cfg)
    assert src["terrain_family"] == "heightmap" and src["terrain_file"] == ""
    assert src["terrain_sha256"] == provenance.array_hash(hm) != provenance.array_hash(np.zeros((81, 81)))
    overrides = provenance.config_overrides(cfg)  # the array as its shape and hash, not its values
    assert overrides["heightmap"] == {"array": [81, 81], "sha256": src["terrain_sha256"]}


def test_metric_fields_end_with_the_provenance_block():
    assert METRIC_FIELDS[-len(PROVENANCE_FIELDS):] == PROVENANCE_FIELDS
    assert set(provenance.KEYS) | {"compile_s"} == set(PROVENANCE_FIELDS)
    assert "compile_s" in bench.TIMING_FIELDS


# --- every sweep row ---------------------------------------------------------------------------------
def test_every_sweep_row_carries_provenance_also_failed_ones(tmp_path):
    jobs = bench.make_jobs(["astar", "boom"], ["stereo"], [0], ["default"], [{"privileged": True}])
    bench.run_sweep(jobs, tmp_path, episode_fn="test_bench:fake_episode", workers=0, keep_errors=True)
    rows = bench.read_rows(tmp_path / bench.CSV_NAME)
    assert len(rows) == 2 and sum(bool(r["error"]) for r in rows) == 1  # "boom" raised
    for r in rows:
        assert r["stereopath_version"] == stereopath.__version__
        assert r["code_commit"] == provenance.code_commit()
        assert json.loads(r["config_overrides"]) == {"privileged": True}
        assert r["terrain_family"] == "blobs"


# --- compile time ------------------------------------------------------------------------------------
def test_compile_clock_counts_numba_compiles_inside_the_block_only():
    numba = pytest.importorskip("numba")

    @numba.njit(cache=False)
    def inner(x):
        return x * 2.0 + 1.0

    @numba.njit(cache=False)
    def outer(x):
        return inner(x) - 3.0

    t0 = time.perf_counter()
    with provenance.CompileClock() as clock:
        assert outer(2.0) == 2.0  # compiles outer, and inner inside it (nested: counted once)
    wall = time.perf_counter() - t0
    compiled = clock.seconds
    assert 0.0 < compiled <= wall
    outer(3.0)  # already compiled: nothing more inside or outside the block
    with provenance.CompileClock() as again:
        outer(4.0)
    assert again.seconds == 0.0 and clock.seconds == compiled

    @numba.njit(cache=False)
    def later(x):
        return x + 1.0

    later(1.0)  # compiled after the block: not counted
    assert clock.seconds == compiled


# --- --version ---------------------------------------------------------------------------------------
def test_version_imports_no_simulation_stack():
    code = ("import sys\nfrom stereopath.cli import main\nrc = main(['--version'])\n"
            f"print(f'{{rc}}|' + ','.join(m for m in {HEAVY!r} if m in sys.modules))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    first, last = done.stdout.strip().splitlines()
    assert first == f"stereopath {stereopath.__version__}"
    assert last == "0|", f"exit status | imported for --version: {last}"
    done = subprocess.run([sys.executable, "-m", "stereopath.cli", "--version"], capture_output=True, text=True,
                          timeout=60)
    assert (done.returncode, done.stdout, done.stderr) == (0, f"stereopath {stereopath.__version__}\n", "")
