"""A slow job as the runtime runs it: one call of the stack's slow work, its stages charged by the latency model.

:func:`run_slow_job` asks the stack to plan from the job's observation (:meth:`afsp.stacks.Stack.plan`) and
charges each stage the stack reports (:mod:`afsp.stacks.pipeline`) in the latency model's terms
(:class:`StageTiming`): ``topology``, ``decision`` and ``planning`` (refinement included) by their stage
models, ``uplink`` and ``downlink`` by bytes over the network model, and the model's fixed delay once, before
planning (or at the end, for a stack that reports no planning stage). It is a plain function of the job, so the
simulated-time scheduler calls it inline and the wall-clock scheduler in a worker thread; in wall-clock mode it
also *waits* out the modelled latencies (``wait``), so the result really arrives that late. It never raises: a
fault, a planner without a path or an error in a stage ends the job with ``error`` set.

Injected faults (``afsp.runtime.faults``) act at their stage: ``timeout`` after the uplink (the call hangs),
``garbage`` on the decision (a malformed answer fails the parser on its way to the planner: nothing is
planned), ``planner-fail`` at the start of planning.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from afsp.runtime.faults import GARBAGE_ANSWERS
from afsp.runtime.latency import LatencyModel
from afsp.scenario import Reference, Scenario
from afsp.stacks import FaultKind, JobEnded, Observation, Stack, StackFault, StackResult, as_result
from afsp.stacks.pipeline import DecisionOutcome

log = logging.getLogger(__name__)

JOB_VERSION = 1



@dataclass(frozen=True)
class StageTiming:
    """One stage of one job: the latency charged in the latency model [s] and the wall time it computed [s]."""

    stage: str
    latency_s: float
    compute_s: float


@dataclass(frozen=True)
class SlowJob:
    """A request to the slow layer: the observation it plans from, why it was made, and its seeded draws."""

    job: int
    trigger: str
    observation: Observation
    fault: FaultKind | None
    seed: int
    """Seed of this job's latency samples and injected garbage."""


@dataclass
class SlowOutcome:
    """What a slow job produced: the stack's result, the stages it was charged, and how it ended."""

    job: SlowJob
    result: StackResult = field(default_factory=StackResult)
    stages: list[StageTiming] = field(default_factory=list)
    jpeg_bytes: int | None = None
    """Size of a JPEG of the front camera frame of the same observation (the bandwidth comparison)."""
    injected_invalid: int = 0
    """Malformed answers the ``garbage`` fault injected (on top of the decision maker's own)."""
    error: str | None = None
    hung: bool = False
    """The job never answers (an injected timeout)."""
    dropped: bool = False
    """The answer was computed but never delivered (an injected drop)."""
    observed_fault: FaultKind | None = None
    """A fault of the stack's own (a failed cloud call), counted like an injected one."""

    @property
    def latency_s(self) -> float:
        """Request-to-usable latency [s]: the sum of the stage latencies (infinite when the job hangs)."""
        return math.inf if self.hung else sum(s.latency_s for s in self.stages)

    @property
    def fault(self) -> FaultKind | None:
        return self.observed_fault or self.job.fault

    @property
    def decision(self) -> DecisionOutcome | None:
        return self.result.decision

    @property
    def theta(self):
        return self.result.theta

    @property
    def plan(self):
        return self.result.plan

    @property
    def refine(self) -> dict | None:
        return self.result.refine_summary

    @property
    def uplink_bytes(self) -> int:
        return self.result.uplink_bytes

    @property
    def downlink_bytes(self) -> int:
        return self.result.downlink_bytes

    @property
    def invalid_answers(self) -> int:
        return self.result.invalid_answers + self.injected_invalid

    @property
    def reference(self) -> Reference | None:
        return None if self.error else self.result.reference

    def summary(self) -> dict:
        """A JSON-ready line for the run record."""
        latency = self.latency_s
        return {"job": self.job.job, "trigger": self.job.trigger, "observed_at": round(self.job.observation.time, 6),
                "latency_s": None if math.isinf(latency) else round(latency, 6),
                "fault": self.fault.value if self.fault else None, "error": self.error,
                "directives": [d.value for d in self.decision.directives] if self.decision else None,
                "theta": list(self.theta) if self.theta is not None else None,
                "uplink_bytes": self.uplink_bytes, "jpeg_bytes": self.jpeg_bytes,
                "stages": {s.stage: round(s.latency_s, 6) for s in self.stages}}


def jpeg_size(world: Scenario, obs: Observation, quality: int) -> int | None:
    """Bytes of a JPEG of the front-camera frame of ``obs``, for the bandwidth comparison. Computed after the
    run, not in the slow job: matplotlib renders in C holding the GIL, and on the wall clock that stalled the
    fast loop's thread for up to ≈ 40 ms a frame (a measurement must not load what it measures)."""
    try:
        from afsp.perception.render import jpeg_bytes, render_frame

        return len(jpeg_bytes(render_frame(obs.objects, obs.ego, world.road), quality))
    except Exception as exc:  # noqa: BLE001 - the comparison must never break a run
        log.warning("could not render the front frame for the bandwidth comparison: %r", exc)
        return None




Wait = Callable[[float], object]
"""Blocks for the given seconds (wall clock) — ``threading.Event.wait`` so a run's end can cut it short."""


def _no_wait(_seconds: float) -> None:
    return None


class LatencySink:
    """Charges a job's stages in the latency model's terms, waits them out on the wall clock, and injects the
    job's fault at its stage (module docstring)."""

    def __init__(self, outcome: SlowOutcome, latency: LatencyModel, rng: np.random.Generator,
                 wait: Wait | None, target_speed: float) -> None:
        self.outcome, self.latency, self.rng, self.wait = outcome, latency, rng, wait or _no_wait
        self.target_speed = target_speed
        self._delayed = False
        self._refine_s = 0.0

    def begin(self, stage: str) -> None:
        if stage != "planning":
            return
        self.charge_delay()
        if self.outcome.job.fault is FaultKind.PLANNER_FAIL:
            self.end("planning", 0.0)
            raise JobEnded("planner-fail: the planning stage failed")

    def end(self, stage: str, compute_s: float, *, n_bytes: int = 0, reported_s: float | None = None,
            like: str | None = None) -> None:
        model, fault = self.latency, self.outcome.job.fault
        if stage == "refine":  # refinement is charged with the planning it serves
            self._refine_s += compute_s
            return
        if stage == "uplink":
            self._charge(stage, compute_s, model.network.uplink_s(n_bytes))
            if fault is FaultKind.TIMEOUT:
                raise JobEnded("timeout: the cloud call never answered")
            return
        if stage == "downlink":
            self._charge(stage, compute_s, model.network.downlink_s(n_bytes))
            return
        if stage == "decision":
            compute_s = max(compute_s, reported_s or 0.0)
            self._charge(stage, compute_s, model.decision.latency(compute_s, self.rng))
            if fault is FaultKind.GARBAGE:
                self._garbage()
            return
        if stage == "planning":
            compute_s += self._refine_s
            self._refine_s = 0.0
        kind = like or stage
        stage_model = {"topology": model.topology, "decision": model.decision}.get(kind, model.planning)
        self._charge(stage, compute_s, stage_model.latency(max(compute_s, reported_s or 0.0), self.rng))

    def charge_delay(self) -> None:
        """The model's fixed delay, once per job."""
        if not self._delayed and self.latency.fixed_s > 0:
            self._charge("delay", 0.0, self.latency.fixed_s)
        self._delayed = True

    def _charge(self, stage: str, compute_s: float, latency_s: float) -> None:
        self.outcome.stages.append(StageTiming(stage, latency_s, compute_s))
        if latency_s > compute_s:
            self.wait(latency_s - compute_s)

    def _garbage(self) -> None:
        from afsp.decision import PlanParseError, parse_answer

        answer = GARBAGE_ANSWERS[int(self.rng.integers(len(GARBAGE_ANSWERS)))]
        try:
            parse_answer(answer, self.target_speed)
        except PlanParseError as exc:
            self.outcome.injected_invalid += 1
            raise JobEnded(f"garbage: malformed decision answer ({exc})") from None


@dataclass(frozen=True)
class JobRunner:
    """Runs a run's slow jobs: its stack, latency model, job timeout and target speed."""

    stack: Stack
    latency: LatencyModel
    job_timeout_s: float
    target_speed: float

    def __call__(self, job: SlowJob, wait: Wait | None = None) -> SlowOutcome:
        return run_slow_job(job, self, wait)


def run_slow_job(job: SlowJob, runner: JobRunner, wait: Wait | None = None) -> SlowOutcome:
    """Run one slow job (module docstring)."""
    outcome = SlowOutcome(job)
    sink = LatencySink(outcome, runner.latency, np.random.default_rng(job.seed), wait, runner.target_speed)
    try:
        outcome.result = as_result(runner.stack.plan(job.observation, job=job.job, sink=sink))
        sink.charge_delay()
        if outcome.result.reference is not None:  # every reference carries the time of what it was planned from
            outcome.result.reference = outcome.result.reference.stamped(observed_at=job.observation.time)
        outcome.error = outcome.result.error
    except StackFault as exc:
        outcome.observed_fault = exc.fault
        outcome.error = f"{exc.fault.value}: {exc}"
    except Exception as exc:  # noqa: BLE001 - the slow layer never takes the fast loop down
        log.warning("slow job %d failed: %r", job.job, exc)
        outcome.error = f"error: {exc!r}"
    if job.fault is FaultKind.TIMEOUT:
        outcome.hung = True
        outcome.error = "timeout: the cloud call never answered"
        # A hung call holds its worker until the run ends (or well past the deadline).
        (wait or _no_wait)(2.0 * runner.job_timeout_s)
    elif job.fault is FaultKind.DROP and outcome.error is None:
        outcome.dropped = True
        outcome.error = "drop: the answer never arrived"
    return outcome
