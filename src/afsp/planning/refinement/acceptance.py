"""Acceptable(feedback): when a trial's path is good enough to keep θ.

A trial is acceptable when all of these hold (numbers: :class:`AcceptanceRule` defaults):

1. **complete, in order** — a path was found and every directive was realized, in the order given;
2. **passes in time** — a lane change away from the route lane to pass an obstacle triggers within
   ``pass_window`` = 20 m before that obstacle's rear (about 4.8 s at the case study's 4.2 m/s) and not after
   its rear (``0 <= distance <= 20``); earlier is *premature*, later is *late*;
3. **returns after the obstacle** — a lane change back towards the route lane triggers (the ego centre reaches
   the centre of the lane it returns to) only ``return_margin`` = 2.0 m or more past the front of the obstacle
   it passed (``distance >= 2.0``; with the ego's 2.5 m half length its rear is then about level with the
   obstacle's front); earlier is *premature*. A return is premature too when the lane it returns to is blocked
   again within ``pass_window`` ahead (``ahead < 20``): the path then has to leave that lane again at once, so
   the return came before the end of the blocked corridor;
4. **clearance** — the path keeps at least ``min_clearance`` = 1.1 m from every true obstacle (ego centre to
   obstacle boundary: the ego half width 1.0 m plus 0.1 m);
5. **no OVERACT** — at most ``max_overacts`` = 0 repeated lateral moves.

Keep directives and merges (moves into a lane never driven before) carry no timing condition. The verdict
lists every violated condition with the directive and the numbers, so a refiner can act on it.

What is driven is the reference, so conditions 2-4 hold on the grid path **and** on the smooth reference when
the feedback carries its measures (``reference_distance``, ``reference_clearance``): a plan whose grid cells
keep 2 m from a car while its reference passes 0.3 m from it is not acceptable, and a pass that the grid
triggers in time but the reference completes past the obstacle's rear is late.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from afsp.planning.refinement.feedback import TrialFeedback

ViolationKind = Literal["no_path", "missed", "order", "premature", "late", "clearance", "overact"]


@dataclass(frozen=True)
class AcceptanceRule:
    """The thresholds of Acceptable (module docstring)."""

    pass_window: float = 20.0
    """Largest distance [m] before an obstacle's rear at which a pass may trigger."""
    return_margin: float = 2.0
    """How far [m] past the passed obstacle's front the ego centre must be when a return triggers."""
    min_clearance: float = 1.1
    """Smallest allowed distance [m] from the path to a true obstacle."""
    max_overacts: int = 0

    def to_json(self) -> dict:
        return {"pass_window": self.pass_window, "return_margin": self.return_margin,
                "min_clearance": self.min_clearance, "max_overacts": self.max_overacts}


DEFAULT_RULE = AcceptanceRule()


@dataclass(frozen=True)
class Violation:
    kind: ViolationKind
    message: str
    position: int | None = None
    """The directive concerned (0-based position in the guidance), if any."""

    def to_json(self) -> dict:
        return {"kind": self.kind, "position": self.position, "message": self.message}


@dataclass(frozen=True)
class Verdict:
    acceptable: bool
    violations: tuple[Violation, ...] = field(default_factory=tuple)

    def kinds(self) -> set[str]:
        return {v.kind for v in self.violations}

    def to_json(self) -> dict:
        return {"acceptable": self.acceptable, "violations": [v.to_json() for v in self.violations]}


def _label(d) -> str:
    return f"directive {d.position + 1} ({d.directive.value})"


def _obstacle(d) -> str:
    o = d.obstacle
    return f"{o.category} #{o.index} at x={o.x:.1f}" if o is not None else "no obstacle"


def _timing(d, distance: float, on: str, rule: AcceptanceRule) -> list[Violation]:
    """Conditions 2 and 3 for one directive, with ``distance`` measured on the grid path or (``on``) the
    reference."""
    if d.kind == "pass":
        if distance > rule.pass_window:
            return [Violation("premature", f"{_label(d)} triggered{on} {distance:.1f} m before the rear of "
                              f"{_obstacle(d)} (window {rule.pass_window:g} m)", d.position)]
        if distance < 0.0:
            return [Violation("late", f"{_label(d)} triggered{on} {-distance:.1f} m past the rear of "
                              f"{_obstacle(d)}", d.position)]
    elif d.kind == "return" and distance < rule.return_margin:
        where = f"{distance:.1f} m past" if distance >= 0 else f"{-distance:.1f} m before"
        return [Violation("premature", f"{_label(d)} returned{on} {where} the front of {_obstacle(d)} "
                          f"(needs >= {rule.return_margin:g} m past it)", d.position)]
    return []


def _corridor(d, rule: AcceptanceRule) -> list[Violation]:
    """Condition 3's second half: a return into a lane blocked again within the pass window."""
    if d.kind == "return" and d.ahead is not None and d.ahead < rule.pass_window:
        return [Violation("premature", f"{_label(d)} returned {d.ahead:.1f} m before the next obstacle of the lane "
                          f"it returns to (window {rule.pass_window:g} m): the corridor has not ended", d.position)]
    return []


def judge(feedback: TrialFeedback | dict, rule: AcceptanceRule = DEFAULT_RULE) -> Verdict:
    """Acceptable(feedback) with the reasons (module docstring). Takes the feedback or its JSON form."""
    if isinstance(feedback, dict):
        feedback = TrialFeedback.from_json(feedback)
    violations: list[Violation] = []
    if not feedback.found:
        return Verdict(False, (Violation("no_path", f"no collision-free path: {feedback.reason}"),))
    for d in feedback.directives:
        if not d.realized:
            violations.append(Violation("missed", f"{_label(d)} was not realized", d.position))
    steps = [d.step for d in feedback.directives if d.realized and d.step is not None]
    if steps != sorted(steps):
        violations.append(Violation("order", "directives were realized out of order"))
    for d in feedback.directives:
        if not d.realized or d.obstacle is None:
            continue
        for distance, on in ((d.distance, ""), (d.reference_distance, " on the reference")):
            if distance is not None:
                violations.extend(_timing(d, distance, on, rule))
        violations.extend(_corridor(d, rule))
    for clearance, what in ((feedback.min_clearance, "path"), (feedback.reference_clearance, "reference")):
        if clearance is not None and clearance < rule.min_clearance:
            violations.append(Violation("clearance", f"{what} clearance {clearance:.2f} m is below "
                                        f"{rule.min_clearance:g} m"))
    if feedback.overacts > rule.max_overacts:
        violations.append(Violation("overact", f"{feedback.overacts} OVERACT move(s) (repeated lateral moves)"))
    return Verdict(not violations, tuple(violations))


def acceptable(feedback: TrialFeedback | dict, rule: AcceptanceRule = DEFAULT_RULE) -> bool:
    """The paper's Acceptable(feedback) as a boolean; :func:`judge` gives the reasons."""
    return judge(feedback, rule).acceptable
