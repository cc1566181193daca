"""What the service computes, free of HTTP: decide, plan, refine and the whole slow job, on shared state.

The slow job is one call of the slow pipeline (:mod:`afsp.stacks.pipeline`), the same code the in-process
stacks run — decide on the topology, refine θ on the planner's scene unless θ is fixed, plan at the plan's
reference speed — so a vehicle that sends the scene it would have planned on gets the same reference from the
service as from a local call. Its stages fill the reply's timings.

Shared memory. All clients of one service refine against one :class:`SharedMemory`: the library's SQLite store
(WAL journal, one ``BEGIN IMMEDIATE`` transaction per write, so several processes may write) with, in addition,
one writer at a time inside this process, so concurrent requests never queue on SQLite's busy timeout.

Rebuilding the scene from a topology (:func:`scenario_from_request`): the ego at x = 0 in its lane with its
offset and heading; the goal ``goal_distance`` ahead in the goal lane; the road ``goal_distance`` + 30 m long.
Each node is placed on the road by :func:`afsp.decision.scene.perceive` (ego-polar → along-road s and world
y) with its category's typical footprint (:func:`afsp.decision.scene.typical_size`); vehicles become boxes
aligned with the road, static and dynamic objects circles of radius max(length, width)/2, all at rest (the
topology has no velocities). Objects behind the ego, beyond the road's end or off its lateral edges are
dropped (the scenario model refuses obstacles off the road).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from afsp.decision import DecisionMaker, DecisionRequest, DecisionResult, make_decision_maker
from afsp.decision.scene import RoadContext, perceive
from afsp.planning import DEFAULT_COSTS, PlannerParams, ScenarioPlan, SemanticCosts, plan_scenario
from afsp.planning.refinement import Memory, MemoryRow, RefinementOutcome, refine_theta, scene_features
from afsp.planning.refinement.agent import LLMConfig
from afsp.planning.refinement.refiners import Refiner, make_refiner
from afsp.scenario import Directive, ObjectKind, Scenario, category_kind
from afsp.service.models import (
    NearestReply,
    PlanBody,
    PlanReply,
    RefineBody,
    RefineOutcomeModel,
    RefineReply,
    SlowBody,
    SlowReply,
    SlowTiming,
    theta_of,
)
from afsp.stacks import FixedTheta, RefinedTheta, SlowPipeline, ThetaPolicy

log = logging.getLogger(__name__)

ROAD_TAIL_M = 30.0
"""Road beyond the goal [m] in a scene rebuilt from a topology."""


class SharedMemory(Memory):
    """The library's memory with one writer at a time in this process (module docstring)."""

    def __init__(self, path: Path) -> None:
        super().__init__(path)
        self._write_lock = threading.Lock()

    @classmethod
    def open_shared(cls, path: str | Path) -> SharedMemory:
        opened = Memory.open(path)
        return cls(opened.path)

    def add_many(self, rows: Iterable[MemoryRow]) -> list[int]:
        with self._write_lock:
            return super().add_many(rows)


def scenario_from_request(request: DecisionRequest, name: str = "topology") -> Scenario:
    """The planner's scene rebuilt from a topology and its road context (module docstring)."""
    road = RoadContext(ego_lane=request.ego_lane, lanes=request.lanes, lane_width=request.lane_width,
                       goal_lane=request.goal_lane, goal_distance=request.goal_distance,
                       ego_offset=request.ego_offset, ego_heading=request.ego_heading,
                       ego_length=request.ego_length, ego_width=request.ego_width)
    length = request.goal_distance + ROAD_TAIL_M
    width = request.lane_width
    y_min, y_max = -0.5 * width, (request.lanes - 0.5) * width
    obstacles = []
    for obj in perceive(request.topology, road):
        if not (0.0 <= obj.s <= length and y_min <= obj.y <= y_max):
            continue
        if category_kind(obj.category) is ObjectKind.VEHICLE:
            obstacles.append({"category": obj.category, "x": obj.s, "y": obj.y, "length": obj.length,
                              "width": obj.width})
        else:
            obstacles.append({"category": obj.category, "x": obj.s, "y": obj.y,
                              "radius": 0.5 * max(obj.length, obj.width)})
    return Scenario.model_validate({
        "name": request.scene or name,
        "road": {"length": length, "lanes": request.lanes, "lane_width": width},
        "ego": {"lane": request.ego_lane, "x": 0.0, "y": request.ego_lane * width + request.ego_offset,
                "heading": request.ego_heading, "length": request.ego_length, "width": request.ego_width},
        "goal": {"lane": request.goal_lane, "x": request.goal_distance},
        "target_speed": request.target_speed,
        "obstacles": obstacles,
    })


class _TimingSink:
    """Fills a reply's timings from the pipeline's stages."""

    FIELDS = {"decision": "decide_ms", "refine": "refine_ms", "planning": "plan_ms"}

    def __init__(self, timing: SlowTiming) -> None:
        self.timing = timing

    def begin(self, stage: str) -> None:
        return None

    def end(self, stage: str, compute_s: float, *, n_bytes: int = 0, reported_s: float | None = None,
            like: str | None = None) -> None:
        name = self.FIELDS.get(stage)
        if name is not None:
            setattr(self.timing, name, getattr(self.timing, name) + 1e3 * compute_s)


def outcome_model(outcome: RefinementOutcome) -> RefineOutcomeModel:
    return RefineOutcomeModel.model_validate(outcome.to_json())


@dataclass
class Counters:
    """Domain counters of the service (the HTTP ones live in :mod:`afsp.service.metrics`)."""

    decisions: int = 0
    llm_fallbacks: int = 0
    invalid_answers: int = 0
    backend_errors: int = 0
    sources: dict[str, int] = field(default_factory=dict)
    plans: int = 0
    no_path: int = 0
    refinements: int = 0
    refine_accepted: int = 0
    refine_trials: int = 0
    refine_errors: int = 0
    memory_saves: int = 0
    lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def to_json(self) -> dict:
        with self.lock:
            return {"decisions": self.decisions, "llm_fallbacks": self.llm_fallbacks,
                    "invalid_answers": self.invalid_answers, "backend_errors": self.backend_errors,
                    "decision_sources": dict(self.sources), "plans": self.plans, "no_path": self.no_path,
                    "refinements": self.refinements, "refine_accepted": self.refine_accepted,
                    "refine_trials": self.refine_trials, "refine_errors": self.refine_errors,
                    "memory_saves": self.memory_saves}


class Engine:
    """The service's decision maker, refiner and shared memory (one per service process)."""

    def __init__(self, decider: str = "rules", decider_options: dict | None = None, refiner: str = "rules",
                 memory: SharedMemory | None = None, refiner_llm: LLMConfig | None = None) -> None:
        self.decider_name = decider
        self.maker: DecisionMaker = make_decision_maker(decider, **(decider_options or {}))
        self.refiner_name = refiner
        self._refiner: Refiner = make_refiner(refiner, refiner_llm)
        self.memory = memory
        self.counters = Counters()

    # ---- decide ------------------------------------------------------------------------------------------------

    def decide(self, request: DecisionRequest) -> DecisionResult:
        result = self.maker.decide(request)
        c = self.counters
        with c.lock:
            c.decisions += 1
            c.llm_fallbacks += int(result.fallback_used)
            c.invalid_answers += result.invalid_answers
            c.backend_errors += result.backend_errors
            c.sources[result.source] = c.sources.get(result.source, 0) + 1
        return result

    # ---- plan --------------------------------------------------------------------------------------------------

    @staticmethod
    def scene_of(body: PlanBody) -> Scenario:
        if body.scenario is not None:
            return body.scenario
        assert body.request is not None
        return scenario_from_request(body.request.decision_request())

    def plan(self, scenario: Scenario, directives: Sequence[Directive] | None, theta: SemanticCosts | None,
             *, vanilla: bool = False, heuristic: str = "default", speed: float | None = None,
             planner: PlannerParams = PlannerParams()) -> PlanReply:
        return self._counted(plan_scenario(scenario, directives, theta or DEFAULT_COSTS, vanilla=vanilla,
                                           heuristic=heuristic, speed=speed,  # type: ignore[arg-type]
                                           params=planner))

    def _counted(self, plan: ScenarioPlan) -> PlanReply:
        with self.counters.lock:
            self.counters.plans += 1
            self.counters.no_path += int(plan.reference is None)
        return PlanReply.from_plan(plan)

    def plan_body(self, body: PlanBody) -> PlanReply:
        return self.plan(self.scene_of(body), body.directives, theta_of(body.theta), vanilla=body.vanilla,
                         heuristic=body.heuristic, speed=body.speed, planner=body.planner())

    # ---- refine ------------------------------------------------------------------------------------------------

    def refine(self, scenario: Scenario, directives: Sequence[Directive] | None, max_retries: int,
               planner: PlannerParams = PlannerParams()) -> RefinementOutcome:
        outcome = refine_theta(scenario, tuple(directives) if directives is not None else None, self._refiner,
                               self.memory, max_retries, planner=planner)
        with self.counters.lock:
            self.counters.refinements += 1
            self.counters.refine_accepted += int(outcome.accepted)
            self.counters.refine_trials += len(outcome.trials)
            self.counters.memory_saves += int(outcome.saved)
        return outcome

    def refine_body(self, body: RefineBody) -> RefineReply:
        scenario = self.scene_of(body)
        planner = body.planner()
        outcome = self.refine(scenario, body.directives, body.max_retries, planner)
        plan = self.plan(scenario, outcome.guidance, outcome.theta, heuristic=body.heuristic, speed=body.speed,
                         planner=planner)
        return RefineReply(outcome=outcome_model(outcome), plan=plan)

    # ---- the whole slow job ------------------------------------------------------------------------------------

    def slow(self, body: SlowBody) -> SlowReply:
        """Decide, refine and plan with the slow pipeline (module docstring)."""
        started = time.perf_counter()
        timing = SlowTiming()
        scenario = body.scenario
        request = body.request.decision_request() if body.request is not None else None
        if scenario is None:
            assert request is not None
            scenario = scenario_from_request(request)
        theta, planner = theta_of(body.theta), body.planner()
        if theta is not None or not body.refine:
            policy: ThetaPolicy = FixedTheta(theta or DEFAULT_COSTS)
        else:
            policy = RefinedTheta(lambda scene, directives: self.refine(scene, directives, body.max_retries, planner))
        pipeline = SlowPipeline(decide=self.decide, theta=policy, vanilla=body.vanilla, planner=planner)
        result = pipeline.run(scenario, guide=body.guide, request=None if body.guide is not None else request,
                              sink=_TimingSink(timing), tracking=body.tracked())
        assert result.plan is not None  # the service's sink never ends a job early
        if result.refine_error is not None:
            with self.counters.lock:
                self.counters.refine_errors += 1
        plan = self._counted(result.plan)  # type: ignore[arg-type]
        timing.total_ms = 1e3 * (time.perf_counter() - started)
        directives = result.decision.directives if result.decision is not None else ()
        return SlowReply(decision=result.decision_result, directives=list(directives),
                         theta=tuple(result.theta) if directives and result.theta is not None else None,
                         refine=outcome_model(result.refinement) if result.refinement is not None else None,
                         refine_error=result.refine_error, plan=plan, timing=timing)

    # ---- memory ------------------------------------------------------------------------------------------------

    def nearest(self, scenario: Scenario, guidance: Sequence[Directive]) -> NearestReply:
        features = scene_features(scenario)
        found = self.memory.nearest(features, guidance) if self.memory is not None else None
        values = features.to_json()
        if found is None:
            return NearestReply(found=False, features=values)
        row, distance = found
        return NearestReply(found=True, row=row.to_json(), distance=distance, features=values)
