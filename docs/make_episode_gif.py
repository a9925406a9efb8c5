"""Make docs/episode.gif: one default episode (seed 0, image_based planner) seen from above.

The frames are the env's ``render()`` top view with the UGV's trail (``render_width_px`` x
``render_height_px``), one every 4 control steps (0.2 s of simulated time), played at twice real time;
Pillow quantises them to one shared palette so the GIF stays a few hundred kB.

    python docs/make_episode_gif.py [--seed 0] [--size 320] [--out docs/episode.gif]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
from PIL import Image

from stereopath.episode import run_episode

FRAME_STEPS = 4  # run_episode keeps a frame every 4 control steps (0.2 s at 20 Hz)


def make_gif(seed: int, size_px: int, out: Path, speedup: float = 2.0, colours: int = 96) -> dict:
    """Run the episode, write the GIF; returns the episode's metrics plus the GIF's frame count and size."""
    metrics, rec = run_episode(seed, video=True, env_kwargs={"render_width_px": size_px, "render_height_px": size_px})
    frames = [Image.fromarray(np.asarray(f)) for f in rec.frames]
    if not frames:
        raise RuntimeError(f"the episode produced no frames (reason: {metrics.get('reason')})")
    palette = frames[len(frames) // 2].quantize(colors=colours, method=Image.Quantize.MEDIANCUT)
    quantised = [f.quantize(palette=palette, dither=Image.Dither.NONE) for f in frames]
    frame_ms = int(round(1000 * FRAME_STEPS / 20 / speedup))
    durations = [frame_ms] * (len(quantised) - 1) + [1500]  # hold the last frame
    out.parent.mkdir(parents=True, exist_ok=True)
    quantised[0].save(out, save_all=True, append_images=quantised[1:], duration=durations, loop=0, optimize=True)
    return {**metrics, "gif_frames": len(quantised), "gif_bytes": out.stat().st_size}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--size", type=int, default=320, help="side of the top view [px]")
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "episode.gif")
    args = ap.parse_args()
    m = make_gif(args.seed, args.size, args.out)
    print(f"{args.out}: {m['gif_frames']} frames, {m['gif_bytes'] / 1024:.0f} kB; episode success={m['success']}, "
          f"time {m['time_s']:.1f} s, reason {m['reason']}")


if __name__ == "__main__":
    main()
