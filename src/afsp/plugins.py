"""Objects of the user's own, named ``module:Name``: the one loader behind ``--sim`` and ``--detector``.

``module`` is imported by name (so it must be importable: installed, or on ``PYTHONPATH``; worker processes
import it again), ``Name`` is a class or a zero-argument factory in it, and what it returns must have the
members the option needs. Every way this can go wrong is one ``ValueError`` line naming the option.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any


def load_plugin(spec: str, option: str, kind: str, accepts: Callable[[Any], bool], needs: str) -> Any:
    """``Name()`` from ``module`` for ``spec`` = ``module:Name``, checked by ``accepts`` to be a ``kind``
    (``needs`` says what the check requires)."""
    module_name, _, attribute = spec.strip().partition(":")
    if not module_name or not attribute:
        raise ValueError(f"{option} {spec!r}: expected module:ClassName, e.g. my_module:MyClass")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise ValueError(f"{option} {spec}: cannot import {module_name} ({exc}); is it on PYTHONPATH?") from None
    factory = getattr(module, attribute, None)
    if not callable(factory):
        raise ValueError(f"{option} {spec}: {module_name} has no class or factory named {attribute}")
    try:
        made = factory()
    except Exception as exc:  # noqa: BLE001 - the user's constructor; its failure becomes one line
        raise ValueError(f"{option} {spec}: {attribute}() failed: {type(exc).__name__}: {exc}") from None
    if not accepts(made):
        raise ValueError(f"{option} {spec}: {attribute}() is not {kind}; it needs {needs}")
    return made
