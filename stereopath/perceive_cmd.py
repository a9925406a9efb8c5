"""``stereopath perceive LEFT RIGHT --calib CALIB.json --out DIR``: perception on any stereo pair.

Writes DIR/disparity.npy (float32 px, finite positive or NaN), DIR/depth.npy (float32 m, finite
positive or NaN), DIR/confidence.npy (float32 in [0, 1] per pixel, 0 where the disparity is NaN),
DIR/scene.json (what was found and what was not, which stages ran and why others were skipped,
the reliability flags, timings) and
DIR/overlay.png (the paper's figure style: disparity corners as red asterisks, image corners as
green plus signs, Hough segment endpoints as red crosses, the start and the goal). A pair with
no marker or no goal still yields disparity, depth and features, with exit code 0; bad inputs
(unreadable images, sizes that differ, an invalid calibration) exit with code 2. ``--calib`` takes
any format of :mod:`stereopath.perception.calib_formats`; an OpenCV stereo YAML describes an
unrectified pair, which is rectified first (the overlay then shows the rectified left image and
scene.json's ``calibration`` is the rectified pair's).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from stereopath.cli import UsageError, out_dir_arg, prepare_out_dir, user_errors_exit_2

_UNIT_M = {"m": 1.0, "cm": 0.01, "mm": 0.001}
#: the files ``perceive`` writes into --out
OUTPUT_FILES = ("disparity.npy", "depth.npy", "confidence.npy", "scene.json", "overlay.png")


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "perceive", help="run perception on a stereo pair: disparity.npy, depth.npy, scene.json, overlay.png",
        description="Run StereoPath perception on a stereo pair. CALIB.json holds fx, fy, cx, cy (or K), "
        "baseline_m and optionally camera_height_m, image_size, left_pose, doffs_px and the disparity range "
        "(min_disparity, num_disparities); Middlebury and KITTI calib.txt files and OpenCV stereo YAML files "
        "are read too.",
    )
    p.add_argument("left", type=Path, help="left image (PNG/JPEG)")
    p.add_argument("right", type=Path, help="right image (PNG/JPEG), same size")
    p.add_argument("--calib", type=Path, required=True,
                   help="calibration file: the project's JSON, a Middlebury or KITTI calib.txt, or an OpenCV "
                        "stereo YAML (K1, D1, K2, D2, R, T; the pair is rectified first)")
    p.add_argument("--calib-format", default="auto", choices=("auto", "json", "middlebury", "kitti", "opencv-yaml"),
                   help="format of --calib (default: told by its content)")
    p.add_argument("--kitti-cameras", default="01", choices=("01", "23"),
                   help="KITTI calib.txt: the pair P0/P1 (grey, default) or P2/P3 (colour)")
    p.add_argument("--yaml-translation-unit", default="m", choices=("m", "cm", "mm"),
                   help="OpenCV YAML: the unit of T (that of the calibration target; default m)")
    p.add_argument("--out", type=out_dir_arg, required=True,
                   help="output directory (created if missing; one holding an earlier run's files needs --force)")
    p.add_argument("--force", action="store_true",
                   help="replace an earlier run's files in DIR (without it, a DIR that holds any of them is refused)")
    p.add_argument("--arena-size", type=float, default=None,
                   help="side [m] of the square area the grids cover, centred at the origin "
                        "(default: the left camera's footprint on the ground)")
    p.add_argument("--stereo-preset", default="default", choices=("default", "paper"),
                   help="SGBM settings: default, or the paper's omega=50 / window 10")
    p.add_argument("--marker-id", type=int, default=0,
                   help="ArUco id of the start marker in the UGV's marker dictionary (default 0; DICT_4X4_50: 0-49)")
    p.set_defaults(func=run)


def _read_rgb(path: Path) -> np.ndarray:
    """The image at ``path`` as RGB; ValueError naming the file if it cannot be read or decoded.
    (Read as bytes and decoded, so that OpenCV logs no warning line of its own; what libpng or libjpeg
    print to stderr is captured and folded into the message.)"""
    from stereopath.outputs import captured_stderr, with_captured

    try:
        data = np.fromfile(str(path), dtype=np.uint8)
    except OSError as err:
        raise ValueError(f"cannot read image {path}: {err.strerror or err}") from None
    with captured_stderr() as said:
        img = cv2.imdecode(data, cv2.IMREAD_COLOR) if data.size else None
    if img is None:
        raise ValueError(with_captured(f"cannot read image {path}: not an image OpenCV decodes (PNG, JPEG, ...)",
                                       said))
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def _star(img: np.ndarray, p: tuple[int, int], colour: tuple[int, int, int], r: int = 4) -> None:
    for ang in (0, 60, 120):
        dx, dy = r * math.cos(math.radians(ang)), r * math.sin(math.radians(ang))
        cv2.line(img, (int(p[0] - dx), int(p[1] - dy)), (int(p[0] + dx), int(p[1] + dy)), colour, 1, cv2.LINE_AA)


def draw_overlay(left_rgb: np.ndarray, scene: Any) -> np.ndarray:
    """BGR overlay of the scene's features on the left image, in the paper's figure style."""
    img = cv2.cvtColor(left_rgb, cv2.COLOR_RGB2BGR).copy()
    red, green, blue, yellow = (0, 0, 255), (0, 200, 0), (255, 0, 0), (0, 255, 255)
    f = scene.features
    for a, b in f.segments_px:
        cv2.line(img, (int(round(a[0])), int(round(a[1]))), (int(round(b[0])), int(round(b[1]))), (255, 255, 0), 1)
    for (u, v), kept in zip(f.image_corners_px, f.image_corners_kept, strict=True):
        if kept:
            cv2.drawMarker(img, (int(round(u)), int(round(v))), green, cv2.MARKER_CROSS, 9, 1)
    for (u, v), kept in zip(f.disparity_corners_px, f.disparity_corners_kept, strict=True):
        if kept:
            _star(img, (int(round(u)), int(round(v))), red)
    for u, v in f.segment_endpoints_px:
        cv2.drawMarker(img, (int(round(u)), int(round(v))), red, cv2.MARKER_TILTED_CROSS, 9, 1)
    if scene.start is not None:
        s = scene.start
        cv2.polylines(img, [np.rint(s.corners_px).astype(np.int32)], True, blue, 1)
        c = (int(round(s.centre_px[0])), int(round(s.centre_px[1])))
        cv2.circle(img, c, 3, red, -1)
        tip = (int(round(c[0] + 20 * math.cos(s.yaw_rad))), int(round(c[1] - 20 * math.sin(s.yaw_rad))))
        cv2.arrowedLine(img, c, tip, blue, 2, tipLength=0.3)
        cv2.rectangle(img, (c[0] - 3, c[1] - 3), (c[0] + 3, c[1] + 3), blue, 1)
    if scene.goal is not None:
        g = scene.goal
        c = (int(round(g.centre_px[0])), int(round(g.centre_px[1])))
        cv2.circle(img, c, int(round(g.radius_px)), yellow, 2)
        cv2.drawMarker(img, c, blue, cv2.MARKER_DIAMOND, 8, 2)
    y = 16
    for key in ("start", "goal", "stereo", "reliability"):
        text = f"{key}: {scene.status.get(key, '?')}"[:100]
        cv2.putText(img, text, (6, y), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(img, text, (6, y), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (255, 255, 255), 1, cv2.LINE_AA)
        y += 16
    return img


def check_marker_id(marker_id: int, dictionary: str) -> None:
    """UsageError unless ``marker_id`` is an id of the ArUco ``dictionary`` (e.g. 0-49 in DICT_4X4_50)."""
    n = int(cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary)).bytesList.shape[0])
    if not 0 <= marker_id < n:
        raise UsageError(f"--marker-id {marker_id}: not an id of the UGV's marker dictionary {dictionary}; "
                         f"allowed 0-{n - 1}")


@user_errors_exit_2("perceive")
def run(args: argparse.Namespace) -> int:
    from stereopath import perception
    from stereopath.perception.calib_formats import read_calibration

    check_marker_id(int(args.marker_id), perception.UGVSpec().marker_dictionary)
    try:
        left = _read_rgb(args.left)
        right = _read_rgb(args.right)
        loaded = read_calibration(args.calib, None if args.calib_format == "auto" else args.calib_format,
                                  args.kitti_cameras, _UNIT_M[args.yaml_translation_unit])
        left, right, calib = loaded.for_images(left, right)
        cfg = perception.PerceptionConfig(arena_size_m=args.arena_size,
                                          stereo=perception.stereo_preset(args.stereo_preset),
                                          ugv=perception.UGVSpec(marker_id=int(args.marker_id)),
                                          **perception.PROCESS_TUNING)
    except (ValueError, OSError) as err:  # json.JSONDecodeError is a ValueError
        raise UsageError(str(err)) from None
    out = prepare_out_dir(args.out, files=OUTPUT_FILES, force=args.force)
    try:
        scene = perception.perceive(left, right, calib, cfg)
    except (ValueError, OSError) as err:  # e.g. an invalid calibration
        raise UsageError(str(err)) from None
    # finite positive or NaN: the SceneModel's own contract (perception sets non-positive disparities NaN)
    from stereopath import outputs

    outputs.save_npy(out / "disparity.npy", scene.disparity_px.astype(np.float32), root=out)
    outputs.save_npy(out / "depth.npy", scene.depth_m.astype(np.float32), root=out)
    outputs.save_npy(out / "confidence.npy", scene.confidence.astype(np.float32), root=out)
    summary = scene.to_json_dict()
    summary["inputs"] = {"left": str(args.left), "right": str(args.right), "calib": str(args.calib),
                         "calib_format": loaded.format, "rectified": loaded.stereo is not None}
    summary["calibration"] = calib  # what perception used (for an OpenCV YAML: the rectified pair's)
    summary["not_found"] = [k for k in ("start", "goal") if summary[k] is None]
    outputs.write_text(out / "scene.json", json.dumps(summary, indent=2), root=out)
    outputs.write_image(out / "overlay.png", draw_overlay(left, scene), root=out)
    found = ", ".join(f"{k} {'found' if summary[k] is not None else 'NOT found'}" for k in ("start", "goal"))
    print(f"perceive: {found}; stereo {scene.status['stereo']}; {scene.status['reliability']}; "
          f"{scene.timings_s['total'] * 1000:.0f} ms -> {out}")
    return 0
