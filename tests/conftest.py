"""Shared test settings: hypothesis runs derandomised, so every run checks the same examples.

The suite runs with ``--import-mode=importlib`` (pyproject), so the repository root is not put on
``sys.path`` and ``./control`` cannot shadow an installed ``control`` package; the project is
imported as ``stereopath.*`` from its installation. This folder itself is put on ``sys.path`` so that
test modules are importable by name in spawned worker processes (``"test_bench:fake_episode"``).
"""

import sys
from pathlib import Path

from hypothesis import settings

TESTS_DIR = str(Path(__file__).resolve().parent)
if TESTS_DIR not in sys.path:
    sys.path.insert(0, TESTS_DIR)

settings.register_profile("stereopath", derandomize=True, deadline=None)
settings.load_profile("stereopath")
