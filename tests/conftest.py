"""Shared test configuration: headless rendering and a quiet hypothesis profile for CI."""

import os

os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")
os.environ.setdefault("MPLBACKEND", "Agg")

from hypothesis import settings  # noqa: E402

settings.register_profile("ci", deadline=None, max_examples=150, derandomize=True)
settings.load_profile("ci")
