"""Plan verification (beyond the paper): check a DrivePlan against the road and the topology before it leaves
the decision layer, repair it where a small change suffices, or reject it so that the caller falls back.

Checks, on the lane-level model of :mod:`afsp.decision.scene` (perceived objects only):

* every LEFT/RIGHT moves into a lane that exists;
* at the point of change the lane moved into (and the lane left) is free of perceived objects, with the
  safety gap, over the length of a lane change; KEEP holds the lane;
* the sequence ends in the goal lane, in a free stretch that reaches the goal;
* the speed suits the style: the reference speed is the style's speed, and an aggressive style is not used
  with a high-risk object ahead.

With moving objects (relative speeds in the topology) the lane model is the predicted one of
:mod:`afsp.decision.scene`: every object is predicted at constant velocity to the time the ego, driving at the
plan's reference speed, reaches it, and the gaps — the safety gap, the front time gap behind an object ahead and
the rear time gap before one closing from behind, in the lane moved into and the lane left — are checked there.
A plan also passes when it passes with the ego following the moving objects ahead (their speed when slower,
the planner keeping the headway): following is a safe way to drive it.

Repairs, tried in this order, each recorded with its reason: drop directives that leave the road; drop one
directive; swap two neighbouring directives; accept the plan with reduced margins (:data:`RELAXED_GEOMETRY`)
and set the style to conservative; reset the reference speed or tone the style down. A plan that still fails
is rejected (the original plan comes back with the reasons).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from afsp.decision.plan import DrivePlan, Style, StyleSpeeds
from afsp.decision.request import Repair, VerificationReport, VerificationStatus
from afsp.decision.scene import RELAXED_GEOMETRY, Geometry, LaneModel, LaneState, RoadContext
from afsp.perception.topology import TopologyGraph
from afsp.scenario.model import Directive

_SPEED_TOLERANCE = 1e-6


@dataclass(frozen=True)
class VerifyConfig:
    geometry: Geometry = field(default_factory=Geometry)
    relaxed: Geometry | None = RELAXED_GEOMETRY
    """Second, reduced margins: a plan that passes only with them is kept but driven conservatively."""
    high_risk_distance: float = 30.0
    """An object in the ego lane this close [m] rules out the aggressive style."""


@dataclass(frozen=True)
class Verification:
    plan: DrivePlan
    """The verified (possibly repaired) plan; the original one when rejected."""
    report: VerificationReport

    @property
    def rejected(self) -> bool:
        return self.report.status is VerificationStatus.REJECTED


def _offroad(directives: tuple[Directive, ...], road: RoadContext
             ) -> tuple[tuple[Directive, ...], list[Repair]]:
    lane, kept, repairs = road.ego_lane, [], []
    for index, directive in enumerate(directives):
        delta = {Directive.LEFT: 1, Directive.RIGHT: -1}.get(directive, 0)
        if not 0 <= lane + delta < road.lanes:
            repairs.append(Repair(action="drop", index=index,
                                  reason=f"{directive.value.upper()} #{index + 1} would move into lane "
                                         f"{lane + delta}, which does not exist (lanes 0..{road.lanes - 1})"))
            continue
        lane += delta
        kept.append(directive)
    return tuple(kept), repairs


def sequence_problem(model: LaneModel, directives: tuple[Directive, ...]) -> str | None:
    """None when some choice of change points realizes the directives and reaches the goal; else why not."""
    road = model.road
    start = model.start()
    if start is None:
        blocker = model.blocking_object(road.ego_lane, 0.0)
        what = f" by the {blocker.describe()}" if blocker else ""
        return f"the ego lane {road.ego_lane} is occupied where the ego stands{what}"
    states: list[LaneState] = [start]
    for index, directive in enumerate(directives):
        if directive is Directive.KEEP:
            continue
        nxt = [s for state in states for s, _ in model.changes(state, directive)]
        if not nxt:
            lane = states[0].lane
            target = lane + (1 if directive is Directive.LEFT else -1)
            blocker = min((o for o in model.objects if target in o.lanes or lane in o.lanes),
                          key=lambda o: abs(o.s - states[0].position), default=None)
            what = f" (nearest: {blocker.describe()})" if blocker else ""
            return (f"{directive.value.upper()} #{index + 1}: no free stretch of "
                    f"{model.geometry.change_length:g} m in lanes {lane} and {target} at the point of change"
                    f"{what}")
        # Keep the earliest arrival per interval: it dominates later ones.
        best: dict[tuple[int, int], LaneState] = {}
        for s in nxt:
            key = (s.lane, s.interval)
            if key not in best or s.position < best[key].position:
                best[key] = s
        states = list(best.values())
    if any(model.at_goal(s) for s in states):
        return None
    lanes = sorted({s.lane for s in states})
    if road.goal_lane not in lanes:
        return f"the plan ends in lane {lanes[0]}, not in the goal lane {road.goal_lane}"
    blocker = model.blocking_object(road.goal_lane, min(s.position for s in states))
    what = f" the {blocker.describe()}" if blocker else " an object"
    return f"the plan ends in goal lane {road.goal_lane} before{what} that blocks it short of the goal"


@dataclass(frozen=True)
class _Models:
    """The lane model, and for moving traffic the same with the ego following (module docstring)."""

    models: tuple[LaneModel, ...]

    @classmethod
    def build(cls, topology: TopologyGraph, road: RoadContext, geometry: Geometry) -> _Models:
        model = LaneModel(topology, road, geometry)
        if not model.moving:
            return cls((model,))
        return cls((model, LaneModel(topology, road, geometry, follow=True)))

    @property
    def main(self) -> LaneModel:
        return self.models[0]

    def problem(self, directives: tuple[Directive, ...]) -> str | None:
        """None when some model realizes the directives; else the first model's reason."""
        first: str | None = None
        for model in self.models:
            found = sequence_problem(model, directives)
            if found is None:
                return None
            first = first or found
        return first


def _style_repairs(plan: DrivePlan, model: LaneModel, target_speed: float, speeds: StyleSpeeds,
                   config: VerifyConfig) -> tuple[DrivePlan, list[Repair]]:
    repairs: list[Repair] = []
    style = plan.style
    threat = [o for o in model.objects
              if model.road.ego_lane in o.lanes and 0.0 <= o.s <= config.high_risk_distance]
    if style is Style.AGGRESSIVE and threat:
        style = Style.NORMAL
        repairs.append(Repair(action="restyle", reason=f"aggressive style with the {threat[0].describe()} "
                                                        "in the ego lane; toned down to normal"))
    speed = speeds.speed(style, target_speed)
    if abs(plan.reference_speed - speed) > _SPEED_TOLERANCE and not repairs:
        repairs.append(Repair(action="restyle",
                              reason=f"reference speed {plan.reference_speed:.2f} m/s does not suit style "
                                     f"{style.value} ({speed:.2f} m/s); reset"))
    if repairs:
        plan = plan.model_copy(update={"style": style, "reference_speed": speed})
    return plan, repairs


def _repair_sequence(models: _Models, directives: tuple[Directive, ...], problem: str
                     ) -> tuple[tuple[Directive, ...], Repair] | None:
    """The first single drop or neighbour swap that makes the sequence pass, or None."""
    candidates: list[tuple[tuple[Directive, ...], Repair]] = []
    for i in range(len(directives)):
        if len(directives) > 1:
            candidates.append((directives[:i] + directives[i + 1:],
                               Repair(action="drop", index=i,
                                      reason=f"dropped {directives[i].value.upper()} #{i + 1}: {problem}")))
    for i in range(len(directives) - 1):
        if directives[i] != directives[i + 1]:
            swapped = directives[:i] + (directives[i + 1], directives[i]) + directives[i + 2:]
            candidates.append((swapped, Repair(action="reorder", index=i,
                                               reason=f"swapped #{i + 1} and #{i + 2}: {problem}")))
    return next(((d, r) for d, r in candidates if models.problem(d) is None), None)


def verify_plan(plan: DrivePlan, topology: TopologyGraph, road: RoadContext, target_speed: float,
                speeds: StyleSpeeds | None = None, config: VerifyConfig | None = None) -> Verification:
    """Check, repair or reject a plan (module docstring). Pure: depends only on its arguments."""
    speeds = speeds or StyleSpeeds()
    config = config or VerifyConfig()
    if any(node.moving for node in topology.nodes):
        # The gaps at the times this plan's own speed gives.
        road = replace(road, plan_speed=plan.reference_speed)
    models = _Models.build(topology, road, config.geometry)
    model = models.main
    directives, repairs = _offroad(plan.directives, road)
    reasons = [r.reason for r in repairs]
    reduced = False
    problem = models.problem(directives) if directives else "no directive is left"
    if problem is not None:
        reasons.append(problem)
        fixed = _repair_sequence(models, directives, problem) if directives else None
        if fixed is None and config.relaxed is not None and directives:
            relaxed = _Models.build(topology, road, config.relaxed)
            if relaxed.problem(directives) is None:
                reduced = True
            else:
                fixed = _repair_sequence(relaxed, directives, problem)
                reduced = fixed is not None
        if fixed is None and not reduced:
            return Verification(plan, VerificationReport(status=VerificationStatus.REJECTED,
                                                         repairs=tuple(repairs), reasons=tuple(reasons)))
        if fixed is not None:
            directives = fixed[0]
            repairs.append(fixed[1])
    repaired = plan.model_copy(update={"directives": directives}) if directives != plan.directives else plan
    if reduced:
        reasons.append("the plan passes only with the reduced margins")
        if repaired.style is not Style.CONSERVATIVE:
            repairs.append(Repair(action="restyle", reason="passes only with reduced margins; style set to "
                                                            "conservative"))
            repaired = repaired.model_copy(update={"style": Style.CONSERVATIVE,
                                                   "reference_speed": speeds.speed(Style.CONSERVATIVE,
                                                                                   target_speed)})
    repaired, style_repairs = _style_repairs(repaired, model, target_speed, speeds, config)
    repairs += style_repairs
    reasons += [r.reason for r in style_repairs]
    status = VerificationStatus.REPAIRED if repairs else VerificationStatus.VERIFIED
    return Verification(repaired, VerificationReport(status=status, repairs=tuple(repairs),
                                                     reasons=tuple(reasons)))
