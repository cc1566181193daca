"""Experiment 2: robustness of semantic guidance to map misalignment.

The planner's map is shifted (Shift 1: none; Shift 2: 0.5 m left; Shift 3: 0.5 m left and 1.0 m forward) while
the obstacles stay where they are, and four planners run on each: vanilla A* and the Semantic-Guided A* with
G1 = [right, keep, left], G2 = [left, keep, right], G3 = [left, left].

Each guided run's goal lane is the lane its guide ends in (start lane plus its lateral directives), so a path
that follows the guide needs no other lane change. A guided path is *intent-consistent* when it is complete and
its lateral moves, in order, are exactly the guide's lateral directives (KEEP has no lateral move): nothing
extra is interleaved and nothing is skipped. Vanilla A* has no intent of its own; it is consistent when its
lateral-move sequence on the shifted map equals the one on the original map (it has not drifted).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from afsp.planning import (
    DEFAULT_COSTS,
    LaneGrid,
    Move,
    PlanResult,
    SemanticCosts,
    build_grid,
    plan_path,
    reference_from_cells,
)
from afsp.planning.reference import ReferenceTrajectory
from afsp.planning.semantic_astar import Heuristic
from afsp.scenario import Directive, Scenario, load_scenario

SHIFTS: dict[str, tuple[float, float]] = {
    "Shift 1": (0.0, 0.0),
    "Shift 2": (0.0, 0.5),
    "Shift 3": (1.0, 0.5),
}
"""Map shifts [dx, dy] in metres (x forward, y left)."""

GUIDES: dict[str, tuple[Directive, ...]] = {
    "vanilla": (),
    "G1": (Directive.RIGHT, Directive.KEEP, Directive.LEFT),
    "G2": (Directive.LEFT, Directive.KEEP, Directive.RIGHT),
    "G3": (Directive.LEFT, Directive.LEFT),
}


def lateral_sequence(moves: tuple[Move, ...]) -> tuple[Directive, ...]:
    """The lateral directives a move sequence performs, in order (F moves perform none)."""
    return tuple(Directive.LEFT if m is Move.FL else Directive.RIGHT for m in moves if m is not Move.F)


def guide_lateral(guide: tuple[Directive, ...]) -> tuple[Directive, ...]:
    return tuple(d for d in guide if d is not Directive.KEEP)


def final_lane(start_lane: int, guide: tuple[Directive, ...]) -> int:
    return start_lane + sum(+1 if d is Directive.LEFT else -1 for d in guide_lateral(guide))


@dataclass(frozen=True)
class Exp2Row:
    shift: str
    map_shift: tuple[float, float]
    planner: str
    guide: tuple[Directive, ...]
    found: bool
    complete: bool
    sequence: tuple[Directive, ...]
    consistent: bool
    cost: float
    reason: str

    def to_json(self) -> dict:
        return {"shift": self.shift, "map_shift": list(self.map_shift), "planner": self.planner,
                "guide": [d.value for d in self.guide], "found": self.found, "complete": self.complete,
                "sequence": [d.value for d in self.sequence], "consistent": self.consistent,
                "cost": round(self.cost, 4) if self.found else None, "reason": self.reason}


@dataclass(frozen=True)
class Exp2Result:
    scenario: str
    theta: SemanticCosts
    heuristic: str
    rows: tuple[Exp2Row, ...]
    plans: dict[str, list[tuple[str, LaneGrid, PlanResult, ReferenceTrajectory | None]]]

    def to_json(self) -> dict:
        return {"scenario": self.scenario, "theta": list(self.theta), "heuristic": self.heuristic,
                "rows": [r.to_json() for r in self.rows]}


def shifted(scenario: Scenario, map_shift: tuple[float, float]) -> Scenario:
    return scenario.with_changes(perturbation=scenario.perturbation.model_copy(update={"map_shift": map_shift}))


def run_exp2(scenario: Scenario | str = "exp2", theta: SemanticCosts = DEFAULT_COSTS,
             heuristic: Heuristic = "default") -> Exp2Result:
    base = load_scenario(scenario) if isinstance(scenario, str) else scenario
    rows: list[Exp2Row] = []
    plans: dict[str, list] = {}
    vanilla_nominal: tuple[Directive, ...] | None = None
    for shift_name, map_shift in SHIFTS.items():
        plans[shift_name] = []
        for planner, guide in GUIDES.items():
            world = shifted(base, map_shift)
            if guide:
                world = world.with_changes(goal=world.goal.model_copy(
                    update={"lane": final_lane(world.ego.lane, guide)}))
            grid = build_grid(world)
            result = plan_path(grid, guide, theta=theta if guide else None, heuristic=heuristic)
            sequence = lateral_sequence(result.moves) if result.found else ()
            if guide:
                consistent = result.complete and sequence == guide_lateral(guide)
            else:
                if vanilla_nominal is None:
                    vanilla_nominal = sequence
                consistent = result.found and sequence == vanilla_nominal
            rows.append(Exp2Row(shift_name, map_shift, planner, guide, result.found, result.complete, sequence,
                                consistent, result.cost, result.reason))
            reference = reference_from_cells(grid, result.cells, world.target_speed) if result.found else None
            plans[shift_name].append((planner, grid, result, reference))
    return Exp2Result(base.name, theta, heuristic, tuple(rows), plans)


def exp2_figure(result: Exp2Result, path: Path, road_lanes: int) -> Path:
    """One panel per shift: the four paths over the shifted grid and the fixed obstacles."""
    from afsp.experiments.plots import COLORS, PlanDrawing, _plan_axes_height, plan_axes, plan_legend, plt

    grids = [plans[0][1] for plans in result.plans.values()]
    width = 11.0
    height = sum(_plan_axes_height(g, width - 0.8, road_lanes) + 0.45 for g in grids) + 0.9
    fig, axes = plt.subplots(len(result.plans), 1, figsize=(width, height), squeeze=False, sharex=True,
                             layout="constrained")
    note = ""
    for ax, (shift_name, plans) in zip(axes[:, 0], result.plans.items(), strict=True):
        grid = plans[0][1]
        drawings = [PlanDrawing(planner, plan, reference, color)
                    for color, (planner, _, plan, reference) in zip(COLORS, plans, strict=False)]
        note = plan_axes(ax, grid, drawings, title=f"{shift_name}: map shift {SHIFTS[shift_name]} m (dx, dy)",
                         road_lanes=road_lanes)
    for ax in axes[:-1, 0]:
        ax.set_xlabel("")
    plan_legend(fig, axes[0, 0], note)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
