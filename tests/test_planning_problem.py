"""Data types, validation, registry, inflation and the exact segment test."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import stereopath.planning.ompl_adapter as ompl_adapter
from stereopath.planning import Features, GridMap, Planner, PlanProblem, PlanResult, available_planners, make_planner
from stereopath.planning.inflate import disk_element, inflate_occupancy, inflate_occupancy_rectangles
from stereopath.planning.path_check import dense_samples
from stereopath.planning.raster import segment_free


def test_grid_conventions_round_trip() -> None:
    grid = GridMap(np.zeros((4, 6), dtype=bool), 0.5, (-1.0, 2.0))
    assert np.allclose(grid.cell_to_world((0, 0)), (-1.0, 2.0))
    assert np.allclose(grid.cell_to_world((1, 2)), (-1.0 + 2 * 0.5, 2.0 + 1 * 0.5))  # col <-> x, row <-> y
    assert tuple(grid.world_to_cell((0.0, 2.5))) == (1, 2)
    assert tuple(grid.world_to_cell((-1.0 + 0.25, 2.0))) == (0, 1)  # halves round up
    assert grid.extent_m == (-1.25, 1.75, 1.75, 3.75)
    rc = np.array([[3, 5], [0, 0], [2, 1]])
    assert np.array_equal(grid.world_to_cell(grid.cell_to_world(rc)), rc)


@pytest.mark.parametrize(
    ("occupied", "cell", "match"),
    [
        (np.zeros((3, 3), dtype=np.uint8), 0.1, "dtype bool"),
        (np.zeros(5, dtype=bool), 0.1, "2-D"),
        (np.zeros((0, 4), dtype=bool), 0.1, "at least 1 row"),
        ([[False]], 0.1, "numpy bool array"),
        (np.zeros((3, 3), dtype=bool), 0.0, "cell_size_m"),
        (np.zeros((3, 3), dtype=bool), -1.0, "cell_size_m"),
        (np.zeros((3, 3), dtype=bool), float("nan"), "cell_size_m"),
    ],
)
def test_gridmap_rejects_malformed_input(occupied, cell, match) -> None:
    with pytest.raises(ValueError, match=match):
        GridMap(occupied, cell)


def test_gridmap_is_a_frozen_copy() -> None:
    occ = np.zeros((3, 3), dtype=bool)
    grid = GridMap(occ, 0.1)
    occ[1, 1] = True
    assert not grid.occupied[1, 1]
    with pytest.raises(ValueError):
        grid.occupied[0, 0] = True


def test_problem_and_features_validation() -> None:
    grid = GridMap(np.zeros((3, 3), dtype=bool), 0.1)
    ok = dict(stereo_map=grid, image_map=None, start_xy_m=(0, 0), goal_xy_m=(0.2, 0.2), footprint_radius_m=0.1)
    PlanProblem(**ok)
    for field, bad, match in [
        ("footprint_radius_m", -0.1, "footprint_radius_m"),
        ("footprint_radius_m", math.inf, "footprint_radius_m"),
        ("start_xy_m", (float("nan"), 0.0), "start_xy_m"),
        ("goal_xy_m", (1.0, 2.0, 3.0), "goal_xy_m"),
        ("map_kind", "lidar", "map_kind"),
        ("stereo_map", np.zeros((3, 3), dtype=bool), "stereo_map"),
        ("start_yaw_rad", math.nan, "start_yaw_rad"),
    ]:
        with pytest.raises(ValueError, match=match):
            PlanProblem(**{**ok, field: bad})
    with pytest.raises(ValueError, match="corners_m"):
        Features(np.zeros((3, 3)), np.zeros((0, 2, 2)))
    with pytest.raises(ValueError, match="segments_m"):
        Features(np.zeros((3, 2)), np.zeros((4, 2)))
    with pytest.raises(ValueError, match="corner_source"):
        Features(np.zeros((3, 2)), np.zeros((0, 2, 2)), corner_source=("image",))
    f = Features(np.zeros((2, 2)), np.zeros((1, 2, 2)), corner_source=("image", "disparity"))
    assert f.corner_source == ("image", "disparity")


def test_plan_result_cannot_fake_a_path() -> None:
    with pytest.raises(ValueError):
        PlanResult(np.zeros((3, 2)), False, "no path", math.inf, 0.0)
    with pytest.raises(ValueError):
        PlanResult(np.zeros((1, 2)), True, "ok", 0.0, 0.0)


def test_registry() -> None:
    names = available_planners()
    for required in ("image_based", "image_based_paper", "astar", "prm", "theta_star"):
        assert required in names
    for name in names:
        planner = make_planner(name, **({"seed": 0} if "prm" in name or name.startswith("ompl") else {}))
        assert isinstance(planner, Planner) and planner.name == name
    with pytest.raises(ValueError, match="unknown planner"):
        make_planner("dijkstra")
    with pytest.raises(ValueError, match="rng"):
        make_planner("prm")
    with pytest.raises(ValueError, match="n_samples"):
        make_planner("prm", seed=0, n_samples=0)
    with pytest.raises(ValueError, match="k must"):
        make_planner("prm", seed=0, k=0)
    with pytest.raises(TypeError):
        make_planner("astar", no_such_option=1)


def test_ompl_absent_gives_a_clear_import_error(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(name: str):
        raise ImportError(f"No module named {name!r}")

    monkeypatch.setattr(ompl_adapter.importlib, "import_module", refuse)
    with pytest.raises(ImportError, match="pip install ompl"):
        make_planner("ompl_prm", seed=0)


def test_inflation_matches_brute_force_disk() -> None:
    rng = np.random.default_rng(2)
    ii, jj = np.mgrid[0:40, 0:50]
    for radius_cells in (0.0, 0.3, 0.5, 0.8, 1.0, 1.5, 2.2, 3.7):
        occ = rng.random((40, 50)) < 0.03
        got = inflate_occupancy(occ, radius_cells * 0.1, 0.1, outside_occupied=False)
        ref = occ.copy()
        for a, b in np.argwhere(occ):
            gap = np.hypot(np.maximum(np.abs(ii - a) - 0.5, 0), np.maximum(np.abs(jj - b) - 0.5, 0))
            ref |= gap < (radius_cells * 0.1) / 0.1
        assert np.array_equal(got, ref), radius_cells
    assert disk_element(0.0).shape == (1, 1)
    assert inflate_occupancy(np.zeros((5, 5), dtype=bool), 0.15, 0.1, outside_occupied=True)[0].all()
    assert not inflate_occupancy(np.zeros((5, 5), dtype=bool), 0.15, 0.1, outside_occupied=True)[2, 2]
    with pytest.raises(ValueError, match="radius_m"):
        inflate_occupancy(np.zeros((5, 5), dtype=bool), -1.0, 0.1)


def test_inflation_with_outside_occupied_matches_brute_force_on_a_padded_grid() -> None:
    rng = np.random.default_rng(8)
    for radius_cells in (0.4, 1.0, 2.2, 3.7):
        occ = rng.random((23, 31)) < 0.02
        pad = int(math.ceil(radius_cells)) + 1
        big = np.pad(occ, pad, constant_values=True)  # the area beyond the grid is occupied
        ii, jj = np.mgrid[0 : big.shape[0], 0 : big.shape[1]]
        ref = big.copy()
        for a, b in np.argwhere(big):
            gap = np.hypot(np.maximum(np.abs(ii - a) - 0.5, 0), np.maximum(np.abs(jj - b) - 0.5, 0))
            ref |= gap < radius_cells
        got = inflate_occupancy(occ, radius_cells * 0.1, 0.1, outside_occupied=True)
        assert np.array_equal(got, ref[pad:-pad, pad:-pad]), radius_cells


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2**31 - 1), st.integers(1, 40), st.integers(1, 40),
       st.sampled_from([0.0, 0.002, 0.05, 0.3]),
       st.sampled_from([0.0, 0.3, 0.5, 0.7071, 1.0, 1.5, 2.2, 3.7, 7.3, 12.0, 60.0]), st.booleans())
def test_compiled_inflation_equals_rectangle_union(seed: int, rows: int, cols: int, density: float,
                                                   radius_cells: float, outside: bool) -> None:
    occ = np.random.default_rng(seed).random((rows, cols)) < density
    got = inflate_occupancy(occ, radius_cells * 0.1, 0.1, outside)
    ref = inflate_occupancy_rectangles(occ, radius_cells * 0.1, 0.1, outside)
    assert got.dtype == np.bool_ and got.flags.c_contiguous and got.shape == occ.shape
    assert np.array_equal(got, ref)


@settings(max_examples=150, deadline=None)
@given(st.integers(0, 2**31 - 1), st.lists(st.floats(-1.0, 20.0), min_size=4, max_size=4))
def test_segment_free_is_conservative_against_dense_sampling(seed: int, ends: list[float]) -> None:
    rng = np.random.default_rng(seed)
    blocked = rng.random((20, 20)) < 0.15
    r0, c0, r1, c1 = ends
    free = segment_free(blocked, r0, c0, r1, c1)
    pts = dense_samples(np.array([[r0, c0], [r1, c1]]), 0.01)
    for tie in (0.5, 0.5 - 1e-12):  # both ways of rounding a point on a cell edge
        rc = np.floor(pts + tie).astype(int)
        inside = np.all((rc >= 0) & (rc < 20), axis=1)
        sampled_free = bool(inside.all()) and not bool(blocked[rc[:, 0], rc[:, 1]].any())
        if free:
            assert sampled_free
    # and it is not trivially False: on an empty grid every segment inside the grid is free
    assert segment_free(np.zeros((20, 20), dtype=bool), *np.clip(ends, -0.4, 19.4))
