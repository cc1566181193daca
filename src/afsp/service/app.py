"""The FastAPI application of the cloud service: versioned endpoints under ``/v1``.

| method | path | body → answer |
| --- | --- | --- |
| GET | /v1/health | → :class:`HealthReply` (no token needed) |
| GET | /v1/metrics | → request counts, latencies, rejections, decisions, LLM fallbacks, refinements |
| POST | /v1/decide | :class:`DecideBody` (a DecisionRequest; topology as JSON or text) → DecisionResult |
| POST | /v1/plan | :class:`PlanBody` → :class:`PlanReply` (reference, θ, cells, categories …) |
| POST | /v1/refine | :class:`RefineBody` → :class:`RefineReply` (trials with feedback, final θ, plan) |
| POST | /v1/slow | :class:`SlowBody` → :class:`SlowReply` (decide + refine + plan in one round trip) |
| GET | /v1/memory | → :class:`MemoryRowsReply` (``?guidance=right,keep&accepted=true&limit=100``) |
| POST | /v1/memory/nearest | :class:`NearestBody` → :class:`NearestReply` (the warm start a scene would get) |
| GET | /v1/memory/export | → JSON lines, one memory row each |
| GET | /v1/openapi.json | → the OpenAPI schema (kept in the repository as ``service/openapi.json``) |

The gate in front of every request (:class:`Gate`, in this order): the bearer token when one is configured
(401); the per-client bound (429 at once: at most ``max_per_client`` requests of one address open, sending their
body or in flight); the body size limit (413, also for bodies without a Content-Length) and the body timeout
(408: the whole body within ``body_timeout_s`` of the headers); only then, with the body in hand, the
concurrency bound (503 at once with ``Retry-After``, never an unbounded queue). The work itself runs in the
compute pool (:mod:`afsp.service.pool`), off the event loop, within a per-request budget (503 ``over_budget``).
Errors are ``{"error": {"code", "message"}}`` with a one-line message that names the field; no stack trace
ever leaves the process (it is logged, with the request id).
"""

from __future__ import annotations

import asyncio
import hmac
import json
import logging
import re
import time
import uuid
from collections.abc import Awaitable, Callable
from contextlib import asynccontextmanager
from typing import Any

from fastapi import Depends, FastAPI, Query, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse, PlainTextResponse
from fastapi.security import HTTPBearer
from starlette.exceptions import HTTPException as StarletteHTTPException

import afsp
from afsp.decision import DecisionResult
from afsp.planning.refinement import MemoryStoreError
from afsp.scenario import Directive
from afsp.service.config import ServiceConfig
from afsp.service.engine import Engine, SharedMemory
from afsp.service.metrics import HttpMetrics
from afsp.service.models import (
    DecideBody,
    ErrorReply,
    HealthReply,
    MemoryRowsReply,
    NearestBody,
    NearestReply,
    PlanBody,
    PlanReply,
    RefineBody,
    RefineReply,
    SlowBody,
    SlowReply,
)
from afsp.service.pool import ComputePool, OverBudget

log = logging.getLogger(__name__)

API_PREFIX = "/v1"
OPEN_PATHS = frozenset({f"{API_PREFIX}/health"})
"""Paths answered without a token (nothing secret, and load balancers probe them)."""
REQUEST_ID = re.compile(r"^[A-Za-z0-9_.:\-]{1,64}$")

Scope = dict[str, Any]
Receive = Callable[[], Awaitable[dict]]
Send = Callable[[dict], Awaitable[None]]


CLOSE = {"connection": "close"}
"""Headers of a rejection sent before the body was read: the rest of the body must not be taken for the next
request on the connection."""


class GateRejection(Exception):
    def __init__(self, status: int, code: str, message: str, headers: dict[str, str] | None = None) -> None:
        super().__init__(message)
        self.status, self.code, self.message, self.headers = status, code, message, headers or {}


def _too_large(limit: int) -> GateRejection:
    return GateRejection(413, "too_large", f"too_large: request body over the limit of {limit} bytes", CLOSE)


def error_json(code: str, message: str) -> dict:
    return {"error": {"code": code, "message": message}}


class Gate:
    """ASGI middleware: auth, per-client bound, body limit and timeout, concurrency bound, request id, HTTP
    metrics (module docstring)."""

    def __init__(self, app: Callable, config: ServiceConfig, metrics: HttpMetrics, routes: frozenset[str]) -> None:
        self.app, self.config, self.metrics, self.routes = app, config, metrics, routes
        self._token = config.token.encode() if config.token else None
        self._in_flight = 0
        self._per_client: dict[str, int] = {}

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        started = time.perf_counter()
        path = scope.get("path", "")
        route = path if path in self.routes else "other"
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope.get("headers", [])}
        rid = headers.get("x-request-id", "")
        rid = rid if REQUEST_ID.fullmatch(rid) else uuid.uuid4().hex[:16]
        status_box: dict[str, int] = {"status": 500}

        async def send_tagged(message: dict) -> None:
            if message["type"] == "http.response.start":
                status_box["status"] = message["status"]
                status_box["sent"] = 1
                message.setdefault("headers", [])
                message["headers"] = list(message["headers"]) + [(b"x-request-id", rid.encode())]
            await send(message)

        scope.setdefault("state", {})["request_id"] = rid
        client = (scope.get("client") or ("unknown", 0))[0]
        rejected: str | None = None
        counted = admitted = False
        try:
            self._authorise(path, headers)
            open_requests = self._per_client.get(client, 0)
            if open_requests >= self.config.max_per_client:
                raise GateRejection(429, "too_many", f"too_many: {open_requests} requests from this address are "
                                    f"open (limit {self.config.max_per_client}); retry after a short wait",
                                    {"retry-after": "1"})
            self._per_client[client] = open_requests + 1
            counted = True
            # The body first: a client that is slow to send it holds no in-flight slot (one that never sends it
            # is cut off by the body timeout), so slow uploads cannot lock the others out.
            body_receive = await self._bounded_body(scope, receive, headers)
            if self._in_flight >= self.config.max_concurrency:
                raise GateRejection(503, "saturated", f"saturated: {self._in_flight} requests in flight (limit "
                                    f"{self.config.max_concurrency}); retry after a short wait",
                                    {"retry-after": "1"})
            self._in_flight += 1
            admitted = True
            self.metrics.enter()
            await self.app(scope, body_receive, send_tagged)
        except GateRejection as rejection:
            rejected = rejection.code
            await self._reject(send_tagged, rejection)
        except Exception:  # noqa: BLE001 - the trace goes to the log, never into a response
            log.exception("internal error (request %s)", rid)
            if not status_box.get("sent"):
                await self._reject(send_tagged, GateRejection(
                    500, "internal", f"internal: the service failed on this request (id {rid})"))
        finally:
            if admitted:
                self._in_flight -= 1
                self.metrics.leave()
            if counted:
                remaining = self._per_client[client] - 1
                if remaining:
                    self._per_client[client] = remaining
                else:  # no entry per address ever seen: the table stays as small as the open requests
                    del self._per_client[client]
            self.metrics.record(route, status_box["status"], 1e3 * (time.perf_counter() - started), rejected)

    def _authorise(self, path: str, headers: dict[str, str]) -> None:
        if self._token is None or path in OPEN_PATHS:
            return
        value = headers.get("authorization", "")
        scheme, _, given = value.partition(" ")
        # compare_digest: the time taken does not tell how much of a guessed token was right.
        if scheme.lower() != "bearer" or not hmac.compare_digest(given.strip().encode(), self._token):
            raise GateRejection(401, "unauthorized", "unauthorized: expected the header 'Authorization: Bearer "
                                "<token>' with the service's token", {"www-authenticate": "Bearer"})

    async def _bounded_body(self, scope: Scope, receive: Receive, headers: dict[str, str]) -> Receive:
        """Read the whole body (at most the limit, within the body timeout) up front and replay it to the app."""
        limit = self.config.max_body_bytes
        declared = headers.get("content-length")
        if declared is not None:
            if not declared.isdigit():
                raise GateRejection(400, "invalid", "invalid: Content-Length is not a number", CLOSE)
            if int(declared) > limit:
                raise _too_large(limit)
        if scope.get("method") in ("GET", "HEAD"):
            return receive
        timeout = self.config.body_timeout_s
        try:
            body = await asyncio.wait_for(self._read_body(receive, limit), timeout)
        except TimeoutError:
            raise GateRejection(408, "body_timeout", f"body_timeout: the request body did not arrive within "
                                f"{timeout:g} s", CLOSE) from None
        replayed = False

        async def replay() -> dict:
            nonlocal replayed
            if not replayed:
                replayed = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()

        return replay

    @staticmethod
    async def _read_body(receive: Receive, limit: int) -> bytes:
        chunks, size = [], 0
        while True:
            message = await receive()
            if message["type"] == "http.disconnect":
                break
            chunk = message.get("body", b"")
            size += len(chunk)
            if size > limit:
                raise _too_large(limit)
            chunks.append(chunk)
            if not message.get("more_body", False):
                break
        return b"".join(chunks)

    @staticmethod
    async def _reject(send: Send, rejection: GateRejection) -> None:
        payload = json.dumps(error_json(rejection.code, rejection.message)).encode()
        headers = [(b"content-type", b"application/json"), (b"content-length", str(len(payload)).encode())]
        headers += [(k.encode(), v.encode()) for k, v in rejection.headers.items()]
        await send({"type": "http.response.start", "status": rejection.status, "headers": headers})
        await send({"type": "http.response.body", "body": payload})


def _validation_message(exc: RequestValidationError) -> tuple[str, list[dict]]:
    details = []
    for error in exc.errors()[:5]:
        loc = [str(p) for p in error.get("loc", ()) if p not in ("body", "query")]
        # Unions report every branch; the tag of the branch (e.g. 'TopologyGraph', 'str') is noise to a user.
        loc = [p for p in loc if not p[:1].isupper() and p not in ("str", "function-after[_graph(), "
                                                                    "union[TopologyGraph,str]]")]
        message = str(error.get("msg", "invalid value")).removeprefix("Value error, ")
        if error.get("type") == "json_invalid":
            loc, message = ["body"], f"not valid JSON ({error.get('ctx', {}).get('error', 'decode error')})"
        elif "got " not in message and isinstance(error.get("input"), int | float | str | bool):
            shown = repr(error["input"])
            message += f", got {shown if len(shown) <= 40 else shown[:40] + '…'}"
        details.append({"loc": ".".join(loc) or "(body)", "msg": message.splitlines()[0][:300]})
    if not details:
        return "invalid: the request body is not valid", []
    first = details[0]
    if first["loc"] == "(body)":  # a whole-body check names the field in its message already
        return f"invalid: {first['msg']}", details
    return f"invalid: {first['loc']}: {first['msg']}", details


ERRORS = {401: {"model": ErrorReply, "description": "missing or wrong bearer token"},
          408: {"model": ErrorReply, "description": "the body did not arrive within the body timeout"},
          413: {"model": ErrorReply, "description": "body over the size limit"},
          422: {"model": ErrorReply, "description": "invalid body; the message names the field"},
          429: {"model": ErrorReply, "description": "too many requests of this client open at once; retry"},
          503: {"model": ErrorReply, "description": "saturated (too many requests in flight) or over_budget "
                                                    "(the work took longer than the compute budget); retry"}}


def create_app(config: ServiceConfig | None = None, engine: Engine | None = None) -> FastAPI:
    """The service application for ``config`` (checked here); ``engine`` defaults to one built from it."""
    config = (config or ServiceConfig()).check()
    if engine is None:
        memory = SharedMemory.open_shared(config.memory) if config.memory is not None else None
        engine = Engine(config.decider, config.decider_options, config.refiner, memory)
    metrics = HttpMetrics()
    pool = ComputePool(config.compute_workers, config.compute_budget_s)

    @asynccontextmanager
    async def lifespan(_app: FastAPI):
        try:
            yield
        finally:
            pool.close()

    app = FastAPI(title="AFSP cloud service", version=str(1), lifespan=lifespan,
                  description="The slow layer of Agentic Fast-Slow Planning over HTTP: decision, planning, "
                              "refinement and a memory shared by every vehicle.",
                  openapi_url=f"{API_PREFIX}/openapi.json", docs_url=None, redoc_url=None)
    app.state.engine, app.state.metrics, app.state.config, app.state.pool = engine, metrics, config, pool
    bearer = HTTPBearer(auto_error=False, description="required when the service has a token")
    secured = [Depends(bearer)]  # documents the scheme; the Gate enforces it before the body is read

    @app.exception_handler(RequestValidationError)
    async def _invalid(_request: Request, exc: RequestValidationError) -> JSONResponse:
        message, details = _validation_message(exc)
        body = error_json("invalid", message)
        body["error"]["details"] = details
        return JSONResponse(body, status_code=422)

    @app.exception_handler(StarletteHTTPException)
    async def _http(_request: Request, exc: StarletteHTTPException) -> JSONResponse:
        code = {404: "not_found", 405: "method_not_allowed"}.get(exc.status_code, "http_error")
        if exc.status_code == 400 and "parsing the body" in str(exc.detail):
            # FastAPI's answer to a body its JSON parser gave up on (numbers of thousands of digits, nesting
            # deeper than the parser's limit) rather than one it found malformed.
            return JSONResponse(error_json("invalid", "invalid: the body is not usable JSON (a number too long or "
                                           "nesting too deep)"), status_code=422)
        return JSONResponse(error_json(code, f"{code}: {exc.detail}"), status_code=exc.status_code)

    @app.exception_handler(MemoryStoreError)
    async def _memory(request: Request, exc: MemoryStoreError) -> JSONResponse:
        log.error("memory error (request %s): %s", request.scope.get("state", {}).get("request_id"), exc)
        return JSONResponse(error_json("memory", "memory: the shared memory is unavailable"), status_code=503)

    @app.exception_handler(OverBudget)
    async def _over_budget(request: Request, exc: OverBudget) -> JSONResponse:
        log.warning("request %s over the compute budget of %g s", request.scope.get("state", {}).get("request_id"),
                    exc.budget_s)
        return JSONResponse(error_json("over_budget", str(exc)), status_code=503, headers={"retry-after": "1"})

    @app.exception_handler(ValueError)
    async def _value(_request: Request, exc: ValueError) -> JSONResponse:
        return JSONResponse(error_json("invalid", f"invalid: {str(exc).splitlines()[0][:300]}"), status_code=422)

    @app.get(f"{API_PREFIX}/health", response_model=HealthReply)
    def health() -> HealthReply:
        """Liveness and what the service runs (no token needed)."""
        return HealthReply(afsp=afsp.__version__, decider=engine.decider_name, refiner=engine.refiner_name,
                           memory=engine.memory is not None, auth=config.token is not None)

    @app.get(f"{API_PREFIX}/metrics", dependencies=secured, responses=ERRORS)
    def metrics_route() -> dict:
        """Request counts and latencies per route, rejections, decisions (LLM fallbacks), refinements."""
        data = {"version": 1, "http": metrics.to_json(), "engine": engine.counters.to_json()}
        if engine.memory is not None:
            data["memory_rows"] = len(engine.memory)
        return data

    @app.post(f"{API_PREFIX}/decide", response_model=DecisionResult, dependencies=secured, responses=ERRORS)
    async def decide(body: DecideBody) -> DecisionResult:
        """A DrivePlan for a topology graph with its road, ego and goal context."""
        return await pool.run(engine.decide, body.decision_request())

    @app.post(f"{API_PREFIX}/plan", response_model=PlanReply, dependencies=secured, responses=ERRORS)
    async def plan(body: PlanBody) -> PlanReply:
        """Semantic-Guided A* (or vanilla A*) and the reference trajectory for one scene."""
        return await pool.run(engine.plan_body, body)

    @app.post(f"{API_PREFIX}/refine", response_model=RefineReply, dependencies=secured, responses=ERRORS)
    async def refine(body: RefineBody) -> RefineReply:
        """Refine θ on one scene with the shared memory, then plan with the final θ."""
        return await pool.run(engine.refine_body, body)

    @app.post(f"{API_PREFIX}/slow", response_model=SlowReply, dependencies=secured, responses=ERRORS)
    async def slow(body: SlowBody) -> SlowReply:
        """One slow job: decide, refine, plan; the reference goes down."""
        return await pool.run(engine.slow, body)

    @app.get(f"{API_PREFIX}/memory", response_model=MemoryRowsReply, dependencies=secured, responses=ERRORS)
    def memory_rows(guidance: str | None = Query(None, max_length=100, description="e.g. right,keep,left"),
                    accepted: bool | None = None, limit: int = Query(100, ge=1, le=1000)) -> MemoryRowsReply:
        """Stored rows, newest last (at most ``limit``, the newest ones)."""
        store = _memory_or_404(engine)
        directives = _guidance(guidance) if guidance else None
        rows = store.rows(guidance=directives, accepted=accepted)
        return MemoryRowsReply(count=len(rows), rows=[r.to_json() for r in rows[-limit:]])

    @app.post(f"{API_PREFIX}/memory/nearest", response_model=NearestReply, dependencies=secured,
              responses=ERRORS)
    async def memory_nearest(body: NearestBody) -> NearestReply:
        """The accepted row a scene with this guidance would warm-start from."""
        _memory_or_404(engine)
        return await pool.run(engine.nearest, body.scenario, body.guidance)

    @app.get(f"{API_PREFIX}/memory/export", response_class=PlainTextResponse, dependencies=secured,
             responses={**ERRORS, 200: {"content": {"application/x-ndjson": {}}}})
    def memory_export() -> PlainTextResponse:
        """Every row as one JSON line (the format of ``afsp memory import``)."""
        store = _memory_or_404(engine)
        lines = "".join(json.dumps(r.to_json(), sort_keys=True) + "\n" for r in store.rows())
        return PlainTextResponse(lines, media_type="application/x-ndjson")

    routes = frozenset(getattr(r, "path", "") for r in app.routes)
    app.add_middleware(Gate, config=config, metrics=metrics, routes=routes)
    return app


def _memory_or_404(engine: Engine) -> SharedMemory:
    if engine.memory is None:
        raise StarletteHTTPException(404, "the service runs without a memory (start it with --memory DB)")
    return engine.memory  # type: ignore[return-value]


def _guidance(text: str) -> list[Directive]:
    try:
        return [Directive.parse(p) for p in text.split(",") if p.strip()]
    except ValueError as exc:
        raise ValueError(f"guidance: {exc}") from None


def openapi_schema() -> dict:
    """The schema the service serves (independent of the configuration)."""
    return create_app(ServiceConfig()).openapi()
