"""OSQP's step size follows its own estimate on the stiff steps (``MPCConfig.adaptive_rho_tolerance``; docs/mpc.md,
"Solve time"): a pass beside a stopped car no longer takes thousands of iterations on a step, and the plans are
the same optimum."""

from __future__ import annotations

import numpy as np
import pytest

from afsp.control import LTVMPC, MPCConfig, VehicleParams, circles_for_box, lane_keeping_reference
from afsp.control.vehicle import bicycle_step
from afsp.scenario.state import VehicleState

PARAMS = VehicleParams()
ROAD = (-1.5, 7.5)
"""Three 3 m lanes at y = 0, 3, 6: the stopped car stands in the middle one."""


def pass_stopped_car(steps: int = 140) -> dict:
    """Drive past a stopped car 20 m ahead on the lane-keeping reference (10 Hz, the bicycle at 20 Hz) with the
    default MPC; two more controllers solve at every step from the same state and previous command: one with
    OSQP's own rho adaptation (tolerance 5, every 50 iterations) and one at a tight tolerance (1e-6: the optimum).
    Returns, per controller, (iterations, command) of every step, and the default one's end state and fallbacks."""
    # No real-time limit: OSQP's iteration counts are then deterministic, and no step falls back.
    mpcs = {"default": LTVMPC(PARAMS, MPCConfig(time_limit=10.0)),
            "osqp-5": LTVMPC(PARAMS, MPCConfig(time_limit=10.0, adaptive_rho_tolerance=5.0, adaptive_rho_interval=50)),
            "tight": LTVMPC(PARAMS, MPCConfig(time_limit=10.0, eps_abs=1e-6, eps_rel=1e-6, max_iter=200_000))}
    scene = circles_for_box(20.0, 3.0, 0.0, 4.5, 1.8, inflate=1.1, obstacle_id=0)
    state, prev = VehicleState(0.0, 3.1, 0.0, 4.2), None
    out = {name: ([], []) for name in mpcs}
    for _ in range(steps):
        ref = lane_keeping_reference(state, 3.0, 4.2, length=60.0)
        for name, mpc in mpcs.items():
            sol = mpc.solve(state, ref, scene, prev, road=ROAD)
            out[name][0].append(sol.iterations)
            out[name][1].append((sol.accel, sol.steer))
        prev = mpcs["default"]._last_command
        for _sub in range(2):
            state = bicycle_step(state, prev, 0.05, PARAMS)
    result = {name: (np.array(its), np.array(cmds)) for name, (its, cmds) in out.items()}
    result["end"], result["fallbacks"] = state, mpcs["default"].fallbacks
    return result


@pytest.fixture(scope="module")
def drive():
    return pass_stopped_car()


def test_the_default_lets_rho_follow_osqps_estimate():
    assert (MPCConfig().adaptive_rho_tolerance, MPCConfig().adaptive_rho_interval) == (1.2, 150)
    settings = LTVMPC(PARAMS, MPCConfig(adaptive_rho_tolerance=1.7, adaptive_rho_interval=70))._solver._solver
    assert (settings.get_settings().adaptive_rho_tolerance, settings.get_settings().adaptive_rho_interval) == (1.7, 70)


@pytest.mark.parametrize("bad", [{"adaptive_rho_tolerance": 0.5}, {"adaptive_rho_tolerance": float("nan")},
                                 {"adaptive_rho_interval": 0}])
def test_bad_rho_settings_are_refused_naming_the_field(bad):
    with pytest.raises(ValueError, match=next(iter(bad))):
        MPCConfig(**bad)


def test_no_step_of_the_pass_takes_a_thousand_iterations(drive):
    assert drive["fallbacks"] == 0 and drive["end"].x > 55.0, "the ego passes the car"
    # Beside the car the obstacle row and the road-edge row are active with slack; with OSQP's tolerance of 5 the
    # rho inherited from the previous step stays 2-4x off OSQP's own estimate, and one step takes ~1,800.
    assert drive["default"][0].max() < 1000
    assert drive["osqp-5"][0].max() > 1000, "the scene still has the stiff step the test is about"


def test_the_commands_are_the_same_optimum_as_accurately_as_before(drive):
    # The rho settings change how OSQP gets to the optimum, not the QP: every command stays within the solver's
    # accuracy (eps 1e-3) of the tight solve, and the errors are as small as with OSQP's own rho adaptation. Single
    # steps differ by up to ~0.1-0.2 m/s^2 with either setting (where OSQP stops is luck), so the comparison is on
    # the typical and the 90th-percentile error.
    tight = drive["tight"][1]
    err = np.abs(drive["default"][1] - tight)
    before = np.abs(drive["osqp-5"][1] - tight)
    assert np.all(err.max(axis=0) < (0.25, 0.03)), "acceleration [m/s^2], steering [rad]"
    assert np.all(err.mean(axis=0) <= 1.5 * before.mean(axis=0) + 1e-3)
    assert np.all(np.percentile(err, 90, axis=0) <= 1.5 * np.percentile(before, 90, axis=0) + 1e-3)
