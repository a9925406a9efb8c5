"""Issue 26, item 3: no silent surprises in the inputs. Each case is refused with a message naming the
field and what is allowed, or accepted by a documented rule:

- a start inside the goal disc plus the UGV's footprint (generated scenes, heightmaps, ``ugv_pose``);
- integer heights (8/16-bit PNG, integer ``.npy``, integer arrays): one rule, ``heightmap_scale_m``;
- nodata samples (a GeoTIFF's GDAL_NODATA tag, ``heightmap_nodata``, -32768/-9999): refused;
- calibration keys the calibration does not read, and a ``K`` that contradicts fx/fy/cx/cy: refused;
- one rule for repeated options (``--sweep-param`` as ``--set``), and an empty option is not the default.
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from stereopath.envs.config import DIFFICULTIES, UGV_FOOTPRINT_RADIUS_M, StereoPathConfig, preset
from stereopath.envs.terrain import from_heightmap
from stereopath.envs.terrain_dem import load_elevation, tiff_nodata
from stereopath.perception.calibration import CALIBRATION_KEYS, StereoCalibration

SMALL = dict(image_width_px=320, image_height_px=320, tracking_roi_px=128)
CELL = 0.0625  # [m] 161 samples a side span the default 10 m arena


def _relief(n: int = 161) -> np.ndarray:
    """A smooth bump [m] (traversable) on a square grid."""
    y, x = np.mgrid[0:n, 0:n] / (n - 1) - 0.5
    return 0.3 * np.exp(-(x**2 + y**2) / 0.05)


# --- the start outside the goal disc plus the footprint ------------------------------------------------
def test_a_start_inside_the_goal_disc_plus_the_footprint_is_refused() -> None:
    with pytest.raises(ValueError, match=r"^start_goal_separation_m=\(1, 1\.2\): its min must exceed goal_radius_m "
                                         r"\+ the UGV's footprint radius \(1\.5 \+ 0\.29 = 1\.790 m\)"):
        StereoPathConfig(goal_radius_m=1.5, start_goal_separation_m=(1, 1.2))
    reach = 0.8 + UGV_FOOTPRINT_RADIUS_M
    with pytest.raises(ValueError, match="start_goal_separation_m"):
        StereoPathConfig(goal_radius_m=0.8, start_goal_separation_m=(reach, 2.0))  # at the bound: refused
    StereoPathConfig(goal_radius_m=0.8, start_goal_separation_m=(reach + 0.01, 2.0))  # beyond it: accepted


@pytest.mark.parametrize("difficulty", DIFFICULTIES)
@pytest.mark.parametrize("terrain", ["blobs", "natural", "mixed"])
def test_the_shipped_presets_still_validate(difficulty: str, terrain: str) -> None:
    cfg = preset(difficulty, terrain=terrain)
    assert cfg.start_goal_separation_m[0] > cfg.goal_radius_m + UGV_FOOTPRINT_RADIUS_M


def test_a_heightmap_whose_start_may_lie_in_the_goal_disc_is_refused() -> None:
    hm = np.zeros((49, 49))  # 3 m at 0.0625 m: start and goal at least 1.5 m apart
    with pytest.raises(ValueError, match=r"^goal_radius_m=1\.3: on a heightmap .* allowed goal_radius_m < 1\.210"):
        StereoPathConfig(heightmap=hm, heightmap_cell_m=CELL, arena_size_m=3.0, goal_radius_m=1.3)
    StereoPathConfig(heightmap=hm, heightmap_cell_m=CELL, arena_size_m=3.0, goal_radius_m=1.2)


def test_a_ugv_pose_inside_the_goal_disc_plus_the_footprint_is_refused_at_reset() -> None:
    import gymnasium as gym

    import stereopath  # noqa: F401  (registers StereoPath-v0)

    env = gym.make("StereoPath-v0", arena_size_m=6.0, terrain_cell_m=0.125, start_goal_separation_m=(3.0, 4.0),
                   n_distractors=0, **SMALL)
    try:
        _, info = env.reset(seed=3)
        goal = env.unwrapped.ground_truth().goal_xy_m
        reach = env.unwrapped.config.goal_radius_m + UGV_FOOTPRINT_RADIUS_M
        inside = (goal[0] + 0.9 * reach, goal[1], 0.0)
        said = (r"options\['ugv_pose'\]=\(.*\) is 0\.576 m from the goal \(.*\), inside the goal disc plus the "
                r"UGV's footprint \(goal_radius_m \+ 0\.29 = 0\.640 m\)")
        with pytest.raises(ValueError, match=said):
            env.reset(seed=3, options={"ugv_pose": inside})
        sign = -1.0 if goal[0] > 0 else 1.0  # towards the arena's middle
        env.reset(seed=3, options={"ugv_pose": (goal[0] + sign * 1.1 * reach, goal[1], 0.0)})  # outside: accepted
    finally:
        env.close()


# --- integer heights: one rule for arrays and files ---------------------------------------------------
def test_integer_heights_need_heightmap_scale_m_as_arrays_and_as_files(tmp_path: Path) -> None:
    levels = np.round(_relief() / 0.001).astype(np.uint16)  # 1 mm per level
    np.save(tmp_path / "int.npy", levels.astype(np.int32))
    cv2.imwrite(str(tmp_path / "h16.png"), levels)
    cv2.imwrite(str(tmp_path / "h8.png"), (levels // 2).astype(np.uint8))
    sources = [("heightmap", levels), ("heightmap_path", str(tmp_path / "int.npy")),
               ("heightmap_path", str(tmp_path / "h16.png")), ("heightmap_path", str(tmp_path / "h8.png"))]
    for field, value in sources:
        with pytest.raises(ValueError, match=r"integer heights \(dtype (u?int\d+)[^)]*\), not metres: give "
                                             r"heightmap_scale_m, the metres per level \(allowed \(0, 100\]\)"):
            StereoPathConfig(**{field: value}, heightmap_cell_m=CELL)
    metres = levels * 0.001
    want = from_heightmap(StereoPathConfig(heightmap=metres, heightmap_cell_m=CELL), np.random.default_rng(0), 0.29)
    for field, value in sources[:3]:
        cfg = StereoPathConfig(**{field: value}, heightmap_cell_m=CELL, heightmap_scale_m=0.001)
        got = from_heightmap(cfg, np.random.default_rng(0), 0.29)
        np.testing.assert_allclose(got.heights_m, want.heights_m, atol=1e-12)
        assert got.start_xy_m == want.start_xy_m and got.goal_xy_m == want.goal_xy_m
    h8 = load_elevation(str(tmp_path / "h8.png"), "heightmap_path", scale_m=0.002, scale_field="heightmap_scale_m")
    np.testing.assert_allclose(h8, (levels // 2) * 0.002)
    # the config keeps the integers as given, so a round trip through its keywords scales once
    cfg = StereoPathConfig(heightmap=levels, heightmap_cell_m=CELL, heightmap_scale_m=0.001)
    again = StereoPathConfig(**cfg.to_kwargs())
    np.testing.assert_allclose(from_heightmap(again, np.random.default_rng(0), 0.29).heights_m, want.heights_m)
    # a float map is metres; with heightmap_scale_m it is scaled too
    cfg = StereoPathConfig(heightmap=_relief() * 100.0, heightmap_cell_m=CELL, heightmap_scale_m=0.01)
    np.testing.assert_allclose(from_heightmap(cfg, np.random.default_rng(0), 0.29).heights_m,
                               from_heightmap(StereoPathConfig(heightmap=_relief(), heightmap_cell_m=CELL),
                                              np.random.default_rng(0), 0.29).heights_m)
    with pytest.raises(ValueError, match="heightmap_scale_m is given but no heightmap"):
        StereoPathConfig(heightmap_scale_m=0.01)


# --- nodata --------------------------------------------------------------------------------------------
def test_nodata_samples_are_refused_naming_the_count_and_the_value(tmp_path: Path) -> None:
    for sentinel in (-32768.0, -9999.0):
        h = _relief()
        h[10, 20:23] = sentinel
        with pytest.raises(ValueError, match=rf"^heightmap: 3 of 25921 samples are {sentinel:g} \(a common nodata "
                                             r"value\), i\.e\. missing heights"):
            StereoPathConfig(heightmap=h, heightmap_cell_m=CELL)
        np.save(tmp_path / "n.npy", h)
        with pytest.raises(ValueError, match=r"^heightmap_path='.*n\.npy': 3 of 25921 samples are"):
            StereoPathConfig(heightmap_path=str(tmp_path / "n.npy"), heightmap_cell_m=CELL)
    h = _relief()
    h[0, 0] = -1.0  # the user's own nodata value
    with pytest.raises(ValueError, match=r"1 of 25921 samples are -1 \(heightmap_nodata\)"):
        StereoPathConfig(heightmap=h, heightmap_cell_m=CELL, heightmap_nodata=-1.0)
    StereoPathConfig(heightmap=h, heightmap_cell_m=CELL)  # without the field, -1 m is a height
    dem = np.tile(np.linspace(0.0, 50.0, 64), (64, 1))
    dem[3, 3] = -32768.0
    np.save(tmp_path / "dem.npy", dem)
    with pytest.raises(ValueError, match=r"^dem_path='.*dem\.npy': 1 of 4096 samples are -32768"):
        StereoPathConfig(terrain="dem", dem_path=str(tmp_path / "dem.npy"))
    with pytest.raises(ValueError, match="heightmap_nodata is given but no heightmap"):
        StereoPathConfig(heightmap_nodata=-1.0)


def test_a_geotiffs_gdal_nodata_tag_is_read_and_its_samples_refused(tmp_path: Path) -> None:
    tifffile = pytest.importorskip("tifffile")
    h = _relief().astype(np.float32) + 100.0
    tag = [(42113, "s", 0, "-5000", True)]  # GDAL_NODATA (ASCII), not one of the common sentinels
    tifffile.imwrite(tmp_path / "clean.tif", h, extratags=tag)
    assert tiff_nodata(str(tmp_path / "clean.tif")) == -5000.0
    tifffile.imwrite(tmp_path / "big.tif", h, extratags=tag, bigtiff=True)
    assert tiff_nodata(str(tmp_path / "big.tif")) == -5000.0
    cv2.imwrite(str(tmp_path / "plain.tif"), h)
    assert tiff_nodata(str(tmp_path / "plain.tif")) is None
    StereoPathConfig(heightmap_path=str(tmp_path / "clean.tif"), heightmap_cell_m=CELL)
    h[7, 7] = -5000.0
    tifffile.imwrite(tmp_path / "holes.tif", h, extratags=tag)
    with pytest.raises(ValueError, match=r"1 of 25921 samples are -5000 \(the GeoTIFF's GDAL_NODATA tag\)"):
        StereoPathConfig(heightmap_path=str(tmp_path / "holes.tif"), heightmap_cell_m=CELL)


# --- calibration ---------------------------------------------------------------------------------------
CAL = {"fx": 80.0, "fy": 80.0, "cx": 40.0, "cy": 32.0, "baseline_m": 0.2}


def test_unknown_calibration_keys_are_refused_naming_the_key() -> None:
    bad = {k: v for k, v in CAL.items() if k != "baseline_m"} | {"baselin_m": 0.2}
    with pytest.raises(ValueError, match=r"^calibration key 'baselin_m' is not one the calibration reads \(did you "
                                         r"mean 'baseline_m'\?\); allowed: fx, fy"):
        StereoCalibration.from_dict(bad)
    with pytest.raises(ValueError, match="'notes'"):
        StereoCalibration.from_dict({**CAL, "notes": "lab rig"})
    from stereopath.envs.cameras import make_rig

    env_cal = make_rig(np.array([0.0, 0.0, 12.0]), 1.0, 60.0, 320, 320).calibration()  # the env's dict
    assert set(env_cal) <= set(CALIBRATION_KEYS)
    StereoCalibration.from_dict(env_cal)


def test_a_k_that_contradicts_fx_or_cx_is_refused() -> None:
    k = [[80.0, 0.0, 40.0], [0.0, 80.0, 32.0], [0.0, 0.0, 1.0]]
    assert StereoCalibration.from_dict({**CAL, "K": k}).cx == 40.0  # both, alike: accepted
    assert StereoCalibration.from_dict({"K": k, "baseline_m": 0.2}).fy == 80.0  # K alone
    for i, j, key in ((0, 2, "cx"), (0, 0, "fx"), (1, 1, "fy"), (1, 2, "cy")):
        wrong = [row[:] for row in k]
        wrong[i][j] += 1.0
        with pytest.raises(ValueError, match=rf"^calibration '{key}'=.* contradicts 'K'"):
            StereoCalibration.from_dict({**CAL, "K": wrong})
    skew = [row[:] for row in k]
    skew[0][1] = 0.5
    with pytest.raises(ValueError, match="no skew"):
        StereoCalibration.from_dict({**CAL, "K": skew})
    assert math.isclose(StereoCalibration.from_dict({**CAL, "K": k, "cx": 40.0 + 1e-12}).cx, 40.0)


# --- repeated and empty options ------------------------------------------------------------------------
def test_one_rule_for_repeated_options_and_an_empty_option_is_not_the_default() -> None:
    from stereopath.bench_cmd import _given, parse_sweep_params
    from stereopath.cli import UsageError
    from stereopath.episode_cmd import parse_overrides

    with pytest.raises(UsageError, match="image_noise_std: given twice"):
        parse_overrides(["image_noise_std=1", "image_noise_std=2"])
    with pytest.raises(ValueError, match="image_noise_std: given twice"):
        parse_sweep_params(["image_noise_std=0,4", "image_noise_std=8"])
    assert parse_sweep_params(["image_noise_std=0,4,8", "baseline_error_m=0.1"]) == {
        "image_noise_std": [0, 4, 8], "baseline_error_m": [0.1]}
    assert _given(None, "0-9") == "0-9" and _given("", "0-9") == ""
