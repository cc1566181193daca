"""Shared helpers of the simulator tests: small hand-written scenarios."""

from __future__ import annotations

from typing import Any

import pytest

from afsp.scenario import Scenario
from afsp.sim import HighwaySimulator, KinematicSimulator


def make_scenario(obstacles: list[dict[str, Any]] | None = None, lanes: int = 3, lane_width: float = 3.0,
                  **ego: Any) -> Scenario:
    """A straight 200 m road with the ego in lane 1 at 4.2 m/s unless ``ego`` says otherwise."""
    return Scenario.model_validate({
        "name": "sim-test",
        "road": {"length": 200.0, "lanes": lanes, "lane_width": lane_width},
        "ego": {"lane": 1, "x": 0.0, "speed": 4.2, **ego},
        "goal": {"lane": 1, "x": 190.0},
        "target_speed": 4.2,
        "obstacles": obstacles or [],
    })


@pytest.fixture(name="make_scenario")
def make_scenario_fixture():
    """The ``make_scenario`` builder, as a fixture so that test modules need not import conftest."""
    return make_scenario


@pytest.fixture(params=["highway", "kinematic"])
def backend(request: pytest.FixtureRequest):
    """Each backend in turn (fresh instance)."""
    sim = HighwaySimulator() if request.param == "highway" else KinematicSimulator()
    yield sim
    sim.close()
