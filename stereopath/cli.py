"""The ``stereopath`` console script: one entry point, one subcommand per job.

User errors (a bad option, a config override the env rejects, an output path that cannot take the
results) end the command with exit status 2 and one line on stderr,
``stereopath COMMAND: error: ...``, naming the option, field or file and what is allowed; no
traceback. Subcommands raise :class:`UsageError` for them (argparse's own errors are shortened to
the same one line); anything else is a bug and keeps its traceback. Outputs are checked (and the
directory created) before any work, so a long run rarely ends in "cannot write"; a write that fails
anyway (a full disk) is one line naming the file and exit status 1
(:class:`stereopath.outputs.OutputError`). A closed stdout (``stereopath ... | head -1``) ends the
command quietly with status 141 (128 + SIGPIPE, as a tool killed by SIGPIPE), after its files are written.
"""

from __future__ import annotations

import argparse
import functools
import os
import sys
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any


class UsageError(Exception):
    """A user error: :func:`main` prints it as one line and returns exit status 2."""


def _print_usage_error(command: str, err: Exception) -> int:
    """The one line; status 2 for a :class:`UsageError`, 1 for a failed write (``OutputError``)."""
    from stereopath.outputs import OutputError

    text = " ".join(str(err).split())
    sys.stderr.write(f"stereopath {command}: error: {text}\n")
    return 1 if isinstance(err, OutputError) else 2


def user_errors_exit_2(command: str) -> Callable[[Callable[[argparse.Namespace], int]],
                                                  Callable[[argparse.Namespace], int]]:
    """Decorate a subcommand's ``run(args)``: a :class:`UsageError` becomes the one line and status 2
    (also when ``run`` is called directly, not through :func:`main`)."""

    def wrap(run: Callable[[argparse.Namespace], int]) -> Callable[[argparse.Namespace], int]:
        @functools.wraps(run)
        def checked(args: argparse.Namespace) -> int:
            from stereopath.outputs import OutputError

            try:
                return run(args)
            except (UsageError, OutputError) as err:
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


def out_dir_arg(text: str) -> Path:
    """argparse type of ``--out``: a path; empty, or a name longer than the file system takes, is refused."""
    from stereopath.outputs import out_path_problem

    problem = out_path_problem(text)
    if problem:
        raise argparse.ArgumentTypeError(problem)
    return Path(text)


def prepare_out_dir(path: Path | str, option: str = "--out", files: Sequence[str] = (),
                    force: bool | None = None, owned: Sequence[str] = ()) -> Path:
    """Create the output directory if missing and check that it takes files; UsageError if not.

    Called before any work. ``files``: the names the command will write there; each one that
    exists already must be a writable regular file. ``force``: False refuses to replace any of them
    (an earlier run's results: give --force), True replaces them, None (``bench``, which resumes into
    its folder) replaces them and the command says which. ``owned``: more names the command writes
    under (folders: all of them). Refused too (:mod:`stereopath.outputs`): an empty path, a name too long
    for the file system, a directory that is itself a symbolic link, and a symbolic link among ``files``
    and ``owned`` (or under an owned folder) that points outside it.
    """
    from stereopath.outputs import check_out_dir, existing, outside_links

    try:
        p = check_out_dir(path, option)
    except ValueError as err:
        raise UsageError(str(err)) from None
    allowed = "give a writable directory (created if missing)"
    if p.exists() and not p.is_dir():
        raise UsageError(f"{option} {p}: exists and is not a directory; {allowed}")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise UsageError(f"{option} {p}: cannot create the directory ({err.strerror or err}); {allowed}") from None
    links = outside_links(p, [*files, *owned])
    if links:
        link, target = links[0]
        more = f" (and {len(links) - 1} more)" if len(links) > 1 else ""
        raise UsageError(f"{option} {p}: {link} is a symbolic link to {target}, outside the folder{more}; the "
                         "command does not write through links: remove it or use another --out")
    for name in files:
        f = p / name
        if f.is_dir() or (f.exists() and not os.access(f, os.W_OK)):
            raise UsageError(f"{option} {p}: {name} there is {'a directory' if f.is_dir() else 'not writable'}; "
                             f"the command writes it as a file")
    if force is False:
        there = existing(p, files)
        if there:
            raise UsageError(f"{option} {p}: holds an earlier run's {', '.join(there)}; give --force to replace "
                             "them, or another --out")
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
    from stereopath.outputs import OutputError

    stderr, sys.stderr = sys.stderr, _ClosedPipeTolerant(sys.stderr)  # type: ignore[assignment]
    try:
        parser = build_parser(only)
        args = parser.parse_args(words)
        if args.command is None:
            parser.print_help()
            return 0
        try:
            return int(args.func(args))
        except (UsageError, OutputError) as err:  # a subcommand without the decorator
            return _print_usage_error(args.command, err)
    except BrokenPipeError:  # stdout closed by the reader (| head): the files are written; end quietly
        _silence_stdout()
        return 141
    finally:
        sys.stderr = stderr


class _ClosedPipeTolerant:
    """stderr for the command's run: a write to a reader that has gone (``2>&1 | head``) is dropped, so
    the progress lines never stop the work before its files are written."""

    def __init__(self, stream: Any) -> None:
        self._stream = stream

    def write(self, text: str) -> int:
        try:
            return self._stream.write(text)
        except BrokenPipeError:
            return len(text)

    def flush(self) -> None:
        try:
            self._stream.flush()
        except BrokenPipeError:
            pass

    def __getattr__(self, name: str) -> Any:
        return getattr(self._stream, name)


def _silence_stdout() -> None:
    """Point fd 1 at /dev/null, so that the interpreter's final flush of stdout raises nothing."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 1)
        os.close(devnull)
    except OSError:
        pass


if __name__ == "__main__":  # python -m stereopath.cli: run the imported module's main, so that the
    from stereopath.cli import main as _main  # UsageError the subcommands raise is the one it catches

    sys.exit(_main())
