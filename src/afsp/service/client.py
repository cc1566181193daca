"""The vehicle side of the cloud service: one HTTP client per run, with bytes and round trips measured.

Every call returns a :class:`CloudReply` — the typed answer and its :class:`CallStats` (uplink and downlink
bytes of the HTTP bodies, round-trip time on the wall clock) — or raises a :class:`CloudError` whose ``fault``
is the :class:`~afsp.stacks.FaultKind` the runtime's fault logic counts it as:

| what happened | error | ``fault`` |
| --- | --- | --- |
| no answer within the timeout (connect, write or read) | :class:`CloudTimeout` | ``timeout`` |
| connection refused or reset, server gone, 5xx, 503 saturated | :class:`CloudUnavailable` | ``drop`` |
| an answer that is not the expected JSON | :class:`CloudBadAnswer` | ``garbage`` |
| the request was refused (4xx: token, size, validation) | :class:`CloudRejected` | ``drop`` |

In every case the vehicle keeps the reference it has (DESIGN §5): the client never retries on its own, so the
runtime's back-off decides when to ask again. The bearer token is sent in a header and never logged.

Typical use (the remote stack, :mod:`afsp.service.remote`, does this in every slow job; the planner's scene is
what :func:`afsp.stacks.planner_view` gives, and the service then plans exactly what an in-process call
would)::

    client = CloudClient(url, timeout_s=job_timeout_s)          # token from $AFSP_SERVICE_TOKEN
    reply = client.slow(request=decision_request, scenario=planner_scene, theta=fixed_theta_or_None,
                        refine=refine_enabled, max_retries=k)
    reply.value.plan.to_scenario_plan(planner_scene)   # a ScenarioPlan, as plan_scenario returns it
    reply.stats.uplink_bytes, reply.stats.rtt_s         # for the run record
"""

from __future__ import annotations

import json
import logging
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Generic, TypeVar

import httpx
from pydantic import BaseModel, ValidationError

from afsp.decision import DecisionRequest, DecisionResult
from afsp.planning import SemanticCosts
from afsp.planning.scenario_plan import Tracking
from afsp.scenario import Directive, Scenario
from afsp.service.models import HealthReply, PlanReply, RefineReply, SlowReply
from afsp.stacks import FaultKind, StackFault

log = logging.getLogger(__name__)

TOKEN_ENV = "AFSP_SERVICE_TOKEN"
"""Environment variable the client reads the bearer token from (the same one ``afsp serve`` reads)."""
DEFAULT_TIMEOUT_S = 12.0
"""Whole-call limit [s] (matches the runtime's default job timeout)."""
DEFAULT_CONNECT_TIMEOUT_S = 2.0
"""Limit on opening the connection [s]: an unreachable cloud is noticed quickly."""

T = TypeVar("T", bound=BaseModel)


class CloudError(StackFault):
    """A cloud call that yielded no usable answer; ``fault`` says how the runtime counts it."""

    fault: FaultKind = FaultKind.DROP
    kind: str = "error"

    def __init__(self, message: str, *, status: int | None = None, rtt_s: float | None = None,
                 uplink_bytes: int = 0) -> None:
        super().__init__(message)
        self.status, self.rtt_s, self.uplink_bytes = status, rtt_s, uplink_bytes


class CloudTimeout(CloudError):
    fault = FaultKind.TIMEOUT
    kind = "timeout"


class CloudUnavailable(CloudError):
    fault = FaultKind.DROP
    kind = "unavailable"


class CloudRejected(CloudError):
    fault = FaultKind.DROP
    kind = "rejected"


class CloudBadAnswer(CloudError):
    fault = FaultKind.GARBAGE
    kind = "bad-answer"


@dataclass(frozen=True)
class CallStats:
    """One round trip, measured on the vehicle."""

    endpoint: str
    uplink_bytes: int
    """Bytes of the request body sent up."""
    downlink_bytes: int
    """Bytes of the response body received."""
    rtt_s: float
    """Wall time from sending the request to having parsed the answer [s]."""
    status: int
    request_id: str | None = None

    def to_json(self) -> dict:
        return {"endpoint": self.endpoint, "uplink_bytes": self.uplink_bytes, "downlink_bytes": self.downlink_bytes,
                "rtt_s": round(self.rtt_s, 6), "status": self.status}


@dataclass(frozen=True)
class CloudReply(Generic[T]):
    value: T
    stats: CallStats


class CloudClient:
    """A keep-alive HTTP client for one service (module docstring). Thread-safe; close it when done."""

    def __init__(self, url: str, token: str | None = None, *, timeout_s: float = DEFAULT_TIMEOUT_S,
                 connect_timeout_s: float = DEFAULT_CONNECT_TIMEOUT_S, transport: httpx.BaseTransport | None = None
                 ) -> None:
        if not url.startswith(("http://", "https://")):
            raise ValueError(f"--cloud: expected a URL such as http://127.0.0.1:8765, got {url!r}")
        if not (timeout_s > 0 and connect_timeout_s > 0):
            raise ValueError("cloud timeouts: expected positive seconds")
        self.url = url.rstrip("/")
        token = token if token is not None else (os.environ.get(TOKEN_ENV, "").strip() or None)
        headers = {"content-type": "application/json", "accept": "application/json"}
        if token:
            headers["authorization"] = f"Bearer {token}"
        self._http = httpx.Client(base_url=self.url, headers=headers, transport=transport,
                                  timeout=httpx.Timeout(timeout_s, connect=min(connect_timeout_s, timeout_s)))
        self._counter = 0

    def __repr__(self) -> str:  # the token stays out of reprs and logs
        return f"CloudClient({self.url!r})"

    def close(self) -> None:
        self._http.close()

    def __enter__(self) -> CloudClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---- the endpoints -----------------------------------------------------------------------------------------

    def health(self) -> CloudReply:
        return self._call("GET", "/v1/health", None, HealthReply)

    def decide(self, request: DecisionRequest | dict, *, topology_as_text: bool = False
               ) -> CloudReply[DecisionResult]:
        """A DrivePlan for a decision request; ``topology_as_text`` uplinks the topology in its text form."""
        body = request.model_dump(mode="json") if isinstance(request, BaseModel) else dict(request)
        if topology_as_text and isinstance(request, DecisionRequest):
            body["topology"] = request.topology.to_text()
        return self._call("POST", "/v1/decide", body, DecisionResult)

    def plan(self, scenario: Scenario, directives: Sequence[Directive] | None = None,
             theta: SemanticCosts | None = None, *, vanilla: bool = False, speed: float | None = None,
             heuristic: str = "default", planner_moves: str = "drivable", astar_heuristic: str = "plain"
             ) -> CloudReply:
        """A plan of ``scenario``; ``planner_moves`` and ``astar_heuristic`` as the stacks' options."""
        body = {"scenario": scenario.model_dump(mode="json"), "vanilla": vanilla, "heuristic": heuristic,
                "planner_moves": planner_moves, "astar_heuristic": astar_heuristic,
                "directives": [Directive(d).value for d in directives] if directives is not None else None,
                "theta": list(theta) if theta is not None else None, "speed": speed}
        return self._call("POST", "/v1/plan", body, PlanReply)

    def refine(self, scenario: Scenario, directives: Sequence[Directive] | None = None, max_retries: int = 5
               ) -> CloudReply:
        body = {"scenario": scenario.model_dump(mode="json"), "max_retries": max_retries,
                "directives": [Directive(d).value for d in directives] if directives is not None else None}
        return self._call("POST", "/v1/refine", body, RefineReply)

    def slow(self, *, request: DecisionRequest | None = None, scenario: Scenario | None = None,
             guide: Sequence[Directive] | None = None, theta: SemanticCosts | None = None, refine: bool = True,
             max_retries: int = 5, vanilla: bool = False, planner_moves: str = "drivable",
             astar_heuristic: str = "plain", tracking: Tracking | None = None) -> CloudReply:
        """One slow job in one round trip: decide (unless ``guide``), refine (unless ``theta``), plan, with the
        stack's planner options; ``tracking``: where the reference in use is (``Observation.tracking``)."""
        body = {"request": request.model_dump(mode="json") if request is not None else None,
                "scenario": scenario.model_dump(mode="json") if scenario is not None else None,
                "guide": [Directive(d).value for d in guide] if guide is not None else None,
                "theta": list(theta) if theta is not None else None, "refine": refine,
                "max_retries": max_retries, "vanilla": vanilla, "planner_moves": planner_moves,
                "astar_heuristic": astar_heuristic}
        if tracking is not None:
            body["tracking"] = [tracking.dy, tracking.heading]
        return self._call("POST", "/v1/slow", body, SlowReply)

    def metrics(self) -> dict:
        return self._raw("GET", "/v1/metrics")

    # ---- transport ---------------------------------------------------------------------------------------------

    def _raw(self, method: str, path: str) -> dict:
        response = self._http.request(method, path)
        response.raise_for_status()
        return response.json()

    def _call(self, method: str, path: str, body: dict | None, model: type[T]) -> CloudReply[T]:
        payload = json.dumps(body, separators=(",", ":")).encode("utf-8") if body is not None else b""
        self._counter += 1
        rid = f"v{os.getpid()}-{self._counter}"
        started = time.perf_counter()
        try:
            response = self._http.request(method, path, content=payload or None, headers={"x-request-id": rid})
        except httpx.TimeoutException as exc:
            raise CloudTimeout(f"cloud {path}: no answer in time ({type(exc).__name__})",
                               rtt_s=time.perf_counter() - started, uplink_bytes=len(payload)) from None
        except httpx.TransportError as exc:
            raise CloudUnavailable(f"cloud {path}: connection failed ({type(exc).__name__}: {exc})",
                                   rtt_s=time.perf_counter() - started, uplink_bytes=len(payload)) from None
        raw = response.content
        rtt = time.perf_counter() - started
        if response.status_code != 200:
            message = _error_message(raw) or response.reason_phrase
            error = CloudRejected if 400 <= response.status_code < 500 else CloudUnavailable
            raise error(f"cloud {path}: HTTP {response.status_code}: {message}", status=response.status_code,
                        rtt_s=rtt, uplink_bytes=len(payload))
        try:
            value = model.model_validate_json(raw)
        except ValidationError as exc:
            first = exc.errors()[0]
            where = ".".join(str(p) for p in first.get("loc", ())) or "(body)"
            raise CloudBadAnswer(f"cloud {path}: unexpected answer: {where}: {first.get('msg')}",
                                 status=response.status_code, rtt_s=rtt, uplink_bytes=len(payload)) from None
        rtt = time.perf_counter() - started
        echoed = response.headers.get("x-request-id")
        if echoed is not None and echoed != rid:
            raise CloudBadAnswer(f"cloud {path}: answer for request {echoed!r}, expected {rid!r}",
                                 status=response.status_code, rtt_s=rtt, uplink_bytes=len(payload))
        stats = CallStats(path, len(payload), len(raw), rtt, response.status_code, echoed)
        log.debug("cloud %s: %d B up, %d B down, %.1f ms", path, stats.uplink_bytes, stats.downlink_bytes,
                  1e3 * rtt)
        return CloudReply(value, stats)


def _error_message(raw: bytes) -> str | None:
    try:
        data = json.loads(raw)
        return str(data["error"]["message"])[:300]
    except (ValueError, KeyError, TypeError):
        return None
