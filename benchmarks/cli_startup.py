"""``stereopath perceive``'s start-up: everything but perceive itself, with a warm compile cache.

Runs the CLI (``python -m stereopath.cli perceive``) ``--repeats`` times on a real pair (Middlebury
Teddy, with benchmarks/perception_real.py's calibration as a JSON file) in fresh processes and prints, as medians [s]:

- wall: the whole command, process start to exit;
- perceive: perceive's own time inside that command (``timings_s["total"]`` of scene.json);
- start-up = wall - perceive (interpreter, imports, argument parsing, reading the images and the
  calibration, writing the outputs) -- the figure issue 15 bounds at 0.6 s;
- imports: the modules the command imports, timed alone in a fresh process, beside what it imported
  before perceive got its own parser and Gymnasium's registration became lazy (gymnasium, pybullet
  and every subcommand's parser);
- first-call penalty: perceive's first call in a process minus a warm call in the same process
  (numba loading its cached kernels, OpenCV's first allocations); it is part of ``perceive`` above,
  not of start-up, and is printed so that what remains is stated.

One warm-up command first fills the compile cache. The machine may be shared: absolute figures
carry that contention.

``stereopath --version`` (issue 26: under 0.2 s, without pybullet): its wall time beside a bare
interpreter's, medians of ``--repeats`` fresh processes, printed first; ``--only-version`` prints just that.

    python benchmarks/cli_startup.py [--repeats 5] [--only-version]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))

from perception_real import load_pairs  # noqa: E402

_IMPORTS = ("import stereopath.cli as c; c.build_parser('perceive'); from stereopath import perception; "
            "from stereopath.perception.calib_formats import read_calibration")
_IMPORTS_BEFORE = ("import gymnasium, pybullet; import stereopath.cli as c; c.build_parser(); "
                   "from stereopath import perception; "
                   "from stereopath.perception.calib_formats import read_calibration")
_FIRST_CALL = """
import json, sys, time
import cv2
from stereopath import perception
from stereopath.perception.calib_formats import read_calibration
l = cv2.cvtColor(cv2.imread(sys.argv[1]), cv2.COLOR_BGR2RGB)
r = cv2.cvtColor(cv2.imread(sys.argv[2]), cv2.COLOR_BGR2RGB)
l, r, cal = read_calibration(sys.argv[3], None, "01", 1.0).for_images(l, r)
t = []
for _ in range(3):
    t0 = time.perf_counter(); perception.perceive(l, r, cal); t.append(time.perf_counter() - t0)
print(json.dumps(t))
"""
_CHECK = ("import sys, stereopath.cli as c; c.build_parser('perceive'); from stereopath import perception; "
          "print(','.join(m for m in ('gymnasium', 'pybullet', 'ray', 'matplotlib') if m in sys.modules))")


def _wall(cmd: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, env=dict(os.environ))
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--only-version", action="store_true", help="time `stereopath --version` alone")
    args = ap.parse_args(argv)
    version_s = statistics.median(_wall([sys.executable, "-m", "stereopath.cli", "--version"])
                                  for _ in range(args.repeats))
    bare_s = statistics.median(_wall([sys.executable, "-c", "pass"]) for _ in range(args.repeats))
    print(f"stereopath --version: {version_s:.3f} s wall (a bare interpreter {bare_s:.3f} s; target < 0.2), "
          f"medians of {args.repeats}")
    if args.only_version:
        return 0
    teddy = next(p for p in load_pairs(with_mars=False) if p.name == "teddy")
    py = sys.executable
    with tempfile.TemporaryDirectory() as tmp:
        left, right, calib = (str(Path(tmp) / n) for n in ("left.png", "right.png", "calib.json"))
        cv2.imwrite(left, cv2.cvtColor(teddy.left, cv2.COLOR_RGB2BGR))
        cv2.imwrite(right, cv2.cvtColor(teddy.right, cv2.COLOR_RGB2BGR))
        Path(calib).write_text(json.dumps(teddy.calibration))
        out = str(Path(tmp) / "out")
        cli = [py, "-m", "stereopath.cli", "perceive", left, right, "--calib", calib, "--out", out]
        _wall(cli)  # warm-up: compile cache
        walls, percs = [], []
        for _ in range(args.repeats):
            walls.append(_wall(cli))
            percs.append(json.loads((Path(out) / "scene.json").read_text())["timings_s"]["total"])
        bare = [_wall([py, "-c", "pass"]) for _ in range(args.repeats)]
        imports = [_wall([py, "-c", _IMPORTS]) for _ in range(args.repeats)]
        before = [_wall([py, "-c", _IMPORTS_BEFORE]) for _ in range(args.repeats)]
        firsts = json.loads(subprocess.run([py, "-c", _FIRST_CALL, left, right, calib], check=True,
                                           capture_output=True, text=True).stdout)
    heavy = subprocess.run([py, "-c", _CHECK], check=True, capture_output=True, text=True).stdout.strip()
    wall, perc = statistics.median(walls), statistics.median(percs)
    print(f"stereopath perceive on Teddy, medians of {args.repeats} [s] (warm compile cache):")
    print(f"  wall {wall:.3f}  perceive {perc:.3f}  start-up (wall - perceive) {wall - perc:.3f}  (target <= 0.6)")
    b = statistics.median(bare)
    print(f"  imports alone (minus a bare interpreter, {b:.3f}): {statistics.median(imports) - b:.3f}; "
          f"before (gymnasium, pybullet, all parsers) {statistics.median(before) - b:.3f}")
    print(f"  perceive in one process: first {firsts[0]:.3f}, then {firsts[1]:.3f}, {firsts[2]:.3f} "
          f"(first-call penalty {firsts[0] - min(firsts[1:]):.3f}, inside 'perceive' above)")
    print(f"  heavy modules imported for perceive: {heavy or 'none (gymnasium, pybullet, ray, matplotlib absent)'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
