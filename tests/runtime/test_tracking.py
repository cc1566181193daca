"""The slow layer tells a new job where the reference in use is at the ego (``Observation.tracking``), so that a
plan continues a lane change the ego is part of the way through on it."""

from __future__ import annotations

import numpy as np
import pytest

from afsp.runtime import RunConfig, run_closed_loop
from afsp.runtime.config import RuntimeConfig, TriggerConfig
from afsp.scenario import Reference, Scenario
from afsp.stacks import BaseStack, StackConfig


class ChangesLanes(BaseStack):
    """Always the same reference: a 1.5 m ramp to the left from x = 5 m to x = 35 m; records what it was given."""

    name = "changes-lanes"

    def __init__(self) -> None:
        super().__init__()
        self.seen = []

    def plan(self, observation, *, job=0, sink=None):
        self.seen.append(observation)
        x = np.arange(-5.0, 150.0, 0.5)
        y = np.interp(x, [5.0, 35.0], [0.0, 1.5])
        heading = np.where((x > 5.0) & (x < 35.0), np.arctan(1.5 / 30.0), 0.0)
        return Reference.from_columns(x, y, heading, 0.0, 4.0, source=self.name)


def road() -> Scenario:
    return Scenario.model_validate({
        "name": "tracking", "road": {"length": 150.0, "lanes": 2, "lane_width": 3.0},
        "ego": {"lane": 0, "x": 0.0, "speed": 4.0}, "goal": {"lane": 0, "x": 120.0}, "target_speed": 4.0,
        "obstacles": []})


def test_every_job_after_the_first_knows_where_the_reference_in_use_is():
    stack = ChangesLanes()
    config = RunConfig(stack=StackConfig("mpc"), simulator="kinematic", max_time=6.0,
                       runtime=RuntimeConfig(triggers=TriggerConfig(period_s=1.0)))
    run_closed_loop(road(), config, stack=stack)
    first, *later = stack.seen
    assert first.tracking is None and len(later) >= 4
    for observation in later:
        ego, tracking = observation.ego, observation.tracking
        expected_y = float(np.interp(ego.x, [5.0, 35.0], [0.0, 1.5]))
        assert tracking.dy == pytest.approx(expected_y - ego.y, abs=1e-6)
        on_ramp = 5.0 < ego.x < 35.0
        assert tracking.heading == pytest.approx(np.arctan(1.5 / 30.0) if on_ramp else 0.0, abs=0.02)
