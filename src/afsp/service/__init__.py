"""The cloud side as an HTTP service (``afsp serve``): decision, planning, refinement and a shared memory, and
its vehicle side: the HTTP client (:mod:`afsp.service.client`) and the remote stack (:mod:`afsp.service.remote`)
that runs a stack's slow work on the service.

``create_app(ServiceConfig(...))`` builds the FastAPI application; :class:`ServiceThread` and
:class:`ServiceProcess` run it on 127.0.0.1 for tests and the load test. Names are imported on first use, so
the vehicle side works on the core install, without the ``[serve]`` extra (FastAPI, uvicorn).
"""

from importlib import import_module

_HOMES = {
    "API_PREFIX": "app", "create_app": "app", "openapi_schema": "app",
    "TOKEN_ENV": "config", "ServiceConfig": "config", "is_loopback": "config", "read_token": "config",
    "Engine": "engine", "SharedMemory": "engine", "scenario_from_request": "engine",
    "API_VERSION": "models", "DecideBody": "models", "PlanBody": "models", "PlanReply": "models",
    "RefineBody": "models", "RefineReply": "models", "SlowBody": "models", "SlowReply": "models",
    "ServiceProcess": "server", "ServiceThread": "server", "serve": "server",
    "CloudClient": "client", "RemoteStack": "remote",
}

__all__ = sorted(_HOMES)


def __getattr__(name: str):
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f"module 'afsp.service' has no attribute {name!r}")
    return getattr(import_module(f"afsp.service.{home}"), name)
