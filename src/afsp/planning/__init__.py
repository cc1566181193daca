"""Planning: the lane grid, Semantic-Guided A* (vanilla A* is the same search without semantics) and
reference trajectories."""

from afsp.planning.grid import Footprint, LaneGrid, build_grid
from afsp.planning.semantic_astar import (
    DEFAULT_COSTS,
    Category,
    Move,
    PlannerParams,
    PlanResult,
    Realization,
    SemanticCosts,
    plan_path,
    translate,
    vanilla_astar,
)

__all__ = [
    "DEFAULT_COSTS", "Category", "Footprint", "LaneGrid", "Move", "PlanResult", "PlannerParams", "Realization",
    "SemanticCosts", "build_grid", "plan_path", "translate", "vanilla_astar",
]
