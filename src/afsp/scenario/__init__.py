"""Scenarios: road, lanes, obstacles, ego start, goal, perturbations and the built-in set."""

from afsp.scenario.categories import CATEGORIES, ObjectKind, category_kind
from afsp.scenario.loader import ScenarioError, builtin_names, builtin_yaml, load_scenario, parse_scenario
from afsp.scenario.model import Directive, Ego, Goal, GridSpec, Obstacle, Perturbation, Road, Scenario
from afsp.scenario.reference import Reference
from afsp.scenario.state import Control, ObjectState, VehicleState

__all__ = [
    "CATEGORIES", "Control", "Directive", "Ego", "Goal", "GridSpec", "ObjectKind", "ObjectState", "Obstacle",
    "Perturbation", "Reference", "Road", "Scenario", "ScenarioError", "VehicleState", "builtin_names", "builtin_yaml",
    "category_kind", "load_scenario", "parse_scenario",
]
