"""Pictures of the terrain families: the drone's left image beside the truth map, per texture and light.

For each terrain family (config field ``terrain``; a family this checkout's config does not know is
skipped with a message), each ground texture and each light (flat, or the sun at ``--sun-elevation``),
one reset at ``--seed`` renders the default survey's left image; the arena is cut out of it (its four
corners projected by the calibrated left camera) and put beside the truth map ``Terrain.kind``
(ground, hill, pit, box in the colours of the legend strip; north up in both). Written to
``docs/terrain/<family>_<texture>_<light>.png``, palette PNGs (128 colours) of about 2 x 300 px,
<= 150 KB each (the script fails if one is larger).

    python docs/make_terrain_gallery.py [--families blobs,natural,dem,mixed] [--textures all]
        [--sun-textures earth,mixed]
"""

from __future__ import annotations

import argparse
import io
from pathlib import Path

import cv2
import gymnasium as gym
import numpy as np
from PIL import Image

import stereopath  # noqa: F401  (registers StereoPath-v0)
from stereopath.envs.config import FIELD_RULES, GROUND_TEXTURES
from stereopath.envs.terrain import BOX, GROUND, HILL, KIND_NAMES, PIT
from stereopath.envs.truth import CONDITIONAL

OUT = Path(__file__).resolve().parent / "terrain"
_ROOT = Path(__file__).resolve().parents[1]
_DEM_REL = "shared/external/dem/hydrosheds_dem.npy"
KIND_RGB = {GROUND: (222, 222, 222), CONDITIONAL: (235, 200, 120), HILL: (205, 120, 40), PIT: (40, 70, 170),
            BOX: (200, 30, 30)}
PANEL_PX = 300
MAX_BYTES = 150_000


def family_overrides(family: str) -> dict | None:
    """Config overrides of a terrain family, or None if this checkout's config does not know it."""
    rule = FIELD_RULES.get("terrain")
    if rule is None:
        return {} if family == "blobs" else None
    if family not in rule.choices:
        return None
    out: dict = {"terrain": family}
    if family == "dem" and "dem_path" in FIELD_RULES:
        path = next((d / _DEM_REL for d in (_ROOT.parent, _ROOT.parent.parent) if (d / _DEM_REL).is_file()), None)
        if path is not None:
            out["dem_path"] = str(path)
    return out


def truth_image(kind: np.ndarray) -> np.ndarray:
    rgb = np.zeros((*kind.shape, 3), np.uint8)
    for k, c in KIND_RGB.items():
        rgb[kind == k] = c
    return rgb[::-1]  # row 0 is the south edge (y min): north up


def arena_crop(env: gym.Env, left: np.ndarray) -> np.ndarray:
    u = env.unwrapped
    gt = u.ground_truth()
    (w_m, h_m), (x0, y0) = gt.size_m, gt.origin_m
    corners = np.array([[x0, y0], [x0 + w_m, y0], [x0 + w_m, y0 + h_m], [x0, y0 + h_m]])
    px = u._rig.left.project(np.column_stack([corners, gt.height_at(corners)]))
    target = np.array([[0, PANEL_PX - 1], [PANEL_PX - 1, PANEL_PX - 1], [PANEL_PX - 1, 0], [0, 0]], np.float32)
    warp = cv2.getPerspectiveTransform(px.astype(np.float32), target)
    return cv2.warpPerspective(left, warp, (PANEL_PX, PANEL_PX), flags=cv2.INTER_AREA)


def legend(width: int, title: str) -> np.ndarray:
    strip = np.full((22, width, 3), 255, np.uint8)
    cv2.putText(strip, title, (4, 15), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (0, 0, 0), 1, cv2.LINE_AA)
    x = width // 2 + 6
    for k, c in KIND_RGB.items():
        cv2.rectangle(strip, (x, 5), (x + 11, 16), c, -1)
        cv2.putText(strip, KIND_NAMES[k], (x + 14, 15), cv2.FONT_HERSHEY_SIMPLEX, 0.38, (0, 0, 0), 1, cv2.LINE_AA)
        x += 18 + 8 * len(KIND_NAMES[k])
    return strip


def picture(family: str, texture: str, sun: float | None, seed: int) -> np.ndarray | None:
    over = family_overrides(family)
    if over is None:
        return None
    env = gym.make("StereoPath-v0", ground_texture=texture, sun_elevation_deg=sun, tracking_hz=0.0, **over)
    obs, _ = env.reset(seed=seed)
    left = arena_crop(env, obs["left"])
    truth = cv2.resize(truth_image(env.unwrapped.ground_truth().kind), (PANEL_PX, PANEL_PX),
                       interpolation=cv2.INTER_NEAREST)
    env.close()
    body = np.hstack([left, np.full((PANEL_PX, 4, 3), 255, np.uint8), truth])
    light = "flat light" if sun is None else f"sun {sun:g} deg"
    return np.vstack([legend(body.shape[1], f"{family}, {texture}, {light}, seed {seed}"), body])


def save_png(rgb: np.ndarray, path: Path) -> int:
    buf = io.BytesIO()
    Image.fromarray(rgb).quantize(colors=128, method=Image.Quantize.MEDIANCUT).save(buf, format="PNG", optimize=True)
    data = buf.getvalue()
    if len(data) > MAX_BYTES:
        raise RuntimeError(f"{path.name}: {len(data)} bytes > {MAX_BYTES}")
    path.write_bytes(data)
    return len(data)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--families", default="blobs,natural,dem,mixed")
    ap.add_argument("--textures", default="all", help="comma-separated, or 'all' (flat light)")
    ap.add_argument("--sun-textures", default="earth,mixed", help="textures also drawn under the sun")
    ap.add_argument("--sun-elevation", type=float, default=40.0)
    ap.add_argument("--seed", type=int, default=3)
    args = ap.parse_args()
    textures = list(GROUND_TEXTURES) if args.textures == "all" else [t.strip() for t in args.textures.split(",")]
    sun_textures = [t.strip() for t in args.sun_textures.split(",") if t.strip()]
    jobs = [(t, None) for t in textures] + [(t, args.sun_elevation) for t in sun_textures]
    OUT.mkdir(parents=True, exist_ok=True)
    for family in (f.strip() for f in args.families.split(",") if f.strip()):
        if family_overrides(family) is None:
            print(f"family {family!r}: not in this checkout's config (field 'terrain'), skipped")
            continue
        for texture, sun in jobs:
            img = picture(family, texture, sun, args.seed)
            assert img is not None
            path = OUT / f"{family}_{texture}_{'flat' if sun is None else 'sun'}.png"
            n = save_png(img, path)
            print(f"{path.relative_to(_ROOT)}  {n / 1000:.0f} KB")


if __name__ == "__main__":
    main()
