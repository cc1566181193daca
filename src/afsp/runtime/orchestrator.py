"""The slow layer as the fast loop drives it: triggers, in-flight limit, deliveries, faults and retries.

Each fast step calls :meth:`SlowLayer.step` with the step's observation. It collects the jobs that resolved
by now, updates the cloud reference in use, and asks for a new one when a trigger fires:

- ``start``: the first step;
- ``retry``: a back-off after a failed job (1 s, doubling per consecutive failure, at most 8 s);
- ``topology``: an object is new, or moved by more than 1 m from where the last request's observation (at its
  speed and heading) puts it;
- ``stale`` / ``blocked`` / ``lost`` / ``ended``: the reference in use stopped being valid (once per reference);
- ``period``: the optional re-planning period elapsed since the last request.

A request is made only while fewer than ``max_in_flight`` jobs are outstanding and the ego is more than the goal
margin from the goal; a trigger that cannot be served yet is served at a later step. A result older than the one
in use (a slow job overtaken by a faster one) is ignored. Every request, arrival and fault is logged as an
event with its simulated time, for the record and the timeline plot.
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from afsp.runtime.config import RuntimeConfig
from afsp.runtime.scheduler import TIME_EPS, Resolved, SimScheduler, WallScheduler
from afsp.runtime.slow import SlowJob, SlowOutcome
from afsp.runtime.switching import CloudReference, Status, predicted_conflict, reference_status
from afsp.stacks.observation import Observation, changed_objects, tracking_of

log = logging.getLogger(__name__)

_STREAM = 0x5107
"""Spawn key of the slow layer's own random stream (faults, latency samples), apart from the run's noise."""


@dataclass
class SlowReport:
    """What the slow layer did during a run, for the run record."""

    jobs: list[dict] = field(default_factory=list)
    faults: dict[str, int] = field(default_factory=dict)
    events: list[dict] = field(default_factory=list)
    invalid_answers: int = 0
    fallbacks: int = 0
    uplink_bytes: int = 0
    downlink_bytes: int = 0
    decisions: int = 0
    verification: dict[str, int] = field(default_factory=dict)
    """How many decisions the plan verification verified, repaired, rejected or skipped."""
    jpeg_bytes: list[int] = field(default_factory=list)
    unresolved: list[dict] = field(default_factory=list)
    """Jobs requested but neither answered nor given up on when the run ended: {job, trigger, requested_at}."""
    first: SlowOutcome | None = None
    """The first job that produced a usable reference."""


class SlowLayer:
    """Triggers and bookkeeping of the slow layer for one run (module docstring)."""

    def __init__(self, runtime: RuntimeConfig, scheduler: SimScheduler | WallScheduler, seed: int,
                 lane_width: float, ego_half_width: float, goal_x: float) -> None:
        self.runtime, self.scheduler = runtime, scheduler
        self.triggers, self.switching = runtime.triggers, runtime.switching
        self.rng = np.random.default_rng([seed, _STREAM])
        self.lane_width, self.ego_half_width, self.goal_x = lane_width, ego_half_width, goal_x
        self.current: CloudReference | None = None
        self.status: Status | None = None
        self.resolved: list[Resolved] = []
        self.faults: Counter[str] = Counter()
        self.events: list[dict] = []
        self._last_request: Observation | None = None
        self._retry_at: float | None = None
        self._failures = 0
        self._next_job = 0
        self._invalidated: int | None = None
        self._followed: int | None = None
        self._still_since: float | None = None
        self._stalled: set[int] = set()
        self._conflicted: int | None = None

    def step(self, obs: Observation) -> None:
        """Deliver what resolved by ``obs.time``, then request a new reference if a trigger fires."""
        self._deliver(obs.time)
        self._update_status(obs)
        reason = self._trigger(obs)
        if (reason and self.scheduler.in_flight < self.triggers.max_in_flight
                and obs.ego.x < self.goal_x - self.triggers.goal_margin_m):
            self._submit(obs, reason)
            self._deliver(obs.time)  # a zero-latency answer is usable at once
            self._update_status(obs)

    def _update_status(self, obs: Observation) -> None:
        if self.current is None:
            self.status = None
            return
        followed = self._followed == self.current.job
        self.status = reference_status(self.current, obs, self.lane_width, self.ego_half_width, self.switching,
                                       self.triggers.move_threshold_m, followed)
        if self.status is Status.VALID:
            self._followed = self.current.job
        self._check_stall(obs, followed)

    def _check_stall(self, obs: Observation, followed: bool) -> None:
        """A reference the ego stands still on for ``stall_s`` is dropped for good (module docstring)."""
        job = self.current.job  # type: ignore[union-attr]
        if job in self._stalled:
            self.status = Status.STALLED
            return
        if not followed or self.status not in (Status.VALID, Status.STALE):
            self._still_since = None
            return
        if obs.ego.v >= self.switching.stall_speed:
            self._still_since = None
            return
        if self._still_since is None:
            self._still_since = obs.time
        if obs.time - self._still_since >= self.switching.stall_s - TIME_EPS:
            self._stalled.add(job)
            self._still_since = None
            self.status = Status.STALLED
            self.events.append({"t": obs.time, "event": "stalled", "job": job})

    def _trigger(self, obs: Observation) -> str | None:
        if self._last_request is None:
            return "start"
        if self._retry_at is not None and obs.time >= self._retry_at - TIME_EPS:
            return "retry"
        if self.triggers.on_change:
            elapsed = obs.time - self._last_request.time
            if changed_objects(obs.objects, self._last_request.objects, elapsed, self.triggers.move_threshold_m):
                return "topology"
        if (self.current is not None and self.status not in (None, Status.VALID)
                and self._invalidated != self.current.job):
            return str(self.status)
        if (self.triggers.on_predicted and self.current is not None and self.status is Status.VALID
                and self._conflicted != self.current.job
                and predicted_conflict(self.current.reference, obs.objects, obs.ego.x, self.switching.lookahead_m,
                                       self.ego_half_width + self.switching.block_margin_m) is not None):
            self._conflicted = self.current.job  # once per reference: the next plan accounts for the motion
            return "predicted"
        period = self.triggers.period_s
        if period is not None and obs.time - self._last_request.time >= period - TIME_EPS:
            return "period"
        return None

    def _submit(self, obs: Observation, reason: str) -> None:
        if self.current is not None and self.status is Status.VALID:
            # The plan continues a lane change the reference in use is part of the way through (Tracking).
            obs = replace(obs, tracking=tracking_of(self.current.reference, obs.ego))
        fault = self.runtime.faults.draw(self.rng)
        job = SlowJob(self._next_job, reason, obs, fault, int(self.rng.integers(2**32)))
        self._next_job += 1
        self._last_request = obs
        self._retry_at = None
        if self.current is not None and self.status not in (None, Status.VALID):
            self._invalidated = self.current.job
        self.events.append({"t": obs.time, "event": "request", "job": job.job, "trigger": reason,
                            "fault": fault.value if fault else None})
        log.debug("slow job %d requested at %.2f s (%s)", job.job, obs.time, reason)
        self.scheduler.submit(job)

    def _deliver(self, now: float) -> None:
        for item in self.scheduler.due(now):
            self.resolved.append(item)
            outcome, job = item.outcome, item.outcome.job
            if item.ok:
                self._failures = 0
                if self.current is None or job.job > self.current.job:
                    self.current = CloudReference(job.job, job.observation.time, item.at, outcome.reference,
                                                  job.observation.objects, outcome)
                    self.events.append({"t": item.at, "event": "ready", "job": job.job,
                                        "age_s": item.at - job.observation.time})
                else:
                    self.events.append({"t": item.at, "event": "superseded", "job": job.job})
                continue
            if item.fault:
                self.faults[item.fault] += 1
            self._failures += 1
            backoff = min(self.triggers.retry_backoff_s * 2 ** (self._failures - 1), self.triggers.retry_max_s)
            self._retry_at = item.at + backoff
            self.events.append({"t": item.at, "event": "fault" if item.fault else "failed", "job": job.job,
                                "fault": item.fault, "error": outcome.error})
            log.info("slow job %d failed at %.2f s: %s", job.job, item.at, outcome.error)

    def close(self) -> None:
        self.scheduler.close()

    def report(self, jpeg_size: Callable[[Observation], int | None] | None = None) -> SlowReport:
        """The run's slow-layer summary; ``jpeg_size`` (the observation's frame as a JPEG, in bytes) fills in
        the bandwidth comparison for every job that uplinked a topology."""
        report = SlowReport(faults=dict(sorted(self.faults.items())), events=list(self.events))
        for item in self.resolved:
            outcome = item.outcome
            if jpeg_size is not None and outcome.uplink_bytes and outcome.jpeg_bytes is None:
                outcome.jpeg_bytes = jpeg_size(outcome.job.observation)
            line = outcome.summary()
            line.update({"resolved_at": round(item.at, 6), "ok": item.ok, "counted_fault": item.fault})
            report.jobs.append(line)
            report.invalid_answers += outcome.invalid_answers
            report.uplink_bytes += outcome.uplink_bytes
            report.downlink_bytes += outcome.downlink_bytes
            if outcome.decision is not None:
                report.fallbacks += outcome.decision.fallbacks
                if outcome.decision.verification is not None:
                    status = outcome.decision.verification
                    report.verification[status] = report.verification.get(status, 0) + 1
                if outcome.uplink_bytes:
                    report.decisions += 1
            if outcome.jpeg_bytes is not None:
                report.jpeg_bytes.append(outcome.jpeg_bytes)
            if item.ok and report.first is None:
                report.first = outcome
        resolved = {item.outcome.job.job for item in self.resolved}
        report.unresolved = [{"job": e["job"], "trigger": e["trigger"], "requested_at": round(e["t"], 6)}
                             for e in self.events if e["event"] == "request" and e["job"] not in resolved]
        return report
