"""The run profile of ``afsp bench suite --profile``: the parts add up and land where the time was spent."""

import cProfile
import pstats

import pytest

from afsp.suite import RunKey, RunTask, run_task
from afsp.suite.bench import breakdown


@pytest.mark.slow
def test_breakdown_of_a_profiled_run(tiny_settings):
    task = RunTask(RunKey("static", 0.0, 0, "afsp", 0, tiny_settings.config_hash()), tiny_settings)
    profiler = cProfile.Profile()
    profiler.enable()
    row = run_task(task)
    profiler.disable()
    stats = pstats.Stats(profiler)
    total = sum(tt for (_cc, _nc, tt, _ct, _c) in stats.stats.values())  # every function's own time
    parts = breakdown(stats, total)
    assert row["error"] is None and row["steps"] > 10
    assert sum(parts.values()) == pytest.approx(total)
    # Every step solves the MPC and steps the simulator; the one slow job plans once.
    for part in ("MPC: OSQP solve", "MPC: assembly (linearise, build and update the QP, side choice)",
                 "simulator steps", "slow layer (perception, decision, planning)"):
        assert parts[part] > 0, part
    assert parts["other (loop, record, profiler overhead)"] >= -1e-6
    # The solver's own time is inside the MPC's: it is never more than the whole solve.
    solve = next(ct for (f, _l, fn), (_cc, _nc, _tt, ct, _c) in stats.stats.items()
                 if fn == "solve" and "afsp/control/mpc" in f)
    assert parts["MPC: OSQP solve"] <= solve
