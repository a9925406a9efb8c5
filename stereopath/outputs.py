"""How the command line writes its result files: never lost, never misplaced.

Every writer here writes to a temporary name in the target's own folder, flushes it to disk and
renames it over the target (``os.replace``), so a reader sees the old file or the new one, never half
of one, and a failed write leaves no partial file. A failed write (``OSError`` such as a full disk,
``cv2.imwrite`` returning False, a matplotlib ``savefig`` error) raises :class:`OutputError`, one line
naming the file; the CLI prints it and exits with status 1. Output locations are checked by
:func:`check_out_dir` before any work: an empty path, a name longer than the file system allows
(:data:`NAME_MAX_BYTES` per component, :data:`PATH_MAX_BYTES` in all), an ``--out`` that is itself a
symbolic link, and a symbolic link inside it that points outside it are refused (the rename replaces a
link inside the folder, it never writes through one). ``root`` (the ``--out`` folder) makes each writer
check again at write time that the file lands inside it.

Third-party libraries (OpenCV, libpng, libtiff) print their own diagnostics straight to file
descriptor 2; :func:`captured_stderr` redirects that descriptor into a temporary file around a read
or a write, so a failure's message can carry those lines folded into one, and a success prints none.
The redirect is process-wide while the block runs (other threads' stderr lands there too).
"""

from __future__ import annotations

import contextlib
import os
import secrets
import sys
import tempfile
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

#: the longest name of one path component [bytes] (Linux NAME_MAX, most file systems)
NAME_MAX_BYTES = 255
#: the longest path [bytes] (Linux PATH_MAX, the terminating NUL included)
PATH_MAX_BYTES = 4096


class OutputError(Exception):
    """A result file could not be written (one line naming the file); the CLI exits with status 1.

    Not an ``OSError``, so that no ``except OSError`` meant for a read swallows it."""


class CapturedStderr:
    """What a :func:`captured_stderr` block's C libraries wrote to fd 2 (``text``, after the block)."""

    def __init__(self) -> None:
        self.text = ""

    def folded(self) -> str:
        """The captured lines folded into one (``""`` when there were none), for an error message."""
        return " | ".join(line.strip() for line in self.text.splitlines() if line.strip())


@contextlib.contextmanager
def captured_stderr() -> Iterator[CapturedStderr]:
    """Redirect file descriptor 2 into a temporary file for the block; the text is in ``.text`` after it.

    Where fd 2 cannot be duplicated (no such descriptor), the block runs unredirected."""
    out = CapturedStderr()
    try:
        sys.stderr.flush()
    except (AttributeError, ValueError, OSError):
        pass
    try:
        saved = os.dup(2)
    except OSError:
        yield out
        return
    with tempfile.TemporaryFile() as sink:
        try:
            os.dup2(sink.fileno(), 2)
            yield out
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            sink.seek(0)
            out.text = sink.read().decode(errors="replace")


def with_captured(message: str, captured: CapturedStderr) -> str:
    """``message`` with the captured third-party lines appended (as ``(library said: ...)``)."""
    text = captured.folded()
    return f"{message} (library said: {text})" if text else message


def name_problem(path: str | os.PathLike[str]) -> str | None:
    """Why ``path`` is not a name the file system takes (a component or the whole too long), else None."""
    raw = os.fsencode(path)
    if len(raw) >= PATH_MAX_BYTES:
        return f"the path is {len(raw)} bytes long; at most {PATH_MAX_BYTES - 1} bytes allowed"
    for part in raw.split(b"/"):
        if len(part) > NAME_MAX_BYTES:
            shown = part[:40].decode(errors="replace") + "..."
            return f"the name {shown!r} is {len(part)} bytes long; at most {NAME_MAX_BYTES} bytes per name allowed"
    return None


def _inside(path: str, root: str) -> bool:
    return path == root or path.startswith(root.rstrip(os.sep) + os.sep)


def outside_links(root: Path, names: Iterable[str]) -> list[tuple[Path, str]]:
    """The symbolic links among ``root / name`` for ``names`` (a folder among them: everything under it, the
    links not followed) whose targets resolve outside ``root``: (link, target) pairs. Only the names a
    command writes are looked at, so a link elsewhere in the folder (a venv's ``bin/python``) is no concern."""
    real_root = os.path.realpath(root)
    found: list[tuple[Path, str]] = []

    def check(path: str) -> bool:
        """Record ``path`` if it is a link leading outside; True when it is a real folder to descend into."""
        if os.path.islink(path):
            target = os.path.realpath(path)
            if not _inside(target, real_root):
                found.append((Path(path), target))
            return False
        return os.path.isdir(path)

    stack = [str(root / n) for n in names if check(str(root / n))]
    while stack:
        folder = stack.pop()
        try:
            entries = list(os.scandir(folder))
        except OSError:
            continue
        stack += [e.path for e in entries if check(e.path)]
    return found


def out_path_problem(text: str | os.PathLike[str]) -> str | None:
    """Why ``text`` cannot name an output folder (empty, or a name too long), else None. Touches nothing."""
    raw = os.fspath(text)
    if not str(raw).strip():
        return "an empty path; give a directory (e.g. --out results; '.' for this one)"
    return name_problem(os.path.abspath(raw))


def check_out_dir(text: str | os.PathLike[str], option: str = "--out") -> Path:
    """``text`` as an output folder path, or ValueError (one line naming ``option``): empty, too long a
    name (:func:`out_path_problem`), or a symbolic link itself. Touches nothing."""
    raw = os.fspath(text)
    problem = out_path_problem(raw)
    if problem:
        shown = f" {raw[:60]}..." if len(raw) > 60 else (f" {raw}" if raw.strip() else "")
        raise ValueError(f"{option}{shown}: {problem}")
    p = Path(raw)
    if p.is_symlink():
        raise ValueError(f"{option} {p}: is a symbolic link (to {os.path.realpath(p)}); give the directory "
                         "itself, the command does not write through links")
    return p


def check_target(path: Path, root: Path | None) -> None:
    """OutputError unless ``path`` may be written: its name fits, and it lands inside ``root`` (default:
    its own folder): its folder resolves inside ``root`` and it is not a link to outside."""
    problem = name_problem(os.path.abspath(path))
    if problem:
        raise OutputError(f"cannot write {path}: {problem}")
    if root is None:
        root = path.parent
    real_root = os.path.realpath(root)
    if not _inside(os.path.realpath(path.parent), real_root):
        raise OutputError(f"cannot write {path}: its folder leads outside {root} (a symbolic link); "
                          "the command writes only inside --out")
    if path.is_symlink() and not _inside(os.path.realpath(path), real_root):
        raise OutputError(f"cannot write {path}: it is a symbolic link to {os.path.realpath(path)}, outside "
                          f"{root}; remove the link")


def _temporary_name(path: Path) -> Path:
    """A fresh name in ``path``'s folder that keeps its suffix (cv2, matplotlib and numpy choose the format
    by it) and fits in one component."""
    stem = path.stem[:120]
    return path.with_name(f".{stem}.{secrets.token_hex(4)}.tmp{path.suffix}")


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_atomic(path: Path | str, write: Callable[[Path], Any], root: Path | None = None) -> Path:
    """Write ``path`` by ``write(tmp)`` to a temporary name beside it, then rename it over ``path``.

    ``write`` returning False (``cv2.imwrite``'s way to fail) or raising counts as a failure: the
    temporary file is removed and :class:`OutputError` names ``path``, with what the library printed
    to stderr (captured) and the reason. Returns ``path``."""
    path = Path(path)
    check_target(path, root)
    tmp = _temporary_name(path)
    with captured_stderr() as said:
        try:
            ok = write(tmp)
            if ok is False:
                raise OutputError(f"cannot write {path}: the writer reported failure")
            if not tmp.is_file():
                raise OutputError(f"cannot write {path}: the writer produced no file")
            _fsync(tmp)
            os.replace(tmp, path)
        except OutputError as err:
            _remove(tmp)
            failure: str = str(err)
        except Exception as err:  # OSError (full disk, permissions), cv2.error, matplotlib's errors, ...
            _remove(tmp)
            reason = err.strerror if isinstance(err, OSError) and err.strerror else f"{type(err).__name__}: {err}"
            failure = f"cannot write {path}: {reason}"
        else:
            failure = ""
    if failure:
        raise OutputError(" ".join(with_captured(failure, said).split()))
    return path


def _remove(p: Path) -> None:
    with contextlib.suppress(OSError):
        p.unlink()


def write_text(path: Path | str, text: str, root: Path | None = None) -> Path:
    """``text`` (UTF-8) to ``path``, atomically (see :func:`write_atomic`)."""
    return write_atomic(path, lambda tmp: tmp.write_text(text, encoding="utf-8"), root)


def write_image(path: Path | str, image: Any, root: Path | None = None) -> Path:
    """A BGR (or grey) image to ``path`` with ``cv2.imwrite`` (format by the suffix), atomically."""
    import cv2

    return write_atomic(path, lambda tmp: bool(cv2.imwrite(str(tmp), image)), root)


def save_figure(fig: Any, path: Path | str, root: Path | None = None, **savefig_kwargs: Any) -> Path:
    """A matplotlib figure to ``path`` (``fig.savefig``; format by the suffix), atomically."""
    suffix = Path(path).suffix.lstrip(".") or None
    return write_atomic(path, lambda tmp: fig.savefig(tmp, format=suffix, **savefig_kwargs), root)


def save_npy(path: Path | str, array: Any, root: Path | None = None) -> Path:
    """``np.save`` to ``path`` (which ends in .npy), atomically."""
    import numpy as np

    return write_atomic(path, lambda tmp: np.save(tmp, array), root)


def save_npz(path: Path | str, root: Path | None = None, **arrays: Any) -> Path:
    """``np.savez_compressed`` to ``path`` (which ends in .npz), atomically."""
    import numpy as np

    return write_atomic(path, lambda tmp: np.savez_compressed(tmp, **arrays), root)


def existing(out: Path, names: Iterable[str]) -> list[str]:
    """The names of ``names`` that exist in ``out`` (as files or links)."""
    return [n for n in names if os.path.lexists(out / n)]


def describe_replaced(names: Sequence[str]) -> str:
    """``"a, b and c"``."""
    names = list(names)
    return names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]
