"""The MPC's QP stays well conditioned where OSQP used to crawl: exact slack penalty, one real-time budget per
step shared by the side trials, and the optional interior-point solver (docs/mpc.md, "Solve time")."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from afsp.control import LTVMPC, MPCConfig, VehicleParams, circles_for_box, lane_keeping_reference
from afsp.control.mpc import _interp_one
from afsp.scenario.state import VehicleState

PARAMS = VehicleParams()
EXACT = {"slack_weight": 50.0, "slack_quadratic": 5.0, "road_slack_weight": 50.0, "road_slack_quadratic": 5.0}
"""The exact slack penalty of docs/mpc.md; the default is a small linear and a heavy quadratic term."""
UNGUARDED = {"plan_slack_limit": math.inf}
"""The blocked scene's optimum needs more than the safety distance of slack within a second, so the plan guard
refuses it (tests/control/test_mpc_guard.py); these tests are about the QP and its solvers, so they see it."""


def solve_once(config: MPCConfig, state: VehicleState, car: tuple[float, float], road, lane_y: float):
    """One solve against a stopped car (id 0) with a lane-keeping reference; returns (solution, mpc, trials),
    trials being (sides, status, iterations) of every QP the step solved."""
    mpc = LTVMPC(PARAMS, config)
    trials = []
    inner = mpc._passes

    def record(*args, **kwargs):
        out = inner(*args, **kwargs)
        trials.append((tuple(int(v) for v in args[4]), out[0], out[2]))
        return out

    mpc._passes = record
    scene = circles_for_box(car[0], car[1], 0.0, 4.5, 1.8, inflate=1.1, obstacle_id=0)
    ref = lane_keeping_reference(state, lane_y, 4.2, length=60.0)
    return mpc.solve(state, ref, scene, None, road=road), mpc, trials


# The ego already 1.6 m to the right of a stopped car 7 m ahead and heading right, the reference through the car:
# the ``reference`` side rule tries both sides; the left one needs metres of slack within the horizon.
BESIDE = (VehicleState(0.0, 1.4, -0.25, 4.5), (7.0, 3.0), (-1.5, 7.5), 3.0)
# A stopped car 5.6 m ahead on a one-lane road: no side, and too close to stop behind at the safety distance.
BLOCKED = (VehicleState(0.0, 0.0, 0.0, 4.2), (5.6, 0.0), (-1.5, 1.5), 0.0)


def test_the_side_the_ego_is_on_wins_and_keeps_its_full_clearance():
    sol, mpc, trials = solve_once(MPCConfig(time_limit=5.0, **EXACT), *BESIDE)
    assert not sol.used_fallback
    assert {t[0][0] for t in trials} == {1, -1}, "both sides are tried"
    assert list(mpc.last_sides) == [-1, -1, -1]
    assert mpc.last_slack < 1e-3, "a multiplier below the exact penalty leaves the clearance untouched"
    _, old, _ = solve_once(MPCConfig(time_limit=5.0), *BESIDE)
    assert old.last_slack > 5e-3, "the old quadratic penalty ate into the safety distance here"


def test_a_hopeless_side_no_longer_takes_thousands_of_iterations():
    # Deterministic iteration counts of OSQP (no wall time): with the old penalty the left trial's multipliers
    # grow to ~1e5 and OSQP needs > 3000 iterations; the exact penalty bounds them by about the weight.
    _, _, trials = solve_once(MPCConfig(time_limit=5.0, **EXACT), *BESIDE)
    _, _, old = solve_once(MPCConfig(time_limit=5.0), *BESIDE)
    hopeless = dict((t[0][0], t[2]) for t in trials)[1]
    assert hopeless <= 1000
    assert dict((t[0][0], t[2]) for t in old)[1] > 2 * hopeless


def test_an_infeasible_hard_problem_is_solved_not_dropped():
    # Too close to stop behind and no side to pass on: the hard QP is infeasible, the soft one has an optimum
    # that OSQP reaches in a few hundred iterations per QP (the old penalty: 1,000 with the default rho adaptation,
    # 3,000 with OSQP's own, MPCConfig.adaptive_rho_tolerance).
    sol, mpc, trials = solve_once(MPCConfig(time_limit=5.0, **EXACT, **UNGUARDED), *BLOCKED)
    assert not sol.used_fallback and sol.status == "solved"
    assert 0.1 < mpc.last_slack < np.inf
    assert trials[-1][0] == (2, 2, 2), "with no passable side it follows (stays behind)"
    assert max(t[2] for t in trials) <= 600
    _, _, old = solve_once(MPCConfig(time_limit=5.0, **UNGUARDED), *BLOCKED)
    assert min(t[2] for t in old[:2]) > 3 * max(t[2] for t in trials)


def test_side_trials_share_one_real_time_budget(monkeypatch):
    # A fake clock: every OSQP solve "takes" 30 ms. With a 50 ms limit the second side trial gets the 20 ms left,
    # not a fresh 50 ms, so the pair cannot exceed the limit while one of them is usable.
    clock = [1000.0]
    monkeypatch.setattr("afsp.control.mpc.time.perf_counter", lambda: clock[0])
    mpc = LTVMPC(PARAMS, MPCConfig(time_limit=0.05))
    limits = []
    solve, update = mpc._solver.solve, mpc._solver.update_settings

    def slow_solve(*args, **kwargs):
        clock[0] += 0.03
        return solve(*args, **kwargs)

    def record(**kwargs):
        limits.append(kwargs["time_limit"])
        # OSQP itself gets a real-time limit no loaded machine reaches: the fake clock decides what is left, and a
        # solve cut short by real time would change which trials run (seen once under a load of 6).
        return update(**{**kwargs, "time_limit": 10.0})

    monkeypatch.setattr(mpc._solver, "solve", slow_solve)
    monkeypatch.setattr(mpc._solver, "update_settings", record)
    state, car, road, lane_y = BESIDE
    scene = circles_for_box(car[0], car[1], 0.0, 4.5, 1.8, inflate=1.1, obstacle_id=0)
    mpc.solve(state, lane_keeping_reference(state, lane_y, 4.2, length=60.0), scene, None, road=road)
    assert limits and limits[0] == pytest.approx(0.02)


def test_unknown_qp_solver_is_rejected_with_the_option_name():
    with pytest.raises(ValueError, match="--mpc-solver: expected one of osqp, piqp"):
        MPCConfig(qp_solver="gurobi")


def test_piqp_finds_the_same_plan_in_few_iterations():
    pytest.importorskip("piqp")
    ref_sol, ref_mpc, _ = solve_once(MPCConfig(time_limit=5.0, **EXACT), *BESIDE)
    sol, mpc, trials = solve_once(MPCConfig(time_limit=5.0, qp_solver="piqp", **EXACT), *BESIDE)
    assert not sol.used_fallback and list(mpc.last_sides) == list(ref_mpc.last_sides)
    assert max(t[2] for t in trials) <= 40, "an interior-point method: tens of iterations, hopeless side or not"
    # OSQP stops at eps 1e-3 on a slightly different point; the plans agree to a few hundredths
    np.testing.assert_allclose(sol.inputs, ref_sol.inputs, atol=0.05)
    assert mpc.last_slack < 1e-3
    # the infeasible-as-hard problem has one soft optimum, which both solvers find
    _, osqp_blocked, _ = solve_once(MPCConfig(time_limit=5.0, **EXACT, **UNGUARDED), *BLOCKED)
    blocked, blocked_mpc, _ = solve_once(MPCConfig(time_limit=5.0, qp_solver="piqp", **EXACT, **UNGUARDED), *BLOCKED)
    assert not blocked.used_fallback
    assert blocked_mpc.last_slack == pytest.approx(osqp_blocked.last_slack, abs=0.02)


def test_piqp_failure_is_a_fallback_not_an_accepted_plan():
    pytest.importorskip("piqp")
    sol, mpc, _ = solve_once(MPCConfig(time_limit=5.0, qp_solver="piqp", max_iter=1), *BESIDE)
    assert sol.used_fallback and "piqp" in sol.reason and mpc.failures == 1


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(0.01, 50.0), min_size=1, max_size=12), st.lists(st.floats(-20.0, 20.0), min_size=13,
                                                                           max_size=13), st.floats(-10.0, 400.0),
       st.integers(0, 12))
def test_the_scalar_interpolation_is_numpys_to_the_last_bit(steps, values, x, node):
    # horizon_reference interpolates the speed 15 times a step in Python; the static regression fixture needs
    # the very same doubles numpy.interp gives, at nodes, between them and off both ends.
    xp = np.concatenate(([0.0], np.cumsum(steps)))
    fp = np.array(values[: xp.size])
    for point in (x, float(xp[min(node, xp.size - 1)])):
        assert _interp_one(point, xp.tolist(), fp.tolist()) == float(np.interp(point, xp, fp))
