"""The cloud side as an HTTP service (``afsp serve``): decision, planning, refinement and a shared memory.

``create_app(ServiceConfig(...))`` builds the FastAPI application; :class:`ServiceThread` and
:class:`ServiceProcess` run it on 127.0.0.1 for tests and the load test; :mod:`afsp.runtime.cloud` is the
vehicle-side client.
"""

from afsp.service.app import API_PREFIX, create_app, openapi_schema
from afsp.service.config import TOKEN_ENV, ServiceConfig, is_loopback, read_token
from afsp.service.engine import Engine, SharedMemory, scenario_from_request
from afsp.service.models import (
    API_VERSION,
    DecideBody,
    PlanBody,
    PlanReply,
    RefineBody,
    RefineReply,
    SlowBody,
    SlowReply,
)
from afsp.service.server import ServiceProcess, ServiceThread, serve

__all__ = [
    "API_PREFIX", "API_VERSION", "DecideBody", "Engine", "PlanBody", "PlanReply", "RefineBody", "RefineReply",
    "ServiceConfig", "ServiceProcess", "ServiceThread", "SharedMemory", "SlowBody", "SlowReply", "TOKEN_ENV",
    "create_app", "is_loopback", "openapi_schema", "read_token", "scenario_from_request", "serve",
]
