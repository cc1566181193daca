"""The slow pipeline: topology → uplink → decision → planning + refinement → downlink, for one observation.

:func:`run_slow_job` runs one job to completion and reports what it produced and how long each stage took in
the latency model's terms (:class:`StageTiming`). It is a plain function of the job, so the simulated-time
scheduler calls it inline and the wall-clock scheduler in a worker thread; in wall-clock mode it also *waits*
out the modelled latencies (``wait``), so the result really arrives that late. It never raises: a fault, a
planner without a path or an error in a stage ends the job with ``error`` set.

Stages per stack: ``mpc`` has no slow layer; ``astar`` runs planning (vanilla A*) and the network round trip;
``afsp`` runs all stages, with refinement of θ when enabled and θ is not fixed by the caller.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from afsp.planning import ScenarioPlan, SemanticCosts, plan_scenario
from afsp.runtime.config import RefineConfig
from afsp.runtime.faults import GARBAGE_ANSWERS, FaultKind
from afsp.runtime.latency import LatencyModel, StageLatency
from afsp.runtime.observation import Observation, planner_view
from afsp.scenario import Directive, Scenario

log = logging.getLogger(__name__)

JOB_VERSION = 1


@dataclass(frozen=True)
class DecisionOutcome:
    """What the slow layer's decision step hands the planner."""

    directives: tuple[Directive, ...]
    source: str
    speed: float | None = None
    """Reference speed of the plan [m/s] (None: the scenario's target speed)."""
    latency_s: float = 0.0
    """Latency the decision maker reported [s] (local work plus model calls)."""
    uplink_bytes: int = 0
    """Bytes of the topology text sent up for this decision."""
    invalid_answers: int = 0
    fallbacks: int = 0
    verification: str | None = None
    """Outcome of the decision layer's plan verification: verified, repaired, rejected or skipped."""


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
    """What a slow job produced (module docstring)."""

    job: SlowJob
    stages: list[StageTiming] = field(default_factory=list)
    decision: DecisionOutcome | None = None
    plan: ScenarioPlan | None = None
    theta: SemanticCosts | None = None
    refine: dict | None = None
    """``{"accepted", "trials", "theta", "stop_reason"}`` when θ was refined."""
    uplink_bytes: int = 0
    downlink_bytes: int = 0
    jpeg_bytes: int | None = None
    """Size of a JPEG of the front camera frame of the same observation (the bandwidth comparison)."""
    invalid_answers: int = 0
    error: str | None = None
    hung: bool = False
    """The job never answers (an injected timeout)."""
    dropped: bool = False
    """The answer was computed but never delivered (an injected drop)."""
    observed_fault: FaultKind | None = None
    """A real fault of the job (a failed cloud call), counted like an injected one."""

    @property
    def latency_s(self) -> float:
        """Request-to-usable latency [s]: the sum of the stage latencies (infinite when the job hangs)."""
        return math.inf if self.hung else sum(s.latency_s for s in self.stages)

    @property
    def fault(self) -> FaultKind | None:
        return self.observed_fault or self.job.fault

    @property
    def reference(self) -> np.ndarray | None:
        return None if self.error or self.plan is None or self.plan.reference is None else self.plan.reference.samples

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


@dataclass
class PipelineContext:
    """Everything a run's slow jobs share: the world, the stack and its options, the latency model."""

    world: Scenario
    method: str
    seed: int
    theta: SemanticCosts | None
    """Fixed θ (no refinement); None: θ0, refined when refinement is on."""
    guide: tuple[Directive, ...] | None
    decider: str
    decider_options: dict
    latency: LatencyModel
    refine: RefineConfig
    memory_path: Path | None
    move_threshold_m: float
    job_timeout_s: float
    cloud: object | None = None
    """A :class:`~afsp.runtime.cloud.CloudClient`: the slow job then runs on the service."""
    detector_spec: str = "oracle"
    _maker: object | None = None
    _detector: object | None = None

    def maker(self):
        """The decision maker, built once per run (a replay cassette is read once)."""
        if self._maker is None:
            from afsp.decision import make_decision_maker

            options = dict(self.decider_options)
            if self.decider != "rules" and math.isfinite(self.job_timeout_s):
                options.setdefault("budget_s", self.job_timeout_s)  # a model's real waits end with the job
            self._maker = make_decision_maker(self.decider, **options)
        return self._maker

    def detector(self, job: int):
        """The topology detector for a job. The oracle's noise is reseeded per job (job 0 uses the run's seed, so
        a run planned only at the start sees what the one-shot layer saw); a VLM detector is built once."""
        from afsp.perception import OracleDetector

        if self.detector_spec == "oracle":
            return OracleDetector(seed=self.seed if job == 0 else self.seed + 7919 * job)
        if self._detector is None:
            from afsp.perception.detector import make_detector

            self._detector = make_detector(self.detector_spec, road=self.world.road, seed=self.seed)
        return self._detector

    def detector_stats(self) -> dict:
        """For the run record: which detector, and for a VLM how many frames it read and failed to parse."""
        stats: dict = {"detector": self.detector_spec}
        if self._detector is not None:
            stats.update({"detector_frames": int(getattr(self._detector, "frames", 0)),
                          "detector_parse_errors": int(getattr(self._detector, "parse_errors", 0))})
        return stats

    def close(self) -> None:
        close = getattr(self._detector, "close", None)
        if close is not None:
            close()


Wait = Callable[[float], object]
"""Blocks for the given seconds (wall clock) — ``threading.Event.wait`` so a run's end can cut it short."""


def _no_wait(_seconds: float) -> None:
    return None


class _Stages:
    """Charges stage latencies; in wall-clock mode waits out what the model asks beyond the real compute."""

    def __init__(self, outcome: SlowOutcome, rng: np.random.Generator, wait: Wait | None) -> None:
        self.outcome, self.rng, self.wait = outcome, rng, wait or _no_wait

    def charge(self, stage: str, compute_s: float, model: StageLatency | None = None,
               latency_s: float | None = None) -> None:
        latency = latency_s if latency_s is not None else (model or StageLatency()).latency(compute_s, self.rng)
        self.outcome.stages.append(StageTiming(stage, latency, compute_s))
        if latency > compute_s:
            self.wait(latency - compute_s)


def _decide(ctx: PipelineContext, job: SlowJob, outcome: SlowOutcome, stages: _Stages) -> DecisionOutcome | None:
    """Topology, uplink and decision for the AFSP stack; None when the job ends here."""
    world, obs = ctx.world, job.observation
    if ctx.guide is not None:
        return DecisionOutcome(ctx.guide, "guide")
    if ctx.decider == "scenario":
        return DecisionOutcome(world.guide or (), "scenario")
    from afsp.decision import DecisionRequest, PlanParseError, parse_answer

    started = time.perf_counter()
    request = DecisionRequest.from_state(world, list(obs.objects), obs.ego, ctx.detector(job.job))
    stages.charge("topology", time.perf_counter() - started, ctx.latency.topology)
    outcome.uplink_bytes = request.topology.text_bytes
    stages.charge("uplink", 0.0, latency_s=ctx.latency.network.uplink_s(outcome.uplink_bytes))
    if job.fault is FaultKind.TIMEOUT:
        return None
    started = time.perf_counter()
    result = ctx.maker().decide(request)
    compute = time.perf_counter() - started
    # The decision maker's own latency covers replayed model calls, which took no wall time here.
    stages.charge("decision", max(compute, result.latency_s), ctx.latency.decision)
    decision = DecisionOutcome(tuple(result.plan.directives), f"{ctx.decider}:{result.source}",
                               speed=result.plan.reference_speed, latency_s=result.latency_s,
                               uplink_bytes=outcome.uplink_bytes, invalid_answers=result.invalid_answers,
                               fallbacks=int(result.fallback_used), verification=result.verification.status.value)
    outcome.invalid_answers = result.invalid_answers
    if job.fault is FaultKind.GARBAGE:
        answer = GARBAGE_ANSWERS[int(stages.rng.integers(len(GARBAGE_ANSWERS)))]
        try:
            parse_answer(answer, request.target_speed)
        except PlanParseError as exc:
            outcome.invalid_answers += 1
            outcome.decision = decision
            outcome.error = f"garbage: malformed decision answer ({exc})"
            return None
    return decision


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


def _refined_theta(ctx: PipelineContext, scenario: Scenario, directives: tuple[Directive, ...],
                   outcome: SlowOutcome) -> SemanticCosts:
    from afsp.planning import DEFAULT_COSTS

    if ctx.theta is not None:
        return ctx.theta
    if not ctx.refine.enabled or not directives:
        return DEFAULT_COSTS
    try:
        from afsp.planning.refinement import Memory, refine_theta

        memory = Memory.open(ctx.refine.memory or ctx.memory_path) if (ctx.refine.memory or ctx.memory_path) \
            else None
        refined = refine_theta(scenario, directives, ctx.refine.refiner, memory, ctx.refine.max_retries)
    except Exception as exc:  # noqa: BLE001 - a refiner failure falls back to θ0, it does not end the job
        log.warning("refinement failed, planning with the default theta: %r", exc)
        outcome.refine = {"accepted": False, "trials": 0, "theta": list(DEFAULT_COSTS), "error": repr(exc)}
        return DEFAULT_COSTS
    outcome.refine = {"accepted": refined.accepted, "trials": len(refined.trials), "theta": list(refined.theta),
                      "stop_reason": refined.stop_reason}
    return refined.theta


def run_slow_job(job: SlowJob, ctx: PipelineContext, wait: Wait | None = None) -> SlowOutcome:
    """Run one slow job (module docstring)."""
    outcome = SlowOutcome(job)
    stages = _Stages(outcome, np.random.default_rng(job.seed), wait)
    try:
        _run(job, ctx, outcome, stages)
    except Exception as exc:  # noqa: BLE001 - the slow layer never takes the fast loop down
        log.warning("slow job %d failed: %r", job.job, exc)
        outcome.error = f"error: {exc!r}"
    if job.fault is FaultKind.TIMEOUT:
        outcome.hung = True
        outcome.error = "timeout: the cloud call never answered"
        # A hung call holds its worker until the run ends (or well past the deadline).
        (wait or _no_wait)(2.0 * ctx.job_timeout_s)
    elif job.fault is FaultKind.DROP and outcome.error is None:
        outcome.dropped = True
        outcome.error = "drop: the answer never arrived"
    return outcome


def _run_in_cloud(job: SlowJob, ctx: PipelineContext, outcome: SlowOutcome, stages: _Stages) -> None:
    """The whole slow job as one round trip to the service (decision, refinement and planning run there)."""
    from afsp.runtime.cloud import CloudError

    world, obs = ctx.world, job.observation
    scene = planner_view(world, obs, ctx.move_threshold_m)
    guide = ctx.guide if ctx.guide is not None else (tuple(world.guide or ()) if ctx.decider == "scenario" else None)
    request = None
    if ctx.method == "afsp" and guide is None:
        from afsp.decision import DecisionRequest

        request = DecisionRequest.from_state(world, list(obs.objects), obs.ego, ctx.detector(job.job))
    started = time.perf_counter()
    try:
        reply = ctx.cloud.slow(request=request, scenario=scene, guide=guide, theta=ctx.theta,  # type: ignore[attr-defined]
                               refine=ctx.refine.enabled and ctx.theta is None, max_retries=ctx.refine.max_retries,
                               vanilla=ctx.method == "astar")
    except CloudError as exc:
        stages.charge("cloud", time.perf_counter() - started)
        outcome.observed_fault = exc.fault
        outcome.error = f"{exc.fault.value}: {exc}"
        return
    # The latency model decides when the answer is usable: zero (the paper's setting) at once, measured after the
    # real round trip, paper after its modelled LLM latency; the measured round trip is kept as the compute time.
    stages.charge("cloud", reply.stats.rtt_s, ctx.latency.decision if ctx.method == "afsp" else ctx.latency.planning)
    if ctx.latency.fixed_s > 0:
        stages.charge("delay", 0.0, latency_s=ctx.latency.fixed_s)
    value = reply.value
    outcome.uplink_bytes, outcome.downlink_bytes = reply.stats.uplink_bytes, reply.stats.downlink_bytes
    if ctx.method == "afsp":
        decided = value.decision
        outcome.decision = DecisionOutcome(
            tuple(value.directives), f"cloud:{decided.source}" if decided else "cloud:guide",
            speed=decided.plan.reference_speed if decided else None,
            latency_s=decided.latency_s if decided else 0.0, uplink_bytes=outcome.uplink_bytes,
            invalid_answers=decided.invalid_answers if decided else 0,
            fallbacks=int(decided.fallback_used) if decided else 0,
            verification=decided.verification.status.value if decided else None)
    outcome.theta = SemanticCosts(*value.theta) if value.theta is not None else None
    outcome.plan = value.plan.to_scenario_plan(scene)
    if outcome.plan.reference is None:
        outcome.error = f"no path: {outcome.plan.result.reason}"


def _run(job: SlowJob, ctx: PipelineContext, outcome: SlowOutcome, stages: _Stages) -> None:
    world, obs = ctx.world, job.observation
    if ctx.cloud is not None:
        _run_in_cloud(job, ctx, outcome, stages)
        return
    decision: DecisionOutcome | None = None
    if ctx.method == "afsp":
        decision = _decide(ctx, job, outcome, stages)
        if decision is None:
            return
        outcome.decision = decision
    else:
        stages.charge("uplink", 0.0, latency_s=ctx.latency.network.uplink_s(0))
        if job.fault is FaultKind.TIMEOUT:
            return
    if ctx.latency.fixed_s > 0:
        stages.charge("delay", 0.0, latency_s=ctx.latency.fixed_s)
    started = time.perf_counter()
    if job.fault is FaultKind.PLANNER_FAIL:
        stages.charge("planning", time.perf_counter() - started, ctx.latency.planning)
        outcome.error = "planner-fail: the planning stage failed"
        return
    scenario = planner_view(world, obs, ctx.move_threshold_m)
    if ctx.method == "astar":
        plan = plan_scenario(scenario, vanilla=True)
    else:
        assert decision is not None
        theta = _refined_theta(ctx, scenario, decision.directives, outcome)
        outcome.theta = theta
        plan = plan_scenario(scenario, decision.directives, theta, vanilla=not decision.directives,
                             speed=decision.speed)
    stages.charge("planning", time.perf_counter() - started, ctx.latency.planning)
    outcome.plan = plan
    if plan.reference is None:
        outcome.error = f"no path: {plan.result.reason}"
        return
    # The reference goes down as float32 samples [x, y, psi, kappa, v].
    outcome.downlink_bytes = int(plan.reference.samples.astype(np.float32).nbytes)
    stages.charge("downlink", 0.0, latency_s=ctx.latency.network.downlink_s(outcome.downlink_bytes))
