"""Shared test configuration: headless rendering, a quiet hypothesis profile for CI, and user modules."""

import os
import sys
from dataclasses import dataclass

os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")
os.environ.setdefault("MPLBACKEND", "Agg")

import pytest  # noqa: E402
from hypothesis import settings  # noqa: E402

settings.register_profile("ci", deadline=None, max_examples=150, derandomize=True)
settings.load_profile("ci")


@dataclass(frozen=True)
class UserModule:
    """A module of the user's own written for a test, importable here and in the CLI's subprocesses."""

    folder: object
    env: dict


@pytest.fixture
def user_module(tmp_path, monkeypatch):
    """``user_module(name, source)`` writes ``name.py`` and puts it on ``sys.path`` and ``PYTHONPATH``."""
    written = []

    def write(name: str, source: str) -> UserModule:
        (tmp_path / f"{name}.py").write_text(source)
        monkeypatch.syspath_prepend(str(tmp_path))
        written.append(name)
        path = os.pathsep.join(p for p in (str(tmp_path), os.environ.get("PYTHONPATH", "")) if p)
        return UserModule(tmp_path, {**os.environ, "PYTHONPATH": path})

    yield write
    for name in written:
        sys.modules.pop(name, None)
