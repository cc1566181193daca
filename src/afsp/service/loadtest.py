"""The load test of ``afsp bench serve``: N simulated vehicles, each sending M requests over its own keep-alive
connection, every answer checked against the answer computed locally.

Requests. A pool of decision requests from the built-in scenarios with the ego moved along the road (ego x
from 0 to 60 m in 10 m steps, in its start lane), in the topology's JSON form; vehicle k sends the pool's
entries k, k+1, … in turn. Before the clock starts, the expected DrivePlan of each entry is computed with the
same offline decision maker in this process. An answer counts as

* *lost* when it never arrives (connection error, timeout, the connection closed early);
* an *error* when its status is not 200;
* *mismatched* when its request id (``X-Request-ID``, unique per request) or its plan (directives, style,
  reference speed) differs from the expected one.

Pacing. ``rate_hz = 0`` sends the next request as soon as the answer is in (a saturating closed loop: latency
then grows with N by queueing); ``rate_hz > 0`` paces each vehicle at that rate (open loop, the way a fleet of
vehicles re-planning every so often loads a service), sleeping out what is left of each period.

The client is a minimal HTTP/1.1 client on asyncio streams, so the generator spends far less CPU per request
than the service and measures the service rather than itself.
"""

from __future__ import annotations

import asyncio
import json
import time
from dataclasses import dataclass
from urllib.parse import urlsplit

import numpy as np

from afsp.service.config import is_loopback

MAX_CLIENTS = 500
MAX_REQUESTS = 10_000
"""Bounds of one load test (per client), so a typo cannot flood a machine."""


@dataclass(frozen=True)
class Probe:
    """One request of the pool and the answer it must get."""

    body: bytes
    directives: tuple[str, ...]
    style: str
    reference_speed: float


def request_pool() -> list[Probe]:
    """Decision requests from the built-in scenarios and their expected plans (module docstring)."""
    from afsp.decision import DecisionRequest, make_decision_maker
    from afsp.scenario import builtin_names, load_scenario

    maker = make_decision_maker("rules")
    pool = []
    for name in builtin_names():
        scenario = load_scenario(name)
        for x in np.arange(0.0, 61.0, 10.0):
            ego_x = scenario.ego.x + float(x)
            if ego_x >= scenario.goal.x - 1.0:
                continue
            request = DecisionRequest.from_scenario(scenario, ego_x=ego_x)
            plan = maker.decide(request).plan
            pool.append(Probe(request.model_dump_json().encode(), tuple(d.value for d in plan.directives),
                              plan.style.value, plan.reference_speed))
    return pool


@dataclass
class _Tally:
    latencies_ms: list[float]
    ok: int = 0
    lost: int = 0
    errors: int = 0
    mismatched: int = 0
    saturated: int = 0


async def _read_response(reader: asyncio.StreamReader) -> tuple[int, dict[str, str], bytes]:
    head = await reader.readuntil(b"\r\n\r\n")
    lines = head.decode("latin-1").split("\r\n")
    status = int(lines[0].split(" ", 2)[1])
    headers = {}
    for line in lines[1:]:
        if ":" in line:
            key, value = line.split(":", 1)
            headers[key.strip().lower()] = value.strip()
    body = await reader.readexactly(int(headers.get("content-length", "0")))
    return status, headers, body


async def _vehicle(index: int, offset_s: float, host: str, port: int, path: str, token: str | None,
                   pool: list[Probe], requests: int, rate_hz: float, timeout_s: float, tally: _Tally) -> None:
    auth = f"Authorization: Bearer {token}\r\n" if token else ""
    period = 1.0 / rate_hz if rate_hz > 0 else 0.0
    reader = writer = None
    next_at = time.perf_counter() + offset_s  # vehicles spread over one period, not all at once
    for n in range(requests):
        if period:
            delay = next_at - time.perf_counter()
            if delay > 0:
                await asyncio.sleep(delay)
            next_at += period
        probe = pool[(index + n) % len(pool)]
        rid = f"bench-{index}-{n}"
        message = (f"POST {path} HTTP/1.1\r\nHost: {host}:{port}\r\nContent-Type: application/json\r\n"
                   f"Content-Length: {len(probe.body)}\r\nX-Request-ID: {rid}\r\n{auth}\r\n").encode() + probe.body
        started = time.perf_counter()
        try:
            if writer is None:
                reader, writer = await asyncio.wait_for(asyncio.open_connection(host, port), timeout_s)
            writer.write(message)
            await writer.drain()
            status, headers, body = await asyncio.wait_for(_read_response(reader), timeout_s)  # type: ignore[arg-type]
        except (TimeoutError, OSError, asyncio.IncompleteReadError, ValueError, IndexError):
            tally.lost += 1
            if writer is not None:
                writer.close()
            reader = writer = None
            continue
        tally.latencies_ms.append(1e3 * (time.perf_counter() - started))
        if status != 200:
            tally.errors += 1
            tally.saturated += int(status == 503)
            continue
        try:
            plan = json.loads(body)["plan"]
            same = (headers.get("x-request-id") == rid and tuple(plan["directives"]) == probe.directives
                    and plan["style"] == probe.style and plan["reference_speed"] == probe.reference_speed)
        except (ValueError, KeyError, TypeError):
            same = False
        if same:
            tally.ok += 1
        else:
            tally.mismatched += 1
    if writer is not None:
        writer.close()


def run_load(url: str, clients: int, requests: int, *, token: str | None = None, rate_hz: float = 0.0,
             timeout_s: float = 10.0) -> dict:
    """Run the load test against ``url`` (loopback only) and return the figures (module docstring)."""
    parts = urlsplit(url)
    host, port = parts.hostname or "", parts.port or 80
    if parts.scheme != "http" or not is_loopback(host):
        raise ValueError(f"--url: the load test runs against a loopback http:// service only, got {url!r}")
    if not 1 <= clients <= MAX_CLIENTS:
        raise ValueError(f"--clients: expected 1..{MAX_CLIENTS}, got {clients}")
    if not 1 <= requests <= MAX_REQUESTS:
        raise ValueError(f"--requests: expected 1..{MAX_REQUESTS} per client, got {requests}")
    if rate_hz < 0:
        raise ValueError(f"--rate: expected requests per second per client >= 0, got {rate_hz}")
    pool = request_pool()
    tally = _Tally([])
    path = (parts.path.rstrip("/") or "") + "/v1/decide"

    async def main() -> float:
        started = time.perf_counter()
        period = 1.0 / rate_hz if rate_hz > 0 else 0.0
        await asyncio.gather(*(_vehicle(k, period * k / clients, host, port, path, token, pool, requests, rate_hz,
                                        timeout_s, tally) for k in range(clients)))
        return time.perf_counter() - started

    wall = asyncio.run(main())
    lat = np.asarray(tally.latencies_ms) if tally.latencies_ms else np.asarray([np.nan])
    total = clients * requests
    return {"url": url, "endpoint": "/v1/decide", "decider": "rules", "clients": clients,
            "requests_per_client": requests, "requests": total, "rate_hz_per_client": rate_hz,
            "ok": tally.ok, "lost": tally.lost, "errors": tally.errors, "mismatched": tally.mismatched,
            "saturated_503": tally.saturated, "wall_s": round(wall, 4),
            "throughput_rps": round((total - tally.lost) / wall, 2) if wall > 0 else None,
            "p50_ms": round(float(np.percentile(lat, 50)), 3), "p90_ms": round(float(np.percentile(lat, 90)), 3),
            "p99_ms": round(float(np.percentile(lat, 99)), 3), "max_ms": round(float(np.max(lat)), 3),
            "pool": len(pool)}
