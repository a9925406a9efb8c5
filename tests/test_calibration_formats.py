"""Calibration files in the four formats (perception/calib_formats.py), doffs in depth, errors naming file and field.

The KITTI file is the real one of KITTI 2012 pair 000070; the Middlebury calib.txt and the OpenCV stereo
YAML are written here from the formats' published descriptions (Middlebury 2014 ``calib.txt``:
``cam0``, ``cam1``, ``doffs``, ``baseline`` in mm, ``width``, ``height``, ``ndisp``, ...; OpenCV
``FileStorage`` YAML as ``cv2.stereoCalibrate`` results are saved), with values of our own.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from stereopath.perception.calib_formats import detect_format, read_calibration
from stereopath.perception.calibration import PixelWorldTransform, StereoCalibration

_ROOT = Path(__file__).resolve().parents[1]
# ../shared/external relative to the project root (a worktree one level deeper: ../../shared)
KITTI = next((d / "shared/external/stereo/kitti2012_000070/calib.txt" for d in (_ROOT.parent, _ROOT.parent.parent)
              if (d / "shared/external/stereo/kitti2012_000070/calib.txt").exists()),
             _ROOT.parent / "shared/external/stereo/kitti2012_000070/calib.txt")

MIDDLEBURY = """cam0=[1200.5 0 310.25; 0 1200.5 240.75; 0 0 1]
cam1=[1200.5 0 342.75; 0 1200.5 240.75; 0 0 1]
doffs=32.5
baseline=160.0
width=640
height=480
ndisp=70
isint=0
vmin=12
vmax=61
dyavg=0.2
dymax=0.6
"""


def _perceive(tmp_path: Path, left: np.ndarray, right: np.ndarray, calib: Path, *extra: str) -> tuple[int, Path]:
    from stereopath import perceive_cmd

    parser = argparse.ArgumentParser()
    perceive_cmd.add_parser(parser.add_subparsers())
    cv2.imwrite(str(tmp_path / "l.png"), left)
    cv2.imwrite(str(tmp_path / "r.png"), right)
    out = tmp_path / "out"
    args = parser.parse_args(["perceive", str(tmp_path / "l.png"), str(tmp_path / "r.png"), "--calib", str(calib),
                              "--out", str(out), *extra])
    return perceive_cmd.run(args), out


def _texture(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    base = cv2.resize(rng.integers(0, 256, (h // 4, w // 4)).astype(np.float32), (w, h),
                      interpolation=cv2.INTER_CUBIC)
    return np.clip(cv2.GaussianBlur(base, (0, 0), 1.0), 0, 255).astype(np.uint8)


# --- KITTI: the real file ----------------------------------------------------------------------------------
def test_kitti_real_file_both_pairs() -> None:
    if not KITTI.exists():
        pytest.skip(f"external data missing: {KITTI}")
    assert detect_format(KITTI.read_text()) == "kitti"
    grey = read_calibration(KITTI)
    assert grey.format == "kitti" and grey.stereo is None
    cal = grey.calibration
    assert cal is not None
    assert cal["fx"] == pytest.approx(718.856) and cal["fy"] == pytest.approx(718.856)
    assert cal["cx"] == pytest.approx(607.1928) and cal["cy"] == pytest.approx(185.2157)
    assert cal["baseline_m"] == pytest.approx(0.5372, abs=5e-5)  # 386.1448 / 718.856
    assert "doffs_px" not in cal  # one principal point for both cameras
    colour = read_calibration(KITTI, kitti_cameras="23").calibration
    assert colour is not None
    assert colour["baseline_m"] == pytest.approx((45.38225 + 337.2877) / 718.856, rel=1e-6)
    StereoCalibration.from_dict(colour)


def test_kitti_through_the_cli_with_the_colour_pair_and_the_raw_names(tmp_path: Path) -> None:
    if not KITTI.exists():
        pytest.skip(f"external data missing: {KITTI}")
    rng = np.random.default_rng(8)
    base = _texture(rng, 160, 256)
    rc, out = _perceive(tmp_path, base[:, 16:240], base[:, 24:248], KITTI, "--kitti-cameras", "23",
                        "--calib-format", "kitti")
    assert rc == 0
    scene = json.loads((out / "scene.json").read_text())
    assert scene["inputs"]["calib_format"] == "kitti"
    assert scene["calibration"]["baseline_m"] == pytest.approx((45.38225 + 337.2877) / 718.856, rel=1e-6)
    # the raw data's calib_cam_to_cam.txt names them P_rect_00 .. P_rect_03, among other lines
    raw = tmp_path / "calib_cam_to_cam.txt"
    raw.write_text("calib_time: 09-Jan-2012 13:57:47\nS_00: 1.392000e+03 5.120000e+02\n" + "".join(
        line.replace(f"P{i}:", f"P_rect_0{i}:") + "\n" for i, line in enumerate(KITTI.read_text().splitlines()[:4])))
    assert read_calibration(raw).calibration["baseline_m"] == pytest.approx(0.5372, abs=5e-5)  # type: ignore[index]


def test_kitti_missing_or_bad_projection_names_file_and_field(tmp_path: Path) -> None:
    p = tmp_path / "calib.txt"
    p.write_text("P0: 700 0 600 0 0 700 180 0 0 0 1 0\nP2: 700 0 600 45 0 700 180 0 0 0 1 0\n")
    with pytest.raises(ValueError, match=r"calib\.txt.*'P1' is missing"):
        read_calibration(p)
    p.write_text("P0: 700 0 600 0 0 700 180 0 0 0 1 0\nP1: 700 0 600 -350 0 700 180 0 0 0 1\n")
    with pytest.raises(ValueError, match=r"calib\.txt.*'P1' must hold 12"):
        read_calibration(p)
    p.write_text("P0: 700 0 600 -350 0 700 180 0 0 0 1 0\nP1: 700 0 600 0 0 700 180 0 0 0 1 0\n")
    with pytest.raises(ValueError, match=r"calib\.txt.*baseline of -0\.5"):
        read_calibration(p)


# --- Middlebury ----------------------------------------------------------------------------------------------
def test_middlebury_fields_and_doffs_in_depth(tmp_path: Path) -> None:
    p = tmp_path / "calib.txt"
    p.write_text(MIDDLEBURY)
    assert detect_format(MIDDLEBURY) == "middlebury"
    loaded = read_calibration(p)
    cal = loaded.calibration
    assert loaded.format == "middlebury" and cal is not None
    assert (cal["fx"], cal["cx"], cal["cy"]) == (1200.5, 310.25, 240.75)
    assert cal["baseline_m"] == pytest.approx(0.160)
    assert cal["doffs_px"] == 32.5 and cal["image_size"] == [640, 480]
    assert (cal["min_disparity"], cal["num_disparities"]) == (0, 80)  # ndisp 70 -> SGBM's multiple of 16
    t = PixelWorldTransform.from_calibration(StereoCalibration.from_dict(cal), 1.0)
    d = np.array([10.0, 40.0, -32.5, np.nan])
    z = t.depth_from_disparity(d)
    assert z[:2] == pytest.approx(1200.5 * 0.16 / (d[:2] + 32.5))  # Z = f B / (d + doffs)
    assert np.isnan(z[2:]).all()
    assert t.disparity_from_depth(z[:2]) == pytest.approx(d[:2])
    # doffs derived from the camera matrices when the line is absent
    p.write_text(MIDDLEBURY.replace("doffs=32.5\n", ""))
    assert read_calibration(p).calibration["doffs_px"] == pytest.approx(32.5)  # type: ignore[index]


@pytest.mark.parametrize("edit, words", [
    (lambda s: s.replace("baseline=160.0\n", ""), "'baseline' is missing"),
    (lambda s: s.replace("baseline=160.0", "baseline=abc"), "'baseline' must hold numbers"),
    (lambda s: s.replace("baseline=160.0", "baseline=-3"), "'baseline' must be > 0"),
    (lambda s: s.replace("cam1=[1200.5 0 342.75; 0 1200.5 240.75; 0 0 1]", "cam1=[1200.5 0 342.75; 0 1 2]"),
     "'cam1' must be a 3x3"),
    (lambda s: s.replace("height=480\n", ""), "'width' and 'height'"),
    (lambda s: s.replace("ndisp=70", "ndisp=7.5"), "'ndisp' must be a positive integer"),
    (lambda s: s.replace("doffs=32.5", "doffs=nan"), "'doffs' must be one finite number"),
])
def test_middlebury_errors_name_file_and_field(tmp_path: Path, edit, words: str) -> None:
    p = tmp_path / "mb_calib.txt"
    p.write_text(edit(MIDDLEBURY))
    with pytest.raises(ValueError) as err:
        read_calibration(p, "middlebury")
    assert str(err.value).startswith(str(p)) and words in str(err.value)


def test_perceive_cli_applies_doffs_to_depth(tmp_path: Path) -> None:
    """depth.npy = f B / (disparity.npy + doffs) on a pair read through a Middlebury calib.txt."""
    rng = np.random.default_rng(4)
    h, w, d_true = 160, 224, 12.0
    base = _texture(rng, h, w + 32)
    left = base[:, 16:16 + w]
    right = base[:, 16 + int(d_true):16 + int(d_true) + w]
    calib = tmp_path / "calib.txt"
    calib.write_text(f"cam0=[300 0 {(w - 1) / 2}; 0 300 {(h - 1) / 2}; 0 0 1]\n"
                     f"cam1=[300 0 {(w - 1) / 2 + 20}; 0 300 {(h - 1) / 2}; 0 0 1]\n"
                     f"doffs=20\nbaseline=100\nwidth={w}\nheight={h}\nndisp=32\n")
    rc, out = _perceive(tmp_path, left, right, calib)
    assert rc == 0
    disp, depth = np.load(out / "disparity.npy"), np.load(out / "depth.npy")
    ok = np.isfinite(disp)
    assert ok.mean() > 0.3 and np.nanmedian(np.abs(disp - d_true)) < 0.2
    assert np.allclose(depth[ok], 300 * 0.1 / (disp[ok] + 20.0), rtol=1e-5)
    scene = json.loads((out / "scene.json").read_text())
    assert scene["inputs"]["calib_format"] == "middlebury" and scene["calibration"]["doffs_px"] == 20.0


# --- OpenCV stereo YAML --------------------------------------------------------------------------------------
def _write_yaml(path: Path, k1: np.ndarray, d1: np.ndarray, k2: np.ndarray, d2: np.ndarray, rot: np.ndarray,
                t: np.ndarray, size: tuple[int, int] | None = None) -> None:
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    for name, m in (("K1", k1), ("D1", d1), ("K2", k2), ("D2", d2), ("R", rot), ("T", t)):
        fs.write(name, m)
    if size is not None:
        fs.write("image_width", size[0])
        fs.write("image_height", size[1])
    fs.release()


def test_opencv_yaml_pair_is_rectified_to_the_plane_disparity(tmp_path: Path) -> None:
    """A plane at depth Z seen by an unrectified pair (rotated right camera, different intrinsics, T in mm):
    after rectification its rows align and its disparity is f' B / Z."""
    rng = np.random.default_rng(11)
    h, w, z_m, b_m = 240, 320, 4.0, 0.3
    k1 = np.array([[350.0, 0, 158.0], [0, 352.0, 121.0], [0, 0, 1]])
    k2 = np.array([[340.0, 0, 165.0], [0, 341.0, 117.0], [0, 0, 1]])
    rot = cv2.Rodrigues(np.array([0.01, -0.03, 0.02]))[0]
    t = rot @ np.array([-b_m, 0.0, 0.0])  # right camera centre at +b_m along the left camera's x
    # the plane z = Z (left camera frame) maps left pixels to right pixels by H = K2 (R + t n^T / Z) K1^-1
    n = np.array([0.0, 0.0, 1.0])
    hom = k2 @ (rot + np.outer(t, n) / z_m) @ np.linalg.inv(k1)
    left = _texture(rng, h, w)
    right = cv2.warpPerspective(left, hom, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    path = tmp_path / "stereo.yml"
    _write_yaml(path, k1, np.zeros((1, 5)), k2, np.zeros((1, 5)), rot, t * 1000.0, (w, h))
    assert detect_format(path.read_text()) == "opencv-yaml"
    loaded = read_calibration(path, translation_unit_m=0.001)
    assert loaded.format == "opencv-yaml" and loaded.stereo is not None
    lr, rr, cal = loaded.for_images(left, right)
    assert cal["baseline_m"] == pytest.approx(b_m, rel=1e-6)
    StereoCalibration.from_dict(cal)
    # the rectified left camera is turned by R1 against the original one, so the plane is slanted in its
    # frame: each tracked pixel's expected disparity from its ray's depth; tracked by pyramidal LK
    r1 = cv2.stereoRectify(k1, np.zeros(5), k2, np.zeros(5), (w, h), rot, t.reshape(3, 1),
                           flags=cv2.CALIB_ZERO_DISPARITY, alpha=0.0)[0]
    gx, gy = np.meshgrid(np.arange(60, 260, 20.0), np.arange(50, 190, 20.0))
    pts = np.stack([gx.ravel(), gy.ravel()], axis=1).astype(np.float32)
    moved, status, _ = cv2.calcOpticalFlowPyrLK(lr, rr, pts[:, None], None, winSize=(21, 21), maxLevel=3)
    ok = status.ravel() == 1
    assert ok.mean() > 0.9
    rays = np.stack([(pts[:, 0] - cal["cx"]) / cal["fx"], (pts[:, 1] - cal["cy"]) / cal["fy"], np.ones(len(pts))])
    depth_rect = z_m / (r1.T @ rays)[2]
    d_expected = cal["fx"] * b_m / depth_rect - cal.get("doffs_px", 0.0)
    flow = moved.reshape(-1, 2)[ok] - pts[ok]
    assert np.median(np.abs(flow[:, 1])) < 0.1  # rows aligned
    assert np.median(np.abs(-flow[:, 0] - d_expected[ok])) < 0.1  # the right image shows the point d px left
    # the unrectified pair's rows are off by pixels: the test sees a real change
    raw, status0, _ = cv2.calcOpticalFlowPyrLK(left, right, pts[:, None], None, winSize=(21, 21), maxLevel=3)
    dy0 = np.abs(raw.reshape(-1, 2)[status0.ravel() == 1, 1] - pts[status0.ravel() == 1, 1])
    assert np.percentile(dy0, 90) > 1.0


def test_opencv_yaml_through_the_cli_reports_the_rectified_calibration(tmp_path: Path) -> None:
    rng = np.random.default_rng(2)
    h, w = 160, 224
    k = np.array([[300.0, 0, 111.5], [0, 300.0, 79.5], [0, 0, 1]])
    path = tmp_path / "stereo.yaml"
    _write_yaml(path, k, np.zeros((1, 5)), k, np.zeros((1, 5)), np.eye(3), np.array([[-0.2], [0.0], [0.0]]))
    base = _texture(rng, h, w + 32)
    rc, out = _perceive(tmp_path, base[:, 16:16 + w], base[:, 26:26 + w], path)
    assert rc == 0
    scene = json.loads((out / "scene.json").read_text())
    assert scene["inputs"]["calib_format"] == "opencv-yaml" and scene["inputs"]["rectified"]
    assert scene["calibration"]["baseline_m"] == pytest.approx(0.2)
    assert np.nanmedian(np.load(out / "disparity.npy")) == pytest.approx(10.0, abs=0.3)


@pytest.mark.parametrize("field, value, words", [
    ("K1", None, "'K1' is missing"),
    ("T", np.zeros((3, 1)), "'T' is zero"),
    ("T", np.array([[0.2], [0.0], [0.0]]), "'T'"),
    ("R", np.array([[1.0, 0, 0], [0, 2.0, 0], [0, 0, 1]]), "'R' is not a rotation"),
    ("D1", np.zeros((1, 3)), "'D1' must be"),
])
def test_opencv_yaml_errors_name_file_and_field(tmp_path: Path, field: str, value, words: str) -> None:
    k = np.array([[300.0, 0, 111.5], [0, 300.0, 79.5], [0, 0, 1]])
    mats = {"K1": k, "D1": np.zeros((1, 5)), "K2": k, "D2": np.zeros((1, 5)), "R": np.eye(3),
            "T": np.array([[-0.2], [0.0], [0.0]])}
    mats[field] = value
    path = tmp_path / "bad.yml"
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    for name, m in mats.items():
        if m is not None:
            fs.write(name, m)
    fs.release()
    img = np.zeros((160, 224), np.uint8)
    with pytest.raises(ValueError) as err:
        read_calibration(path).for_images(img, img)
    assert str(err.value).startswith(str(path)) and words in str(err.value)
    path.write_text("%YAML:1.0\nK1: [1, 2\n  foo: :")
    with pytest.raises(ValueError, match="bad.yml: not a readable OpenCV YAML"):
        read_calibration(path, "opencv-yaml")


# --- JSON and the CLI's user errors ---------------------------------------------------------------------------
@pytest.mark.parametrize("text, words", [
    ('{"fx": 300, "fy": 300, "cx": 1, "cy": 1}', "baseline_m"),
    ('{"fx": "abc", "fy": 300, "cx": 1, "cy": 1, "baseline_m": 0.2}', "'fx' must be a number"),
    ('{"fx": true, "fy": 300, "cx": 1, "cy": 1, "baseline_m": 0.2}', "'fx' must be a number"),
    ('{"fx": 300, "fy": 300, "cx": 1, "cy": 1, "baseline_m": 0.2, "image_size": [1, "a"]}', "'image_size'"),
    ('{"fx": 300, "fy": 300, "cx": 1, "cy": 1, "baseline_m": 0.2, "num_disparities": "x"}', "'num_disparities'"),
    ('{"K": [[1, 0], [0, 1]], "baseline_m": 0.2}', "'K'"),
    ('{"K": "abc", "baseline_m": 0.2}', "'K'"),
    ('{"fx": 300, "fy": 300, "cx": 1, "cy": 1, "baseline_m": 0.2, "doffs_px": "x"}', "'doffs_px'"),
    ('{"fx": 300, "fy": ', "not valid JSON"),
    ("[1, 2]", "must be a dict"),
])
def test_json_errors_name_file_and_field(tmp_path: Path, text: str, words: str) -> None:
    p = tmp_path / "calib.json"
    p.write_text(text)
    with pytest.raises(ValueError) as err:
        read_calibration(p)
    assert str(err.value).startswith(str(p)) and words in str(err.value)


def test_cli_user_errors_exit_2_with_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    img = np.zeros((64, 64), np.uint8)
    cases = [("c.json", '{"fx": 300, "fy": 300, "cx": 1, "cy": 1, "baseline_m": "x"}', "'baseline_m'"),
             ("m.txt", MIDDLEBURY.replace("baseline=160.0\n", ""), "'baseline'"),
             ("u.txt", "hello\n", "not a calibration in any known format"),
             ("missing.json", None, "cannot read")]
    for name, text, words in cases:
        if text is not None:
            (tmp_path / name).write_text(text)
        rc, _ = _perceive(tmp_path, img, img, tmp_path / name)
        err = capsys.readouterr().err.strip().splitlines()
        assert rc == 2 and len(err) == 1 and name in err[0] and words in err[0], (name, err)
