"""The horizon rollout is the bicycle step applied in turn, and both are highway-env's own vehicle step."""

from __future__ import annotations

import numpy as np
import pytest
from highway_env.vehicle.kinematics import Vehicle
from hypothesis import given, settings
from hypothesis import strategies as st

from afsp.sim.bicycle import MAX_SPEED, bicycle_rollout, bicycle_step

inputs = st.lists(st.tuples(st.floats(-5.0, 5.0), st.floats(-0.7, 0.7)), min_size=0, max_size=20)


@settings(max_examples=100, deadline=None)
@given(start=st.tuples(st.floats(-100, 100), st.floats(-20, 20), st.floats(-3.2, 3.2), st.floats(0.0, 45.0)),
       controls=inputs)
def test_the_rollout_chains_the_step_and_matches_highway_env(start, controls) -> None:
    states = bicycle_rollout(*start, controls, 0.2, 5.0)
    assert len(states) == len(controls) + 1 and states[0] == start
    chained = [start]
    for accel, steer in controls:
        chained.append(bicycle_step(*chained[-1], accel, steer, 0.2, 5.0))
    assert states == chained  # bitwise: one state carried from step to step
    # highway-env's Vehicle.step on the same numbers (its frame's y is ours mirrored; the formula is the same)
    vehicle = Vehicle(None, list(start[:2]), start[2], start[3])
    vehicle.LENGTH = 5.0
    for (accel, steer), expected in zip(controls, states[1:], strict=True):
        vehicle.action = {"acceleration": accel, "steering": steer}
        vehicle.step(0.2)
        got = (*vehicle.position, vehicle.heading, vehicle.speed)
        assert got == pytest.approx(expected, rel=1e-12, abs=1e-12)


def test_the_speed_cap_limits_acceleration_above_max_speed() -> None:
    states = bicycle_rollout(0.0, 0.0, 0.0, MAX_SPEED + 2.0, [(5.0, 0.0), (5.0, 0.0)], 0.1, 5.0)
    # above the cap the acceleration is min(a, MAX_SPEED - v) = -2: the speed falls towards the cap
    assert states[1][3] == pytest.approx(MAX_SPEED + 2.0 - 0.2)
    assert states[2][3] < states[1][3]
    assert np.isclose(states[1][0], (MAX_SPEED + 2.0) * 0.1)
