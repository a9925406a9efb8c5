"""Plug-ins: planners and controllers from outside the package.

A *spec* names a factory (a class, or any callable that builds the object from keyword options) in
one of three ways, tried in this order:

1. a built-in name of the registry (``"astar"``, ``"pure_pursuit"``, ...);
2. an entry point of that name in the group :data:`PLANNER_GROUP` / :data:`CONTROLLER_GROUP`
   (``importlib.metadata``), declared by an installed distribution, e.g. in its pyproject.toml::

       [project.entry-points."stereopath.planners"]
       mine = "my_package.planners:MyPlanner"

3. a ``"module:Attribute"`` string (the attribute may be dotted, ``"mod:Outer.Inner"``), imported
   with :func:`importlib.import_module`.

The command line makes the current directory importable the way ``python -m`` does
(:func:`ensure_cwd_importable`), so ``stereopath bench --planners mymod:MyPlanner`` finds
``./mymod.py``. The benchmark's spawned workers inherit ``sys.path`` from their parent
(multiprocessing's spawn start method passes it on); Ray workers get the same directories through
:func:`stereopath.bench.execute_job`'s ``import_paths``.

Errors are :class:`PluginError` (a ``ValueError``) with one line naming the spec and what is wrong.
"""

from __future__ import annotations

import importlib
import inspect
import os
import sys
from collections.abc import Callable, Mapping
from importlib import metadata
from typing import Any

PLANNER_GROUP = "stereopath.planners"
CONTROLLER_GROUP = "stereopath.controllers"


class PluginError(ValueError):
    """A spec that names no factory, or whose module fails to import (one line, names the spec)."""


class PluginProtocolError(PluginError, TypeError):
    """A factory that built an object without the planner's or controller's protocol (a TypeError, as
    before, and a PluginError, so that the command line reports it as the user's spec, in one line)."""


def ensure_cwd_importable() -> str:
    """Put the current directory (absolute) first on ``sys.path``, as ``python -m`` does; returns it."""
    cwd = os.getcwd()
    if cwd not in sys.path:
        sys.path.insert(0, cwd)
    return cwd


def add_import_paths(paths: tuple[str, ...] | list[str] | None) -> None:
    """Put each directory of ``paths`` on ``sys.path`` (front, in order) unless it is already there."""
    for p in reversed(list(paths or ())):
        if p not in sys.path:
            sys.path.insert(0, p)


def entry_point_names(group: str) -> tuple[str, ...]:
    """Names of the entry points installed in ``group`` (sorted, without duplicates)."""
    try:
        return tuple(sorted({ep.name for ep in metadata.entry_points(group=group)}))
    except Exception:  # a broken distribution's metadata must not break the built-ins
        return ()


def _one_line(exc: BaseException) -> str:
    return " ".join(f"{type(exc).__name__}: {exc}".split())


def load_entry_point(group: str, name: str) -> Any | None:
    """The object of entry point ``name`` in ``group``, or None when there is none of that name."""
    try:
        eps = [ep for ep in metadata.entry_points(group=group) if ep.name == name]
    except Exception:
        return None
    if not eps:
        return None
    try:
        return eps[0].load()
    except Exception as exc:  # ImportError, SyntaxError, AttributeError, ... of the plug-in's own code
        raise PluginError(f"entry point {name!r} ({eps[0].value}) in group {group} failed to load: "
                          f"{_one_line(exc)}") from exc


def import_object(spec: str) -> Any:
    """The object named by ``"module:Attribute"`` (dotted attribute allowed)."""
    module_name, sep, attr = spec.partition(":")
    if not sep or not module_name.strip() or not attr.strip():
        raise PluginError(f"{spec!r} is not of the form module:Attribute")
    try:
        obj: Any = importlib.import_module(module_name.strip())
    except Exception as exc:  # the plug-in's module, or one it imports, is broken or missing
        raise PluginError(f"{spec!r}: module {module_name.strip()!r} failed to import: {_one_line(exc)}") from exc
    for part in attr.strip().split("."):
        if not hasattr(obj, part):
            raise PluginError(f"{spec!r}: {module_name.strip()} has no attribute {attr.strip()!r}")
        obj = getattr(obj, part)
    return obj


def resolve(spec: str, group: str, builtins: Mapping[str, Any], what: str) -> Any:
    """The factory ``spec`` names: a built-in, an entry point of ``group``, or ``module:Attribute``.

    ``what`` ("planner", "controller") is used in messages. Raises :class:`PluginError`.
    """
    if not isinstance(spec, str) or not spec.strip():
        raise PluginError(f"{what} must be a non-empty name or module:Class string, got {spec!r}")
    spec = spec.strip()
    if spec in builtins:
        return builtins[spec]
    obj = load_entry_point(group, spec)
    if obj is None and ":" in spec:
        obj = import_object(spec)
    if obj is None:
        known = list(builtins) + [n for n in entry_point_names(group) if n not in builtins]
        raise PluginError(f"unknown {what} {spec!r}; known: {', '.join(known)} "
                          f"(or an entry point in group {group}, or module:Class)")
    if not callable(obj):
        raise PluginError(f"{what} {spec!r} names a {type(obj).__name__}, not a class or factory")
    return obj


def accepts_keyword(factory: Callable[..., Any], name: str) -> bool:
    """True when ``factory``'s signature has a parameter ``name`` that can be given by keyword.

    A bare ``**kwargs`` does not count: passing ``seed`` to a constructor that merely forwards its
    keywords could reach something that refuses it.
    """
    try:
        sig = inspect.signature(factory)
    except (TypeError, ValueError):
        return False
    p = sig.parameters.get(name)
    return p is not None and p.kind in (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)
