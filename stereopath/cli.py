"""The ``stereopath`` console script: one entry point, one subcommand per job."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="stereopath",
        description="StereoPath: a closed-loop PyBullet testbed for image-based, terrain-aware path planning "
        "(a UAV's stereo survey guides a UGV around hills, pits and boxes).",
    )
    from stereopath import __version__

    parser.add_argument("--version", action="version", version=f"stereopath {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    from stereopath import bench_cmd, episode_cmd, perceive_cmd

    episode_cmd.add_parser(sub)
    bench_cmd.add_parser(sub)
    perceive_cmd.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
