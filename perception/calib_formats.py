"""Calibration files in the formats people have, read into the project's calibration dict.

Four formats, told apart by their content, else by the file's suffix (or named explicitly):

``json``
    The project's own dict (:mod:`stereopath.perception.calibration`).
``middlebury``
    The Middlebury stereo benchmark's ``calib.txt`` (2014 / 2021 datasets): ``key=value`` lines
    ``cam0=[f 0 cx0; 0 f cy; 0 0 1]``, ``cam1=[...]``, ``doffs`` (cx1 - cx0 [px]), ``baseline`` [mm],
    ``width``, ``height``, ``ndisp`` (a bound on the disparity), and others (``isint``, ``vmin``,
    ``vmax``, ``dyavg``, ``dymax``) that are read but not needed. Depth is z = f B / (d + doffs).
    ``ndisp`` becomes the search range 0 .. ndisp rounded up to SGBM's multiple of 16.
``kitti``
    The KITTI stereo/odometry benchmarks' ``calib.txt`` / ``calib_cam_to_cam`` rectified
    projections: lines ``P0: p00 p01 ... p23`` (12 numbers, row-major 3x4) for P0..P3 (``P_rect_0N``
    is accepted as an alias of ``PN``). The pair is P0/P1 (grey) or P2/P3 (colour), chosen by
    ``kitti_cameras``; fx, fy, cx, cy come from the left matrix, the baseline is
    (Pl[0,3] - Pr[0,3]) / fx and a different principal point on the right becomes ``doffs_px``.
``opencv-yaml``
    An OpenCV ``FileStorage`` YAML of an unrectified stereo pair as ``cv2.stereoCalibrate`` gives it:
    ``K1``, ``D1``, ``K2``, ``D2`` (``M1``/``M2`` accepted for K), ``R`` (3x3, or a Rodrigues vector) and
    ``T`` such that a point X1 in the left camera's frame is R X1 + T in the right one's; optionally
    ``image_width``/``image_height`` (or ``image_size: [W, H]``). Such a pair is first rectified
    (``cv2.stereoRectify`` with ``CALIB_ZERO_DISPARITY`` and alpha = 0, so no invalid border is
    left, then ``cv2.initUndistortRectifyMap`` + ``cv2.remap``) and the rectified calibration is
    what perception gets. ``T`` is in the unit of the calibration target; ``translation_unit_m``
    says how many metres that is (1 for metres, 0.001 for millimetres).

Every error is a ``ValueError`` that starts with the file's path and names the field.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from stereopath.perception.calibration import StereoCalibration

FORMATS = ("json", "middlebury", "kitti", "opencv-yaml")
KITTI_CAMERAS = ("01", "23")

_KITTI_LINE = re.compile(r"^\s*(P[0-3]|P_rect_0[0-3])\s*:\s*(.*)$")
_MIDDLEBURY_LINE = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_]*)\s*=\s*(.*?)\s*$")


def detect_format(text: str) -> str | None:
    """The format of a calibration file's text, or None when it is none of :data:`FORMATS`."""
    body = text.lstrip("\ufeff \t\r\n")
    if body.startswith(("{", "[")):
        return "json"
    if body.startswith("%YAML") or "!!opencv-matrix" in text or re.search(r"^\s*[KM]1\s*:", text, re.M):
        return "opencv-yaml"
    if re.search(r"^\s*cam0\s*=", text, re.M):
        return "middlebury"
    if any(_KITTI_LINE.match(line) for line in text.splitlines()):
        return "kitti"
    return None


@dataclass(frozen=True)
class OpenCVStereo:
    """An unrectified pair's calibration (OpenCV stereo YAML): rectify the images before matching."""

    source: str  # the file, for error messages
    K1: np.ndarray  # noqa: N815 (OpenCV's names)
    D1: np.ndarray  # noqa: N815
    K2: np.ndarray  # noqa: N815
    D2: np.ndarray  # noqa: N815
    R: np.ndarray
    T: np.ndarray  # [m] (already scaled by translation_unit_m)
    image_size: tuple[int, int] | None  # (W, H)

    def rectify(self, left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
        """The rectified pair and its calibration dict (see the module docstring)."""
        if left.shape != right.shape:
            raise ValueError(f"left and right images differ in size: {left.shape} vs {right.shape}")
        size = (int(left.shape[1]), int(left.shape[0]))
        if self.image_size is not None and self.image_size != size:
            raise ValueError(f"{self.source}: field 'image_size' {list(self.image_size)} (W, H) does not match the "
                             f"images ({size[0]}, {size[1]})")
        try:
            r1, r2, p1, p2, _q, _roi1, _roi2 = cv2.stereoRectify(self.K1, self.D1, self.K2, self.D2, size, self.R,
                                                                self.T, flags=cv2.CALIB_ZERO_DISPARITY, alpha=0.0)
        except cv2.error as err:
            raise ValueError(f"{self.source}: cv2.stereoRectify rejects K1, D1, K2, D2, R, T "
                             f"({str(err).strip().splitlines()[-1][:160]})") from None
        if not (np.all(np.isfinite(p1)) and np.all(np.isfinite(p2))):
            raise ValueError(f"{self.source}: fields K1, D1, K2, D2, R, T give no finite rectification")
        fx = float(p1[0, 0])
        if abs(p2[1, 3]) > abs(p2[0, 3]):  # stereoRectify chose a vertical rectification
            raise ValueError(f"{self.source}: field 'T' {self.T.ravel().tolist()} puts the cameras one above the "
                             "other; perception needs a horizontal pair")
        baseline_m = -float(p2[0, 3]) / float(p2[0, 0])
        if not baseline_m > 0.0:
            raise ValueError(f"{self.source}: field 'T' {self.T.ravel().tolist()} puts the right camera to the left "
                             "of the left one (T[0] must be < 0): swap the images or the cameras")
        m1 = cv2.initUndistortRectifyMap(self.K1, self.D1, r1, p1, size, cv2.CV_32FC1)
        m2 = cv2.initUndistortRectifyMap(self.K2, self.D2, r2, p2, size, cv2.CV_32FC1)
        left_r = cv2.remap(left, m1[0], m1[1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        right_r = cv2.remap(right, m2[0], m2[1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        cal = {"fx": fx, "fy": float(p1[1, 1]), "cx": float(p1[0, 2]), "cy": float(p1[1, 2]),
               "baseline_m": baseline_m, "image_size": [size[0], size[1]],
               "doffs_px": float(p2[0, 2] - p1[0, 2])}
        if cal["doffs_px"] == 0.0:
            del cal["doffs_px"]
        StereoCalibration.from_dict(cal)
        return left_r, right_r, cal


@dataclass(frozen=True)
class LoadedCalibration:
    """A calibration file, read: ``calibration`` for a rectified pair, or ``stereo`` to rectify first."""

    path: Path
    format: str
    calibration: dict[str, Any] | None
    stereo: OpenCVStereo | None = None

    def for_images(self, left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
        """The images to match (rectified if the file asks for it) and the calibration dict for them."""
        if self.stereo is not None:
            return self.stereo.rectify(left, right)
        assert self.calibration is not None
        return left, right, dict(self.calibration)


def read_calibration(path: str | Path, fmt: str | None = None, kitti_cameras: str = "01",
                     translation_unit_m: float = 1.0) -> LoadedCalibration:
    """Read a calibration file in any of :data:`FORMATS` (``fmt`` None: told by its content)."""
    path = Path(path)
    if fmt is not None and fmt not in FORMATS:
        raise ValueError(f"calibration format {fmt!r} is not one of {', '.join(FORMATS)}")
    if kitti_cameras not in KITTI_CAMERAS:
        raise ValueError(f"kitti_cameras {kitti_cameras!r} must be one of {', '.join(KITTI_CAMERAS)}")
    if not (math.isfinite(translation_unit_m) and translation_unit_m > 0.0):
        raise ValueError(f"translation_unit_m must be finite and > 0, got {translation_unit_m!r}")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise ValueError(f"{path}: not a text file (calibration formats: {', '.join(FORMATS)})") from None
    except OSError as err:
        raise ValueError(f"{path}: cannot read the calibration file ({err.strerror or err})") from None
    kind = fmt if fmt is not None else detect_format(text)
    if kind is None:  # the content says nothing: the file's suffix may (then the format's own errors follow)
        kind = {".json": "json", ".yml": "opencv-yaml", ".yaml": "opencv-yaml"}.get(path.suffix.lower())
    if kind is None:
        raise ValueError(f"{path}: not a calibration in any known format ({', '.join(FORMATS)}); "
                         "name one with --calib-format")
    if kind == "opencv-yaml":
        return LoadedCalibration(path, kind, None, parse_opencv_yaml(path, translation_unit_m))
    if kind == "json":
        cal = parse_json(text, str(path))
    elif kind == "middlebury":
        cal = parse_middlebury(text, str(path))
    else:
        cal = parse_kitti(text, str(path), kitti_cameras)
    return LoadedCalibration(path, kind, cal)


def _validated(cal: Mapping[str, Any], source: str) -> dict[str, Any]:
    try:
        StereoCalibration.from_dict(cal)
    except ValueError as err:
        raise ValueError(f"{source}: {err}") from None
    return dict(cal)


def parse_json(text: str, source: str = "calibration") -> dict[str, Any]:
    try:
        cal = json.loads(text)
    except json.JSONDecodeError as err:
        raise ValueError(f"{source}: not valid JSON ({err.msg} at line {err.lineno}, column {err.colno})") from None
    return _validated(cal, source)


def _numbers(text: str, source: str, field: str) -> np.ndarray:
    try:
        return np.array([float(v) for v in text.replace(",", " ").split()], dtype=np.float64)
    except ValueError:
        raise ValueError(f"{source}: field {field!r} must hold numbers, got {text!r}") from None


def _number(fields: Mapping[str, str], source: str, field: str, required: bool = True) -> float | None:
    if field not in fields:
        if required:
            raise ValueError(f"{source}: field {field!r} is missing")
        return None
    vals = _numbers(fields[field], source, field)
    if vals.size != 1 or not math.isfinite(vals[0]):
        raise ValueError(f"{source}: field {field!r} must be one finite number, got {fields[field]!r}")
    return float(vals[0])


def _middlebury_camera(fields: Mapping[str, str], source: str, field: str) -> np.ndarray:
    if field not in fields:
        raise ValueError(f"{source}: field {field!r} is missing")
    raw = fields[field].strip()
    if not (raw.startswith("[") and raw.endswith("]")):
        raise ValueError(f"{source}: field {field!r} must be a matrix [f 0 cx; 0 f cy; 0 0 1], got {raw!r}")
    rows = [_numbers(r, source, field) for r in raw[1:-1].split(";")]
    if len(rows) != 3 or any(r.size != 3 for r in rows):
        raise ValueError(f"{source}: field {field!r} must be a 3x3 matrix [f 0 cx; 0 f cy; 0 0 1], got {raw!r}")
    k = np.vstack(rows)
    if not np.all(np.isfinite(k)) or k[0, 0] <= 0 or k[1, 1] <= 0 or not np.allclose(k[2], [0, 0, 1]):
        raise ValueError(f"{source}: field {field!r} is not a camera matrix (f > 0, last row 0 0 1), got {raw!r}")
    return k


def parse_middlebury(text: str, source: str = "calib.txt") -> dict[str, Any]:
    """A Middlebury ``calib.txt`` as the project's calibration dict (see the module docstring)."""
    fields: dict[str, str] = {}
    for line in text.splitlines():
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        m = _MIDDLEBURY_LINE.match(line)
        if m is None:
            raise ValueError(f"{source}: line {line.strip()!r} is not 'key=value'")
        fields[m.group(1)] = m.group(2)
    k0 = _middlebury_camera(fields, source, "cam0")
    k1 = _middlebury_camera(fields, source, "cam1")
    if abs(k0[0, 0] - k1[0, 0]) > 1e-6 * k0[0, 0] or abs(k0[1, 2] - k1[1, 2]) > 0.5:
        raise ValueError(f"{source}: fields 'cam0' and 'cam1' differ in focal length or cy: not a rectified pair")
    baseline_mm = _number(fields, source, "baseline")
    assert baseline_mm is not None
    if baseline_mm <= 0:
        raise ValueError(f"{source}: field 'baseline' must be > 0 [mm], got {baseline_mm!r}")
    doffs = _number(fields, source, "doffs", required=False)
    if doffs is None:
        doffs = float(k1[0, 2] - k0[0, 2])
    cal: dict[str, Any] = {"fx": float(k0[0, 0]), "fy": float(k0[1, 1]), "cx": float(k0[0, 2]),
                           "cy": float(k0[1, 2]), "baseline_m": baseline_mm / 1000.0, "doffs_px": doffs}
    width, height = _number(fields, source, "width", False), _number(fields, source, "height", False)
    if (width is None) != (height is None):
        raise ValueError(f"{source}: fields 'width' and 'height' come together (one is missing)")
    if width is not None and height is not None:
        for name, v in (("width", width), ("height", height)):
            if v <= 0 or not float(v).is_integer():
                raise ValueError(f"{source}: field {name!r} must be a positive integer [px], got {v!r}")
        cal["image_size"] = [int(width), int(height)]
    ndisp = _number(fields, source, "ndisp", required=False)
    if ndisp is not None:
        if ndisp <= 0 or not float(ndisp).is_integer():
            raise ValueError(f"{source}: field 'ndisp' must be a positive integer [px], got {ndisp!r}")
        cal["min_disparity"] = 0
        cal["num_disparities"] = int(math.ceil(ndisp / 16.0)) * 16
    return _validated(cal, source)


def parse_kitti(text: str, source: str = "calib.txt", cameras: str = "01") -> dict[str, Any]:
    """A KITTI ``calib.txt`` as the project's calibration dict for the pair ``cameras`` ("01" or "23")."""
    if cameras not in KITTI_CAMERAS:
        raise ValueError(f"kitti cameras {cameras!r} must be one of {', '.join(KITTI_CAMERAS)}")
    mats: dict[str, np.ndarray] = {}
    for line in text.splitlines():
        m = _KITTI_LINE.match(line)
        if m is None:
            continue
        name = "P" + m.group(1)[-1]
        vals = _numbers(m.group(2), source, m.group(1))
        if vals.size != 12 or not np.all(np.isfinite(vals)):
            raise ValueError(f"{source}: field {m.group(1)!r} must hold 12 finite numbers (a 3x4 projection), "
                             f"got {vals.size}")
        mats[name] = vals.reshape(3, 4)
    left, right = f"P{cameras[0]}", f"P{cameras[1]}"
    for name in (left, right):
        if name not in mats:
            raise ValueError(f"{source}: field {name!r} is missing (cameras {cameras} need {left} and {right})")
    pl, pr = mats[left], mats[right]
    fx = float(pl[0, 0])
    if fx <= 0 or pl[1, 1] <= 0 or abs(pr[0, 0] - fx) > 1e-6 * fx or abs(pr[1, 2] - pl[1, 2]) > 0.5:
        raise ValueError(f"{source}: fields {left!r} and {right!r} differ in focal length or cy (or f <= 0): "
                         "not a rectified pair")
    baseline_m = float(pl[0, 3] - pr[0, 3]) / fx
    if baseline_m <= 0:
        raise ValueError(f"{source}: fields {left!r}/{right!r} give a baseline of {baseline_m:.4f} m "
                         "(Pl[0,3] - Pr[0,3]) / fx: it must be > 0 (is the right camera on the right?)")
    cal: dict[str, Any] = {"fx": fx, "fy": float(pl[1, 1]), "cx": float(pl[0, 2]), "cy": float(pl[1, 2]),
                           "baseline_m": baseline_m}
    doffs = float(pr[0, 2] - pl[0, 2])
    if doffs != 0.0:
        cal["doffs_px"] = doffs
    return _validated(cal, source)


def _yaml_matrix(fs: cv2.FileStorage, source: str, names: tuple[str, ...], shapes: tuple[tuple[int, ...], ...]
                 ) -> np.ndarray:
    for name in names:
        node = fs.getNode(name)
        if node.isNone():
            continue
        if node.isSeq():
            vals = np.array([node.at(i).real() for i in range(node.size())], dtype=np.float64)
        else:
            mat = node.mat()
            if mat is None:
                raise ValueError(f"{source}: field {name!r} must be a matrix (!!opencv-matrix or a list)")
            vals = np.asarray(mat, dtype=np.float64)
        for shape in shapes:
            if vals.size == int(np.prod(shape)):
                out = vals.reshape(shape)
                if not np.all(np.isfinite(out)):
                    raise ValueError(f"{source}: field {name!r} holds non-finite values")
                return out
        want = " or ".join("x".join(str(v) for v in s) for s in shapes)
        raise ValueError(f"{source}: field {name!r} must be {want}, got {vals.size} values")
    raise ValueError(f"{source}: field {names[0]!r} is missing")


def parse_opencv_yaml(path: str | Path, translation_unit_m: float = 1.0) -> OpenCVStereo:
    """An OpenCV stereo YAML (see the module docstring)."""
    source = str(path)
    try:
        fs = cv2.FileStorage(source, cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as err:
        first = str(err).strip().splitlines()[-1] if str(err).strip() else "parse error"
        raise ValueError(f"{source}: not a readable OpenCV YAML ({first[:160]})") from None
    if not fs.isOpened():
        raise ValueError(f"{source}: not a readable OpenCV YAML")
    try:
        k1 = _yaml_matrix(fs, source, ("K1", "M1"), ((3, 3),))
        k2 = _yaml_matrix(fs, source, ("K2", "M2"), ((3, 3),))
        d1 = _yaml_matrix(fs, source, ("D1",), ((1, 4), (1, 5), (1, 8), (1, 12), (1, 14)))
        d2 = _yaml_matrix(fs, source, ("D2",), ((1, 4), (1, 5), (1, 8), (1, 12), (1, 14)))
        rot = _yaml_matrix(fs, source, ("R",), ((3, 3), (3, 1)))
        t = _yaml_matrix(fs, source, ("T",), ((3, 1),))
        size = None
        w_node, h_node, s_node = fs.getNode("image_width"), fs.getNode("image_height"), fs.getNode("image_size")
        if not s_node.isNone():
            s = _yaml_matrix(fs, source, ("image_size",), ((2,),))
            size = (s[0], s[1])
            field = "image_size"
        elif not w_node.isNone() or not h_node.isNone():
            if w_node.isNone() or h_node.isNone():
                raise ValueError(f"{source}: fields 'image_width' and 'image_height' come together (one is missing)")
            size = (w_node.real(), h_node.real())
            field = "image_width/image_height"
        if size is not None:
            if not all(v > 0 and float(v).is_integer() for v in size):
                raise ValueError(f"{source}: field {field!r} must be two positive integers [px], got {list(size)}")
            size = (int(size[0]), int(size[1]))
    finally:
        fs.release()
    for name, k in (("K1", k1), ("K2", k2)):
        if k[0, 0] <= 0 or k[1, 1] <= 0 or not np.allclose(k[2], [0, 0, 1]):
            raise ValueError(f"{source}: field {name!r} is not a camera matrix (fx, fy > 0, last row 0 0 1)")
    if rot.shape == (3, 1):
        rot = cv2.Rodrigues(rot)[0]
    if not np.allclose(rot @ rot.T, np.eye(3), atol=1e-6) or np.linalg.det(rot) <= 0:
        raise ValueError(f"{source}: field 'R' is not a rotation matrix (orthonormal, det +1)")
    t = t * float(translation_unit_m)
    if not np.linalg.norm(t) > 0:
        raise ValueError(f"{source}: field 'T' is zero: the cameras must be apart")
    return OpenCVStereo(source, k1, d1, k2, d2, rot, t, size)
