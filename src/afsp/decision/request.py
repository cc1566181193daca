"""What a decision maker is asked (:class:`DecisionRequest`) and what it answers (:class:`DecisionResult`).

Every decision maker — the offline rules, an OpenAI-compatible LLM, a replayed cassette — sits behind the
:class:`DecisionMaker` protocol; the runtime and the experiments know them only through it.
"""

from __future__ import annotations

from enum import StrEnum
from typing import TYPE_CHECKING, Literal, Protocol

from pydantic import BaseModel, ConfigDict, Field, model_validator

from afsp.decision.plan import DrivePlan
from afsp.decision.scene import RoadContext
from afsp.perception.topology import TopologyGraph
from afsp.scenario.limits import MAX_SPEED_MPS

if TYPE_CHECKING:
    from afsp.perception.detector import Detector
    from afsp.scenario.model import Scenario
    from afsp.scenario.state import ObjectState, VehicleState

RESULT_VERSION = 1


class DecisionRequest(BaseModel):
    """The topology graph plus the road, ego and goal context a decision needs (world conventions, SI)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    topology: TopologyGraph
    ego_lane: int = Field(ge=0)
    lanes: int = Field(ge=1)
    lane_width: float = Field(gt=0.0, description="[m]")
    goal_lane: int = Field(ge=0)
    goal_distance: float = Field(gt=0.0, description="goal distance ahead of the ego along the road [m]")
    target_speed: float = Field(gt=0.0, description="[m/s]")
    ego_offset: float = Field(0.0, description="ego lateral offset from its lane centre [m], positive left")
    ego_heading: float = Field(0.0, description="ego heading relative to the road [rad]")
    ego_length: float = Field(5.0, gt=0.0, description="[m]")
    ego_width: float = Field(2.0, gt=0.0, description="[m]")
    ego_speed: float = Field(0.0, ge=0.0, le=MAX_SPEED_MPS, allow_inf_nan=False,
                             description="ego speed now [m/s]: turns the topology's relative speeds into "
                                         "ground speeds (used only when an object moves)")
    sample: int = Field(0, ge=0, description="index of a repeated sample of the same scene (replay key)")
    scene: str = Field("", description="a label for logs and records")

    @model_validator(mode="after")
    def _lanes(self) -> DecisionRequest:
        if self.ego_lane >= self.lanes:
            raise ValueError(f"ego_lane: expected a lane index 0..{self.lanes - 1}, got {self.ego_lane}")
        if self.goal_lane >= self.lanes:
            raise ValueError(f"goal_lane: expected a lane index 0..{self.lanes - 1}, got {self.goal_lane}")
        return self

    @property
    def topology_text(self) -> str:
        return self.topology.to_text()

    def road(self) -> RoadContext:
        return RoadContext(ego_lane=self.ego_lane, lanes=self.lanes, lane_width=self.lane_width,
                           goal_lane=self.goal_lane, goal_distance=self.goal_distance,
                           ego_offset=self.ego_offset, ego_heading=self.ego_heading,
                           ego_length=self.ego_length, ego_width=self.ego_width,
                           ego_speed=self.ego_speed, plan_speed=self.target_speed)

    @classmethod
    def from_state(cls, scenario: Scenario, objects: list[ObjectState], ego: VehicleState,
                   detector: Detector, *, sample: int = 0) -> DecisionRequest:
        """A request from simulator truth: the detector builds the topology, the road comes from the scenario.

        The ego lane is the lane nearest to the ego's lateral position; the goal distance is measured from the
        ego's x (at least 1 m, so a request can still be made at the goal).
        """
        width = scenario.road.lane_width
        lane = min(max(round(ego.y / width), 0), scenario.road.lanes - 1)
        return cls(topology=detector.detect(objects, ego), ego_lane=lane, lanes=scenario.road.lanes,
                   lane_width=width, goal_lane=scenario.goal.lane,
                   goal_distance=max(scenario.goal.x - ego.x, 1.0), target_speed=scenario.target_speed,
                   ego_offset=ego.y - lane * width, ego_heading=ego.psi, ego_length=scenario.ego.length,
                   ego_width=scenario.ego.width, ego_speed=min(max(ego.v, 0.0), MAX_SPEED_MPS),
                   sample=sample, scene=scenario.name)

    @classmethod
    def from_scenario(cls, scenario: Scenario, detector: Detector | None = None, *, sample: int = 0,
                      ego_x: float | None = None, ego_lane: int | None = None) -> DecisionRequest:
        """A request at the scenario's start (or with the ego moved to ``ego_x``/``ego_lane``).

        Without a detector a noise-free oracle detector with the default camera is used.
        """
        from afsp.perception.detector import (
            NoiseModel,
            OracleDetector,
            ego_from_scenario,
            objects_from_scenario,
        )

        detector = detector or OracleDetector(noise=NoiseModel.none())
        return cls.from_state(scenario, objects_from_scenario(scenario),
                              ego_from_scenario(scenario, ego_x, ego_lane), detector, sample=sample)


class TokenUsage(BaseModel):
    model_config = ConfigDict(extra="forbid")

    prompt_tokens: int = 0
    completion_tokens: int = 0
    total_tokens: int = 0

    def __add__(self, other: TokenUsage) -> TokenUsage:
        return TokenUsage(prompt_tokens=self.prompt_tokens + other.prompt_tokens,
                          completion_tokens=self.completion_tokens + other.completion_tokens,
                          total_tokens=self.total_tokens + other.total_tokens)


class VerificationStatus(StrEnum):
    VERIFIED = "verified"
    """The plan passed every check unchanged."""
    REPAIRED = "repaired"
    """The plan passed after repairs (recorded)."""
    REJECTED = "rejected"
    """No repair made it pass; the caller falls back."""
    SKIPPED = "skipped"
    """Verification was switched off."""


class Repair(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    action: Literal["drop", "reorder", "restyle"]
    index: int | None = Field(None, description="index of the directive dropped or moved first (0-based)")
    reason: str


class VerificationReport(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    status: VerificationStatus
    repairs: tuple[Repair, ...] = ()
    reasons: tuple[str, ...] = Field((), description="why the plan as given failed (empty when verified)")


class DecisionResult(BaseModel):
    """A decision with the bookkeeping the run record needs."""

    model_config = ConfigDict(extra="forbid")

    version: Literal[1] = RESULT_VERSION
    plan: DrivePlan
    backend: str = Field(description="the decision maker asked: rules, openai or replay")
    source: Literal["rules", "llm", "rules-fallback"] = Field(description="who produced the plan used")
    model: str | None = None
    prompt_version: str | None = None
    latency_s: float = Field(description="decision latency [s]: local work plus model calls (as recorded "
                                         "for replayed ones)")
    invalid_answers: int = 0
    repair_attempts: int = 0
    backend_errors: int = 0
    fallback_used: bool = False
    fallback_reason: str | None = None
    verification: VerificationReport
    usage: TokenUsage = TokenUsage()
    errors: tuple[str, ...] = ()
    raw_answer: str | None = None

    @property
    def directives(self) -> tuple:
        return self.plan.directives


class DecisionMaker(Protocol):
    """Turns a request into a DrivePlan. ``decide`` never raises for a bad model answer or a network fault."""

    name: str

    def decide(self, request: DecisionRequest) -> DecisionResult: ...
