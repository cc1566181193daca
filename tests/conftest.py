"""Shared test configuration: headless rendering, a quiet hypothesis profile for CI, and user modules."""

import os
import sys
from dataclasses import dataclass
from pathlib import Path

os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")
os.environ.setdefault("MPLBACKEND", "Agg")

import pytest  # noqa: E402
from hypothesis import settings  # noqa: E402

settings.register_profile("ci", deadline=None, max_examples=150, derandomize=True)
settings.load_profile("ci")

CHECKOUT = Path(__file__).resolve().parents[1]
CACHES = {".pytest_cache", ".hypothesis", ".ruff_cache", "__pycache__"}


@pytest.fixture(scope="session", autouse=True)
def checkout_stays_clean():
    """Tests write only to temporary folders. Anything new at the top of the checkout after the session is a
    test writing into the user's working tree (a refused `vlm train` once left an empty runs/vlm/ there)."""
    before = {p.name for p in CHECKOUT.iterdir()}
    yield
    left = {p.name for p in CHECKOUT.iterdir()} - before - CACHES
    assert not left, f"the tests left {sorted(left)} in the checkout {CHECKOUT}"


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
