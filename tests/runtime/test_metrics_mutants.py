"""The run record (``afsp.experiments.metrics.run_record``) field by field, on a hand-made trace.

Written for the mutation run of issue #19 (``scripts/mutation.sh metrics``): the closed-loop tests check a few
fields of real runs; here every field of the record is worked out by hand from a small trace whose arrays
differ from step to step (so that mean, median, max, first and last all differ) and from a stand-in slow
report, and the stack-without-slow-layer case gets its own expectations.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from afsp.experiments.metrics import RECORD_VERSION, failure_reason, run_record
from afsp.planning import SemanticCosts
from afsp.runtime import CONTROL_BUDGET_MS, FaultPlan, RunConfig, RuntimeConfig, RunTrace
from afsp.runtime.orchestrator import SlowReport
from afsp.scenario import Directive, load_scenario
from afsp.stacks import StackConfig
from afsp.stacks.pipeline import DecisionOutcome


def trace(**changes) -> RunTrace:
    """Five states 0.1 s apart on paper-s1 (start lane centre y = 3): the expectations in the tests below."""
    scenario = load_scenario("paper-s1")
    t = np.array([0.0, 0.1, 0.2, 0.3, 0.4])
    states = np.array([[0.0, 3.0, 0.0, 2.0],
                       [3.0, 7.0, 0.0, 4.0],
                       [6.0, 7.0, 0.0, 6.0],
                       [6.0, 1.0, 0.0, 4.0],
                       [9.0, 5.0, 0.0, 4.0]])
    base = dict(scenario=scenario, config=RunConfig(stack=StackConfig("mpc"), seed=7), t=t, states=states,
                controls=np.zeros((5, 2)), mpc_ms=np.array([3.0, 1.0, 2.0, 50.0]),
                step_ms=np.array([10.0, 100.0, 100.5, 40.0]), fallbacks=2,
                clearance=np.array([np.inf, 2.5, 0.75, 1.0, np.inf]), z=np.zeros(4), collided=False,
                reached_goal=True, goal_time=0.4, plan=None, decision=None, stack="mpc")
    base.update(changes)
    return RunTrace(**base)


def test_the_path_metrics_of_the_trace():
    record = run_record(trace())
    # Steps (3, 4), (3, 0), (0, -6), (3, 4): 5 + 3 + 6 + 5 m.
    assert record["tlen"] == pytest.approx(19.0)
    # |y - 3| = 0, 4, 4, 2, 2: mean 12 / 5, max 4 (the largest is reached away from both ends).
    assert record["avg_ld"] == pytest.approx(2.4) and record["mlat"] == pytest.approx(4.0)
    # Speeds 2, 4, 6, 4, 4: mean 4, population variance (4 + 0 + 4 + 0 + 0) / 5 = 1.6.
    assert record["svar"] == pytest.approx(math.sqrt(1.6))
    assert record["final_x"] == 9.0 and record["ftime"] == 0.4
    assert record["min_clearance"] == 0.75  # the infinite clearances (nothing near) are ignored


def test_the_timing_fields_of_the_trace():
    record = run_record(trace())
    assert record["mpc_ms_median"] == pytest.approx(2.5)  # median of 1, 2, 3, 50
    assert record["mpc_ms_p99"] == pytest.approx(50.0 - 0.03 * (50.0 - 3.0))  # linear interpolation at 99 %
    assert record["step_ms_median"] == pytest.approx(70.0) and record["step_ms_max"] == 100.5
    # A step over the 100 ms budget misses it; one that takes exactly 100 ms does not.
    assert CONTROL_BUDGET_MS == 100.0 and record["deadline_ms"] == 100.0
    assert record["missed_deadlines"] == 1
    assert record["steps"] == 4 and record["sim_time"] == pytest.approx(0.4)
    assert record["mpc_fallbacks"] == 2


def test_the_identity_fields_of_the_trace():
    record = run_record(trace())
    assert record["version"] == RECORD_VERSION == 2
    assert (record["scenario"], record["method"], record["seed"]) == ("paper-s1", "mpc", 7)
    assert record["simulator"] == RunConfig().simulator and record["clock"] == RunConfig().runtime.clock
    assert record["success"] is True and record["failure"] is None and record["collisions"] == 0


def test_a_stack_without_slow_layer_reports_empty_slow_fields():
    record = run_record(trace())
    assert record["z_mean"] == 0.0 and record["cloud_first_used_s"] is None
    assert record["reference_age_max_s"] is None and record["reference_age_mean_s"] is None
    assert record["local_fallbacks"] == 0
    assert record["decider"] is None and record["directives"] is None and record["decision_latency_s"] is None
    assert record["theta"] is None and record["refine_trials"] is None and record["refine_accepted"] is None
    assert record["plan_verification"] == {} and record["faults"] == {}
    assert (record["uplink_bytes"], record["downlink_bytes"], record["invalid_llm_answers"],
            record["fallbacks"], record["stalls"]) == (0, 0, 0, 0, 0)
    assert record["uplink_bytes_per_decision"] is None and record["jpeg_bytes_per_decision"] is None
    assert record["slow_jobs"] == [] and record["slow_jobs_unresolved"] == []
    assert record["plan"] is None


def test_an_empty_trace_has_no_timing_and_zero_sim_time():
    empty = trace(t=np.array([]), states=np.array([[0.0, 3.0, 0.0, 1.0]]), mpc_ms=np.array([]),
                  step_ms=np.array([]), z=np.array([]), clearance=np.array([np.inf]), reached_goal=False,
                  goal_time=None)
    record = run_record(empty)
    assert record["mpc_ms_median"] is None and record["mpc_ms_p99"] is None
    assert record["step_ms_median"] is None and record["step_ms_max"] is None
    assert record["sim_time"] == 0.0 and record["z_mean"] == 0.0 and record["steps"] == 0
    assert record["min_clearance"] is None and record["tlen"] == 0.0
    assert record["failure"] == "timeout"


def slow_report() -> SlowReport:
    first = SimpleNamespace(theta=(-5.0, 0.3, 5.0, 0.8), refine={"trials": 3, "accepted": True})
    return SlowReport(jobs=[{"job": 0}, {"job": 1}], faults={"drop": 2}, invalid_answers=1, fallbacks=4,
                      events=[{"event": "stalled"}, {"event": "blocked"}, {"event": "stalled"}],
                      uplink_bytes=900, downlink_bytes=120, decisions=3,
                      verification={"verified": 2, "repaired": 1}, jpeg_bytes=[1000, 3000],
                      unresolved=[{"job": 2}], first=first)


def cloud_trace(**changes) -> RunTrace:
    runtime = RuntimeConfig(faults=FaultPlan.parse("timeout:0.5,drop"))
    decision = DecisionOutcome(directives=(Directive.RIGHT, Directive.KEEP, Directive.LEFT), source="rules",
                               latency_s=1.5)
    realized = SimpleNamespace(to_json=lambda: {"directive": "right"})
    plan = SimpleNamespace(result=SimpleNamespace(found=True, complete=False, reason="short",
                                                  moves=[SimpleNamespace(name="RIGHT"), SimpleNamespace(name="UP")],
                                                  realized=[realized]))
    base = dict(config=RunConfig(stack=StackConfig("afsp"), seed=7, runtime=runtime), z=np.array([0.0, 0.5, 1.0, 0.0]),
                ref_age=np.array([np.nan, 2.0, 4.0, np.nan]), slow=slow_report(), local_fallbacks=1,
                decision=decision, plan=plan, stack="afsp", stack_stats={"detector": "oracle"})
    base.update(changes)
    return trace(**base)


def test_the_cloud_fields_of_a_run_with_a_slow_layer():
    record = run_record(cloud_trace())
    assert record["z_mean"] == pytest.approx(1.5 / 4)
    assert record["cloud_first_used_s"] == pytest.approx(0.1)  # z > 0 first at step 1
    assert record["reference_age_max_s"] == 4.0 and record["reference_age_mean_s"] == 3.0  # NaN: not used
    assert record["local_fallbacks"] == 1 and record["detector"] == "oracle"
    assert record["decider"] == "rules" and record["directives"] == ["right", "keep", "left"]
    assert record["decision_latency_s"] == 1.5
    assert record["theta"] == [-5.0, 0.3, 5.0, 0.8]
    assert record["refine_trials"] == 3 and record["refine_accepted"] is True


def test_the_slow_layer_counts_of_a_run():
    record = run_record(cloud_trace())
    # Every configured kind is listed, counted or not.
    assert record["faults"] == {"timeout": 0, "drop": 2}
    assert record["plan_verification"] == {"repaired": 1, "verified": 2}
    assert list(record["plan_verification"]) == ["repaired", "verified"]  # sorted
    assert (record["uplink_bytes"], record["downlink_bytes"]) == (900, 120)
    assert record["uplink_bytes_per_decision"] == pytest.approx(300.0)
    assert record["jpeg_bytes_per_decision"] == pytest.approx(2000.0)
    assert record["invalid_llm_answers"] == 1 and record["fallbacks"] == 4
    assert record["slow_jobs"] == [{"job": 0}, {"job": 1}] and record["slow_jobs_unresolved"] == [{"job": 2}]
    assert record["stalls"] == 2


def test_the_plan_of_a_run():
    assert run_record(cloud_trace())["plan"] == {"found": True, "complete": False, "reason": "short",
                                                 "moves": ["RIGHT", "UP"], "realized": [{"directive": "right"}]}


def test_a_slow_layer_without_decisions_or_frames_reports_none_per_decision():
    slow = slow_report()
    slow.decisions, slow.jpeg_bytes = 0, []
    record = run_record(cloud_trace(slow=slow))
    assert record["uplink_bytes_per_decision"] is None and record["jpeg_bytes_per_decision"] is None


def test_theta_falls_back_to_the_stacks_fixed_one_and_refine_fields_follow_the_first_plan():
    slow = slow_report()
    slow.first = SimpleNamespace(theta=None, refine=None)
    fixed = SemanticCosts(-1.0, 0.5, 2.0, 0.9)
    record = run_record(cloud_trace(slow=slow, fixed_theta=fixed))
    assert record["theta"] == [-1.0, 0.5, 2.0, 0.9]
    assert record["refine_trials"] is None and record["refine_accepted"] is None
    # A first plan with θ but without refinement: no trials, nothing accepted.
    slow.first = SimpleNamespace(theta=(1.0, 1.0, 1.0, 1.0), refine=None)
    record = run_record(cloud_trace(slow=slow, fixed_theta=fixed))
    assert record["theta"] == [1.0, 1.0, 1.0, 1.0]
    assert record["refine_trials"] == 0 and record["refine_accepted"] is None
    # No usable plan at all: the fixed θ, and no refine fields.
    slow.first = None
    record = run_record(cloud_trace(slow=slow, fixed_theta=fixed))
    assert record["theta"] == [-1.0, 0.5, 2.0, 0.9] and record["refine_trials"] is None


def test_non_finite_numbers_become_null():
    record = run_record(trace(goal_time=math.inf, wall_s=math.nan))
    assert record["ftime"] is None and record["wall_s"] is None
    assert record["tlen"] == pytest.approx(19.0)  # finite ones stay


@pytest.mark.parametrize(("speeds", "collided", "expected"), [
    ([1.0] * 40, True, "collision"),
    ([1.0] * 10 + [0.29] * 31, False, "stall"),    # below 0.3 m/s for the last 3 s (t = 1.0 .. 4.0)
    ([1.0] * 11 + [0.29] * 30, False, "timeout"),  # t = 1.0 itself was still moving
    ([1.0] * 10 + [0.3] * 31, False, "timeout"),   # exactly the stall speed is not below it
    ([0.0] * 30, False, "timeout"),                # a run shorter than the stall time cannot stall
])
def test_the_failure_reason_of_a_run_that_missed_the_goal(speeds, collided, expected):
    n = len(speeds)
    t = np.arange(n) * 0.1
    states = np.column_stack([t, np.full(n, 3.0), np.zeros(n), speeds])
    failed = trace(t=np.round(t, 10), states=states, reached_goal=False, goal_time=None, collided=collided)
    assert failure_reason(failed) == expected


def test_a_run_that_reached_the_goal_has_no_failure_even_with_a_collision():
    assert failure_reason(trace(collided=True)) is None


def test_the_stall_window_follows_the_switching_config():
    from afsp.runtime import SwitchingConfig

    n = 41
    t = np.round(np.arange(n) * 0.1, 10)
    states = np.column_stack([t, np.full(n, 3.0), np.zeros(n), [1.0] * 20 + [0.5] * 21])
    runtime = RuntimeConfig(switching=SwitchingConfig(stall_s=2.0, stall_speed=0.6))
    failed = trace(t=t, states=states, reached_goal=False, goal_time=None,
                   config=RunConfig(stack=StackConfig("mpc"), runtime=runtime))
    assert failure_reason(failed) == "stall"
    assert failure_reason(trace(t=t, states=states, reached_goal=False, goal_time=None)) == "timeout"


def test_the_latency_model_of_the_run_is_recorded():
    from afsp.runtime import LatencyModel

    runtime = RuntimeConfig(latency=LatencyModel.parse("2.5"))
    record = run_record(trace(config=RunConfig(stack=StackConfig("mpc"), runtime=runtime)))
    assert record["latency"] == "fixed:2.5" and record["slow_delay_s"] == 2.5
    default = run_record(trace())
    assert default["latency"] == RunConfig().runtime.latency.name and default["slow_delay_s"] == 0.0


def test_a_run_exactly_as_long_as_the_stall_time_standing_still_stalled():
    # 31 states 0.1 s apart: t = 0 .. 3.0 s, the default stall time, all of it below the stall speed.
    t = np.round(np.arange(31) * 0.1, 10)
    states = np.column_stack([np.zeros(31), np.full(31, 3.0), np.zeros(31), np.full(31, 0.1)])
    assert failure_reason(trace(t=t, states=states, reached_goal=False, goal_time=None)) == "stall"
