"""Slow-job schedulers for the two clocks.

Both take jobs with :meth:`submit` and hand back :class:`Resolved` results with :meth:`due` at a fast step's
simulated time. A job resolves either when its answer is usable or, for a call that hangs, an answer that is
dropped or one slower than the job timeout, at request time + timeout, when the vehicle gives up on it.

- :class:`SimScheduler` (simulated time, deterministic): runs a job inline at its request and holds the
  outcome until request time + its modelled latency. No wall time passes in simulated time meanwhile.
- :class:`WallScheduler` (wall clock): runs each job in a daemon worker thread that also waits out the
  modelled latencies; the fast loop only polls. ``close`` wakes workers still waiting so the run can end.
"""

from __future__ import annotations

import heapq
import logging
import math
import threading
import time
from dataclasses import dataclass

from afsp.runtime.slow import JobRunner, SlowJob, SlowOutcome
from afsp.stacks import FaultKind

log = logging.getLogger(__name__)

TIME_EPS = 1e-9
"""Tolerance [s] when comparing a ready time with a control step's time (both sums of floats)."""


@dataclass(frozen=True)
class Resolved:
    """A slow job's end as the vehicle sees it: at simulated time ``at`` [s], with ``fault`` counted if any."""

    outcome: SlowOutcome
    at: float
    fault: str | None

    @property
    def ok(self) -> bool:
        return self.fault is None and self.outcome.reference is not None


def resolve(outcome: SlowOutcome, timeout_s: float) -> tuple[float, str | None]:
    """When (seconds after the request) and with which fault a finished outcome resolves."""
    if outcome.hung:
        return timeout_s, FaultKind.TIMEOUT.value
    if outcome.dropped:
        return timeout_s, FaultKind.DROP.value
    latency = outcome.latency_s
    if latency > timeout_s:
        outcome.error = f"timeout: the slow layer took {latency:.2f} s (> {timeout_s:g} s)"
        return timeout_s, FaultKind.TIMEOUT.value
    fault = outcome.fault.value if outcome.fault is not None and outcome.error else None
    return latency, fault


class SimScheduler:
    """Simulated-time scheduling (module docstring)."""

    def __init__(self, runner: JobRunner) -> None:
        self.runner, self.timeout_s = runner, runner.job_timeout_s
        self._pending: list[tuple[float, int, Resolved]] = []

    @property
    def in_flight(self) -> int:
        return len(self._pending)

    def submit(self, job: SlowJob) -> None:
        outcome = self.runner(job)
        after, fault = resolve(outcome, self.timeout_s)
        at = job.observation.time + after
        heapq.heappush(self._pending, (at, job.job, Resolved(outcome, at, fault)))

    def due(self, now: float) -> list[Resolved]:
        out = []
        while self._pending and self._pending[0][0] <= now + TIME_EPS:
            out.append(heapq.heappop(self._pending)[2])
        return out

    def close(self) -> None:
        self._pending.clear()


class WallScheduler:
    """Wall-clock scheduling in worker threads (module docstring)."""

    def __init__(self, runner: JobRunner) -> None:
        self.runner, self.timeout_s = runner, runner.job_timeout_s
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self._running: dict[int, tuple[SlowJob, float]] = {}
        self._done: dict[int, SlowOutcome] = {}
        self.workers_started = 0

    @property
    def in_flight(self) -> int:
        return len(self._running)

    def submit(self, job: SlowJob) -> None:
        with self._lock:
            self._running[job.job] = (job, time.monotonic())
        thread = threading.Thread(target=self._work, args=(job,), name=f"afsp-slow-{job.job}", daemon=True)
        thread.start()
        self.workers_started += 1

    def _work(self, job: SlowJob) -> None:
        outcome = self.runner(job, wait=self._stop.wait)
        with self._lock:
            if job.job in self._running:
                self._done[job.job] = outcome

    def due(self, now: float) -> list[Resolved]:
        out = []
        wall = time.monotonic()
        with self._lock:
            for job_id, (job, submitted) in sorted(self._running.items()):
                outcome = self._done.pop(job_id, None)
                expired = wall - submitted > self.timeout_s
                if outcome is not None and not (outcome.hung or outcome.dropped):
                    fault = outcome.fault.value if outcome.fault is not None and outcome.error else None
                    out.append(Resolved(outcome, now, fault))
                elif expired:
                    if outcome is None:
                        outcome = SlowOutcome(job, hung=True, error=f"timeout: no answer within {self.timeout_s:g} s")
                    fault = FaultKind.DROP.value if outcome.dropped else FaultKind.TIMEOUT.value
                    out.append(Resolved(outcome, now, fault))
                elif outcome is not None:
                    self._done[job_id] = outcome  # dropped: the vehicle only notices at the deadline
                    continue
                else:
                    continue
                del self._running[job_id]
        return out

    def close(self) -> None:
        self._stop.set()
        with self._lock:
            self._running.clear()
            self._done.clear()


def make_scheduler(clock: str, runner: JobRunner) -> SimScheduler | WallScheduler:
    if clock == "wall":
        return WallScheduler(runner)
    if not math.isfinite(runner.job_timeout_s):
        raise ValueError("job timeout: expected a finite timeout in seconds")
    return SimScheduler(runner)
