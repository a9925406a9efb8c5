"""Shared test settings: hypothesis runs derandomised, so every run checks the same examples."""

from hypothesis import settings

settings.register_profile("stereopath", derandomize=True, deadline=None)
settings.load_profile("stereopath")
