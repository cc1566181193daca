"""Behaviour of the three built-in stacks, frozen before the stacks refactor (issue 13).

``tests/fixtures/stack_regression.json`` holds the run records of paper-s1/s2/s3 × mpc/astar/afsp × seeds 0
and 1 on the kinematic and highway simulators, first recorded by ``scripts/record_stack_regression.py`` at 423aeea,
before the refactor. A difference here is a change of behaviour, to be explained, not re-recorded. It was
regenerated once, on branch mpc-osqp at c6832f1, in a commit of its own: OSQP's rho adaptation changed every run at
the solver's tolerance (FTime by -0.3..+0.1 s in 16 runs, min clearance by -0.011..+0.034 m, no success,
collision, stall or fallback field), which a tolerance here would have hidden along with real changes. At
59fd32d (the MPC's plan guard) it was re-recorded and came out identical: only its ``commit`` and ``note``
changed. The file's ``note`` says the same.
"""

import json
import math
from pathlib import Path

import pytest

from afsp.control import MPCConfig
from afsp.experiments.metrics import run_record
from afsp.runtime import RunConfig, run_closed_loop
from afsp.scenario import load_scenario
from afsp.stacks import StackConfig

FIXTURE = json.loads((Path(__file__).parent.parent / "fixtures" / "stack_regression.json").read_text())
LEGACY_STACK = {"astar_heuristic": "potential", "planner_moves": "legacy"}
LEGACY_MPC = {"side_rule": "commit"}
"""The options that restore the behaviour of the fixture's commit, where the defaults have since changed to the
paper's definitions of the baselines (``--astar-heuristic potential --mpc-side commit``)."""
ADDED_FIELDS = {"failure", "final_x", "min_time_headway_s", "min_ttc_s", "mean_speed", "lane_changes", "progress_m",
                "progress", "replan_period_s"}
"""Run-record fields added after the fixture's commit: new information, compared by their own tests."""
RELATIVE = 1e-9
"""Floats may differ in their last bits only (an operation reordered), not in any digit a metric shows."""


def differences(expected, actual, path="") -> list[str]:
    """Every field where ``actual`` differs from ``expected``, as ``path: expected != actual``."""
    if isinstance(expected, dict) and isinstance(actual, dict):
        out = [f"{path}.{k}: missing" for k in expected if k not in actual]
        out += [f"{path}.{k}: unexpected" for k in actual if k not in expected]
        for key in expected.keys() & actual.keys():
            out += differences(expected[key], actual[key], f"{path}.{key}")
        return out
    if isinstance(expected, list) and isinstance(actual, list):
        if len(expected) != len(actual):
            return [f"{path}: {len(expected)} items != {len(actual)}"]
        pairs = enumerate(zip(expected, actual, strict=True))
        return [d for n, (e, a) in pairs for d in differences(e, a, f"{path}[{n}]")]
    if isinstance(expected, float) and isinstance(actual, (int, float)) and not isinstance(actual, bool):
        if math.isclose(expected, actual, rel_tol=RELATIVE, abs_tol=RELATIVE):
            return []
    elif expected == actual and type(expected) is type(actual):
        return []
    return [f"{path}: {expected!r} != {actual!r}"]


@pytest.mark.slow
@pytest.mark.parametrize("expected", FIXTURE["runs"],
                         ids=lambda r: f"{r['simulator']}-{r['scenario']}-{r['method']}-{r['seed']}")
def test_run_record_matches_the_pre_refactor_fixture(expected):
    config = RunConfig(stack=StackConfig(expected["method"], **LEGACY_STACK), mpc=MPCConfig(**LEGACY_MPC),
                       seed=expected["seed"], simulator=expected["simulator"])
    record = run_record(run_closed_loop(load_scenario(expected["scenario"]), config))
    for key in (*FIXTURE["wall_clock_fields"], *ADDED_FIELDS):
        record.pop(key, None)
    found = differences(expected, record)
    assert not found, f"{len(found)} field(s) differ from commit {FIXTURE['commit'][:7]}:\n" + "\n".join(found[:20])


def test_the_comparison_sees_a_changed_field():
    # The comparer must be able to fail: a metric moved in its 6th digit, a list shortened, a key renamed.
    base = {"ftime": 20.3, "jobs": [{"stages": {"planning": 0.0}}], "moves": ["F", "FR"]}
    assert differences(base, base) == []
    assert differences(base, {**base, "ftime": 20.300001})
    assert differences(base, {**base, "moves": ["F"]})
    assert differences(base, {**base, "jobs": [{"stages": {"plan": 0.0}}]})
    assert differences({"n": 1}, {"n": 1.0})
