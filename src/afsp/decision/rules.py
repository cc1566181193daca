"""The offline, deterministic rule-based decision maker (the default).

It carries out the reasoning the prompt asks of a language model, explicitly:

1. enumerate the perceived objects and place them on the road (:mod:`afsp.decision.scene`);
2. assign each a risk level by lane and distance — *high*: in the ego lane within ``high_risk_distance``;
   *medium*: in the ego lane farther ahead, or in an adjacent lane within ``high_risk_distance``;
   *low*: the rest;
3. search the lane-level paths from the ego to the goal lane through the free intervals of the lanes (at most
   ``max_changes`` lane changes), preferring the fewest changes, then the side with more lateral clearance
   (the smallest gap to objects alongside on the way), then the left side (overtaking convention); with moving
   traffic and the goal beyond the prediction horizon a path may also end in another lane (ranked after every
   path that reaches the goal lane): a later plan returns;
4. turn the chosen path into directives — one LEFT/RIGHT per change, a KEEP where the ego stays in a lane
   for a while between changes (or before a first change that can wait), [KEEP] when no change is needed —
   and plan the return to the goal lane;
5. pick a style: *conservative* when the clearance is small, a pedestrian is near or no safe path exists,
   *aggressive* when no lane is occupied before the goal, *normal* otherwise.

With moving objects (relative speeds in the topology) step 3 runs on the predicted lane model of
:mod:`afsp.decision.scene`, the ego driving at the target speed: **overtake or follow**. A lead car ahead at
the target speed, or slower by less than ``Geometry.follow_margin`` (0.5 m/s), is never met: the plan keeps the
lane and follows it. A slower lead blocks the ego lane where the ego would catch up with it, so the search
overtakes when the target lane has the gaps at the predicted times — the front time gap
``Geometry.front_time_gap`` (1.5 s) behind whatever is ahead there and the rear time gap
``Geometry.rear_time_gap`` (1.0 s) ahead of a car closing from behind. When no such path exists the search is
repeated with the ego following every moving object ahead; its plan (usually [KEEP]) is the *follow*
decision; in it a path into a neighbouring lane whose traffic ahead moves at least
``RulesConfig.faster_lane_gain`` faster than the ego lane's goes first and one that much slower last (MOBIL's
speed incentive). Only then are the reduced margins tried. The reasoning names the lead's speed and the time
gaps now in the neighbouring lanes. A scene without moving objects takes exactly the static path above.

It answers in the same schema as the LLM, reasoning text included.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

from afsp.decision.plan import MAX_DIRECTIVES, DrivePlan, Style, StyleSpeeds
from afsp.decision.request import DecisionRequest, DecisionResult
from afsp.decision.scene import RELAXED_GEOMETRY, Change, Geometry, LaneModel, LaneState, PerceivedObject, RoadContext
from afsp.scenario.categories import ObjectKind
from afsp.scenario.limits import LANE_CHANGE_MIN_FRACTION
from afsp.scenario.model import Directive


@dataclass(frozen=True)
class RulesConfig:
    """Thresholds of the rule-based maker (distances in metres)."""

    geometry: Geometry = field(default_factory=Geometry)
    relaxed: Geometry = RELAXED_GEOMETRY
    """Margins tried when no path exists with ``geometry``; a plan found this way is conservative."""
    high_risk_distance: float = 30.0
    max_changes: int = 5
    keep_lead: float = 20.0
    """A first change that can start this far ahead or later gets a KEEP before it."""
    keep_gap: float = 6.0
    """A stay in a lane at least this long between two changes gets a KEEP."""
    conservative_clearance: float = 0.8
    """Below this lateral clearance along the path the style is conservative."""
    pedestrian_distance: float = 40.0
    """A dynamic object (pedestrian, child, animal) this close makes the style conservative."""
    max_expansions: int = 20000
    """Bound on the path enumeration."""
    faster_lane_gain: float = 1.0
    """[m/s] When no lane has the gaps to overtake (the follow decision), a path that ends in a lane whose traffic
    ahead moves at least this much faster than the ego lane's is preferred, and one that ends in a lane this much
    slower is avoided, even back into the goal lane (MOBIL's speed incentive, here in speed: the rear gap the path
    search checks is its safety criterion). ``math.inf`` turns it off (before 2026-12-21: always off)."""


@dataclass(frozen=True)
class LanePath:
    changes: tuple[Change, ...]
    clearance: float
    directives: tuple[Directive, ...]
    in_goal_lane: bool = True
    """Whether it ends in the goal lane (one that does not is a path only when the goal lies beyond the
    prediction horizon, :attr:`~afsp.decision.scene.LaneModel.goal_beyond_horizon`)."""


def risk_level(obj: PerceivedObject, ego_lane: int, config: RulesConfig, goal_distance: float) -> str:
    """high / medium / low by lane and distance (module docstring)."""
    ahead = obj.s >= 0.0
    if ahead and ego_lane in obj.lanes:
        if obj.s <= config.high_risk_distance:
            return "high"
        return "medium" if obj.s <= goal_distance else "low"
    adjacent = any(abs(lane - ego_lane) == 1 for lane in obj.lanes)
    if ahead and adjacent and obj.s <= config.high_risk_distance:
        return "medium"
    return "low"


def changing_towards(road: RoadContext, directive: Directive) -> bool:
    """Whether the ego is already changing lanes the way ``directive`` goes: at least
    ``LANE_CHANGE_MIN_FRACTION`` of a lane off its lane's centre on that side and heading further out."""
    side = 1.0 if directive is Directive.LEFT else -1.0
    return (side * road.ego_offset >= LANE_CHANGE_MIN_FRACTION * road.lane_width
            and side * road.ego_heading > 0.0)


def _encode(model: LaneModel, changes: tuple[Change, ...], config: RulesConfig) -> tuple[Directive, ...]:
    if not changes:
        return (Directive.KEEP,)
    directives: list[Directive] = []
    # No KEEP before a change the ego is already driving: the planner would realize the KEEP first and so
    # restart the change at the lane centre in every plan.
    if changes[0].latest_start >= config.keep_lead and not changing_towards(model.road, changes[0].directive):
        directives.append(Directive.KEEP)
    position = 0.0
    for index, change in enumerate(changes):
        if index > 0 and change.start - position >= config.keep_gap:
            directives.append(Directive.KEEP)
        directives.append(change.directive)
        position = change.start + model.geometry.change_length
    return tuple(directives)


def _clearance(model: LaneModel, changes: tuple[Change, ...]) -> float:
    """Bottleneck lateral clearance [m] of a path, capped at one lane width (farther is as good)."""
    length = model.geometry.change_length
    lane, entered = model.road.ego_lane, 0.0
    worst = math.inf
    for change in changes:
        worst = min(worst, model.lateral_clearance(lane, entered, change.start + length))
        lane, entered = change.to_lane, change.start
    worst = min(worst, model.lateral_clearance(lane, entered, model.road.goal_distance))
    return min(worst, model.road.lane_width)


def lane_paths(model: LaneModel, config: RulesConfig, past_goal_lane: bool = False) -> list[LanePath]:
    """Every lane-level path to the goal with at most ``max_changes`` changes and at most 6 directives; a path
    that has reached the goal lane is extended further only with ``past_goal_lane`` (the speed incentive
    weighs lanes beyond it)."""
    start = model.start()
    if start is None:
        return []
    found: list[LanePath] = []
    budget = [config.max_expansions]

    def walk(state: LaneState, changes: tuple[Change, ...], seen: frozenset[tuple[int, int]]) -> None:
        budget[0] -= 1
        if budget[0] < 0:
            return
        if model.at_goal(state):
            directives = _encode(model, changes, config)
            in_goal_lane = state.lane == model.road.goal_lane
            if len(directives) <= MAX_DIRECTIVES:
                found.append(LanePath(changes, _clearance(model, changes), directives, in_goal_lane))
            if in_goal_lane and not past_goal_lane:
                return
        if len(changes) >= config.max_changes:
            return
        for directive in (Directive.LEFT, Directive.RIGHT):
            for nxt, change in model.changes(state, directive):
                key = (nxt.lane, nxt.interval)
                if key not in seen:
                    walk(nxt, (*changes, change), seen | {key})

    walk(start, (), frozenset({(start.lane, start.interval)}))
    return found


def _rank(path: LanePath) -> tuple:
    first = path.changes[0].directive if path.changes else Directive.KEEP
    return (not path.in_goal_lane, len(path.changes), -round(path.clearance, 1),
            0 if first is Directive.LEFT else 1, [c.start for c in path.changes])


LaneClass = Callable[[int | None], int]
"""The follow decision's speed incentive: a lane (None: the ego lane) -> +1 faster, 0, -1 slower."""


def best_path(paths: list[LanePath], lane_class: LaneClass | None = None) -> LanePath | None:
    """The best-ranked path; ``lane_class(lane)`` (+1 faster, 0, -1 slower than the ego lane, the follow
    decision's speed incentive) ranks before everything else when given."""
    if lane_class is None:
        return min(paths, key=_rank, default=None)
    return min(paths, key=lambda p: (-lane_class(_end_lane(p)), *_rank(p)), default=None)


def _end_lane(path: LanePath) -> int | None:
    return path.changes[-1].to_lane if path.changes else None


def speed_incentive(model: LaneModel, gain: float) -> LaneClass:
    """``lane -> +1 / 0 / -1``: whether the traffic ahead in ``lane`` (None: the ego lane) moves at least ``gain``
    faster, within ``gain`` of, or at least ``gain`` slower than the ego lane's
    (:meth:`~afsp.decision.scene.LaneModel.lane_speed`)."""
    # Once per lane: the ranking asks for every path it compares.
    speeds = [model.lane_speed(lane) for lane in range(model.road.lanes)]
    own = speeds[model.road.ego_lane]

    def lane_class(lane: int | None) -> int:
        if lane is None:
            return 0
        difference = speeds[lane] - own
        return 1 if difference >= gain else -1 if difference <= -gain else 0

    return lane_class


class RulesDecisionMaker:
    """The offline default decision maker (module docstring)."""

    name = "rules"

    def __init__(self, config: RulesConfig | None = None, speeds: StyleSpeeds | None = None) -> None:
        self.config = config or RulesConfig()
        self.speeds = speeds or StyleSpeeds()

    def plan(self, request: DecisionRequest) -> DrivePlan:
        """The plan with its reasoning text (what :meth:`decide` wraps)."""
        config = self.config
        road = request.road()
        model = LaneModel(request.topology, road, config.geometry)
        lines = [_enumerate(model, road.ego_lane, config)]
        if model.moving:
            lines.append(_motion(model))
        paths = lane_paths(model, config)
        relaxed = False
        lane_class: LaneClass | None = None
        if not paths and model.moving:
            follow_model = LaneModel(request.topology, road, config.geometry, follow=True)
            incentive = math.isfinite(config.faster_lane_gain)
            paths = lane_paths(follow_model, config, past_goal_lane=incentive)
            if paths:
                model = follow_model
                lines.append(_follow_note(model))
                if incentive:
                    lane_class = speed_incentive(model, config.faster_lane_gain)
        if not paths:
            for follow in (False, True) if model.moving else (False,):
                relaxed_model = LaneModel(request.topology, road, config.relaxed, follow=follow)
                paths = lane_paths(relaxed_model, replace(config, geometry=config.relaxed))
                if paths:
                    relaxed, model = True, relaxed_model
                    lines.append("No path keeps the full safety gaps; using reduced margins.")
                    if follow:
                        lines.append(_follow_note(model))
                    break
        chosen = best_path(paths, lane_class)
        if chosen is None:
            lines.append(f"No lane-level path to goal lane {road.goal_lane} is free: "
                         "keep the lane and slow down.")
            return DrivePlan.make((Directive.KEEP,), Style.CONSERVATIVE, request.target_speed, self.speeds,
                                  " ".join(lines))
        if lane_class is not None:
            lines.append(_incentive_note(model, chosen, lane_class))
        faster = lane_class is not None and lane_class(_end_lane(chosen)) > 0
        lines.append(_explain(model, paths, chosen, faster=faster))
        style, why = _style(model, chosen, relaxed, config)
        lines.append(f"Style {style.value}: {why}.")
        return DrivePlan.make(chosen.directives, style, request.target_speed, self.speeds, " ".join(lines))

    def decide(self, request: DecisionRequest) -> DecisionResult:
        """The plan, verified like any other; a rejected rules plan is still used (nothing is safer to fall
        back to) and its verification status says so."""
        from afsp.decision.verify import VerifyConfig, verify_plan

        started = time.perf_counter()
        plan = self.plan(request)
        checked = verify_plan(plan, request.topology, request.road(), request.target_speed, self.speeds,
                              VerifyConfig(geometry=self.config.geometry, relaxed=self.config.relaxed,
                                           high_risk_distance=self.config.high_risk_distance))
        return DecisionResult(plan=checked.plan if not checked.rejected else plan, backend=self.name,
                              source="rules", latency_s=time.perf_counter() - started,
                              verification=checked.report)


def _lane_word(lane: int, ego_lane: int) -> str:
    if lane == ego_lane:
        return f"lane {lane} (ego lane)"
    return f"lane {lane} ({'left' if lane > ego_lane else 'right'})"


def _enumerate(model: LaneModel, ego_lane: int, config: RulesConfig) -> str:
    if not model.objects:
        return "Objects: none detected."
    parts = []
    for number, obj in enumerate(model.objects, start=1):
        where = (", ".join(_lane_word(j, ego_lane) for j in obj.lanes)
                 or f"off the road (lane {obj.center_lane})")
        risk = risk_level(obj, ego_lane, config, model.road.goal_distance)
        parts.append(f"({number}) {obj.describe()}{obj.describe_motion()}: {where}, {obj.s:.1f} m ahead, "
                     f"risk {risk}")
    return "Objects: " + "; ".join(parts) + "."


def _seconds(value: float) -> str:
    return "none" if math.isinf(value) else f"{value:.1f} s"


def _motion(model: LaneModel) -> str:
    """The lead's speed against the target and the time gaps now in the neighbouring lanes."""
    road, geometry = model.road, model.geometry
    speed = road.drive_speed
    text = []
    lead = model.lead()
    if lead is None:
        text.append("No lead ahead in the ego lane.")
    elif not lead.moving:
        text.append(f"The lead {lead.category} at {lead.s:.1f} m stands still.")
    elif lead.ground_speed >= speed - geometry.follow_margin:
        text.append(f"The lead {lead.category} at {lead.s:.1f} m moves at {lead.ground_speed:.1f} m/s, "
                    f"within {geometry.follow_margin:g} m/s of the {speed:g} m/s target: follow it.")
    else:
        text.append(f"The lead {lead.category} at {lead.s:.1f} m moves at {lead.ground_speed:.1f} m/s, "
                    f"{speed - lead.ground_speed:.1f} m/s below the {speed:g} m/s target: overtake if a "
                    "neighbouring lane has the gaps.")
    gaps = []
    for lane in (road.ego_lane + 1, road.ego_lane - 1):
        if 0 <= lane < road.lanes:
            front, rear = model.time_gaps(lane)
            gaps.append(f"lane {lane} front {_seconds(front)}, rear {_seconds(rear)}")
    if gaps:
        text.append(f"Time gaps now: {'; '.join(gaps)} (needed at the predicted times: front "
                    f"{geometry.front_time_gap:g} s, rear {geometry.rear_time_gap:g} s).")
    return " ".join(text)


def _follow_note(model: LaneModel) -> str:
    lead = model.lead()
    what = f"the {lead.category} ahead" if lead is not None and lead.moving else "the traffic ahead"
    return (f"No lane has the gaps to overtake: follow {what} with a "
            f"{model.geometry.front_time_gap:g} s headway.")


def _incentive_note(model: LaneModel, chosen: LanePath, lane_class: LaneClass) -> str:
    """The follow decision's lane speeds, and why the chosen lane."""
    road = model.road
    speeds = ", ".join(f"lane {lane} {model.lane_speed(lane):.1f} m/s" for lane in range(road.lanes)
                       if abs(lane - road.ego_lane) <= 1)
    lane = _end_lane(chosen)
    if lane is not None and lane_class(lane) > 0:
        why = f"lane {lane} is faster: move there and follow"
    elif lane is None:
        why = "no reachable lane is faster: stay"
    else:
        why = f"lane {lane} is as fast"
    return f"Speed of the traffic ahead: {speeds}; {why}."


def _explain(model: LaneModel, paths: list[LanePath], chosen: LanePath, faster: bool = False) -> str:
    road = model.road
    blocker = model.blocking_object(road.ego_lane, 0.0)
    if faster:
        return (f"Return to goal lane {road.goal_lane} in a later plan. "
                f"Plan: {', '.join(d.value.upper() for d in chosen.directives)}.")
    if not chosen.in_goal_lane:
        lane = chosen.changes[-1].to_lane if chosen.changes else road.ego_lane
        return (f"Goal lane {road.goal_lane} cannot be reached with the gaps now, and the goal at "
                f"{road.goal_distance:.1f} m lies beyond the {model.geometry.prediction_horizon:g} s the traffic is "
                f"predicted: drive in lane {lane} and return in a later plan. "
                f"Plan: {', '.join(d.value.upper() for d in chosen.directives)}.")
    if not chosen.changes:
        if blocker is None or blocker.s > road.goal_distance:
            return f"Ego lane {road.ego_lane} is free up to the goal at {road.goal_distance:.1f} m: keep it."
        return f"Ego lane {road.ego_lane} leads to the goal at {road.goal_distance:.1f} m: keep it."
    text = []
    if blocker is not None and blocker.s <= road.goal_distance:
        text.append(f"Ego lane {road.ego_lane} is blocked by the {blocker.describe()}.")
    elif road.ego_lane != road.goal_lane:
        text.append(f"Ego lane {road.ego_lane} is free, but the goal is in lane {road.goal_lane}.")
    sides = []
    for directive in (Directive.LEFT, Directive.RIGHT):
        side = [p for p in paths if p.changes and p.changes[0].directive is directive]
        best = best_path(side)
        lane = road.ego_lane + (1 if directive is Directive.LEFT else -1)
        if not 0 <= lane < road.lanes:
            sides.append(f"{directive.value}: no lane")
        elif best is None:
            sides.append(f"{directive.value} (lane {lane}): no free path")
        else:
            count = len(best.changes)
            sides.append(f"{directive.value} (lane {lane}): {count} change{'s' if count != 1 else ''}, "
                         f"clearance {best.clearance:.1f} m")
    text.append("Options " + "; ".join(sides) + ".")
    first = chosen.changes[0]
    text.append(f"Choose {first.directive.value} into lane {first.to_lane} "
                f"(fewest changes, then more clearance).")
    returns = [c for c in chosen.changes[1:]]
    if returns:
        moves = ", ".join(f"{c.directive.value} into lane {c.to_lane} after {c.start:.1f} m" for c in returns)
        text.append(f"Then {moves}; goal lane {road.goal_lane} at {road.goal_distance:.1f} m.")
    text.append(f"Plan: {', '.join(d.value.upper() for d in chosen.directives)}.")
    return " ".join(text)


def _style(model: LaneModel, chosen: LanePath, relaxed: bool, config: RulesConfig) -> tuple[Style, str]:
    if relaxed:
        return Style.CONSERVATIVE, "safety margins had to be reduced"
    near_people = [o for o in model.objects if o.kind is ObjectKind.DYNAMIC
                   and 0.0 <= o.s <= config.pedestrian_distance]
    if near_people:
        return Style.CONSERVATIVE, f"a {near_people[0].category} is {near_people[0].s:.1f} m ahead"
    if chosen.clearance < config.conservative_clearance:
        return Style.CONSERVATIVE, f"lateral clearance only {chosen.clearance:.1f} m"
    occupied = [o for o in model.objects if o.lanes and 0.0 <= o.s <= model.road.goal_distance]
    if not occupied:
        return Style.AGGRESSIVE, "no lane is occupied before the goal"
    return Style.NORMAL, f"lateral clearance {chosen.clearance:.1f} m"
