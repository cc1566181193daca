"""OSQP's C messages never reach stdout, and an update OSQP refuses is a counted fallback, not a stale solve."""

from __future__ import annotations

import numpy as np
import osqp
import pytest
import scipy.sparse as sp

from afsp.control import LTVMPC, MPCConfig, VehicleParams, lane_keeping_reference
from afsp.control.osqp_guard import SolverDataError, checked_update
from afsp.scenario.state import VehicleState


def _tiny() -> osqp.OSQP:
    solver = osqp.OSQP()
    solver.setup(sp.csc_matrix(np.eye(2)), np.zeros(2), sp.csc_matrix(np.eye(2)), -np.ones(2), np.ones(2),
                 verbose=False)
    return solver


def test_an_update_osqp_refuses_raises_and_its_message_goes_to_stderr(capfd):
    solver = _tiny()
    with pytest.raises(SolverDataError, match="refused"):  # P no longer positive: OSQP says so in C
        checked_update(solver, q=np.zeros(2), l=-np.ones(2), u=np.ones(2), Px=-np.ones(2), Ax=np.ones(2))
    out, err = capfd.readouterr()
    assert out == "" and "quasidefinite" in err


@pytest.mark.parametrize("l, u, q", [
    ([2.0, 0.0], [1.0, 1.0], [0.0, 0.0]),
    ([np.nan, 0.0], [1.0, 1.0], [0.0, 0.0]),
    ([0.0, 0.0], [1.0, 1.0], [np.inf, 0.0]),
])
def test_data_osqp_would_refuse_is_refused_before_it_is_sent(capfd, l, u, q):  # noqa: E741
    with pytest.raises(SolverDataError):
        checked_update(_tiny(), q=np.array(q), l=np.array(l), u=np.array(u), Px=np.ones(2), Ax=np.ones(2))
    assert capfd.readouterr().out == ""


def test_huge_states_print_nothing_on_stdout_and_count_as_fallbacks(capfd):
    mpc = LTVMPC(VehicleParams(), MPCConfig())
    solutions = []
    for v, psi in [(4.0, 0.0), (1e6, 0.0), (4.0, 1e6), (1e12, 1e9), (1e200, 0.0)]:
        state = VehicleState(x=0.0, y=0.0, psi=psi, v=v)
        solutions.append(mpc.solve(state, lane_keeping_reference(state, 0.0, 4.2, length=60.0), [], None))
    assert capfd.readouterr().out == ""
    assert solutions[-1].used_fallback
    assert mpc.fallbacks == sum(s.used_fallback for s in solutions) and mpc.fallbacks >= 1
