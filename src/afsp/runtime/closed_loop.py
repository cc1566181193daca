"""The closed loop of Experiment 3: simulator, local perception, reference choice and LTV-MPC at 10 Hz.

The three stacks differ only in the reference the MPC tracks (DESIGN §5):

- ``mpc``: τ_local only (z ≡ 0): the lane the ego is in, at the target speed; obstacles are avoided by the
  MPC's constraints alone.
- ``astar``: τ_cloud from vanilla A* on the planner's (possibly misaligned) map.
- ``afsp``: τ_cloud from the Semantic-Guided A* with directives (the scenario's guide, or a decision maker)
  and θ.

The slow layer here is computed before the first control step and is usable from t = 0, which is the paper's
setting. The MPC always perceives the obstacles where they are in the world (plus seeded noise), whatever map
the planner believed.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from afsp.control import LTVMPC, MPCConfig, ObstacleCircle, VehicleParams, circles_for_box, lane_keeping_reference
from afsp.planning import (
    DEFAULT_COSTS,
    PlanResult,
    ScenarioPlan,
    SemanticCosts,
    build_grid,
    plan_scenario,
)
from afsp.planning.grid import VEHICLE_INFLATION
from afsp.scenario import Control, Directive, ObjectKind, ObjectState, Scenario, VehicleState
from afsp.sim import CONTROL_PERIOD, Overlay, Simulator, make_simulator

log = logging.getLogger(__name__)

Method = Literal["mpc", "astar", "afsp"]
METHODS: tuple[str, ...] = ("mpc", "astar", "afsp")
CONTROL_BUDGET_MS = 100.0
"""Compute budget of one fast step [ms] (10 Hz)."""


@dataclass(frozen=True)
class NoiseModel:
    """Seeded disturbances that make repeats differ: perception offsets and initial-state jitter."""

    position_bias: float = 0.10
    """Std of a per-object position offset, fixed for a run [m]."""
    position_jitter: float = 0.02
    """Std of per-step position noise [m]."""
    initial_x: float = 0.3
    """Std of the ego's initial x [m]."""
    initial_y: float = 0.1
    """Std of the ego's initial y [m]."""
    initial_heading: float = 0.01
    """Std of the ego's initial heading [rad]."""

    @classmethod
    def none(cls) -> NoiseModel:
        return cls(0.0, 0.0, 0.0, 0.0, 0.0)


@dataclass(frozen=True)
class RunConfig:
    method: Method = "afsp"
    seed: int = 0
    simulator: str = "highway"
    max_time: float = 45.0
    """Give up after this much simulated time [s]."""
    theta: SemanticCosts = DEFAULT_COSTS
    guide: tuple[Directive, ...] | None = None
    """Fixed directives for the AFSP stack; when given, no decision maker is asked."""
    decider: str = "rules"
    """Where the AFSP stack's directives come from: ``scenario`` (the scenario's guide) or a decision maker
    (``rules``, ``openai``, ``replay``; see ``afsp.decision.make_decision_maker``)."""
    decider_options: tuple[tuple[str, object], ...] = ()
    """Options of the decision maker, as (name, value) pairs (kept hashable and picklable for workers)."""
    noise: NoiseModel = field(default_factory=NoiseModel)
    mpc: MPCConfig = field(default_factory=MPCConfig)
    record_frames: bool = False
    frame_every: int = 2
    """Record every n-th control step as a frame (when recording)."""


@dataclass(frozen=True)
class DecisionOutcome:
    """What the slow layer's decision step hands the planner."""

    directives: tuple[Directive, ...]
    source: str
    speed: float | None = None
    latency_s: float = 0.0
    uplink_bytes: int = 0
    invalid_answers: int = 0
    fallbacks: int = 0


@dataclass
class RunTrace:
    """Everything a closed-loop run produced, step by step (arrays are per control step)."""

    scenario: Scenario
    config: RunConfig
    t: np.ndarray
    states: np.ndarray
    """(N, 4) x, y, psi, v."""
    controls: np.ndarray
    """(N, 2) accel, steer applied after each state (the last row repeats)."""
    mpc_ms: np.ndarray
    step_ms: np.ndarray
    fallbacks: int
    clearance: np.ndarray
    """(N,) distance between the ego's covering discs and the nearest true obstacle footprint [m]."""
    z: np.ndarray
    collided: bool
    reached_goal: bool
    goal_time: float | None
    plan: ScenarioPlan | None
    decision: DecisionOutcome | None
    frames: list[np.ndarray] = field(default_factory=list)
    wall_s: float = 0.0


def jittered(scenario: Scenario, rng: np.random.Generator, noise: NoiseModel) -> Scenario:
    """The scenario with the ego's start disturbed (a world-side change: every stack sees the same start)."""
    ego = scenario.ego
    y = (ego.y if ego.y is not None else scenario.road.lane_center(ego.lane)) + rng.normal(0.0, noise.initial_y)
    return scenario.with_changes(ego=ego.model_copy(update={
        "x": ego.x + rng.normal(0.0, noise.initial_x), "y": y,
        "heading": ego.heading + rng.normal(0.0, noise.initial_heading)}))


def perceived_obstacles(objects: Sequence[ObjectState], scenario: Scenario, bias: np.ndarray, jitter: float,
                        rng: np.random.Generator) -> list[ObstacleCircle]:
    """The MPC's obstacle discs: true objects plus noise, inflated as the planner does (vehicles ×1.1 and the
    scenario's radius scale; props get their enlarged radius), so every stack uses the same safety margins."""
    perturbation = scenario.perturbation
    circles: list[ObstacleCircle] = []
    for index, obj in enumerate(objects):
        dx, dy = bias[index % len(bias)] + rng.normal(0.0, jitter, size=2) if jitter > 0 else bias[index % len(bias)]
        x, y = obj.x + dx, obj.y + dy
        if obj.radius is None:
            scale = (VEHICLE_INFLATION if obj.kind is ObjectKind.VEHICLE else 1.0) * perturbation.radius_scale
            circles.extend(circles_for_box(x, y, obj.heading, obj.length, obj.width, inflate=scale, speed=obj.speed))
        else:
            radius = obj.radius * perturbation.radius_scale + perturbation.static_inflation
            circles.append(ObstacleCircle(x, y, radius, obj.speed * math.cos(obj.heading),
                                          obj.speed * math.sin(obj.heading)))
    return circles


def body_clearance(state: VehicleState, footprints, params: VehicleParams) -> float:
    """Distance [m] from the ego's covering discs to the nearest true obstacle footprint (0 when touching)."""
    offsets, radius = params.footprint_circles()
    c, s = math.cos(state.psi), math.sin(state.psi)
    best = math.inf
    for offset in offsets:
        px, py = state.x + offset * c, state.y + offset * s
        for f in footprints:
            best = min(best, f.distance(px, py) - radius)
    return max(best, 0.0) if best != math.inf else math.inf


def current_lane(scenario: Scenario, y: float) -> int:
    return int(min(max(round(y / scenario.road.lane_width), 0), scenario.road.lanes - 1))


def decide(scenario: Scenario, objects: list[ObjectState], ego: VehicleState, config: RunConfig) -> DecisionOutcome:
    """The slow layer's decision: fixed directives, the scenario's guide, or a decision maker on the topology
    graph that the oracle detector builds from what the simulator shows."""
    if config.guide is not None:
        return DecisionOutcome(config.guide, "guide")
    if config.decider == "scenario":
        return DecisionOutcome(scenario.guide or (), "scenario")
    from afsp.decision import DecisionRequest, make_decision_maker
    from afsp.perception import OracleDetector

    maker = make_decision_maker(config.decider, **dict(config.decider_options))
    request = DecisionRequest.from_state(scenario, objects, ego, OracleDetector(seed=config.seed))
    result = maker.decide(request)
    return DecisionOutcome(tuple(result.plan.directives), f"{config.decider}:{result.source}",
                           speed=result.plan.reference_speed, latency_s=result.latency_s,
                           uplink_bytes=request.topology.text_bytes, invalid_answers=result.invalid_answers,
                           fallbacks=int(result.fallback_used))


def plan_for(method: Method, scenario: Scenario, config: RunConfig, objects: list[ObjectState],
             ego: VehicleState) -> tuple[ScenarioPlan | None, DecisionOutcome | None]:
    """The slow layer, computed once before the loop starts (usable from t = 0)."""
    if method == "mpc":
        return None, None
    if method == "astar":
        return plan_scenario(scenario, vanilla=True), None
    decision = decide(scenario, objects, ego, config)
    plan = plan_scenario(scenario, decision.directives, config.theta, vanilla=not decision.directives,
                         speed=decision.speed)
    return plan, decision


def run_closed_loop(scenario: Scenario, config: RunConfig = RunConfig(),
                    simulator: Simulator | None = None) -> RunTrace:
    """Drive one scenario with one stack until the ego reaches the goal x, collides, or time runs out."""
    started = time.perf_counter()
    rng = np.random.default_rng(config.seed)
    world = jittered(scenario, rng, config.noise)
    bias = (rng.normal(0.0, config.noise.position_bias, size=(max(len(world.obstacles), 1), 2))
            if config.noise.position_bias > 0 else np.zeros((max(len(world.obstacles), 1), 2)))
    sim = simulator or make_simulator(config.simulator)
    state = sim.reset(world, config.seed)
    plan, decision = plan_for(config.method, world, config, sim.objects(), state.ego)
    cloud = plan.reference.samples if plan is not None and plan.reference is not None else None
    if plan is not None and cloud is None:
        log.warning("no cloud reference for %s on %s: %s; driving on the local reference", config.method,
                    world.name, plan.result.reason)
    params = VehicleParams(length=world.ego.length, width=world.ego.width)
    mpc = LTVMPC(params, config.mpc)
    footprints = build_grid(world).obstacles
    speed = decision.speed if decision is not None and decision.speed else world.target_speed
    goal_x = world.goal.x
    rows_t, rows_state, rows_control, rows_mpc, rows_step, rows_clear, rows_z = [], [], [], [], [], [], []
    frames: list[np.ndarray] = []
    previous: Control | None = None
    lane = current_lane(world, state.ego.y)
    goal_time = None
    steps = int(round(config.max_time / CONTROL_PERIOD))
    for step in range(steps + 1):
        ego = state.ego
        rows_t.append(state.time)
        rows_state.append((ego.x, ego.y, ego.psi, ego.v))
        rows_clear.append(body_clearance(ego, footprints, params))
        if ego.x >= goal_x:
            goal_time = state.time
            break
        if state.collided or step == steps:
            break
        tick = time.perf_counter()
        # Lane keeping follows the lane the ego is in; the half-lane hysteresis stops it flickering on a line.
        if abs(ego.y - world.road.lane_center(lane)) > 0.75 * world.road.lane_width:
            lane = current_lane(world, ego.y)
        if cloud is not None:
            reference, z = cloud, 1.0
        else:
            reference, z = lane_keeping_reference(ego, world.road.lane_center(lane), speed), 0.0
        obstacles = perceived_obstacles(sim.objects(), world, bias, config.noise.position_jitter, rng)
        solution = mpc.solve(ego, reference, obstacles, previous)
        control = solution.control
        rows_step.append((time.perf_counter() - tick) * 1e3)
        rows_mpc.append(solution.solve_ms)
        rows_control.append((control.accel, control.steer))
        rows_z.append(z)
        if config.record_frames and step % config.frame_every == 0:
            frames.append(sim.render([Overlay(reference[:, :2], (40, 110, 255), 2),
                                      Overlay(solution.predicted[:, :2], (230, 40, 40), 3)]))
        previous = control
        state = sim.step(control)
    if config.record_frames:
        frames.append(sim.render())
    collided = state.collided
    if simulator is None:
        sim.close()
    n = len(rows_t)
    controls = np.array(rows_control + [rows_control[-1] if rows_control else (0.0, 0.0)] * (n - len(rows_control)))
    return RunTrace(
        scenario=world, config=config, t=np.array(rows_t), states=np.array(rows_state), controls=controls[:n],
        mpc_ms=np.array(rows_mpc), step_ms=np.array(rows_step), fallbacks=mpc.fallbacks,
        clearance=np.array(rows_clear), z=np.array(rows_z), collided=collided,
        reached_goal=goal_time is not None and not collided, goal_time=goal_time, plan=plan, decision=decision,
        frames=frames, wall_s=time.perf_counter() - started)


def plan_summary(result: PlanResult | None) -> dict:
    if result is None:
        return {}
    return {"found": result.found, "complete": result.complete, "reason": result.reason,
            "moves": [m.name for m in result.moves], "cost": None if math.isinf(result.cost) else result.cost}
