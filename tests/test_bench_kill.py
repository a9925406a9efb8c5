"""A killed ``stereopath bench`` leaves no process behind: its pool workers and the multiprocessing
resource tracker end with it, whether it gets SIGKILL (no chance to clean up) or SIGTERM (handled:
the pool is shut down, finished rows are kept, exit status 143).

The sweep runs in its own session (``start_new_session``), so every process it started (workers,
resource tracker) is found by its session id in /proc; only the bench process itself is signalled.
The episodes are test_bench.py's fake ones (planner ``slow`` sleeps ``FAKE_SLEEP_S``).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from stereopath import bench

TESTS_DIR = Path(__file__).resolve().parent
FAKE = "test_bench:fake_episode"

pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")


def _session(sid: int) -> dict[int, str]:
    """pid -> command name of the live (not zombie) processes in session ``sid``."""
    found: dict[int, str] = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
        except OSError:
            continue
        comm = stat[stat.index("(") + 1: stat.rindex(")")]
        fields = stat[stat.rindex(")") + 2:].split()
        state, session = fields[0], int(fields[3])
        if session == sid and state not in ("Z", "X"):
            found[int(entry)] = comm
    return found


def _wait_for(cond, timeout_s: float, step_s: float = 0.05) -> bool:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        if cond():
            return True
        time.sleep(step_s)
    return bool(cond())


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM], ids=["SIGKILL", "SIGTERM"])
def test_killed_bench_leaves_no_process(sig: signal.Signals, tmp_path: Path) -> None:
    out = tmp_path / "sweep"
    cmd = [sys.executable, "-m", "stereopath.cli", "bench", "--episode-fn", FAKE, "--planners", "slow",
           "--maps", "stereo", "--seeds", "0-11", "--workers", "2", "--out", str(out), "--figure-seeds", "0",
           "--quiet"]
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(TESTS_DIR), os.environ.get("PYTHONPATH", "")]),
           "FAKE_SLEEP_S": "1.5"}
    err_file = tmp_path / "stderr.txt"  # not a pipe: a process left behind would hold it open
    with open(err_file, "w") as err_fh:
        proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=err_fh, start_new_session=True)
    sid = proc.pid
    try:
        # both workers busy with an episode, and at least one row written
        running = out / ".running"
        assert _wait_for(lambda: running.is_dir() and len(list(running.iterdir())) >= 2
                         and len(bench.read_rows(out / bench.CSV_NAME)) >= 1, 60), err_file.read_text()
        before = _session(sid)
        children = {p: c for p, c in before.items() if p != proc.pid}
        assert len(children) >= 3, before  # two workers and the resource tracker
        proc.send_signal(sig)
        proc.wait(timeout=30)
        err = err_file.read_text()
        gone = _wait_for(lambda: not _session(sid), 10)
        assert gone, f"left behind after {sig.name}: {_session(sid)} (stderr: {err})"
        if sig == signal.SIGTERM:
            assert proc.returncode == 128 + signal.SIGTERM, err
            assert "Traceback" not in err, err
            assert "terminated" in err and "resume" in err, err
        rows = bench.read_rows(out / bench.CSV_NAME)
        assert 1 <= len(rows) < 12
        assert len({bench.row_key(r) for r in rows}) == len(rows)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for pid in _session(sid):  # what this test started and the fix failed to end
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
