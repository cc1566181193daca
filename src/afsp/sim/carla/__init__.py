"""CARLA backend (optional extra ``afsp[carla]``): importing this package never imports ``carla``.

The client package is imported by the first ``reset`` (``CarlaSimulator.connect``), so the core, the
frame and blueprint mapping and their tests run without it.
"""

from afsp.sim.carla.backend import (
    CarlaConfig,
    CarlaSetupError,
    CarlaSimulator,
    check_versions,
    close_all,
    make_carla_simulator,
    parse_start,
)
from afsp.sim.carla.blueprints import CATEGORY_BLUEPRINTS, BlueprintChoice, blueprint_table_markdown, resolve_blueprint
from afsp.sim.carla.frame import RoadFrame, StretchCheck, StretchError

__all__ = [
    "CATEGORY_BLUEPRINTS", "BlueprintChoice", "CarlaConfig", "CarlaSetupError", "CarlaSimulator", "RoadFrame",
    "StretchCheck", "StretchError", "blueprint_table_markdown", "check_versions", "close_all",
    "make_carla_simulator", "parse_start", "resolve_blueprint",
]
