"""The closed loop of Experiment 3: simulator, local perception, reference choice and LTV-MPC at 10 Hz.

The loop knows a stack only through :class:`afsp.stacks.Stack`: the stacks differ only in the reference the
MPC tracks (τ_cloud; see :mod:`afsp.stacks.builtin` for MPC, A*-MPC and AFSP, or a user's own). A stack
without slow work (pure MPC) follows τ_local only (z ≡ 0): the lane the ego is in, at the target speed.

The other stacks get τ_cloud from the asynchronous slow layer (:mod:`afsp.runtime.orchestrator`): a
reference is usable only from its request time + latency; with the default ``zero`` latency model it is ready
at t = 0, the paper's setting. Before it arrives, and whenever it is not valid, the MPC tracks τ_local
(:mod:`afsp.runtime.switching`). The MPC always perceives the obstacles where they are in the world (plus
seeded noise), whatever map the planner believed.
"""

from __future__ import annotations

import functools
import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from afsp.control import (
    LTVMPC,
    MPCConfig,
    ObstacleCircle,
    VehicleParams,
    blend_references,
    circles_for_box,
    lane_keeping_reference,
)
from afsp.planning import ScenarioPlan, SemanticCosts
from afsp.planning.grid import VEHICLE_INFLATION, Footprint
from afsp.runtime.config import RuntimeConfig
from afsp.runtime.orchestrator import SlowLayer, SlowReport
from afsp.runtime.scheduler import make_scheduler
from afsp.runtime.slow import JobRunner, jpeg_size
from afsp.runtime.switching import ZSwitch
from afsp.scenario import Control, ObjectKind, ObjectState, Reference, Scenario, VehicleState
from afsp.scenario.traffic import spawn_traffic
from afsp.sim import CONTROL_PERIOD, Overlay, Simulator, make_simulator
from afsp.stacks import DecisionOutcome, RunSetup, Stack, StackConfig, check_stack, make_stack
from afsp.stacks.observation import Observation, current_lane

log = logging.getLogger(__name__)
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


@dataclass(frozen=True, kw_only=True)
class RunConfig:
    """Everything one closed-loop run depends on, in typed sub-configurations (hashable and picklable, so it
    travels to worker processes)."""

    stack: StackConfig = field(default_factory=StackConfig)
    """Which stack drives (and the AFSP stack's decider, θ, refinement and detector)."""
    seed: int = 0
    simulator: str = "highway"
    max_time: float = 45.0
    """Give up after this much simulated time [s]."""
    noise: NoiseModel = field(default_factory=NoiseModel)
    mpc: MPCConfig = field(default_factory=MPCConfig)
    runtime: RuntimeConfig = field(default_factory=RuntimeConfig)
    """Clock, latency model, faults, triggers and switching of the fast-slow runtime."""
    record_frames: bool = False
    frame_every: int = 2
    """Record every n-th control step as a frame (when recording)."""
    road_edges: bool = True
    """Give the MPC the road edges."""

    @property
    def method(self) -> str:
        """The stack's name."""
        return self.stack.name

    def with_stack(self, name: str, **changes) -> RunConfig:
        """This configuration driven by the stack ``name`` (other fields changed as given)."""
        return replace(self, stack=replace(self.stack, name=name), **changes)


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
    """(N,) distance between the ego's covering discs and the nearest true obstacle footprint at the same step
    [m] (:func:`clearances`)."""
    z: np.ndarray
    collided: bool
    reached_goal: bool
    goal_time: float | None
    plan: ScenarioPlan | None
    decision: DecisionOutcome | None
    frames: list[np.ndarray] = field(default_factory=list)
    wall_s: float = 0.0
    ref_age: np.ndarray | None = None
    """(N-1,) age of the cloud reference the MPC used at each step [s] (NaN when z = 0)."""
    slow: SlowReport | None = None
    """What the slow layer did (None for the MPC stack, which has none)."""
    local_fallbacks: int = 0
    """How often z fell back to 0 after following a cloud reference."""
    stack: str = ""
    """The name of the stack that drove."""
    stack_stats: dict = field(default_factory=dict)
    """What the stack adds to the run record (e.g. the topology detector: its spec, frames read, parse errors)."""
    fixed_theta: SemanticCosts | None = None
    """The stack's fixed θ, if it has one."""
    replan_period_s: float | None = None
    """The periodic re-planning the run used [s] (:meth:`TriggerConfig.effective_period`; None: none)."""
    objects: list[tuple[ObjectState, ...]] = field(default_factory=list)
    """(N,) the simulator's ground truth of every object at each step (aligned with ``t`` and ``states``)."""
    ego_driver: str = "external"
    """Who drove the ego: ``external`` (the MPC's command) or the simulator's own driver the stack asked for
    (``Stack.ego_driver``, e.g. ``idm-mobil``); then the frames carry no reference or MPC prediction."""


def jittered(scenario: Scenario, rng: np.random.Generator, noise: NoiseModel) -> Scenario:
    """The scenario with the ego's start disturbed (a world-side change: every stack sees the same start)."""
    ego = scenario.ego
    y = (ego.y if ego.y is not None else scenario.road.lane_center(ego.lane)) + rng.normal(0.0, noise.initial_y)
    return scenario.with_changes(ego=ego.model_copy(update={
        "x": ego.x + rng.normal(0.0, noise.initial_x), "y": y,
        "heading": ego.heading + rng.normal(0.0, noise.initial_heading)}))


MPC_PROP_MARGIN = 0.1
"""Radius added to small props in the MPC's view [m] (the paper's small enlargement)."""


def perceived_obstacles(objects: Sequence[ObjectState], scenario: Scenario, bias: np.ndarray, jitter: float,
                        rng: np.random.Generator) -> list[ObstacleCircle]:
    """The MPC's obstacle discs: the true objects plus seeded noise, vehicles ×1.1 and props enlarged by
    ``MPC_PROP_MARGIN``.

    The scenario's ``perturbation`` is what the *planner* believes (DESIGN §8), so it is not applied here: every
    stack's MPC sees the same obstacles in every scenario, and its safety distance adds the rest of the margin.
    (Scaling the MPC's discs by paper-s2's ``radius_scale`` of 1.3 would need 3.3 m from a car's axis to pass
    it, which no 3 m lane offers.)
    """
    circles: list[ObstacleCircle] = []
    offsets = bias[np.arange(len(objects)) % len(bias)]
    if jitter > 0:  # one draw for all objects: the same numbers, in the same order, as one draw per object
        offsets = offsets + rng.normal(0.0, jitter, size=(len(objects), 2))
    # plain floats: the same sums, without numpy scalars' overhead in every disc's arithmetic
    for obj, (dx, dy) in zip(objects, offsets.tolist(), strict=True):
        x, y = obj.x + dx, obj.y + dy
        if obj.radius is None:
            scale = VEHICLE_INFLATION if obj.kind is ObjectKind.VEHICLE else 1.0
            circles.extend(circles_for_box(x, y, obj.heading, obj.length, obj.width, inflate=scale, speed=obj.speed,
                                           obstacle_id=obj.object_id))
        else:
            circles.append(ObstacleCircle(x, y, obj.radius + MPC_PROP_MARGIN, obj.speed * math.cos(obj.heading),
                                          obj.speed * math.sin(obj.heading), obstacle_id=obj.object_id))
    return circles


def body_clearance(state: VehicleState, footprints, params: VehicleParams) -> float:
    """Distance [m] from the ego's covering discs to the nearest true obstacle footprint (0 when touching)."""
    offsets, radius = _ego_discs(params)
    c, s = math.cos(state.psi), math.sin(state.psi)
    best = math.inf
    for offset in offsets:
        px, py = state.x + offset * c, state.y + offset * s
        for f in footprints:
            best = min(best, f.distance(px, py) - radius)
    return max(best, 0.0) if best != math.inf else math.inf


@functools.lru_cache(maxsize=16)
def _ego_discs(params: VehicleParams) -> tuple[tuple[float, ...], float]:
    """The ego's covering discs (offsets as plain floats, radius) per vehicle: the same numbers at every step."""
    offsets, radius = params.footprint_circles()
    return tuple(offsets.tolist()), radius


def object_footprint(obj: ObjectState) -> Footprint:
    """An object's true footprint where the simulator reports it (a box, or a circle of its radius)."""
    if obj.radius is not None:
        return Footprint(obj.object_id, obj.category, obj.x, obj.y, obj.heading, obj.radius, obj.radius, obj.radius)
    return Footprint(obj.object_id, obj.category, obj.x, obj.y, obj.heading, 0.5 * obj.length, 0.5 * obj.width)


def clearances(states: np.ndarray, objects: Sequence[Sequence[ObjectState]], params: VehicleParams) -> np.ndarray:
    """(N,) :func:`body_clearance` of each ego state (rows x, y, psi, v) to the objects as they were at that same
    step: time-aligned, so a moving car is measured where it was, not where it started (inf with no objects)."""
    out: list[float] = []
    last: tuple | None = None
    for row, step_objects in zip(states.tolist(), objects, strict=True):
        step_objects = tuple(step_objects)
        # a step where the ego and every object are as they were (a stall) has the step before's clearance
        if last is None or last[0] != row or last[1] != step_objects:
            last = (row, step_objects,
                    body_clearance(VehicleState(*row), [object_footprint(o) for o in step_objects], params))
        out.append(last[2])
    return np.array(out)


class _Period:
    """The fast loop's clock: nothing to wait for in simulated time; a fixed 100 ms period on the wall clock."""

    def __init__(self, clock: str) -> None:
        self.wall = clock == "wall"
        self.t0 = time.perf_counter()

    def start(self, step: int) -> float:
        """The (scheduled) start of ``step`` on the wall clock, or now in simulated time."""
        return self.t0 + step * CONTROL_PERIOD if self.wall else time.perf_counter()

    def wait_next(self, step: int) -> None:
        if self.wall:
            delay = self.t0 + (step + 1) * CONTROL_PERIOD - time.perf_counter()
            if delay > 0:
                time.sleep(delay)


def check_components(config: RunConfig) -> None:
    """The stack, simulator and detector specs of a run, checked up front (a user's ``module:Name`` is built
    once): a bad one is one error before any run starts, not a failure in every run or a fault in every job."""
    from afsp.perception.detector import check_detector
    from afsp.sim import check_simulator

    check_stack(config.stack.name)
    check_simulator(config.simulator)
    check_detector(config.stack.detector)


def run_closed_loop(scenario: Scenario, config: RunConfig = RunConfig(), simulator: Simulator | None = None,
                    stack: Stack | None = None) -> RunTrace:
    """Drive one scenario with one stack until the ego reaches the goal x, collides, or time runs out.

    The stack is ``stack`` when given (a user's object, or a remote stack from :mod:`afsp.service`), else
    the one ``config.stack`` names; it is set up for this run and closed at its end.

    Every control step: observe, let the slow layer deliver and request (:class:`SlowLayer`), choose the
    reference with the switching rule (:mod:`afsp.runtime.switching`), perceive obstacles, solve the MPC, act.
    In simulated time the slow jobs run inline, outside the step's timed compute; on the wall clock they run in
    worker threads and the loop keeps a 100 ms period, each step's compute measured from its scheduled start.

    A scenario's ``traffic`` block is spawned for ``config.seed`` before the start is jittered (its own random
    stream: the noise of a run without traffic is unchanged). When anything moves, the slow layer re-plans
    every ``triggers.moving_period_s`` unless ``triggers.period_s`` says otherwise
    (:meth:`~afsp.runtime.config.TriggerConfig.effective_period`). Every step's object states are kept in the
    trace, and the clearances are measured against them (time-aligned).
    """
    started = time.perf_counter()
    rng = np.random.default_rng(config.seed)
    world = jittered(spawn_traffic(scenario, config.seed), rng, config.noise)
    bias = (rng.normal(0.0, config.noise.position_bias, size=(max(len(world.obstacles), 1), 2))
            if config.noise.position_bias > 0 else np.zeros((max(len(world.obstacles), 1), 2)))
    sim = simulator or make_simulator(config.simulator)
    state = sim.reset(world, config.seed)
    moving = world.moving or any(o.speed != 0.0 for o in sim.objects())
    period = config.runtime.triggers.effective_period(moving)
    runtime = replace(config.runtime, triggers=replace(config.runtime.triggers, period_s=period))
    params = VehicleParams(length=world.ego.length, width=world.ego.width)
    stack = stack if stack is not None else make_stack(config.stack)
    stack.setup(RunSetup(world=world, seed=config.seed, move_threshold_m=runtime.triggers.move_threshold_m,
                         job_timeout_s=runtime.triggers.job_timeout_s))
    slow: SlowLayer | None = None
    if stack.slow:
        runner = JobRunner(stack, runtime.latency, runtime.triggers.job_timeout_s, world.target_speed)
        slow = SlowLayer(runtime, make_scheduler(runtime.clock, runner), config.seed, world.road.lane_width,
                         0.5 * world.ego.width, world.goal.x)
    switch = ZSwitch(runtime.switching, CONTROL_PERIOD)
    mpc = LTVMPC(params, _mpc_config(config))
    ego_driver = getattr(stack, "ego_driver", "external")
    solve_kwargs = {"road": (world.road.y_min, world.road.y_max)} if config.road_edges else {}
    goal_x = world.goal.x
    rows_t, rows_state, rows_control, rows_mpc, rows_step, rows_z, rows_age = [], [], [], [], [], [], []
    rows_objects: list[tuple[ObjectState, ...]] = []
    frames: list[np.ndarray] = []
    previous: Control | None = None
    overlays: list[Overlay] = []
    lane = current_lane(world, state.ego.y)
    goal_time = None
    local_fallbacks = 0
    steps = int(round(config.max_time / CONTROL_PERIOD))
    clock = _Period(runtime.clock)
    try:
        for step in range(steps + 1):
            ego = state.ego
            objects = sim.objects()
            rows_t.append(state.time)
            rows_state.append((ego.x, ego.y, ego.psi, ego.v))
            rows_objects.append(tuple(objects))
            if ego.x >= goal_x:
                goal_time = state.time
                break
            if state.collided or step == steps:
                break
            observation = Observation(state.time, step, ego, tuple(objects))
            if slow is not None and not clock.wall:
                slow.step(observation)  # simulated time: slow work is not the fast step's compute
            tick = clock.start(step)
            if slow is not None and clock.wall:
                slow.step(observation)  # wall clock: only polls and hands jobs to worker threads
            # Lane keeping follows the lane the ego is in; the half-lane hysteresis stops it flickering on a line.
            if abs(ego.y - world.road.lane_center(lane)) > 0.75 * world.road.lane_width:
                lane = current_lane(world, ego.y)
            cloud = slow.current if slow is not None else None
            z_before = switch.z
            z = switch.update(slow.status if slow is not None else None)
            if z == 0.0 and z_before:
                local_fallbacks += 1
            if z == 1.0:
                reference = cloud.reference
            else:
                # While the stack's reference is not (fully) used, the lane is kept at the speed it planned.
                speed = cloud.outcome.result.speed if cloud is not None and cloud.outcome.result.speed else \
                    world.target_speed
                local = lane_keeping_reference(ego, world.road.lane_center(lane), speed)
                reference = local if z == 0.0 else _blend(local, cloud.reference, z)
            rows_age.append(cloud.age(state.time) if z > 0.0 else math.nan)
            obstacles = perceived_obstacles(objects, world, bias, config.noise.position_jitter, rng)
            solution = mpc.solve(ego, reference, obstacles, previous, **solve_kwargs)
            control = solution.control
            rows_step.append((time.perf_counter() - tick) * 1e3)
            rows_mpc.append(solution.solve_ms)
            rows_control.append((control.accel, control.steer))
            rows_z.append(z)
            if config.record_frames:
                # A stack whose ego the simulator drives ignores this command: draw none of the MPC's lines.
                overlays = [Overlay(np.column_stack([reference.x, reference.y]), (40, 110, 255), 2),
                            Overlay(solution.predicted[:, :2], (230, 40, 40), 3)] if ego_driver == "external" else []
                if step % config.frame_every == 0:
                    frames.append(sim.render(overlays))
            previous = control
            state = sim.step(control)
            clock.wait_next(step)
    finally:
        if slow is not None:
            slow.close()
        stack.close()
    if config.record_frames:  # the last frame keeps the last step's reference and prediction
        frames.append(sim.render(overlays))
    collided = state.collided
    if simulator is None:
        sim.close()
    n = len(rows_t)
    controls = np.array(rows_control + [rows_control[-1] if rows_control else (0.0, 0.0)] * (n - len(rows_control)))
    report = None
    if slow is not None:
        quality = runtime.jpeg_quality
        report = slow.report((lambda obs: jpeg_size(world, obs, quality)) if runtime.jpeg_compare else None)
    first = report.first if report is not None else None
    decision = first.decision if first is not None else None
    if report is not None and decision is None:
        decision = next((item.outcome.decision for item in slow.resolved if item.outcome.decision), None)
    if report is not None and first is None:
        (log.info if runtime.faults.rates else log.warning)(
            "no cloud reference for %s on %s; drove on the local reference", stack.name, world.name)
    return RunTrace(
        scenario=world, config=config, t=np.array(rows_t), states=np.array(rows_state), controls=controls[:n],
        mpc_ms=np.array(rows_mpc), step_ms=np.array(rows_step), fallbacks=mpc.fallbacks,
        clearance=clearances(np.array(rows_state), rows_objects, params), z=np.array(rows_z), collided=collided,
        reached_goal=goal_time is not None and not collided, goal_time=goal_time,
        plan=first.plan if first is not None else None, decision=decision,
        frames=frames, wall_s=time.perf_counter() - started, ref_age=np.array(rows_age), slow=report,
        local_fallbacks=local_fallbacks, stack=stack.name, fixed_theta=getattr(stack, "theta", None),
        stack_stats=stack.stats() if stack.slow and hasattr(stack, "stats") else {}, objects=rows_objects,
        replan_period_s=period if stack.slow else None, ego_driver=ego_driver)


SIM_CLOCK_SOLVE_LIMIT_S = 5.0
"""OSQP wall-time limit on the simulated clock [s]: only a hung solver is cut off there."""


def _mpc_config(config: RunConfig) -> MPCConfig:
    """The MPC's settings for this run. On the simulated clock a solve's wall time must not change what the
    controller does (a run is a function of its seed, however loaded the machine), so the tight real-time
    limit applies on the wall clock only; every step's compute is still counted against the 100 ms budget."""
    if config.runtime.clock == "sim" and config.mpc.time_limit < SIM_CLOCK_SOLVE_LIMIT_S:
        return replace(config.mpc, time_limit=SIM_CLOCK_SOLVE_LIMIT_S)
    return config.mpc


def _blend(local: Reference, cloud: Reference, z: float) -> Reference:
    try:
        return blend_references(local, cloud, z)
    except ValueError:  # no overlap in x (the cloud path ends behind the local one): stay local
        return local
