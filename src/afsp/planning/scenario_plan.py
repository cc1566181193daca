"""Planning a whole scenario in one call: grid, search and reference, as the CLI and the stacks use it."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from afsp.planning.grid import LaneGrid, build_grid
from afsp.planning.reference import ReferenceParams, ReferenceTrajectory, reference_from_cells
from afsp.planning.semantic_astar import (
    DEFAULT_COSTS,
    Heuristic,
    PlannerParams,
    PlanResult,
    SemanticCosts,
    plan_path,
)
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
) -> ScenarioPlan:
    """Plan a scenario. Directives: ``guide`` when given, else the scenario's ``guide``; ``vanilla=True`` (or no
    guide anywhere) runs vanilla A*. The reference runs at ``speed`` (default: the scenario's target speed),
    and the search's lane changes span the rows that reference needs at that speed under ``reference_params``
    (unless ``params.transition_rows`` fixes them; 1 restores the original one-row moves). When only shorter
    lane changes leave a path, the reference runs at the lower speed they are drivable at (``result.speed``)."""
    grid = grid or build_grid(scenario)
    directives = tuple(guide) if guide is not None else (scenario.guide or ())
    planned_speed = reference_speed(speed, scenario)
    vanilla = vanilla or not directives
    result = plan_path(grid, () if vanilla else directives, theta=None if vanilla else theta, heuristic=heuristic,
                       params=params, speed=planned_speed, reference_params=reference_params)
    reference = None
    if result.found:
        # Where only shorter lane changes leave a path, the whole reference slows to the speed they allow.
        driven = min(planned_speed, result.speed) if result.speed is not None else planned_speed
        reference = reference_from_cells(grid, result.cells, driven, reference_params)
    return ScenarioPlan(grid, result, reference)


def parse_guide(text: str) -> tuple[Directive, ...]:
    """Parse ``"right,keep,left"`` into directives."""
    parts = [p for p in text.replace(" ", "").split(",") if p]
    if not parts:
        raise ValueError("guide: expected comma-separated directives such as right,keep,left")
    try:
        return tuple(Directive.parse(p) for p in parts)
    except ValueError as exc:
        raise ValueError(f"guide: {exc}") from None
