"""``stereopath perceive`` starts without the simulation stack, and ``import stereopath`` still
registers StereoPath-v0 with Gymnasium in either import order (stereopath/__init__.py's hook).
Each case runs in a fresh interpreter: what a process has imported is the property tested."""

from __future__ import annotations

import subprocess
import sys

import pytest

HEAVY = ("gymnasium", "pybullet", "ray", "matplotlib")


def _run(code: str) -> str:
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    return done.stdout.strip()


def test_perceive_command_imports_no_simulation_stack() -> None:
    out = _run("import sys\n"
               "from stereopath import cli\n"
               "parser = cli.build_parser('perceive')\n"
               "parser.parse_args(['perceive', 'l.png', 'r.png', '--calib', 'c.json', '--out', 'o'])\n"
               "from stereopath import perception\n"
               f"print(','.join(m for m in {HEAVY!r} if m in sys.modules))")
    assert out == "", f"imported for perceive: {out}"


@pytest.mark.parametrize("order", ["stereopath first", "gymnasium first"])
def test_import_stereopath_registers_the_env(order: str) -> None:
    first, second = ("stereopath", "gymnasium") if order == "stereopath first" else ("gymnasium", "stereopath")
    out = _run(f"import sys\nimport {first}\nimport {second}\nimport gymnasium as gym\n"
               "from stereopath import _RegisterWhenGymnasiumLoads as H\n"
               "print('StereoPath-v0' in gym.registry, any(isinstance(f, H) for f in sys.meta_path))")
    assert out == "True False"  # registered, and the one-shot hook is gone


def test_lazy_registration_leaves_gymnasium_unimported() -> None:
    assert _run("import sys, stereopath\nprint('gymnasium' in sys.modules)") == "False"
