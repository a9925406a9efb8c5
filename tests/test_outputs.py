"""Issue 26, item 2: result files are never lost or misplaced (:mod:`stereopath.outputs`).

Every writer writes a temporary name in the target's folder and renames it; a failed write leaves the
old file (or none) and no temporary, and is an ``OutputError`` naming the file; the CLI turns it into one
line and exit status 1. Links that lead outside ``--out`` are refused; earlier results are replaced only
with ``--force`` (``bench`` resumes and lists what it replaced).
"""

from __future__ import annotations

import errno
import json
import os
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from stereopath import outputs
from stereopath.cli import main
from stereopath.outputs import OutputError

FAKE = "test_bench:fake_episode"
BENCH = ["bench", "--episode-fn", FAKE, "--planners", "astar", "--maps", "stereo", "--workers", "0", "--quiet",
         "--figure-seeds", "0", "--seeds", "0-1"]


def _names(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


def test_each_writer_renames_a_complete_file_into_place(tmp_path: Path) -> None:
    img = np.random.default_rng(0).integers(0, 255, (20, 30, 3), dtype=np.uint8)
    outputs.write_text(tmp_path / "a.json", '{"x": 1}')
    outputs.write_image(tmp_path / "b.png", img)
    outputs.save_npy(tmp_path / "c.npy", np.arange(5.0))
    outputs.save_npz(tmp_path / "d.npz", x=np.arange(3))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plt.figure()
    outputs.save_figure(fig, tmp_path / "e.png", dpi=20)
    plt.close(fig)
    assert _names(tmp_path) == ["a.json", "b.png", "c.npy", "d.npz", "e.png"]  # no temporary left
    assert json.loads((tmp_path / "a.json").read_text()) == {"x": 1}
    np.testing.assert_array_equal(cv2.imread(str(tmp_path / "b.png")), img)
    np.testing.assert_array_equal(np.load(tmp_path / "c.npy"), np.arange(5.0))
    np.testing.assert_array_equal(np.load(tmp_path / "d.npz")["x"], np.arange(3))
    assert (tmp_path / "e.png").read_bytes()[:4] == b"\x89PNG"


def test_a_failed_write_names_the_file_keeps_the_old_one_and_leaves_no_temporary(tmp_path: Path,
                                                                                 monkeypatch: pytest.MonkeyPatch
                                                                                 ) -> None:
    target = tmp_path / "overlay.png"
    target.write_bytes(b"the previous result")
    img = np.zeros((8, 8, 3), np.uint8)
    # cv2.imwrite's way to fail: it returns False (a full disk, a codec error)
    monkeypatch.setattr(cv2, "imwrite", lambda *a, **k: False)
    with pytest.raises(OutputError, match=f"^cannot write {target}: the writer reported failure$"):
        outputs.write_image(target, img)
    monkeypatch.undo()
    # a full disk in the middle of a write
    def full(tmp: Path) -> None:
        tmp.write_bytes(b"half")
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    with pytest.raises(OutputError, match=f"^cannot write {target}: No space left on device$"):
        outputs.write_atomic(target, full)
    # a real library error: OpenCV has no writer for the suffix
    with pytest.raises(OutputError, match=r"cannot write .*x\.nosuchformat: error: .*could not find a writer"):
        outputs.write_image(tmp_path / "x.nosuchformat", img)
    # a real file-system error: the target is a directory
    (tmp_path / "adir").mkdir()
    with pytest.raises(OutputError, match=r"cannot write .*adir: Is a directory"):
        outputs.write_text(tmp_path / "adir", "text")
    assert target.read_bytes() == b"the previous result"
    assert _names(tmp_path) == ["adir", "overlay.png"]


def test_writers_refuse_links_out_and_overlong_names(tmp_path: Path) -> None:
    out, elsewhere = tmp_path / "out", tmp_path / "elsewhere"
    out.mkdir()
    elsewhere.mkdir()
    (elsewhere / "victim.json").write_text("keep")
    (out / "metrics.json").symlink_to(elsewhere / "victim.json")
    (out / "sub").symlink_to(elsewhere, target_is_directory=True)
    with pytest.raises(OutputError, match="symbolic link to .*victim.json, outside"):
        outputs.write_text(out / "metrics.json", "{}", root=out)
    with pytest.raises(OutputError, match="its folder leads outside"):
        outputs.write_text(out / "sub" / "x.json", "{}", root=out)
    assert (elsewhere / "victim.json").read_text() == "keep" and _names(elsewhere) == ["victim.json"]
    # a link inside the folder to a file inside it is replaced by the rename, never written through
    (out / "real.json").write_text("old")
    (out / "alias.json").symlink_to(out / "real.json")
    outputs.write_text(out / "alias.json", "new", root=out)
    assert (out / "real.json").read_text() == "old" and not (out / "alias.json").is_symlink()
    with pytest.raises(OutputError, match="256 bytes long; at most 255"):
        outputs.write_text(out / ("y" * 256), "x")
    assert outputs.name_problem("/" + "/".join(["z" * 200] * 21)) is not None  # > PATH_MAX
    assert outputs.name_problem(str(out / ("y" * 255))) is None


def test_only_the_names_a_command_writes_are_checked_for_links(tmp_path: Path) -> None:
    from stereopath.cli import UsageError, prepare_out_dir

    out = tmp_path / "out"
    (out / "venv" / "bin").mkdir(parents=True)
    (out / "venv" / "bin" / "python").symlink_to("/usr/bin/env")  # not written by the command: no concern
    assert prepare_out_dir(out, files=("metrics.json",), force=False) == out
    (out / "paths").mkdir()
    (out / "paths" / "deep").symlink_to(tmp_path, target_is_directory=True)
    with pytest.raises(UsageError, match=r"paths/deep is a symbolic link to .*, outside the folder"):
        prepare_out_dir(out, files=("metrics.json",), owned=("paths",))


def test_captured_stderr_takes_c_level_lines(capfd: pytest.CaptureFixture) -> None:
    with outputs.captured_stderr() as said:
        os.write(2, b"libfoo: first\nlibfoo: second\n")
    assert capfd.readouterr().err == ""
    assert said.folded() == "libfoo: first | libfoo: second"
    folded = outputs.with_captured("cannot read x", said)
    assert folded == "cannot read x (library said: libfoo: first | libfoo: second)"


def _fake_episode_outputs(monkeypatch: pytest.MonkeyPatch) -> None:
    """``episode`` with a stand-in episode (instant) whose record draws trivially; the writers are real."""
    import stereopath.episode as episode
    import stereopath.episode_cmd as episode_cmd

    keys = ("success", "reached_goal", "reason", "time_s", "path_length_m", "optimal_length_m", "barn_score",
            "collisions", "physical_events", "perception_s", "planning_s", "tracking_rmse_m", "localization_rmse_m",
            "wall_s")
    monkeypatch.setattr(episode, "run_episode", lambda *a, **k: ({k_: 1.0 for k_ in keys}, SimpleNamespace()))
    monkeypatch.setattr(episode, "draw_overlay", lambda rec: np.zeros((8, 8, 3), np.uint8))
    monkeypatch.setattr(episode, "draw_trajectory_plot", lambda rec, path: Path(path).write_bytes(b"png"))
    monkeypatch.setattr(episode_cmd, "check_scene", lambda *a, **k: None)


def test_episode_replaces_results_only_with_force_and_a_failed_write_exits_1(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capfd: pytest.CaptureFixture) -> None:
    _fake_episode_outputs(monkeypatch)
    out = tmp_path / "run"
    argv = ["episode", "--seed", "0", "--out", str(out)]
    assert main(argv) == 0
    assert _names(out) == ["metrics.json", "overlay.png", "trajectory.png"]
    first = (out / "metrics.json").read_text()
    (out / "metrics.json").write_text("edited by hand")
    capfd.readouterr()
    assert main(argv) == 2  # an earlier run's results: refused, untouched
    err = capfd.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--force" in err[0] and "metrics.json" in err[0], err
    assert (out / "metrics.json").read_text() == "edited by hand"
    assert main([*argv, "--force"]) == 0
    assert (out / "metrics.json").read_text() == first
    capfd.readouterr()
    # a write that fails after the run (cv2.imwrite returning False, as on a full disk): exit 1, one line
    monkeypatch.setattr(cv2, "imwrite", lambda *a, **k: False)
    assert main([*argv, "--force"]) == 1
    err = capfd.readouterr().err.strip().splitlines()
    assert err[-1] == f"stereopath episode: error: cannot write {out / 'overlay.png'}: the writer reported failure"
    assert "Traceback" not in "\n".join(err)
    assert _names(out) == ["metrics.json", "overlay.png", "trajectory.png"]  # no temporary left


def test_bench_resumes_lists_what_it_replaced_and_a_failed_plot_exits_1(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capfd: pytest.CaptureFixture) -> None:
    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parent))
    out = tmp_path / "sweep"
    assert main([*BENCH, "--out", str(out)]) == 0
    first = capfd.readouterr().out
    assert f"wrote {out / 'summary.md'}" in first and "replaced" not in first
    assert main([*BENCH, "--out", str(out)]) == 0  # the same command: resumed, the report rebuilt
    again = capfd.readouterr().out
    for name in ("sweep.json", "summary.md", "bars_default.png"):
        assert f"replaced {out / name}" in again, again
    import matplotlib.figure

    def no_space(self: object, *a: object, **k: object) -> None:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", no_space)
    assert main([*BENCH, "--out", str(out)]) == 1
    err = capfd.readouterr().err.strip().splitlines()
    assert err[-1] == f"stereopath bench: error: cannot write {out / 'bars_default.png'}: No space left on device"
    assert "Traceback" not in "\n".join(err)
    assert not [p for p in out.iterdir() if ".tmp" in p.name]
