"""The structured feedback of one planner trial: what AStarPathGenerate returns instead of the full path.

For each directive: where its semantic cost triggered (the cell the realizing move leads to, and its world
position), which obstacle it relates to and the longitudinal distance to it; for the path: completeness, the
minimum clearance, the OVERACT count and the other category counts. The full plan is kept as an artifact
(:mod:`.tools`) and referenced by ``artifact``.

Which obstacle a lateral directive relates to (obstacles "in" a lane are those that block at least one of its
cells in the planner's grid; x extents are the true footprints'):

* **pass** — a move away from the route lane: the first obstacle in the lane being left that is not yet passed
  at the trigger point. ``distance`` = obstacle rear − trigger x [m]: how far ahead it still is.
* **return** — a move towards the route lane, into a lane the path left earlier: the last obstacle of that lane
  the path has passed since leaving it (or, when it has passed none, the first one ahead of the departure).
  ``distance`` = trigger x − obstacle front [m]: how far past the obstacle's front the ego centre is when it
  reaches the centre of the lane it returns to (negative: it returned before passing it). ``ahead`` = rear of
  the next obstacle in that lane before the goal − trigger x [m] (None: the lane is free to the goal): a return
  into a lane that is blocked again soon after is a return before the corridor ends, which the path must leave
  again (the paper's "premature trigger" of the refinement case study).
* **merge** — a move towards the route lane into a lane never driven before: the first obstacle ahead in it,
  ``distance`` = obstacle rear − trigger x; no timing is judged.
* **keep** — the nearest obstacle to the trigger point; ``distance`` = Euclidean clearance [m].

What is driven is the smooth reference, not the grid path, so when the trial's reference is given the same
measures are taken on it too: ``reference_distance`` uses, instead of the grid's trigger cell, the first point
where the reference reaches the target lane's centre (within ``LANE_REACHED`` m) after the realizing move
starts, with the same obstacle and sign; ``reference_clearance`` is the smallest distance from the reference
(between the start and the goal) to a true obstacle. Acceptance judges both.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from afsp.planning.grid import Footprint, LaneGrid
from afsp.planning.reference import ReferenceTrajectory
from afsp.planning.semantic_astar import LANE_DELTA, REALIZING_MOVE, Category, Move, PlanResult, SemanticCosts
from afsp.scenario.model import Directive

DirectiveKind = Literal["pass", "return", "merge", "keep"]
FEEDBACK_VERSION = 2
LANE_REACHED = 0.05
"""[m] how close to a lane's centre the reference must be to count as having reached that lane."""
_CLEARANCE_SAMPLES = 6
"""Points per move segment at which the path's clearance is measured (cell centres included)."""


@dataclass(frozen=True)
class RelatedObstacle:
    index: int
    category: str
    x: float
    y: float
    rear: float
    """Smallest x [m] of the true footprint."""
    front: float
    """Largest x [m] of the true footprint."""

    def to_json(self) -> dict:
        return {"index": self.index, "category": self.category, "x": round(self.x, 3), "y": round(self.y, 3),
                "rear": round(self.rear, 3), "front": round(self.front, 3)}


@dataclass(frozen=True)
class DirectiveFeedback:
    """One directive of the guidance in a trial (see the module docstring for ``kind`` and ``distance``)."""

    position: int
    """0-based position in the guidance."""
    directive: Directive
    realized: bool
    kind: DirectiveKind
    step: int | None = None
    """Index of the realizing move."""
    cell: tuple[int, int] | None = None
    xy: tuple[float, float] | None = None
    """World position [m] where the directive's semantic cost triggered."""
    obstacle: RelatedObstacle | None = None
    distance: float | None = None
    """[m], sign convention by ``kind``."""
    clearance: float | None = None
    """Distance [m] from the trigger point to the nearest true obstacle."""
    reference_distance: float | None = None
    """``distance`` measured where the reference reaches the target lane (None: no reference, or it never
    reaches it)."""
    ahead: float | None = None
    """Returns only: how far [m] past the trigger x the next obstacle of the lane returned to begins (None: free
    to the goal)."""

    def to_json(self) -> dict:
        return {
            "position": self.position, "directive": self.directive.value, "realized": self.realized,
            "kind": self.kind, "step": self.step, "cell": list(self.cell) if self.cell else None,
            "xy": [round(self.xy[0], 3), round(self.xy[1], 3)] if self.xy else None,
            "obstacle": self.obstacle.to_json() if self.obstacle else None,
            "distance": None if self.distance is None else round(self.distance, 3),
            "clearance": None if self.clearance is None or math.isinf(self.clearance) else round(self.clearance, 3),
            "reference_distance": None if self.reference_distance is None else round(self.reference_distance, 3),
            "ahead": None if self.ahead is None else round(self.ahead, 3),
        }


@dataclass(frozen=True)
class TrialFeedback:
    """The paper's structured feedback for one trial."""

    trial: int
    theta: SemanticCosts
    guidance: tuple[Directive, ...]
    found: bool
    complete: bool
    reason: str
    directives: tuple[DirectiveFeedback, ...]
    min_clearance: float | None
    """Smallest distance [m] from the path (cell centres and the segments between them) to a true obstacle."""
    overacts: int
    contradictions: int
    """WRONG moves while directives were still pending (acting against the current directive)."""
    detours: int
    """Lateral moves after every directive was realized (weaving the planner had to add)."""
    categories: dict[str, int] = field(default_factory=dict)
    cost: float | None = None
    artifact: str | None = None
    reference_clearance: float | None = None
    """Smallest distance [m] from the reference, between the start and the goal, to a true obstacle."""

    def to_json(self) -> dict:
        return {
            "version": FEEDBACK_VERSION, "trial": self.trial, "theta": [round(v, 6) for v in self.theta],
            "guidance": [d.value for d in self.guidance], "found": self.found, "complete": self.complete,
            "reason": self.reason, "directives": [d.to_json() for d in self.directives],
            "min_clearance": None if self.min_clearance is None else round(self.min_clearance, 3),
            "overacts": self.overacts, "contradictions": self.contradictions, "detours": self.detours,
            "categories": dict(self.categories), "cost": None if self.cost is None else round(self.cost, 4),
            "artifact": self.artifact,
            "reference_clearance": None if self.reference_clearance is None else round(self.reference_clearance, 3),
        }

    @classmethod
    def from_json(cls, data: dict) -> TrialFeedback:
        """Rebuild from :meth:`to_json` (acceptance can then judge feedback that went through JSON)."""
        directives = []
        for d in data.get("directives", []):
            o = d.get("obstacle")
            directives.append(DirectiveFeedback(
                position=int(d["position"]), directive=Directive(d["directive"]), realized=bool(d["realized"]),
                kind=d["kind"], step=d.get("step"), cell=tuple(d["cell"]) if d.get("cell") else None,
                xy=tuple(d["xy"]) if d.get("xy") else None,
                obstacle=RelatedObstacle(**o) if o else None, distance=d.get("distance"),
                clearance=d.get("clearance"), reference_distance=d.get("reference_distance"),
                ahead=d.get("ahead")))
        return cls(trial=int(data["trial"]), theta=SemanticCosts(*data["theta"]),
                   guidance=tuple(Directive(g) for g in data.get("guidance", [])), found=bool(data["found"]),
                   complete=bool(data["complete"]), reason=data.get("reason", ""), directives=tuple(directives),
                   min_clearance=data.get("min_clearance"), overacts=int(data.get("overacts", 0)),
                   contradictions=int(data.get("contradictions", 0)), detours=int(data.get("detours", 0)),
                   categories=dict(data.get("categories", {})), cost=data.get("cost"),
                   artifact=data.get("artifact"), reference_clearance=data.get("reference_clearance"))


def x_extent(f: Footprint) -> tuple[float, float]:
    """(rear, front): the x range [m] of a true footprint."""
    if f.radius is not None:
        return f.x - f.radius, f.x + f.radius
    half = abs(math.cos(f.heading)) * f.half_length + abs(math.sin(f.heading)) * f.half_width
    return f.x - half, f.x + half


def _related(f: Footprint) -> RelatedObstacle:
    rear, front = x_extent(f)
    return RelatedObstacle(f.index, f.category, f.x, f.y, rear, front)


def lane_obstacles(grid: LaneGrid) -> dict[int, list[Footprint]]:
    """For each lane, the true footprints of the obstacles that block at least one of its cells."""
    lanes: dict[int, set[int]] = {}
    for (_, j), indices in grid.blocked_by.items():
        lanes.setdefault(j, set()).update(indices)
    return {j: [grid.obstacles[k] for k in sorted(indices)] for j, indices in lanes.items()}


def path_clearance(grid: LaneGrid, cells: tuple[tuple[int, int], ...]) -> float | None:
    """Minimum clearance [m] along the polyline through the cell centres; None without a path or obstacles."""
    if not cells or not grid.obstacles:
        return None
    points = [grid.cell_center(*c) for c in cells]
    best = grid.clearance(*points[0])
    for (x0, y0), (x1, y1) in zip(points, points[1:], strict=False):
        for s in range(1, _CLEARANCE_SAMPLES + 1):
            t = s / _CLEARANCE_SAMPLES
            best = min(best, grid.clearance(x0 + t * (x1 - x0), y0 + t * (y1 - y0)))
    return best


def reference_clearance(grid: LaneGrid, reference: ReferenceTrajectory | None) -> float | None:
    """Minimum clearance [m] of the reference's samples between the start and the goal (the reference is
    sampled at most 0.5 m apart); None without a reference or obstacles."""
    if reference is None or not grid.obstacles:
        return None
    x_goal = grid.cell_center(*grid.goal)[0]
    inside = (reference.x >= grid.origin_x) & (reference.x <= x_goal)
    if not np.any(inside):
        return None
    xs, ys = reference.x[inside], reference.y[inside]
    return float(min(np.min(f.distance_field(xs, ys)) for f in grid.obstacles))


def reference_arrival(grid: LaneGrid, reference: ReferenceTrajectory, lane: int, after_x: float) -> float | None:
    """The first x [m] at or after ``after_x`` where the reference is at ``lane``'s centre; None if never."""
    at = (reference.x >= after_x) & (np.abs(reference.y - grid.lane_y(lane)) <= LANE_REACHED)
    hits = np.flatnonzero(at)
    return float(reference.x[hits[0]]) if hits.size else None


def build_feedback(grid: LaneGrid, result: PlanResult, trial: int, artifact: str | None = None,
                   reference: ReferenceTrajectory | None = None) -> TrialFeedback:
    """Turn a plan (and, when given, its reference) into the trial's feedback (module docstring)."""
    directives = result.directives
    theta = result.theta if result.theta is not None else SemanticCosts()
    if not result.found:
        return TrialFeedback(trial, theta, directives, False, False, result.reason,
                             tuple(DirectiveFeedback(p, d, False, "keep" if d is Directive.KEEP else "pass")
                                   for p, d in enumerate(directives)),
                             None, 0, 0, 0, {}, None, artifact)
    cells, moves = result.cells, result.moves
    route = grid.route_lane
    by_lane = lane_obstacles(grid)
    entries: list[DirectiveFeedback] = []
    for p, d in enumerate(directives):
        if p >= len(result.realized):
            entries.append(DirectiveFeedback(p, d, False, "keep" if d is Directive.KEEP else
                                             ("pass" if p == 0 else "return")))
            continue
        r = result.realized[p]
        step, (_, tj) = r.index, r.cell
        tx, ty = r.xy
        j0 = tj - LANE_DELTA[REALIZING_MOVE[d]]
        if d is Directive.KEEP:
            nearest = min(grid.obstacles, key=lambda f: f.distance(tx, ty), default=None)
            entries.append(DirectiveFeedback(p, d, True, "keep", step, r.cell, r.xy,
                                             _related(nearest) if nearest else None,
                                             nearest.distance(tx, ty) if nearest else None, r.clearance))
            continue
        if abs(tj - route) > abs(j0 - route):
            ahead = [f for f in by_lane.get(j0, []) if x_extent(f)[1] > tx]
            obstacle = min(ahead, key=lambda f: x_extent(f)[0], default=None)
            distance = x_extent(obstacle)[0] - tx if obstacle else None
            kind: DirectiveKind = "pass"
        else:
            departure = next((m for m in range(r.cell[0] - 1, -1, -1)
                              if cells[m][1] == tj and cells[m + 1][1] != tj), None)
            if departure is None:
                ahead = [f for f in by_lane.get(tj, []) if x_extent(f)[1] > tx]
                obstacle = min(ahead, key=lambda f: x_extent(f)[0], default=None)
                distance = x_extent(obstacle)[0] - tx if obstacle else None
                kind = "merge"
            else:
                x_dep = grid.cell_center(*cells[departure])[0]
                candidates = [f for f in by_lane.get(tj, []) if x_extent(f)[1] > x_dep]
                passed = [f for f in candidates if x_extent(f)[0] < tx]
                if passed:
                    obstacle = max(passed, key=lambda f: x_extent(f)[1])
                else:
                    obstacle = min(candidates, key=lambda f: x_extent(f)[0], default=None)
                distance = tx - x_extent(obstacle)[1] if obstacle else None
                kind = "return"
        ahead = None
        if kind == "return":
            x_goal = grid.cell_center(*grid.goal)[0]
            rears = [x_extent(f)[0] for f in by_lane.get(tj, []) if tx < x_extent(f)[0] <= x_goal]
            ahead = min(rears) - tx if rears else None
        reference_distance = None
        if reference is not None and obstacle is not None:
            # The realizing move starts on the last row before the realization that is not yet in lane tj.
            start_row = next((m for m in range(r.cell[0] - 1, -1, -1) if cells[m][1] != tj), 0)
            arrival = reference_arrival(grid, reference, tj, grid.cell_center(*cells[start_row])[0])
            if arrival is not None:
                rear, front = x_extent(obstacle)
                reference_distance = arrival - front if kind == "return" else rear - arrival
        entries.append(DirectiveFeedback(p, d, True, kind, step, r.cell, r.xy,
                                         _related(obstacle) if obstacle else None, distance, r.clearance,
                                         reference_distance, ahead))
    # Φ's categories already say which lateral moves were contradictions (before k = T) or extra weaving.
    done_at = result.realized[-1].index if result.complete and result.realized else -1
    contradictions = detours = 0
    for index, (move, category) in enumerate(zip(moves, result.categories, strict=True)):
        if move is Move.F or category is Category.CORRECT:
            continue
        if result.complete and index > done_at:
            detours += 1
        elif category is Category.WRONG:
            contradictions += 1
    return TrialFeedback(
        trial=trial, theta=theta, guidance=directives, found=True, complete=result.complete, reason=result.reason,
        directives=tuple(entries), min_clearance=path_clearance(grid, cells), overacts=result.overacts,
        contradictions=contradictions, detours=detours,
        categories=dict(Counter(c.value for c in result.categories)),
        cost=None if math.isinf(result.cost) else result.cost, artifact=artifact,
        reference_clearance=reference_clearance(grid, reference))
