"""StereoPath: a closed-loop PyBullet testbed for terrain-aware, image-based path planning.

``import stereopath`` registers ``StereoPath-v0`` with Gymnasium (idempotently) without importing
pybullet or OpenCV: the env module is named by string and loaded on the first ``gym.make``.
``gym.make("stereopath:StereoPath-v0")`` imports this package itself.

Registration is lazy when Gymnasium has not been imported yet: importing Gymnasium costs about
0.3 s (numpy and its spaces), which the ``stereopath perceive`` command, a Gymnasium-free job,
should not pay. If Gymnasium is already imported, ``import stereopath`` registers at once;
otherwise it adds a one-shot import hook (:class:`_RegisterWhenGymnasiumLoads`) to
``sys.meta_path`` that registers right after Gymnasium's own module has run -- before any
``gym.make`` can be reached -- and then removes itself. So ``import stereopath; import gymnasium
as gym; gym.make("StereoPath-v0")`` works in either import order.

The subpackages are ``stereopath.envs``, ``stereopath.perception``, ``stereopath.planning``,
``stereopath.control`` and ``stereopath.assets``; ``stereopath.cli`` is the ``stereopath`` command.
"""

from __future__ import annotations

import importlib.abc
import importlib.machinery
import importlib.util
import sys
from importlib.metadata import PackageNotFoundError, version
from types import ModuleType
from typing import Any

try:
    __version__ = version("stereopath")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0+unknown"

ENV_ID = "StereoPath-v0"
ENTRY_POINT = "stereopath.envs.stereo_path_env:StereoPathEnv"
MAX_EPISODE_STEPS = 1200  # 60 s at the default 20 Hz control rate


def register() -> None:
    """Register ``StereoPath-v0`` with Gymnasium; calling it again is harmless."""
    import gymnasium as gym
    from gymnasium.envs.registration import WrapperSpec

    if ENV_ID not in gym.registry:
        # outside the TimeLimit: a step after termination or truncation raises ResetNeeded
        guard = WrapperSpec("EpisodeGuard", "stereopath.envs.stereo_path_env:EpisodeGuard", {})
        gym.register(id=ENV_ID, entry_point=ENTRY_POINT, max_episode_steps=MAX_EPISODE_STEPS,
                     additional_wrappers=(guard,))


class _RegisterWhenGymnasiumLoads(importlib.abc.MetaPathFinder):
    """A one-shot ``sys.meta_path`` hook: when ``gymnasium`` is imported, it is loaded as usual (the
    other finders find it) and :func:`register` runs right after its module has executed."""

    def find_spec(self, fullname: str, path: Any = None, target: ModuleType | None = None
                  ) -> importlib.machinery.ModuleSpec | None:
        if fullname != "gymnasium":
            return None
        _remove_hook(self)
        spec = importlib.util.find_spec(fullname)  # the other finders, this hook removed
        if spec is None or spec.loader is None or not hasattr(spec.loader, "exec_module"):
            return spec
        loader = spec.loader
        run = loader.exec_module

        def exec_and_register(module: ModuleType) -> None:
            run(module)
            register()

        loader.exec_module = exec_and_register  # type: ignore[method-assign]  # this spec's loader only
        return spec


def _remove_hook(hook: object) -> None:
    if hook in sys.meta_path:
        sys.meta_path.remove(hook)


if "gymnasium" in sys.modules:
    register()
elif not any(isinstance(f, _RegisterWhenGymnasiumLoads) for f in sys.meta_path):
    sys.meta_path.insert(0, _RegisterWhenGymnasiumLoads())

__all__ = ["ENTRY_POINT", "ENV_ID", "MAX_EPISODE_STEPS", "__version__", "register"]
