"""The one slow pipeline: decide → θ → plan, in named stages.

Stages, in order (each reported to a :class:`StageSink` when it ends):

| stage | what it computes | reported |
| --- | --- | --- |
| ``topology`` | the decision request (the detector's topology graph) from the observation | compute time |
| ``uplink`` | nothing: the request goes up | bytes of the topology text (0 without one) |
| ``decision`` | the decision maker's directives and style | compute time, and the latency the maker reported |
| ``refine`` | θ tuned by the refiner (only with :class:`RefinedTheta` and directives) | compute time |
| ``planning`` | the Semantic-Guided (or vanilla) A* and the smooth reference | compute time |
| ``downlink`` | nothing: the reference comes down | bytes of the reference as float32 samples |

A sink is told ``begin("planning")`` before θ is chosen, so whoever runs the pipeline can act there (the
runtime adds its fixed delay and injects planner faults there). Who runs it decides what a stage costs: the
runtime charges latencies by stage (:mod:`afsp.runtime.slow`), the service fills its timings
(:mod:`afsp.service.engine`). A sink may end the job early by raising :class:`JobEnded`; the pipeline then
returns what it has, with ``error`` set. Directives come from a fixed guide, or from the decision maker given a
request (or a way to make one, which is then the topology stage); the vanilla pipeline (the A* stack) plans
without directives. The reference runs at the plan's style speed, else the scene's target speed
(:func:`afsp.planning.reference_speed`, the one place that rule lives).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from afsp.decision import DecisionRequest, DecisionResult
from afsp.planning import (
    DEFAULT_COSTS,
    PlannerParams,
    ScenarioPlan,
    SemanticCosts,
    plan_scenario,
    reference_speed,
)
from afsp.planning.refinement import RefinementOutcome
from afsp.planning.scenario_plan import Tracking
from afsp.scenario import Directive, Reference, Scenario

log = logging.getLogger(__name__)

STAGES = ("topology", "uplink", "decision", "refine", "planning", "downlink")


class JobEnded(Exception):
    """Raised by a sink to end a job at a stage; ``reason`` becomes the result's error."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


class StageSink(Protocol):
    """Receives the pipeline's stages (module docstring)."""

    def begin(self, stage: str) -> None: ...

    def end(self, stage: str, compute_s: float, *, n_bytes: int = 0, reported_s: float | None = None,
            like: str | None = None) -> None:
        """``stage`` took ``compute_s`` of wall time (and moved ``n_bytes``; its maker reported ``reported_s``);
        ``like`` names a stage of :data:`STAGES` whose latency model a stage of another name is charged by."""


class NullSink:
    """A sink that charges nothing (a plain call of the pipeline)."""

    def begin(self, stage: str) -> None:
        return None

    def end(self, stage: str, compute_s: float, *, n_bytes: int = 0, reported_s: float | None = None,
            like: str | None = None) -> None:
        return None


NULL_SINK = NullSink()


@dataclass(frozen=True)
class DecisionOutcome:
    """What the decision stage hands the planner."""

    directives: tuple[Directive, ...]
    source: str
    speed: float | None = None
    """The plan's style speed [m/s] (None: the scene's target speed)."""
    latency_s: float = 0.0
    """Latency the decision maker reported [s] (local work plus model calls)."""
    uplink_bytes: int = 0
    """Bytes of the topology text sent up for this decision."""
    invalid_answers: int = 0
    fallbacks: int = 0
    verification: str | None = None
    """Outcome of the decision layer's plan verification: verified, repaired, rejected or skipped."""

    @classmethod
    def of(cls, result: DecisionResult, source: str, uplink_bytes: int = 0) -> DecisionOutcome:
        return cls(tuple(result.plan.directives), source, speed=result.plan.reference_speed,
                   latency_s=result.latency_s, uplink_bytes=uplink_bytes, invalid_answers=result.invalid_answers,
                   fallbacks=int(result.fallback_used), verification=result.verification.status.value)


@dataclass(frozen=True)
class FixedTheta:
    """Plan with this θ."""

    theta: SemanticCosts = DEFAULT_COSTS


@dataclass(frozen=True)
class RefinedTheta:
    """Let a refiner choose θ for each job's scene and directives (θ0 when it fails or there are none)."""

    refine: Callable[[Scenario, tuple[Directive, ...]], RefinementOutcome]


ThetaPolicy = FixedTheta | RefinedTheta


@dataclass
class StackResult:
    """What one slow job of a stack produced."""

    reference: Reference | None = None
    """The reference to track (None: no path, or the job ended early)."""
    plan: ScenarioPlan | None = None
    decision: DecisionOutcome | None = None
    decision_result: DecisionResult | None = None
    """The decision maker's full answer (what the service sends back)."""
    theta: SemanticCosts | None = None
    """The θ the Semantic-Guided A* planned with (None: no semantic planning)."""
    refinement: RefinementOutcome | None = None
    refine_error: str | None = None
    uplink_bytes: int = 0
    downlink_bytes: int = 0
    invalid_answers: int = 0
    speed: float | None = None
    """The speed [m/s] the reference runs at (the local reference uses it too while the cloud one is unused)."""
    error: str | None = None

    @property
    def refine_summary(self) -> dict | None:
        """``{"accepted", "trials", "theta", "stop_reason"}`` when θ was refined (or its error)."""
        if self.refinement is not None:
            r = self.refinement
            return {"accepted": r.accepted, "trials": len(r.trials), "theta": list(r.theta),
                    "stop_reason": r.stop_reason}
        if self.refine_error is not None:
            return {"accepted": False, "trials": 0, "theta": list(DEFAULT_COSTS), "error": self.refine_error}
        return None


def reference_bytes(reference: Reference) -> int:
    """Bytes of a reference sent as float32 samples (the downlink)."""
    return int(reference.as_array().astype(np.float32).nbytes)


class SlowPipeline:
    """decide → θ → plan (module docstring). ``decide`` is the decision maker's call (None when directives are
    always given); ``theta`` the θ policy; ``vanilla`` plans without directives (the A* stack)."""

    def __init__(self, *, decide: Callable[[DecisionRequest], DecisionResult] | None = None,
                 theta: ThetaPolicy = FixedTheta(), vanilla: bool = False, source: str = "",
                 planner: PlannerParams = PlannerParams()) -> None:
        self.decide, self.theta, self.vanilla, self.planner = decide, theta, vanilla, planner
        self.source = source
        """Prefix of the decision source in the result (e.g. the decider's name)."""

    def run(self, scene: Scenario, *, guide: Sequence[Directive] | None = None, guide_source: str = "guide",
            request: DecisionRequest | None = None, observe: Callable[[], DecisionRequest] | None = None,
            sink: StageSink = NULL_SINK, source: str = "planner", tracking: Tracking | None = None) -> StackResult:
        """Plan ``scene``. Directives: ``guide`` when given, else the decision on ``request`` (or on the request
        ``observe`` makes); the reference is stamped with ``source``. ``tracking``: where the reference the ego
        follows is (a lane change it is part of the way through is continued)."""
        result = StackResult()
        try:
            self._run(scene, guide, guide_source, request, observe, sink, source, result, tracking)
        except JobEnded as ended:
            result.error = ended.reason
        return result

    def _run(self, scene: Scenario, guide: Sequence[Directive] | None, guide_source: str,
             request: DecisionRequest | None, observe: Callable[[], DecisionRequest] | None, sink: StageSink,
             source: str, result: StackResult, tracking: Tracking | None = None) -> None:
        directives: tuple[Directive, ...] = ()
        if not self.vanilla and guide is None and request is None:
            if observe is None:
                raise ValueError("slow pipeline: expected a guide, a decision request or a way to observe one")
            started = time.perf_counter()
            request = observe()
            sink.end("topology", time.perf_counter() - started)
            result.uplink_bytes = request.topology.text_bytes
        sink.end("uplink", 0.0, n_bytes=result.uplink_bytes)
        if self.vanilla:
            pass
        elif guide is not None:
            directives = tuple(guide)
            result.decision = DecisionOutcome(directives, guide_source)
        else:
            if self.decide is None:
                raise ValueError("slow pipeline: a decision request needs a decision maker")
            started = time.perf_counter()
            answer = self.decide(request)  # type: ignore[arg-type]
            compute = time.perf_counter() - started
            result.decision_result = answer
            result.decision = DecisionOutcome.of(answer, f"{self.source}:{answer.source}" if self.source
                                                 else answer.source, result.uplink_bytes)
            result.invalid_answers = answer.invalid_answers
            directives = result.decision.directives
            # The maker's own latency covers replayed model calls, which took no wall time here.
            sink.end("decision", compute, reported_s=answer.latency_s)
        sink.begin("planning")
        result.speed = reference_speed(result.decision.speed if result.decision else None, scene)
        # θ is refined for the plan that is driven: the refiner's trials plan at the style's speed too (the grid's
        # cells, lane-change spans and arrival times all depend on it).
        at_speed = scene if result.speed == scene.target_speed else scene.with_changes(target_speed=result.speed)
        theta = None if self.vanilla else self._theta(at_speed, directives, result, sink)
        result.theta = theta
        started = time.perf_counter()
        plan = plan_scenario(scene, directives, theta or DEFAULT_COSTS, vanilla=not directives,
                             speed=result.speed, params=self.planner, tracking=tracking)
        sink.end("planning", time.perf_counter() - started)
        result.plan = plan
        if plan.reference is None:
            result.error = f"no path: {plan.result.reason}"
            return
        result.reference = plan.reference.stamped(source=source)
        result.downlink_bytes = reference_bytes(plan.reference)
        sink.end("downlink", 0.0, n_bytes=result.downlink_bytes)

    def _theta(self, scene: Scenario, directives: tuple[Directive, ...], result: StackResult,
               sink: StageSink) -> SemanticCosts:
        policy = self.theta
        if isinstance(policy, FixedTheta):
            return policy.theta
        if not directives:
            return DEFAULT_COSTS
        started = time.perf_counter()
        try:
            result.refinement = policy.refine(scene, directives)
            return result.refinement.theta
        except Exception as exc:  # noqa: BLE001 - a refiner failure plans with θ0, it does not end the job
            log.warning("refinement failed, planning with the default theta: %s", type(exc).__name__)
            result.refine_error = f"{type(exc).__name__}: {exc}"[:300]
            return DEFAULT_COSTS
        finally:
            sink.end("refine", time.perf_counter() - started)
