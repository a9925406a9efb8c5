"""The ``stereopath`` console script: one entry point, one subcommand per job.

User errors (a bad option, a config override the env rejects, an output path that cannot take the
results) end the command with exit status 2 and one line on stderr,
``stereopath COMMAND: error: ...``, naming the option, field or file and what is allowed; no
traceback. Subcommands raise :class:`UsageError` for them (argparse's own errors are shortened to
the same one line); anything else is a bug and keeps its traceback. Outputs are checked (and the
directory created) before any work, so a long run never ends in "cannot write".
"""

from __future__ import annotations

import argparse
import functools
import os
import sys
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path


class UsageError(Exception):
    """A user error: :func:`main` prints it as one line and returns exit status 2."""


def _print_usage_error(command: str, err: UsageError) -> int:
    text = " ".join(str(err).split())
    sys.stderr.write(f"stereopath {command}: error: {text}\n")
    return 2


def user_errors_exit_2(command: str) -> Callable[[Callable[[argparse.Namespace], int]],
                                                  Callable[[argparse.Namespace], int]]:
    """Decorate a subcommand's ``run(args)``: a :class:`UsageError` becomes the one line and status 2
    (also when ``run`` is called directly, not through :func:`main`)."""

    def wrap(run: Callable[[argparse.Namespace], int]) -> Callable[[argparse.Namespace], int]:
        @functools.wraps(run)
        def checked(args: argparse.Namespace) -> int:
            try:
                return run(args)
            except UsageError as err:
                return _print_usage_error(command, err)

        return checked

    return wrap


class OneLineParser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line (no usage block): ``PROG: error: MESSAGE``."""

    def error(self, message: str) -> None:  # type: ignore[override]
        text = " ".join(str(message).split())
        self.exit(2, f"{self.prog}: error: {text} (see {self.prog} --help)\n")


def non_negative_int(text: str) -> int:
    """argparse type: an integer >= 0."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer; allowed: integers >= 0") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"{value} is negative; allowed: integers >= 0")
    return value


def prepare_out_dir(path: Path | str, option: str = "--out", files: Sequence[str] = ()) -> Path:
    """Create the output directory if missing and check that it takes files; UsageError if not.

    Called before any work. ``files``: the names the command will write there; each one that
    exists already must be a writable regular file (it is overwritten).
    """
    p = Path(path)
    allowed = "give a writable directory (created if missing)"
    if p.exists() and not p.is_dir():
        raise UsageError(f"{option} {p}: exists and is not a directory; {allowed}")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise UsageError(f"{option} {p}: cannot create the directory ({err.strerror or err}); {allowed}") from None
    for name in files:
        f = p / name
        if f.is_dir() or (f.exists() and not os.access(f, os.W_OK)):
            raise UsageError(f"{option} {p}: {name} there is {'a directory' if f.is_dir() else 'not writable'}; "
                             f"the command writes it as a file")
    try:
        with tempfile.NamedTemporaryFile(dir=p, prefix=".stereopath_write_check_"):
            pass
    except OSError as err:
        raise UsageError(f"{option} {p}: cannot write there ({err.strerror or err}); {allowed}") from None
    return p


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The command's parser; ``only="perceive"``: with that subcommand alone (what :func:`main` builds
    for ``stereopath perceive ...``: the other subcommands' parsers import the env, pybullet and
    gymnasium for their choices, about 0.3 s that perceive does not need)."""
    parser = OneLineParser(
        prog="stereopath",
        description="StereoPath: a closed-loop PyBullet testbed for image-based, terrain-aware path planning "
        "(a UAV's stereo survey guides a UGV around hills, pits and boxes).",
    )
    from stereopath import __version__

    parser.add_argument("--version", action="version", version=f"stereopath {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=OneLineParser)
    from stereopath import perceive_cmd

    if only is None:
        from stereopath import bench_cmd, episode_cmd

        episode_cmd.add_parser(sub)
        bench_cmd.add_parser(sub)
    elif only != "perceive":
        raise ValueError(f"only={only!r}: allowed None or 'perceive'")
    perceive_cmd.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    words = list(sys.argv[1:] if argv is None else argv)
    if words == ["--version"]:  # without the parsers (they import the env, pybullet and numba: 1-2 s)
        from stereopath import __version__

        sys.stdout.write(f"stereopath {__version__}\n")
        return 0
    only = "perceive" if words[:1] == ["perceive"] else None
    if only is None:  # perceive never imports pybullet (0.1-0.2 s of start-up saved)
        from stereopath.bench import import_quietly

        import_quietly("pybullet")  # its build-time banner would be a second line on stderr
    parser = build_parser(only)
    args = parser.parse_args(words)
    if args.command is None:
        parser.print_help()
        return 0
    try:
        return int(args.func(args))
    except UsageError as err:  # a subcommand without the decorator
        return _print_usage_error(args.command, err)


if __name__ == "__main__":  # python -m stereopath.cli: run the imported module's main, so that the
    from stereopath.cli import main as _main  # UsageError the subcommands raise is the one it catches

    sys.exit(_main())
