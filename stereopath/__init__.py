"""StereoPath: a closed-loop PyBullet testbed for terrain-aware, image-based path planning.

``import stereopath`` registers ``StereoPath-v0`` with Gymnasium (idempotently) without importing
pybullet or OpenCV: the env module is named by string and loaded on the first ``gym.make``.
``gym.make("stereopath:StereoPath-v0")`` imports this package itself.

The subpackages are ``stereopath.envs``, ``stereopath.perception``, ``stereopath.planning``,
``stereopath.control`` and ``stereopath.assets``; ``stereopath.cli`` is the ``stereopath`` command.
"""

from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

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


register()

__all__ = ["ENTRY_POINT", "ENV_ID", "MAX_EPISODE_STEPS", "__version__", "register"]
