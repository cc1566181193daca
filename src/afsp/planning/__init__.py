"""Planning: the lane grid, Semantic-Guided A* (vanilla A* is the same search without semantics) and
reference trajectories."""

from afsp.planning.grid import Footprint, LaneGrid, build_grid
from afsp.planning.reference import ReferenceParams, ReferenceTrajectory, lane_sequence_reference, reference_from_cells
from afsp.planning.scenario_plan import ScenarioPlan, parse_guide, plan_scenario, reference_speed
from afsp.planning.semantic_astar import (
    DEFAULT_COSTS,
    PLANNER_MOVES,
    Category,
    Move,
    PlannerParams,
    PlanResult,
    Realization,
    SemanticCosts,
    plan_path,
    planner_params,
    translate,
    vanilla_astar,
)

__all__ = [
    "DEFAULT_COSTS", "PLANNER_MOVES", "Category", "Footprint", "LaneGrid", "Move", "PlanResult", "PlannerParams",
    "Realization",
    "ReferenceParams", "ReferenceTrajectory", "ScenarioPlan", "SemanticCosts", "lane_sequence_reference",
    "parse_guide", "plan_scenario", "reference_from_cells", "reference_speed", "build_grid", "plan_path",
    "planner_params", "translate", "vanilla_astar",
]
