"""The cloud side as an HTTP service (``afsp serve``): decision, planning, refinement and a shared memory.

``create_app(ServiceConfig(...))`` builds the FastAPI application; :class:`ServiceThread` and
:class:`ServiceProcess` run it on 127.0.0.1 for tests and the load test; :mod:`afsp.runtime.cloud` is the
vehicle-side client.

The names below are imported on first use: ``afsp.service.config`` (the CLI's defaults) must be importable
without FastAPI and uvicorn, which only the ``serve`` extra installs.
"""

from __future__ import annotations

import importlib
from typing import Any

_WHERE = {
    "API_PREFIX": "app", "create_app": "app", "openapi_schema": "app",
    "TOKEN_ENV": "config", "ServiceConfig": "config", "is_loopback": "config", "read_token": "config",
    "Engine": "engine", "SharedMemory": "engine", "scenario_from_request": "engine",
    "API_VERSION": "models", "DecideBody": "models", "PlanBody": "models", "PlanReply": "models",
    "RefineBody": "models", "RefineReply": "models", "SlowBody": "models", "SlowReply": "models",
    "ServiceProcess": "server", "ServiceThread": "server", "serve": "server",
}

__all__ = sorted(_WHERE)


def __getattr__(name: str) -> Any:
    if name not in _WHERE:
        raise AttributeError(f"module 'afsp.service' has no attribute {name!r}")
    return getattr(importlib.import_module(f"afsp.service.{_WHERE[name]}"), name)
