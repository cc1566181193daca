"""What the MPC keeps between calls to save work gives what a fresh computation gives."""

from __future__ import annotations

import math

import numpy as np
import pytest

import afsp.control.mpc as mpc_module
from afsp.control import LTVMPC, VehicleParams, lane_keeping_reference, steer_for_curvature
from afsp.control.mpc import horizon_reference
from afsp.scenario import Reference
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


def _references() -> list[Reference]:
    x = np.linspace(0.0, 40.0, 81)
    ramp = np.interp(x, [0.0, 20.0, 40.0], [4.2, 2.0, 2.0])
    return [
        lane_keeping_reference(VehicleState(3.3, 3.0, 0.0, 4.2), 3.0, 4.2),  # four constant columns
        Reference.from_columns(x, 3.0, 0.0, 0.0, ramp),  # a varying speed
        Reference.from_columns(x, np.where(x < 15.0, 0.0, -0.0), -0.0, -0.0, 4.2),  # zeros with a negative sign
        Reference.from_columns(x, -0.0, 0.0, np.where(x < 15.0, -0.0, 0.0), 4.2),
        Reference.from_columns(x, 0.1 * np.sin(x / 5.0), np.arctan(0.02 * np.cos(x / 5.0)), 0.0, 3.0),
    ]


def test_constant_columns_give_the_interpolation_of_the_general_path(monkeypatch) -> None:
    state = VehicleState(5.0, 2.6, 0.05, 4.0)
    fast = [horizon_reference(state, ref, 15, 0.2, speed_cap=cap) for ref in _references() for cap in (math.inf, 3.1)]
    monkeypatch.setattr(mpc_module, "_constant", lambda values: None)  # every column interpolated
    monkeypatch.setattr(mpc_module, "_lists_cache", None)
    slow = [horizon_reference(state, ref, 15, 0.2, speed_cap=cap) for ref in _references() for cap in (math.inf, 3.1)]
    for a, b in zip(fast, slow, strict=True):
        assert a.tobytes() == b.tobytes()  # bitwise, the sign of every zero included
