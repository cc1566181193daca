"""The reference rule's two side trials: independent of their order, and a trial that provably loses is skipped.

Closed loop at 10 Hz (bicycle at 20 Hz) past a stopped car on the lane-keeping reference (lane 1 of a 3-lane road,
lanes 3 m wide at y = 0, 3, 6), the default ``reference`` side rule: both sides are decided by solving the QP
for each, and the kept side is compared with the other every ``side_recheck_solves`` solves. No real-time limit
(``time_limit`` 5 s): these tests check what the controller computes, not how fast.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from afsp.control import LTVMPC, MPCConfig, VehicleParams, bicycle_step, circles_for_box, lane_keeping_reference
from afsp.control import mpc as mpc_module
from afsp.scenario.state import Control, VehicleState

PARAMS = VehicleParams()
ROAD = (-1.5, 7.5)
LANE_Y, SPEED = 3.0, 4.2
CAR = circles_for_box(22.0, LANE_Y, 0.0, 4.5, 1.8, inflate=1.1, obstacle_id=0)


def drive(monkeypatch=None, steps=90, y0=LANE_Y + 0.1, **config):
    """Closed loop past CAR; returns the states (steps, 4), the commands and the sides tried on every step."""
    mpc = LTVMPC(PARAMS, MPCConfig(time_limit=5.0, **config))
    tried: list[list[int]] = []
    inner = mpc._passes

    def record(state, st_, href, obs, sides, *rest, **kw):
        tried[-1].append(int(sides[0]))
        return inner(state, st_, href, obs, sides, *rest, **kw)

    mpc._passes = record
    state, prev = VehicleState(0.0, y0, 0.0, SPEED), None
    states, commands = [], []
    for _ in range(steps):
        tried.append([])
        ref = lane_keeping_reference(state, LANE_Y, SPEED, length=60.0)
        sol = mpc.solve(state, ref, CAR, prev, road=ROAD)
        states.append((state.x, state.y, state.psi, state.v))
        commands.append((sol.accel, sol.steer))
        prev = sol.control
        for _sub in range(2):
            state = bicycle_step(state, prev, 0.05, PARAMS)
    return np.array(states), np.array(commands), tried, mpc


def plan_at_recheck(monkeypatch, reverse: bool, restore: bool = True, solve: int = 50):
    """The plan (H, 2) of solve ``solve`` (a re-check beside the car, both sides solved), its two trials' order
    reversed or not; the solves before it are the same in both."""
    monkeypatch.setattr(LTVMPC, "_cannot_win", lambda *args: False)
    normal = mpc_module._trial_order
    if not restore:
        monkeypatch.setattr(LTVMPC, "_restore_duals", lambda self, duals: None)
    plans = []
    original = LTVMPC.solve

    def solve_(self, *args, **kwargs):
        flip = reverse and self.solves + 1 == solve
        monkeypatch.setattr(mpc_module, "_trial_order", (lambda p: normal(p)[::-1]) if flip else normal)
        sol = original(self, *args, **kwargs)
        plans.append(sol.inputs)
        return sol

    monkeypatch.setattr(LTVMPC, "solve", solve_)
    _, _, tried, _ = drive(steps=solve)
    monkeypatch.undo()
    return plans[-1], tried[-1]


def test_the_trials_do_not_depend_on_their_order(monkeypatch):
    # Each trial starts from the duals and rho of the plan the last step kept, so the far side's trial, solved
    # first, leaves nothing to the kept side's (its multipliers of ~1e5 used to be the next QP's warm start).
    plan, tried = plan_at_recheck(monkeypatch, reverse=False)
    plan_r, tried_r = plan_at_recheck(monkeypatch, reverse=True)
    assert tried == tried_r[::-1] and len(tried) == 2, "both sides solved, in the two orders"
    # Within the solver's tolerance (1e-3), not bit for bit: OSQP rescales its data on each update, starting from
    # the last QP's scaling, so the order leaves rounding differences that its iterations carry on.
    assert np.abs(plan - plan_r).max() < 1e-3
    # with the second trial warm-started from the first one's multipliers (the old behaviour) the kept side's
    # plan depends on the order by far more (measured 0.1-1.3 on the re-checks of this drive)
    plan_old, _ = plan_at_recheck(monkeypatch, reverse=True, restore=False)
    assert np.abs(plan - plan_old).max() > 0.05


def test_a_side_that_provably_loses_is_not_solved_and_no_decision_changes(monkeypatch):
    states, commands, tried, mpc = drive()
    assert mpc.skipped_trials >= 3, "the re-checks of the far side beside the car are skipped"
    assert states[-1, 0] > 30.0, "the ego passes the car"
    # The same drive solving every trial: the skipped ones lose, and nothing else differs (the trials are
    # independent of each other, so leaving one out changes no other number).
    monkeypatch.setattr(LTVMPC, "_cannot_win", lambda *args: False)
    states_all, commands_all, tried_all, full = drive()
    assert full.skipped_trials == 0
    assert sum(map(len, tried_all)) == sum(map(len, tried)) + mpc.skipped_trials
    # the same to OSQP's rounding: its rescaling on each update starts from the last QP's scaling
    assert np.abs(states - states_all).max() < 0.01


# A stopped car (or two, side by side) ahead, the ego's pose and speed, the committed side and the last command:
# the bound must hold in every such QP, whatever the solver finds.
@settings(max_examples=40, deadline=None)
@given(
    car_x=st.floats(4.0, 25.0), car_y=st.floats(1.5, 4.5), ego_y=st.floats(0.0, 6.0),
    psi=st.floats(-0.3, 0.3), v=st.floats(0.0, 8.0), side=st.sampled_from([1, -1]),
    accel=st.floats(-3.0, 2.0), steer=st.floats(-0.4, 0.4), cold=st.booleans(),
)
def test_the_slack_bound_never_exceeds_the_slack_the_qp_needs(car_x, car_y, ego_y, psi, v, side, accel, steer, cold):
    mpc = LTVMPC(PARAMS, MPCConfig(time_limit=5.0, eps_abs=1e-5, eps_rel=1e-5, max_iter=100000))
    state = VehicleState(0.0, ego_y, psi, v)
    ref = lane_keeping_reference(state, LANE_Y, SPEED, length=60.0)
    u_prev = None if cold else Control(accel, steer)
    car = circles_for_box(car_x, car_y, 0.0, 4.5, 1.8, inflate=1.1, obstacle_id=0)
    obs, _ = mpc._select_obstacles(state, car)
    href = mpc_module.horizon_reference(state, ref, mpc._h, mpc.config.dt)
    sides = np.full(obs.shape[0], side)
    bound = mpc._slack_lower_bound(state, href, obs, sides, u_prev)
    status, status_val, _, x, objective = mpc._passes(state, np.array([0.0, ego_y, psi, v]), href, obs, sides,
                                                       ROAD, u_prev, 1)
    assert status == "solved"
    slack = x[mpc._is : mpc._ir].reshape(mpc._h, mpc._m)[:, : obs.shape[0]]
    # independent check: the solver's own plan (accurate to 1e-5) needs at least the bounded slack on every row
    assert np.all(slack >= bound - 1e-3)
    # and the cost with its constant is at least the price of the slack the plan uses
    cfg = mpc.config
    price = float(np.sum(cfg.slack_weight * slack + cfg.slack_quadratic * slack**2))
    assert objective + mpc._cost_constant(href, u_prev) >= price - 1e-2 * max(1.0, price)


def test_the_bound_is_tight_enough_beside_the_car():
    # The ego beside the car on the left, 3 m from its lane: passing on the right needs metres of slack within
    # the horizon, and the bound sees most of it (so the re-check is skipped).
    mpc = LTVMPC(PARAMS, MPCConfig(time_limit=5.0))
    state = VehicleState(21.0, 6.0, 0.0, 5.0)
    ref = lane_keeping_reference(state, LANE_Y, SPEED, length=60.0)
    obs, _ = mpc._select_obstacles(state, CAR)
    href = mpc_module.horizon_reference(state, ref, mpc._h, mpc.config.dt)
    right = mpc._slack_lower_bound(state, href, obs, np.full(obs.shape[0], -1), Control(0.0, 0.0))
    left = mpc._slack_lower_bound(state, href, obs, np.full(obs.shape[0], 1), Control(0.0, 0.0))
    assert right.max() > 2.0
    assert left.max() == pytest.approx(0.0, abs=1e-9)
