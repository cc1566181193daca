"""Planning a whole scenario in one call: grid, search and reference, as the CLI and the stacks use it."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

from afsp.planning.grid import DEFAULT_PREDICTION, LaneGrid, Prediction, build_grid, settled_y
from afsp.planning.reference import (
    Lead,
    ReferenceParams,
    ReferenceTrajectory,
    follow_profile,
    lane_change_under_way,
    reference_from_cells,
)
from afsp.planning.semantic_astar import (
    DEFAULT_COSTS,
    Heuristic,
    LaneChangeUnderWay,
    Move,
    PlannerParams,
    PlanResult,
    SemanticCosts,
    plan_path,
)
from afsp.scenario.limits import MIN_FOLLOW_SPEED_MPS
from afsp.scenario.model import Directive, Scenario


@dataclass(frozen=True)
class ScenarioPlan:
    grid: LaneGrid
    result: PlanResult
    reference: ReferenceTrajectory | None
    """None when no path was found."""

    def to_json(self) -> dict:
        data = self.result.to_json()
        data["grid"] = self.grid.to_json()
        data["params"]["route_lane"] = self.grid.route_lane
        data["reference"] = self.reference.to_json() if self.reference is not None else []
        return data


def reference_speed(style_speed: float | None, scenario: Scenario) -> float:
    """The speed a reference runs at [m/s]: the decision's style speed when it gave one, else the scenario's
    target speed (the one place this rule lives)."""
    return style_speed or scenario.target_speed


MIN_FOLLOW_SPEED = MIN_FOLLOW_SPEED_MPS
"""[m/s] The slowest speed a plan follows a lead car at (slower leads: the controller brakes behind them)."""


def lead_vehicle(scenario: Scenario, speed: float,
                 prediction: Prediction = DEFAULT_PREDICTION) -> tuple[int, float] | None:
    """(index, speed) of the nearest obstacle ahead in the ego's lane that moves forward slower than ``speed``;
    None when there is none. Its lane is the one its centre is in, or with a lane-following prediction the one
    it is predicted to end in (a car cutting in is the lead, one leaving the lane is not)."""
    width = scenario.road.lane_width
    ego_y = scenario.ego.lane * width
    ahead = [(o.x, k, o.speed) for k, o in enumerate(scenario.obstacles)
             if o.x > scenario.ego.x and 0.0 < o.speed < speed
             and abs(settled_y(scenario, o, prediction) - ego_y) < 0.5 * width]
    if not ahead:
        return None
    _, index, lead_speed = min(ahead)
    return index, lead_speed


def plan_scenario(
    scenario: Scenario,
    guide: Sequence[Directive] | None = None,
    theta: SemanticCosts = DEFAULT_COSTS,
    *,
    vanilla: bool = False,
    heuristic: Heuristic = "default",
    params: PlannerParams = PlannerParams(),
    reference_params: ReferenceParams = ReferenceParams(),
    speed: float | None = None,
    grid: LaneGrid | None = None,
    prediction: Prediction = DEFAULT_PREDICTION,
    tracking: Tracking | None = None,
) -> ScenarioPlan:
    """Plan a scenario. Directives: ``guide`` when given, else the scenario's ``guide``; ``vanilla=True`` (or no
    guide anywhere) runs vanilla A*. The reference runs at ``speed`` (default: the scenario's target speed),
    and the search's lane changes span the rows that reference needs at that speed under ``reference_params``
    (unless ``params.transition_rows`` fixes them; 1 restores the original one-row moves). When only shorter
    lane changes leave a path, the reference runs at the lower speed they are drivable at (``result.speed``).

    Moving obstacles block the cells where they will be when the ego gets there (:mod:`afsp.planning.grid`), so
    the search passes a slower car where a gap lets it. Where none does (no complete plan) and a slower car is
    ahead in the ego's lane, or where the only paths past it must be driven slower than it (lane changes
    shortened to fit), the plan follows it: grid and search again at the lead's speed, and the reference
    carries a speed profile (:func:`afsp.planning.reference.follow_profile`): never above the style speed, and
    wherever it runs behind the lead in its lane, a bumper gap of at least ``standstill_gap + time_headway·v``
    (1.5 s) to the lead predicted at the time the ego gets there (``reason`` says it follows). Plans that do not
    follow run at the style speed, capped only where the path curves.

    A plan made while the ego is part of the way through a lane change (the reference it follows, ``tracking``, or
    its pose says so: :func:`ego_lane_change`) may continue it over the rows left, and its reference then continues
    the step from there."""
    directives = tuple(guide) if guide is not None else (scenario.guide or ())
    planned_speed = style_speed = reference_speed(speed, scenario)
    followed: int | None = None
    grid = grid or build_grid(scenario, speed=planned_speed, prediction=prediction)
    vanilla = vanilla or not directives

    under_way = ego_lane_change(scenario, grid, planned_speed, reference_params, tracking)

    def search(on: LaneGrid, at: float) -> PlanResult:
        return plan_path(on, () if vanilla else directives, theta=None if vanilla else theta, heuristic=heuristic,
                         params=params, speed=at, reference_params=reference_params, under_way=under_way)

    derived = params.transition_rows is None and not params.legacy

    def pace(found: PlanResult, at: float) -> float:
        """The speed a found path can be driven at: ``at``, or less where only shorter lane changes fit; 0 for
        the one-row lane changes of the search's last resort, which no speed makes drivable."""
        if found.speed is not None:
            return min(at, found.speed)
        return 0.0 if derived else at

    result = search(grid, planned_speed)
    lead = lead_vehicle(scenario, planned_speed, prediction) if grid.moving else None
    # A complete path that only lane changes slower than the lead itself make drivable gains nothing on following
    # it (highway-v0 dense seed 2: a [KEEP] path through three lane changes at 11 m/s behind a 21.6 m/s lead).
    if lead is not None and result.complete and pace(result, planned_speed) >= lead[1]:
        lead = None
    if lead is not None:
        # No way past the slower car ahead at the planned speed (no gap): follow it at its speed instead.
        index, lead_speed = lead
        follow_speed = max(lead_speed, MIN_FOLLOW_SPEED)
        follow_grid = build_grid(scenario, speed=follow_speed, prediction=prediction, followed=index)
        following = search(follow_grid, follow_speed)
        faster = following.complete and pace(following, follow_speed) > pace(result, planned_speed)
        if following.found and (not result.complete and (following.complete or not result.found) or faster):
            why = (f"following vehicle {index} at {follow_speed:g} m/s: no gap to pass it at {planned_speed:g} m/s"
                   + (f"; {following.reason}" if following.reason else ""))
            grid, result, planned_speed, followed = follow_grid, replace(following, reason=why), follow_speed, index
    reference = None
    if result.found:
        # Where only shorter lane changes leave a path, the whole reference slows to the speed they allow.
        driven = min(planned_speed, result.speed) if result.speed is not None else planned_speed
        reference = reference_from_cells(grid, result.cells, driven, reference_params, result.under_way)
        if followed is not None:
            # The lane changes were drawn for ``driven``; the profile's curvature cap keeps them drivable.
            reference = follow_profile(reference, lead_of(scenario, followed, prediction), scenario.ego.x,
                                       0.5 * scenario.ego.length, style_speed, scenario.road.lane_width,
                                       reference_params)
    return ScenarioPlan(grid, result, reference)


@dataclass(frozen=True)
class Tracking:
    """The reference the ego follows, where the ego is along it: its lateral position relative to the ego's
    ``dy`` [m] (positive left) and its ``heading`` [rad]. A plan made while that reference is part of the way
    through a lane change continues the change from there (:func:`ego_lane_change`). The ego lags its reference,
    and judged from the ego's pose alone a change is seen only once the ego is 5 % of a lane across, so in traffic
    that re-plans every 0.3-0.7 s each plan restarted the change at the lane centre and it was never driven
    (highway-v0 dense, docs/traffic-benchmark.md)."""

    dy: float
    heading: float


TRACKED_MIN_FRACTION = 0.005
"""A reference this far across its step (0.5 % of a lane, 2 cm on a 4 m lane) and heading further out is changing
lanes. A reference has no tracking error, so the threshold only keeps rounding off its lane's centre from
counting; the pose's 5 % is for a car's tracking error."""


def ego_lane_change(scenario: Scenario, grid: LaneGrid, speed: float,
                    reference_params: ReferenceParams = ReferenceParams(),
                    tracking: Tracking | None = None) -> LaneChangeUnderWay | None:
    """The lane change the ego is part of the way through (re-planning while it drives one): the one the reference
    it follows is part of the way through at its position (``tracking``: from the first departure, since a
    reference has no tracking error), else the one its pose shows against its lane's centre on the grid
    (:func:`afsp.planning.reference.lane_change_under_way`); None when it is not changing lanes, or heads for a
    lane the road does not have."""
    ego = scenario.ego
    # A scenario that gives only the ego's lane puts it on that lane's centre.
    offset = 0.0 if ego.y is None else ego.y - grid.lane_y(grid.start[1])
    done = None
    if tracking is not None:
        done = lane_change_under_way(offset + tracking.dy, tracking.heading, grid.lane_width, speed,
                                     reference_params, min_fraction=TRACKED_MIN_FRACTION, steepness=False)
        if done is not None:
            offset += tracking.dy
    if done is None:
        done = lane_change_under_way(offset, ego.heading, grid.lane_width, speed, reference_params)
    move = Move.FL if offset > 0 else Move.FR
    lane = grid.start[1] + (1 if move is Move.FL else -1)
    if done is None or not 0 <= lane < grid.lanes:
        return None
    return LaneChangeUnderWay(move, done)


def lead_of(scenario: Scenario, index: int, prediction: Prediction = DEFAULT_PREDICTION) -> Lead:
    """Obstacle ``index`` as the lead car a plan follows (predicted as ``prediction`` says)."""
    obstacle = scenario.obstacles[index]
    half_length, half_width = obstacle.half_extents()
    y = obstacle.y_world(scenario.road.lane_width)
    target = settled_y(scenario, obstacle, prediction)
    return Lead(obstacle.x, y, obstacle.speed, obstacle.heading, half_length, half_width,
                None if target == y else target)


def parse_guide(text: str) -> tuple[Directive, ...]:
    """Parse ``"right,keep,left"`` into directives."""
    parts = [p for p in text.replace(" ", "").split(",") if p]
    if not parts:
        raise ValueError("guide: expected comma-separated directives such as right,keep,left")
    try:
        return tuple(Directive.parse(p) for p in parts)
    except ValueError as exc:
        raise ValueError(f"guide: {exc}") from None
