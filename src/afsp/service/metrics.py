"""HTTP metrics of the service: request counts by route and status, latencies, rejections, in-flight requests.

Latencies keep the last :data:`WINDOW` requests per route (a ring buffer), so percentiles describe recent load
and memory stays bounded however long the service runs.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

WINDOW = 10_000
"""Latency samples kept per route."""


@dataclass
class RouteStats:
    count: int = 0
    statuses: dict[int, int] = field(default_factory=dict)
    latencies_ms: deque = field(default_factory=lambda: deque(maxlen=WINDOW))

    def to_json(self) -> dict:
        data: dict = {"count": self.count, "status": {str(k): v for k, v in sorted(self.statuses.items())}}
        if self.latencies_ms:
            values = np.asarray(self.latencies_ms)
            data.update(p50_ms=round(float(np.percentile(values, 50)), 3),
                        p99_ms=round(float(np.percentile(values, 99)), 3),
                        max_ms=round(float(values.max()), 3))
        return data


class HttpMetrics:
    """Thread-safe counters; ``record`` is called once per answered request."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.started = time.time()
        self.routes: dict[str, RouteStats] = {}
        self.rejected: dict[str, int] = {}
        self.in_flight = 0
        self.max_in_flight = 0

    def enter(self) -> None:
        with self._lock:
            self.in_flight += 1
            self.max_in_flight = max(self.max_in_flight, self.in_flight)

    def leave(self) -> None:
        with self._lock:
            self.in_flight -= 1

    def record(self, route: str, status: int, latency_ms: float, rejected: str | None = None) -> None:
        with self._lock:
            stats = self.routes.setdefault(route, RouteStats())
            stats.count += 1
            stats.statuses[status] = stats.statuses.get(status, 0) + 1
            stats.latencies_ms.append(latency_ms)
            if rejected:
                self.rejected[rejected] = self.rejected.get(rejected, 0) + 1

    def to_json(self) -> dict:
        with self._lock:
            total = sum(s.count for s in self.routes.values())
            return {"uptime_s": round(time.time() - self.started, 3), "requests": total,
                    "in_flight": self.in_flight, "max_in_flight": self.max_in_flight,
                    "rejected": dict(self.rejected),
                    "routes": {name: s.to_json() for name, s in sorted(self.routes.items())}}
