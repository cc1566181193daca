"""What the MPC keeps between calls to save work gives what a fresh computation gives."""

from __future__ import annotations

import math

import numpy as np
import pytest

from afsp.control import LTVMPC, VehicleParams, steer_for_curvature
from afsp.scenario.state import VehicleState
from afsp.sim.bicycle import bicycle_step


def _fresh_rollout(state: VehicleState, inputs: np.ndarray, dt: float, length: float) -> np.ndarray:
    rows = [(state.x, state.y, state.psi, state.v)]
    for accel, steer in inputs:
        rows.append(bicycle_step(*rows[-1], float(accel), float(steer), dt, length))
    return np.array(rows)


def test_the_kept_rollout_is_only_reused_for_the_same_start_and_inputs() -> None:
    mpc = LTVMPC()
    dt, length = mpc.config.dt, mpc.params.length
    u = np.column_stack([np.linspace(-1.0, 1.0, mpc.config.horizon), np.full(mpc.config.horizon, 0.1)])
    a, b = VehicleState(0.0, 0.0, 0.0, 4.0), VehicleState(0.0, 0.0, 0.0, 4.5)
    first = mpc._rollout(a, u)
    np.testing.assert_array_equal(first, _fresh_rollout(a, u, dt, length))
    assert mpc._rollout(a, u.copy()) is first  # the same numbers: the kept array
    np.testing.assert_array_equal(mpc._rollout(b, u), _fresh_rollout(b, u, dt, length))  # another start
    v = u.copy()
    v[-1, 1] = -0.1
    np.testing.assert_array_equal(mpc._rollout(b, v), _fresh_rollout(b, v, dt, length))  # other inputs
    # a zero's sign is part of the key (the rollout keeps it in its first row)
    signed = mpc._rollout(VehicleState(0.0, -0.0, 0.0, 4.5), v)
    assert math.copysign(1.0, signed[0, 1]) == -1.0
    with pytest.raises(ValueError):  # read-only: no caller can change what the next one gets
        first[0, 0] = 1.0


def test_the_steer_feed_forward_is_steer_for_curvature_of_each_value() -> None:
    params = VehicleParams()
    mpc = LTVMPC(params)
    kappas = np.array([0.0, -0.0, 0.01, 0.01, -0.05, 0.3, 0.0, -0.0])
    flipped = -kappas  # the same values but for the zeros' and the others' signs
    for values in (kappas, kappas, flipped, kappas, flipped[::-1]):  # repeats come from the kept values
        got = list(mpc._steer_feedforward(values))
        expected = [steer_for_curvature(k, params) for k in values.tolist()]
        assert got == expected
        assert [math.copysign(1.0, g) for g in got] == [math.copysign(1.0, e) for e in expected]
