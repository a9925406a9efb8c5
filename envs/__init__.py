"""StereoPath environments (``stereopath.envs``). Importing ``stereopath`` registers ``StereoPath-v0``."""

from __future__ import annotations

from stereopath import ENV_ID, MAX_EPISODE_STEPS, register
from stereopath.envs.config import DIFFICULTIES, StereoPathConfig, preset
from stereopath.envs.stereo_path_env import UGV_FOOTPRINT_RADIUS_M, StereoPathEnv

__all__ = ["DIFFICULTIES", "ENV_ID", "MAX_EPISODE_STEPS", "StereoPathConfig", "StereoPathEnv",
           "UGV_FOOTPRINT_RADIUS_M", "preset", "register"]
