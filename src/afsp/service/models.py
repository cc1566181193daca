"""Request and response bodies of the cloud service (API version 1).

The bodies reuse the library's own pydantic models wherever one exists — :class:`~afsp.decision.DecisionRequest`
(topology + ego + road + goal), :class:`~afsp.decision.DecisionResult`, :class:`~afsp.scenario.Scenario`,
:class:`~afsp.decision.DrivePlan` — and add typed wrappers only where the library has a dataclass (plans,
refinement outcomes) or where the network needs more than the library does:

* :class:`DecideBody` is a :class:`DecisionRequest` whose ``topology`` may also be the paper's text form;
* every body refuses non-finite numbers (JSON has none, but Python's parser accepts ``NaN``/``Infinity``),
  free-text labels that could carry prompt text into an LLM (scene names are identifiers, at most 64
  characters), and sizes that would turn one request into minutes of work: every number and size has the range
  of :mod:`afsp.scenario.limits` (lanes, lane width, goal distance — :data:`MAX_ROWS` grid rows on every
  path, a scene sent or one rebuilt from a topology —, speeds, sizes, :data:`MAX_OBJECTS` objects, strings and
  lists), the same ranges a scenario file has.

Where the planner's scene comes from (:func:`afsp.service.engine.planner_scenario`): either the vehicle sends it
(``scenario``: its map with the ego and the observed objects where it saw them — the same
:class:`~afsp.scenario.Scenario` the in-process runtime plans on, so both give the same reference), or the
service rebuilds it from the topology alone (``request``): the ego at x = 0, the goal ``goal_distance`` ahead,
every node placed on the road from its polar coordinates with its category's typical footprint.
"""

from __future__ import annotations

import math
import re
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from afsp.decision import DecisionRequest, DecisionResult
from afsp.perception import TopologyGraph, parse_topology
from afsp.planning import (
    LaneGrid,
    PlannerParams,
    PlanResult,
    ReferenceTrajectory,
    ScenarioPlan,
    build_grid,
    planner_params,
)
from afsp.planning.scenario_plan import Tracking
from afsp.planning.semantic_astar import Category, Move, Realization, SemanticCosts
from afsp.scenario import Directive, Scenario
from afsp.scenario import limits as L
from afsp.scenario.model import GridSpec
from afsp.stacks.builtin import astar_planner

API_VERSION = 1
MAX_OBJECTS = L.MAX_OBSTACLES
"""Most topology nodes or scenario obstacles one request may carry."""
MAX_ROWS = L.MAX_ROWS
"""Most grid rows a planning request may ask for (6 km of road at 3 m cells)."""
MAX_GOAL_DISTANCE_M = MAX_ROWS * GridSpec().cell_length
"""Farthest goal of a topology request [m]: a scene rebuilt from it is planned on the default cells, so this is
:data:`MAX_ROWS` rows too."""
MAX_RETRIES = 10
"""Most re-plans a refinement request may ask for."""
LABEL = re.compile(r"^[A-Za-z0-9_.:\-]{0,64}$")
"""What a scene label or scenario name may be: an identifier, so no prompt text can ride in it."""


def refuse_non_finite(data: Any) -> Any:
    """``data`` unchanged, or a ValueError naming the first NaN or infinity in it (the one check every body
    that arrives from the network passes, before field validation)."""
    where = _non_finite(data, "")
    if where:
        raise ValueError(f"{where}: expected a finite number, got NaN or Infinity")
    return data


def _non_finite(value: Any, path: str) -> str | None:
    """The path of the first non-finite float in a raw JSON value, or None."""
    if isinstance(value, float) and not math.isfinite(value):
        return path or "(body)"
    if isinstance(value, dict):
        for key, item in value.items():
            found = _non_finite(item, f"{path}.{key}" if path else str(key))
            if found:
                return found
    elif isinstance(value, list | tuple):
        for index, item in enumerate(value):
            found = _non_finite(item, f"{path}[{index}]")
            if found:
                return found
    return None


def _check_label(value: str, field: str) -> str:
    if not LABEL.fullmatch(value):
        raise ValueError(f"{field}: expected an identifier of at most 64 characters (letters, digits, _ . : -), "
                         f"got {value[:40]!r}{'…' if len(value) > 40 else ''}")
    return value


def _builtin_or_object(value: Any) -> Any:
    """``"paper-s1"`` for the built-in scenario of that name, so a first request need not spell out a whole
    scenario. Only built-in names: a string is never read as a path on the service's machine."""
    if not isinstance(value, str):
        return value
    from afsp.scenario import builtin_names, load_scenario

    if value not in builtin_names():
        raise ValueError(f"expected a scenario object or a built-in scenario name ({', '.join(builtin_names())}), "
                         f"got {value[:40]!r}")
    return load_scenario(value)


SCENARIO_HELP = "the planner's scene: a Scenario object or the name of a built-in scenario such as paper-s1"


def _check_scenario(scenario: Scenario) -> Scenario:
    # Sizes, numbers and grid rows are the scenario model's own checks (afsp.scenario.limits); the service adds
    # what keeps text out of an LLM's prompt.
    _check_label(scenario.name, "scenario.name")
    if len(scenario.description) > 500:
        raise ValueError("scenario.description: expected at most 500 characters")
    # The description is free text that no planner needs; dropping it keeps it out of any LLM prompt.
    return scenario.with_changes(description="") if scenario.description else scenario


class _Body(BaseModel):
    """Base of every request body: unknown keys and non-finite numbers are refused."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    _finite = model_validator(mode="before")(classmethod(lambda cls, data: refuse_non_finite(data)))


class DecideBody(DecisionRequest):
    """A :class:`DecisionRequest`; ``topology`` may be the JSON form or the paper's text form (one line per
    object). The scene label is an identifier; sizes are bounded (module docstring)."""

    topology: TopologyGraph | str = Field(  # type: ignore[assignment]
        description="the topology graph: its JSON form, or its text form as one string")
    # The library's request leaves sizes open (its callers build it from a checked scenario); a request from
    # the network is bounded here: the rules decider's work grows with lanes and objects, the rebuilt scene's
    # grid with the goal distance.
    ego_lane: int = Field(ge=0, lt=L.MAX_LANES)
    lanes: int = Field(ge=1, le=L.MAX_LANES)
    lane_width: float = Field(ge=L.MIN_LANE_WIDTH_M, le=L.MAX_LANE_WIDTH_M, description="[m]")
    goal_lane: int = Field(ge=0, lt=L.MAX_LANES)
    goal_distance: float = Field(gt=0.0, le=MAX_GOAL_DISTANCE_M,
                                 description="goal distance ahead of the ego along the road [m]")
    target_speed: float = Field(gt=0.0, le=L.MAX_SPEED_MPS, description="[m/s]")
    ego_offset: float = Field(0.0, ge=-L.MAX_LANE_WIDTH_M, le=L.MAX_LANE_WIDTH_M,
                              description="ego lateral offset from its lane centre [m], positive left")
    ego_heading: float = Field(0.0, ge=-L.MAX_HEADING_RAD, le=L.MAX_HEADING_RAD,
                               description="ego heading relative to the road [rad]")
    ego_length: float = Field(5.0, gt=0.0, le=L.MAX_SIZE_M, description="[m]")
    ego_width: float = Field(2.0, gt=0.0, le=L.MAX_SIZE_M, description="[m]")
    sample: int = Field(0, ge=0, le=1_000_000, description="index of a repeated sample of the same scene")
    scene: str = Field("", max_length=64, description="a label for logs and records (an identifier)")

    _finite = model_validator(mode="before")(classmethod(lambda cls, data: refuse_non_finite(data)))

    @field_validator("topology", mode="after")
    @classmethod
    def _graph(cls, value: TopologyGraph | str) -> TopologyGraph:
        graph = parse_topology(value) if isinstance(value, str) else value
        if len(graph.nodes) > MAX_OBJECTS:
            raise ValueError(f"expected at most {MAX_OBJECTS} objects, got {len(graph.nodes)}")
        far = [n.distance for n in graph.nodes if n.distance > L.MAX_TOPOLOGY_DISTANCE_M]
        if far:
            raise ValueError(f"distance: expected at most {L.MAX_TOPOLOGY_DISTANCE_M:g} m, got {far[0]:g}")
        return graph

    @field_validator("scene")
    @classmethod
    def _scene(cls, value: str) -> str:
        return _check_label(value, "scene")

    def decision_request(self) -> DecisionRequest:
        """The plain library request (what the decision makers are asked)."""
        return DecisionRequest.model_validate(self.model_dump())


Theta = tuple[float, float, float, float]


class _PlannerOptions(_Body):
    """The planner options a vehicle's stack runs with (``--planner-moves``, ``--astar-heuristic``), so a
    remote plan is the plan the local stack would make."""

    vanilla: bool = Field(False, description="vanilla A* (no directives, no semantic costs)")
    planner_moves: Literal["drivable", "legacy"] = Field(
        "drivable", description="lane changes spanning the rows a car needs (drivable) or the original one-row "
                                "moves (legacy)")
    astar_heuristic: Literal["plain", "potential"] = Field(
        "plain", description="vanilla plans only: the distance heuristic alone (plain) or with the Semantic-Guided "
                             "A*'s repulsive potential (potential)")

    def planner(self) -> PlannerParams:
        return astar_planner(self.planner_moves, self.astar_heuristic) if self.vanilla else planner_params(
            self.planner_moves)


class PlanBody(_PlannerOptions):
    """Plan one scene with given directives and θ (no refinement). Exactly one of ``scenario`` (the planner's
    scene, sent by the vehicle) or ``request`` (the topology, from which the service rebuilds the scene)."""

    version: Literal[1] = API_VERSION
    scenario: Scenario | None = Field(None, description=SCENARIO_HELP)
    request: DecideBody | None = None
    directives: list[Directive] | None = Field(
        None, max_length=10, description="the directives (default: the scenario's guide); none: vanilla A*")
    theta: Theta | None = Field(None, description="[C_CORR, C_DELAY, C_WRONG, C_OVER]; default θ0")
    heuristic: Literal["default", "none"] = "default"
    speed: float | None = Field(None, gt=0.0, le=60.0, description="reference speed [m/s] (default: the "
                                                                     "scenario's target speed)")

    _scenario_name = field_validator("scenario", mode="before")(_builtin_or_object)

    @model_validator(mode="after")
    def _one_scene(self) -> PlanBody:
        if (self.scenario is None) == (self.request is None):
            raise ValueError("expected exactly one of 'scenario' (the planner's scene) or 'request' (a topology "
                             "with road, ego and goal)")
        if self.scenario is not None:
            object.__setattr__(self, "scenario", _check_scenario(self.scenario))
        return self


class RefineBody(PlanBody):
    """Refine θ on one scene (warm start from the shared memory, plan, judge, adjust, save), then plan it with
    the final θ. ``theta`` is ignored: the refiner chooses it."""

    max_retries: int = Field(5, ge=0, le=MAX_RETRIES, description="re-plans after the first trial")


class SlowBody(_PlannerOptions):
    """The whole cloud side of one slow job in one round trip: decide (unless ``guide`` is given), refine θ
    (unless ``theta`` is fixed or ``refine`` is off), plan, and send the reference down.

    ``request`` is the uplinked topology with its road context; ``scenario`` the planner's scene (default:
    rebuilt from ``request``). ``vanilla`` plans vanilla A* and asks nobody (the A*-MPC stack)."""

    version: Literal[1] = API_VERSION
    request: DecideBody | None = None
    scenario: Scenario | None = Field(None, description=SCENARIO_HELP)
    guide: list[Directive] | None = Field(None, min_length=0, max_length=10,
                                          description="fixed directives: no decision maker is asked")
    theta: Theta | None = Field(None, description="fixed θ: no refinement")
    refine: bool = True
    max_retries: int = Field(5, ge=0, le=MAX_RETRIES)
    tracking: list[float] | None = Field(
        None, min_length=2, max_length=2,
        description="[dy, heading]: where the reference the vehicle follows is at the ego, its lateral position "
                    "relative to the ego [m, positive left] and its heading [rad]; a lane change it is part of the "
                    "way through is continued (default: none)")

    _scenario_name = field_validator("scenario", mode="before")(_builtin_or_object)

    @field_validator("tracking")
    @classmethod
    def _tracking_in_range(cls, value: list[float] | None) -> list[float] | None:
        if value is not None:
            dy, heading = value
            reach = L.MAX_LANES * L.MAX_LANE_WIDTH_M
            if not (abs(dy) <= reach and abs(heading) <= L.MAX_HEADING_RAD):
                raise ValueError(f"expected [dy, heading] with |dy| <= {reach:g} m and |heading| <= 2π rad, "
                                 f"got {value!r}")
        return value

    def tracked(self) -> Tracking | None:
        return Tracking(*self.tracking) if self.tracking is not None else None

    @model_validator(mode="after")
    def _inputs(self) -> SlowBody:
        if self.scenario is None and self.request is None:
            raise ValueError("expected 'scenario' (the planner's scene) and/or 'request' (the topology)")
        if not self.vanilla and self.guide is None and self.request is None:
            raise ValueError("request: expected the topology to decide on (or a fixed 'guide', or vanilla=true)")
        if self.scenario is not None:
            object.__setattr__(self, "scenario", _check_scenario(self.scenario))
        return self


class NearestBody(_Body):
    """Which accepted memory row a scene would warm-start from."""

    version: Literal[1] = API_VERSION
    scenario: Scenario = Field(description=SCENARIO_HELP)
    guidance: list[Directive] = Field(min_length=1, max_length=10)

    _scenario_name = field_validator("scenario", mode="before")(_builtin_or_object)

    @field_validator("scenario")
    @classmethod
    def _scene(cls, value: Scenario) -> Scenario:
        return _check_scenario(value)


# ---- responses ---------------------------------------------------------------------------------------------------


class _Reply(BaseModel):
    model_config = ConfigDict(extra="forbid")


class RealizedModel(_Reply):
    directive: Directive
    index: int
    cell: tuple[int, int]
    xy: tuple[float, float] = Field(description="world position [m]")
    clearance: float | None = Field(description="to the nearest true obstacle [m]; null: no obstacle")


class GridModel(_Reply):
    rows: int
    lanes: int
    cell_length: float = Field(description="[m]")
    lane_width: float = Field(description="[m]")
    origin: tuple[float, float] = Field(description="world position of cell (0, 0) [m]")
    start: tuple[int, int]
    goal: tuple[int, int]
    blocked: list[tuple[int, int]]


class PlanParamsModel(_Reply):
    theta: Theta | None
    eps: float
    w_dev: float
    w_goal: float
    w_rep: float
    influence: float
    route_lane: int
    transition_rows: int | None = Field(None, ge=1, description="rows a lane change spans in this plan")
    legacy: bool = Field(False, description="the paper's original one-row moves (--planner-moves legacy)")


class PlanReply(_Reply):
    """A plan in DESIGN §9's form with the reference at full precision (floats round-trip exactly)."""

    version: Literal[1] = API_VERSION
    found: bool
    complete: bool
    reason: str
    directives: list[Directive]
    cost: float | None = Field(description="null when no path was found")
    cells: list[tuple[int, int]]
    moves: list[Literal["F", "FL", "FR"]]
    categories: list[Category]
    realized: list[RealizedModel]
    expansions: int
    time_ms: float
    heuristic: Literal["default", "none"]
    params: PlanParamsModel
    grid: GridModel
    reference: list[tuple[float, float, float, float, float]] = Field(
        description="[[x, y, psi, kappa, v], …] in the world frame (SI); empty when no path was found")
    reference_max_curvature: float | None = None
    reference_transition_length: float | None = None
    speed: float | None = Field(None, gt=0.0, le=L.MAX_SPEED_MPS, allow_inf_nan=False,
                                 description="[m/s] the speed the path's lane changes are drivable at (the "
                                             "reference runs at it); null when the lane-change length was fixed "
                                             "or only one-row lane changes leave a path")
    under_way: float = Field(0.0, ge=0.0, lt=1.0, description="the fraction of its step the first lane change "
                                                              "had driven before the start (0: a new step)")

    @classmethod
    def from_plan(cls, plan: ScenarioPlan) -> PlanReply:
        r, g = plan.result, plan.grid
        ref = plan.reference
        return cls(
            found=r.found, complete=r.complete, reason=r.reason, directives=list(r.directives),
            cost=None if math.isinf(r.cost) else float(r.cost), cells=[tuple(c) for c in r.cells],
            moves=[m.name for m in r.moves], categories=list(r.categories),
            realized=[RealizedModel(directive=x.directive, index=x.index, cell=x.cell, xy=x.xy,
                                    clearance=None if math.isinf(x.clearance) else x.clearance)
                      for x in r.realized],
            expansions=r.expansions, time_ms=r.time_ms, heuristic=r.heuristic,  # type: ignore[arg-type]
            speed=r.speed, under_way=r.under_way,
            params=PlanParamsModel(theta=tuple(r.theta) if r.theta is not None else None, eps=r.params.eps,
                                   w_dev=r.params.w_dev, w_goal=r.params.w_goal, w_rep=r.params.w_rep,
                                   influence=r.params.influence, route_lane=g.route_lane,
                                   transition_rows=r.params.transition_rows, legacy=r.params.legacy),
            grid=GridModel(rows=g.rows, lanes=g.lanes, cell_length=g.cell_length, lane_width=g.lane_width,
                           origin=(g.origin_x, g.lateral_offset), start=g.start, goal=g.goal,
                           blocked=g.blocked_cells()),
            reference=[tuple(row) for row in ref.as_array().tolist()] if ref is not None else [],
            reference_max_curvature=ref.max_curvature if ref is not None else None,
            reference_transition_length=ref.transition_length if ref is not None else None)

    def reference_samples(self) -> np.ndarray | None:
        """The reference as an (N, 5) array (None when no path was found)."""
        return np.asarray(self.reference, dtype=float) if self.reference else None

    def to_scenario_plan(self, scenario: Scenario, grid: LaneGrid | None = None) -> ScenarioPlan:
        """The library's :class:`ScenarioPlan` of this reply; the grid is rebuilt from ``scenario`` (the scene
        that was planned), which the vehicle has."""
        grid = grid or build_grid(scenario)
        p = self.params
        result = PlanResult(
            found=self.found, complete=self.complete, reason=self.reason, directives=tuple(self.directives),
            theta=SemanticCosts(*p.theta) if p.theta is not None else None, cells=tuple(self.cells),
            moves=tuple(Move[m] for m in self.moves), categories=tuple(self.categories),
            cost=math.inf if self.cost is None else self.cost,
            realized=tuple(Realization(x.directive, x.index, x.cell, x.xy,
                                       math.inf if x.clearance is None else x.clearance) for x in self.realized),
            expansions=self.expansions, time_ms=self.time_ms, heuristic=self.heuristic,
            speed=self.speed, under_way=self.under_way,
            params=PlannerParams(eps=p.eps, w_dev=p.w_dev, w_goal=p.w_goal, w_rep=p.w_rep, influence=p.influence,
                                 transition_rows=p.transition_rows, legacy=p.legacy))
        samples = self.reference_samples()
        reference = None
        if samples is not None:
            reference = ReferenceTrajectory(samples, float(self.reference_max_curvature or 0.0),
                                            float(self.reference_transition_length or 0.0))
        return ScenarioPlan(grid, result, reference)


class TrialModel(_Reply):
    trial: int
    theta: Theta
    acceptable: bool
    feedback: dict[str, Any]
    violations: list[dict[str, Any]]
    next_theta: Theta | None = None
    why: str = ""


class RefineOutcomeModel(_Reply):
    """A refinement outcome (the ``afsp refine --json`` form)."""

    version: int = 1
    scene: str
    guidance: list[Directive]
    refiner: str
    accepted: bool
    theta: Theta
    saved: bool
    saved_id: int | None = None
    warm_start: dict[str, Any]
    trials: list[TrialModel]
    stop_reason: str
    events: list[str] = []
    time_s: float


class RefineReply(_Reply):
    version: Literal[1] = API_VERSION
    outcome: RefineOutcomeModel
    plan: PlanReply = Field(description="the scene planned with the final θ")


class SlowTiming(_Reply):
    decide_ms: float = 0.0
    refine_ms: float = 0.0
    plan_ms: float = 0.0
    total_ms: float = 0.0


class SlowReply(_Reply):
    """What the cloud sends down for one slow job."""

    version: Literal[1] = API_VERSION
    decision: DecisionResult | None = Field(description="null when no decision maker was asked")
    directives: list[Directive]
    theta: Theta | None = Field(description="θ the plan used (null for vanilla A*)")
    refine: RefineOutcomeModel | None = None
    refine_error: str | None = Field(None, description="why refinement failed (the plan then uses θ0)")
    plan: PlanReply
    timing: SlowTiming


class MemoryRowModel(_Reply):
    """One memory row (the JSON-lines export form)."""

    version: int = 1
    id: int | None = None
    scene: str
    features: dict[str, float]
    guidance: list[Directive]
    theta: Theta
    metrics: dict[str, Any] = {}
    accepted: bool
    source: str
    created: float


class MemoryRowsReply(_Reply):
    version: Literal[1] = API_VERSION
    count: int
    rows: list[MemoryRowModel]


class NearestReply(_Reply):
    version: Literal[1] = API_VERSION
    found: bool
    row: MemoryRowModel | None = None
    distance: float | None = None
    features: dict[str, float]


class HealthReply(_Reply):
    version: Literal[1] = API_VERSION
    status: Literal["ok"] = "ok"
    afsp: str
    decider: str
    refiner: str
    memory: bool
    auth: bool


class ErrorBody(_Reply):
    code: str = Field(description="invalid, unauthorized, too_large, saturated, not_found, internal, …")
    message: str = Field(description="one line naming the problem")


class ErrorReply(_Reply):
    error: ErrorBody


def theta_of(values: Theta | None) -> SemanticCosts | None:
    return SemanticCosts(*values) if values is not None else None
