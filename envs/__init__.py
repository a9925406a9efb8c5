"""StereoPath environments. ``import envs`` registers ``StereoPath-v0`` with Gymnasium (idempotently)."""

from __future__ import annotations

import gymnasium as gym

from envs.config import DIFFICULTIES, StereoPathConfig, preset
from envs.stereo_path_env import UGV_FOOTPRINT_RADIUS_M, StereoPathEnv

ENV_ID = "StereoPath-v0"
MAX_EPISODE_STEPS = 1200  # 60 s at the default 20 Hz control rate


def register() -> None:
    """Register ``StereoPath-v0``; calling it again is harmless."""
    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point="envs.stereo_path_env:StereoPathEnv",
                     max_episode_steps=MAX_EPISODE_STEPS)


register()

__all__ = ["DIFFICULTIES", "ENV_ID", "MAX_EPISODE_STEPS", "StereoPathConfig", "StereoPathEnv",
           "UGV_FOOTPRINT_RADIUS_M", "preset", "register"]
