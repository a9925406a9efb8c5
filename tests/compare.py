"""Exact comparison of nested observation / info structures (dicts, lists, arrays, NaN-aware floats)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def assert_same(a: Any, b: Any, path: str = "obs") -> None:
    """Assert ``a`` and ``b`` are equal everywhere: same keys, lengths, dtypes, shapes and values
    (NaN equals NaN); ``path`` names the place of a difference in the assertion message."""
    if isinstance(a, dict):
        assert a.keys() == b.keys(), path
        for k in a:
            assert_same(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{path}[{i}]")
    elif isinstance(a, np.ndarray):
        assert a.dtype == b.dtype and a.shape == b.shape, path
        assert np.array_equal(a, b, equal_nan=a.dtype.kind == "f"), path
    elif isinstance(a, float) and math.isnan(a):
        assert isinstance(b, float) and math.isnan(b), path
    else:
        assert a == b, path
