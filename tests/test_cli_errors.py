"""Every user error of the ``stereopath`` command line: exit status 2, one line on stderr naming the
option, field or file (and what is allowed), no traceback, and no work done before the error.

The table runs the commands in this process (``stereopath.cli.main``) with the work functions
(``run_episode``, ``perceive``, the bench's episode function) replaced by ones that fail the test if
called; two rows also run the real console entry point in a subprocess.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from stereopath import bench
from stereopath.cli import main

TESTS_DIR = Path(__file__).resolve().parent
FAKE = "test_bench:fake_episode"


def _no_work(*_: object, **__: object) -> None:
    raise AssertionError("the command did work before rejecting its input")


@pytest.fixture()
def files(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> dict[str, str]:
    """Paths the table refers to: a valid stereo pair and calibration, a regular file, a missing one."""
    import stereopath.episode
    import stereopath.perception

    monkeypatch.setattr(stereopath.episode, "run_episode", _no_work)
    monkeypatch.setattr(stereopath.perception, "perceive", _no_work)
    img = np.random.default_rng(0).integers(0, 255, (64, 80, 3), dtype=np.uint8)
    cv2.imwrite(str(tmp_path / "left.png"), img)
    cv2.imwrite(str(tmp_path / "right.png"), img)
    (tmp_path / "calib.json").write_text('{"fx": 80, "fy": 80, "cx": 40, "cy": 32, "baseline_m": 0.2, '
                                         '"camera_height_m": 10}')
    (tmp_path / "a_file").write_text("not a directory")
    (tmp_path / "garbage.png").write_bytes(b"not a PNG")
    # issue 26: outputs
    outside = tmp_path / "outside"
    outside.mkdir()
    (outside / "precious.txt").write_text("must survive")
    (tmp_path / "linked_out").symlink_to(outside, target_is_directory=True)  # --out itself a link
    trap = tmp_path / "trap"
    (trap / "paths").mkdir(parents=True)
    (trap / "metrics.json").symlink_to(outside / "precious.txt")  # a result name leading outside
    (trap / "episodes.csv").symlink_to(outside / "precious.txt")
    (trap / "overlay.png").symlink_to(outside / "precious.txt")
    (trap / "paths" / "default").symlink_to(outside, target_is_directory=True)  # deeper, for bench
    done = tmp_path / "done"
    done.mkdir()
    for name in ("metrics.json", "scene.json"):  # an earlier run's results
        (done / name).write_text("{}")
    # issue 26: inputs
    np.savez(tmp_path / "small_first.npz", a=np.zeros((3, 3)), b=np.zeros((65, 65)))
    cv2.imwrite(str(tmp_path / "h16.png"), np.full((65, 65), 1000, np.uint16))
    nod = np.zeros((65, 65), np.float32)
    nod[5, 7] = -32768.0
    np.save(tmp_path / "nodata.npy", nod)
    png = bytearray((tmp_path / "left.png").read_bytes())
    png[40] ^= 0xFF  # a broken chunk: libpng prints its own "libpng error" line
    (tmp_path / "broken.png").write_bytes(bytes(png))
    (tmp_path / "typo.json").write_text('{"fx": 80, "fy": 80, "cx": 40, "cy": 32, "baselin_m": 0.2}')
    (tmp_path / "k_vs_cx.json").write_text('{"fx": 80, "fy": 80, "cx": 40, "cy": 32, "baseline_m": 0.2, '
                                           '"K": [[80, 0, 41], [0, 80, 32], [0, 0, 1]]}')
    return {"DIR": str(tmp_path / "out"), "FILE": str(tmp_path / "a_file"), "UNDER_FILE": str(tmp_path / "a_file/x"),
            "L": str(tmp_path / "left.png"), "R": str(tmp_path / "right.png"), "CAL": str(tmp_path / "calib.json"),
            "MISSING": str(tmp_path / "missing.png"), "TMP": str(tmp_path),
            "GARBAGE": str(tmp_path / "garbage.png"), "LINKED": str(tmp_path / "linked_out"), "TRAP": str(trap),
            "DONE": str(done), "LONG": str(tmp_path / ("x" * 300)), "NPZ3": str(tmp_path / "small_first.npz"),
            "NPZ": str(tmp_path / "small_first.npz") + ":b", "H16": str(tmp_path / "h16.png"),
            "NODATA": str(tmp_path / "nodata.npy"), "BROKEN": str(tmp_path / "broken.png"),
            "TYPO": str(tmp_path / "typo.json"), "KCX": str(tmp_path / "k_vs_cx.json")}


EP = ["episode", "--seed", "0"]
PC = ["perceive", "{L}", "{R}", "--calib", "{CAL}"]
BE0 = ["bench", "--episode-fn", FAKE, "--planners", "astar", "--maps", "stereo", "--workers", "0", "--quiet",
       "--figure-seeds", "0"]
BE = [*BE0, "--seeds", "0-1"]

#: (argv, what the one line must contain)
CASES: list[tuple[list[str], list[str]]] = [
    # episode: config overrides
    ([*EP, "--set", "foo=1", "--out", "{DIR}"], ["foo", "image_noise_std"]),  # names the field, lists the fields
    ([*EP, "--set", "baseline_m=abc", "--out", "{DIR}"], ["baseline_m", "abc"]),
    ([*EP, "--set", "difficulty=hard", "--out", "{DIR}"], ["difficulty", "--difficulty", "paper_scene1"]),
    ([*EP, "--set", "image_noise_std=-3", "--out", "{DIR}"], ["image_noise_std", "allowed"]),
    ([*EP, "--set", "image_noise_std", "--out", "{DIR}"], ["--set", "FIELD=VALUE"]),
    ([*EP, "--set", "n_hills=[1,2,3]", "--out", "{DIR}"], ["n_hills", "pair"]),
    ([*EP, "--set", "control_hz=0", "--out", "{DIR}"], ["control_hz"]),
    ([*EP, "--set", "image_noise_std=1", "--set", "image_noise_std=2", "--out", "{DIR}"], ["image_noise_std", "twice"]),
    # episode: arguments
    (["episode", "--seed", "-1", "--out", "{DIR}"], ["--seed", ">= 0"]),
    (["episode", "--seed", "abc", "--out", "{DIR}"], ["--seed", "abc"]),
    (["episode", "--out", "{DIR}"], ["--seed"]),
    ([*EP, "--planner", "nope", "--out", "{DIR}"], ["--planner", "nope", "image_based"]),
    ([*EP, "--difficulty", "brutal", "--out", "{DIR}"], ["--difficulty", "brutal", "easy"]),
    # episode: outputs, checked before the episode runs
    ([*EP, "--out", "{FILE}"], ["{FILE}", "not a directory"]),
    ([*EP, "--out", "{UNDER_FILE}"], ["{UNDER_FILE}"]),
    ([*EP, "--out", "/proc/stereopath_x"], ["/proc/stereopath_x"]),
    # perceive
    ([*PC, "--marker-id", "999", "--out", "{DIR}"], ["--marker-id", "999", "49"]),
    ([*PC, "--marker-id", "-1", "--out", "{DIR}"], ["--marker-id", "49"]),
    ([*PC, "--out", "{FILE}"], ["{FILE}", "not a directory"]),
    ([*PC, "--out", "/proc/stereopath_x"], ["/proc/stereopath_x"]),
    (["perceive", "{MISSING}", "{R}", "--calib", "{CAL}", "--out", "{DIR}"], ["{MISSING}"]),
    (["perceive", "{L}", "{R}", "--calib", "{MISSING}", "--out", "{DIR}"], ["{MISSING}"]),
    (["perceive", "{GARBAGE}", "{R}", "--calib", "{CAL}", "--out", "{DIR}"], ["{GARBAGE}"]),
    # bench
    ([*BE, "--out", "{FILE}"], ["{FILE}", "not a directory"]),
    ([*BE, "--out", "/proc/stereopath_x"], ["/proc/stereopath_x"]),
    ([*BE, "--set", "difficulty=hard", "--out", "{DIR}"], ["difficulty", "--difficulty"]),
    ([*BE, "--set", "foo=1", "--out", "{DIR}"], ["foo"]),
    ([*BE, "--set", "baseline_m=abc", "--out", "{DIR}"], ["baseline_m", "abc"]),
    ([*BE0, "--seeds", "0-99999999", "--out", "{DIR}"], ["--seeds", "100000000", "at most"]),
    (["bench", "--planners", "astar,nope", "--out", "{DIR}"], ["--planners", "nope", "image_based"]),
    ([*BE, "--workers", "-2", "--out", "{DIR}"], ["--workers"]),
    ([*BE, "--episode-fn", "no_such_module_xyz:run", "--out", "{DIR}"], ["--episode-fn", "no_such_module_xyz"]),
    ([*BE, "--episode-fn", "test_bench:no_such_fn", "--out", "{DIR}"], ["--episode-fn", "no_such_fn"]),
    (["bench", "--report-only", "--out", "{TMP}/nothing_here"], ["{TMP}/nothing_here"]),
    # the command itself
    (["nope"], ["nope", "episode"]),
    # issue 26, outputs: never lost or misplaced
    ([*EP, "--out", ""], ["--out", "empty path"]),
    ([*PC, "--out", ""], ["--out", "empty path"]),
    ([*BE, "--out", ""], ["--out", "empty path"]),
    ([*EP, "--out", "{LONG}"], ["--out", "300 bytes", "255"]),
    ([*PC, "--out", "{LONG}/x"], ["--out", "300 bytes", "255"]),
    ([*BE, "--out", "{LONG}"], ["--out", "300 bytes", "255"]),
    ([*EP, "--out", "{LINKED}"], ["{LINKED}", "symbolic link"]),
    ([*BE, "--out", "{LINKED}"], ["{LINKED}", "symbolic link"]),
    ([*EP, "--out", "{TRAP}"], ["{TRAP}", "symbolic link", "outside"]),
    ([*PC, "--out", "{TRAP}"], ["{TRAP}", "symbolic link", "outside"]),
    ([*BE, "--out", "{TRAP}"], ["{TRAP}", "symbolic link", "outside"]),
    ([*EP, "--out", "{DONE}"], ["{DONE}", "metrics.json", "--force"]),
    ([*PC, "--out", "{DONE}"], ["{DONE}", "scene.json", "--force"]),
    # issue 26, no silent surprises
    ([*BE0, "--seeds", "", "--out", "{DIR}"], ["--seeds", "no seed"]),
    ([*BE, "--planners", "", "--out", "{DIR}"], ["--planners", "no planner"]),
    ([*BE, "--maps", "", "--out", "{DIR}"], ["--maps", "none given"]),
    ([*BE, "--difficulty", "", "--out", "{DIR}"], ["--difficulty", "none given"]),
    ([*BE, "--sweep-param", "image_noise_std=0,4", "--sweep-param", "image_noise_std=8", "--out", "{DIR}"],
     ["--sweep-param image_noise_std", "twice"]),
    ([*BE, "--robustness", "--sweep-param", "image_noise_std=1", "--out", "{DIR}"],
     ["--sweep-param image_noise_std", "--robustness"]),
    ([*EP, "--set", "goal_radius_m=1.5", "--set", "start_goal_separation_m=[1,1.2]", "--out", "{DIR}"],
     ["start_goal_separation_m", "goal_radius_m", "1.790"]),
    ([*EP, "--heightmap", "{H16}", "--out", "{DIR}"], ["heightmap_scale_m", "uint16"]),
    ([*BE, "--heightmap", "{H16}", "--out", "{DIR}"], ["heightmap_scale_m", "uint16"]),
    ([*EP, "--heightmap", "{NODATA}", "--out", "{DIR}"], ["nodata", "-32768", "1 of 4225"]),
    ([*EP, "--dem", "{NODATA}", "--out", "{DIR}"], ["--dem", "nodata", "-32768"]),
    ([*PC[:4], "{TYPO}", "--out", "{DIR}"], ["baselin_m", "baseline_m"]),
    ([*PC[:4], "{KCX}", "--out", "{DIR}"], ["'cx'", "contradicts", "'K'"]),
    # issue 26, no tracebacks for user errors
    ([*EP, "--set", "arena_size_m=3", "--set", "start_goal_separation_m=[1.5,2.5]", "--out", "{DIR}"],
     ["--seed 0", "no feasible scene", "arena_size_m=3"]),
    (["bench", "--planners", "astar", "--maps", "stereo", "--workers", "0", "--quiet", "--seeds", "0",
      "--set", "arena_size_m=3", "--set", "start_goal_separation_m=[1.5,2.5]", "--out", "{DIR}"],
     ["no feasible scene", "arena_size_m=3"]),
    ([*EP, "--planner", "os:system", "--out", "{DIR}"], ["--planner os:system", "planner()"]),
    ([*EP, "--controller", "os:system", "--out", "{DIR}"], ["--controller os:system", "controller(trajectory"]),
    (["bench", "--planners", "astar,os:system", "--workers", "0", "--out", "{DIR}"], ["--planners os:system"]),
    ([*EP, "--heightmap", "{NPZ3}", "--out", "{DIR}"], ["3 x 3", "first array", "sides >= 8"]),
    ([*EP, "--heightmap", "{NPZ}", "--heightmap-cell-m", "0", "--out", "{DIR}"],
     ["--heightmap-cell-m 0", "[0.02, 0.25]", "heightmap_cell_m"]),
    ([*EP, "--heightmap", "{BROKEN}", "--out", "{DIR}"], ["{BROKEN}", "library said: libpng error"]),
    (["perceive", "{BROKEN}", "{R}", "--calib", "{CAL}", "--out", "{DIR}"], ["{BROKEN}", "libpng error"]),
]



def _fill(argv: list[str], files: dict[str, str]) -> list[str]:
    return [a.format(**files) for a in argv]


@pytest.mark.parametrize(("argv", "expect"), CASES, ids=[" ".join(c[0]) for c in CASES])
def test_user_error_exits_2_with_one_line(argv: list[str], expect: list[str], files: dict[str, str],
                                          capfd: pytest.CaptureFixture) -> None:
    try:
        code = main(_fill(argv, files))
    except SystemExit as exc:
        code = exc.code
    captured = capfd.readouterr()  # fd level: a C library's own stderr line would show
    err = captured.err
    assert code == 2, err
    lines = err.strip("\n").splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for text in _fill(expect, files):
        assert text in lines[0], (text, lines[0])
    if "{NPZ3}" in argv:
        assert "heightmap_cell_m=5.0" not in lines[0]  # the .npz's 3 x 3 array is blamed, not a derived cell
    if "--heightmap-cell-m" in argv:
        assert "arena_size_m" not in lines[0]  # the option is blamed, not the arena derived from it
    # no results were written, nothing was run, nothing outside --out was touched
    assert not (Path(files["DIR"]) / bench.CSV_NAME).exists()
    assert not (Path(files["DIR"]) / "metrics.json").exists()
    assert (Path(files["TMP"]) / "outside" / "precious.txt").read_text() == "must survive"
    assert sorted(p.name for p in (Path(files["TMP"]) / "outside").iterdir()) == ["precious.txt"]


@pytest.mark.parametrize("argv", [[*EP, "--set", "foo=1", "--out", "{DIR}"],
                                  [*BE0, "--seeds", "0-99999999", "--out", "{DIR}"]])
def test_console_entry_point_one_line_exit_2(argv: list[str], files: dict[str, str]) -> None:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(TESTS_DIR), os.environ.get("PYTHONPATH", "")])}
    done = subprocess.run([sys.executable, "-m", "stereopath.cli", *_fill(argv, files)], env=env,
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2, done.stderr
    assert len(done.stderr.strip("\n").splitlines()) == 1 and "Traceback" not in done.stderr, done.stderr
    assert done.stdout == ""


def test_seed_count_is_taken_from_the_ranges_before_expanding() -> None:
    assert bench.parse_seeds("0-9,5-14", max_seeds=15) == list(range(15))  # the union: 15 seeds
    with pytest.raises(ValueError, match="16 seeds; at most 15"):
        bench.parse_seeds("0-9,5-14,20", max_seeds=15)
    with pytest.raises(ValueError, match=f"at most {bench.MAX_SEEDS}"):
        bench.parse_seeds("0-999999999999")  # refused without building the list


def test_set_fields_that_need_each_other_pass_together_and_a_bad_one_is_named() -> None:
    """Fields valid only together (a larger square image: width alone would leave the arena out of
    view) pass as a set; a bad field in the set is still named with its range."""
    from stereopath.episode_cmd import UsageError, check_overrides

    check_overrides("default", {"image_width_px": 1600, "image_height_px": 1600})
    with pytest.raises(UsageError, match="^--set image_height_px: "):
        check_overrides("default", {"image_height_px": 1600})
    with pytest.raises(UsageError, match="^--set image_width_px: image_width_px=-3 is out of range"):
        check_overrides("default", {"image_width_px": -3, "image_height_px": 1600})


def test_a_closed_stdout_ends_every_subcommand_quietly(files: dict[str, str]) -> None:
    """``stereopath ... | head -1`` with the reader gone before the first line: no traceback, exit status
    141 (128 + SIGPIPE; --help: 0, argparse's own way), and (bench) the results written all the same. The
    subcommands run in parallel subprocesses whose stdout pipe is closed at once."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(TESTS_DIR), os.environ.get("PYTHONPATH", "")])}
    out = Path(files["TMP"]) / "piped"
    commands = [["episode", "--help"], ["perceive", "--help"], ["bench", "--help"],
                [*BE, "--out", str(out)]]
    procs = []
    for argv in commands:
        p = subprocess.Popen([sys.executable, "-m", "stereopath.cli", *argv], env=env, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
        p.stdout.close()  # the reader is gone
        procs.append(p)
    # stderr into the closed pipe too (``2>&1 | head -1``): its progress lines do not stop the work
    both = Path(files["TMP"]) / "piped_both"
    joint = subprocess.Popen([sys.executable, "-m", "stereopath.cli", *BE, "--out", str(both)], env=env,
                             stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    joint.stdout.close()
    for argv, p in zip(commands, procs, strict=True):
        err = p.stderr.read()
        p.wait(timeout=120)
        p.stderr.close()
        assert "Traceback" not in err and "BrokenPipe" not in err, (argv, err)
        if "--help" in argv:  # argparse drops a failed write of its help text: status 0
            assert p.returncode == 0 and err == "", (argv, p.returncode, err)
        else:
            assert p.returncode == 141, (argv, p.returncode, err)
            assert "error" not in err, err  # bench's own progress lines only
    assert (out / bench.CSV_NAME).is_file() and (out / "summary.md").is_file()
    assert joint.wait(timeout=120) == 141
    assert (both / bench.CSV_NAME).is_file() and (both / "summary.md").is_file()
