"""The closed loop: every stack reaches the goal without collision, runs are reproducible, metrics are right."""

import math

import numpy as np
import pytest

from afsp.experiments.metrics import run_record
from afsp.planning import SemanticCosts
from afsp.runtime import NoiseModel, RunConfig, RunTrace, run_closed_loop
from afsp.scenario import Directive, load_scenario
from afsp.stacks import StackConfig

TIMING_KEYS = {"wall_s", "mpc_ms_median", "mpc_ms_p99", "step_ms_median", "step_ms_max", "missed_deadlines"}


@pytest.mark.parametrize("method", ["mpc", "astar", "afsp"])
def test_each_stack_drives_paper_s1_to_the_goal_without_collision(method):
    trace = run_closed_loop(load_scenario("paper-s1"), RunConfig(stack=StackConfig(method), seed=1))
    record = run_record(trace)
    assert record["success"] and record["collisions"] == 0
    assert 15.0 < record["ftime"] < 45.0
    assert record["min_clearance"] > 0.0
    assert record["steps"] == len(trace.mpc_ms) and record["steps"] > 100
    assert (record["z_mean"] == 0.0) == (method == "mpc")


def test_the_same_seed_reproduces_a_run_and_another_seed_differs():
    scenario = load_scenario("paper-s1")
    first = run_record(run_closed_loop(scenario, RunConfig(stack=StackConfig("astar"), seed=3, simulator="kinematic")))
    again = run_record(run_closed_loop(scenario, RunConfig(stack=StackConfig("astar"), seed=3, simulator="kinematic")))
    other = run_record(run_closed_loop(scenario, RunConfig(stack=StackConfig("astar"), seed=4, simulator="kinematic")))
    strip = lambda r: {k: v for k, v in r.items() if k not in TIMING_KEYS | {"seed"}}  # noqa: E731
    assert strip(first) == strip(again)
    assert strip(first) != strip(other)


def test_the_afsp_stack_uses_the_given_directives_and_theta():
    trace = run_closed_loop(load_scenario("paper-s1"),
                            RunConfig(stack=StackConfig("afsp", guide=(Directive.RIGHT, Directive.KEEP, Directive.LEFT),
                                                        theta=SemanticCosts(-5.0, 0.3, 5.0, 0.8)),
                                      seed=0, simulator="kinematic"))
    record = run_record(trace)
    assert record["directives"] == ["right", "keep", "left"] and record["decider"] == "guide"
    assert record["theta"] == [-5.0, 0.3, 5.0, 0.8]
    assert record["plan"]["complete"]


def _straight_trace(offset: float, speed: float, steps: int = 50) -> RunTrace:
    scenario = load_scenario("paper-s1")
    t = np.arange(steps) * 0.1
    states = np.column_stack([speed * t, np.full(steps, 3.0 + offset), np.zeros(steps), np.full(steps, speed)])
    return RunTrace(scenario=scenario, config=RunConfig(stack=StackConfig("mpc")), t=t, states=states,
                    controls=np.zeros((steps, 2)), mpc_ms=np.full(steps - 1, 1.0), step_ms=np.full(steps - 1, 2.0),
                    fallbacks=0, clearance=np.full(steps, 4.0), z=np.zeros(steps - 1), collided=False,
                    reached_goal=True, goal_time=float(t[-1]), plan=None, decision=None)


def test_metrics_of_a_hand_made_straight_drive():
    record = run_record(_straight_trace(offset=0.5, speed=4.0))
    assert record["tlen"] == pytest.approx(4.0 * 4.9)
    assert record["avg_ld"] == pytest.approx(0.5) and record["mlat"] == pytest.approx(0.5)
    assert record["svar"] == pytest.approx(0.0, abs=1e-12)
    assert record["ftime"] == pytest.approx(4.9) and record["min_clearance"] == 4.0
    assert record["missed_deadlines"] == 0 and record["mpc_ms_median"] == 1.0


def test_metrics_of_a_hand_made_weaving_drive():
    # A trace whose lateral offset and speed vary, so that mean and max, |.| and signed, population and sample
    # deviation all differ; every expectation below is worked out by hand from the four states.
    trace = _straight_trace(offset=0.0, speed=4.0, steps=4)
    trace.states[:, 0] = [0.0, 3.0, 6.0, 9.0]
    trace.states[:, 1] = 3.0 + np.array([0.0, 4.0, -2.0, 0.0])  # offsets from the start lane's centre y = 3
    trace.states[:, 3] = [3.0, 5.0, 3.0, 5.0]
    trace.clearance[:] = [4.0, 1.5, 2.5, 3.0]
    record = run_record(trace)
    assert record["tlen"] == pytest.approx(5.0 + math.sqrt(45.0) + math.sqrt(13.0))  # (3, 4), (3, -6), (3, 2)
    assert record["avg_ld"] == pytest.approx(6.0 / 4)  # (0 + 4 + 2 + 0) / 4
    assert record["mlat"] == pytest.approx(4.0)
    assert record["svar"] == pytest.approx(1.0)  # every speed is 1 m/s from the mean 4 m/s
    assert record["min_clearance"] == 1.5


def test_a_slow_step_counts_as_a_missed_deadline():
    trace = _straight_trace(offset=0.0, speed=4.0)
    trace.step_ms[[3, 7]] = 150.0
    assert run_record(trace)["missed_deadlines"] == 2


def test_noise_free_runs_start_exactly_at_the_scenario_start():
    trace = run_closed_loop(load_scenario("paper-s1"),
                            RunConfig(stack=StackConfig("mpc"), seed=5, simulator="kinematic", noise=NoiseModel.none(),
                                      max_time=1.0))
    assert tuple(trace.states[0]) == (0.0, 3.0, 0.0, 4.2)
    assert not math.isnan(run_record(trace)["avg_ld"])


def test_the_afsp_stack_asks_the_rules_decision_maker_by_default():
    trace = run_closed_loop(load_scenario("paper-s1"), RunConfig(stack=StackConfig("afsp"), seed=0,
                                                                 simulator="kinematic", max_time=2.0))
    record = run_record(trace)
    assert record["decider"].startswith("rules")
    assert record["directives"] == ["right", "keep", "left"]
    assert record["uplink_bytes"] > 100
    scenario_guide = run_record(run_closed_loop(load_scenario("exp2"), RunConfig(
        stack=StackConfig("afsp", decider="scenario"), seed=0, simulator="kinematic", max_time=2.0)))
    assert scenario_guide["decider"] == "scenario" and scenario_guide["directives"] == ["right", "keep", "left"]


def test_a_reference_the_ego_stalls_on_is_dropped_and_the_run_still_reaches_the_goal():
    # paper-s2's 2 m map shift puts the planner's upper lane beyond the road edge; with this seed the MPC stands
    # still between that reference and the first stopped car until the stall rule hands over to τ_local.
    record = run_record(run_closed_loop(load_scenario("paper-s2"), RunConfig(stack=StackConfig("astar"), seed=4)))
    assert record["stalls"] >= 1
    assert record["success"] and record["collisions"] == 0


def test_the_plan_verification_outcome_of_each_decision_is_counted():
    record = run_record(run_closed_loop(load_scenario("paper-s1"), RunConfig(
        stack=StackConfig("afsp"), seed=0, simulator="kinematic", max_time=2.0)))
    assert record["plan_verification"] == {"verified": 1}
    fixed = run_record(run_closed_loop(load_scenario("paper-s1"), RunConfig(
        stack=StackConfig("afsp", guide=(Directive.RIGHT,)), seed=0, simulator="kinematic", max_time=2.0)))
    assert fixed["plan_verification"] == {}


def _failed_trace(speeds: np.ndarray, collided: bool = False) -> RunTrace:
    trace = _straight_trace(offset=0.0, speed=4.0, steps=len(speeds))
    trace.states[:, 3] = speeds
    trace.reached_goal, trace.goal_time, trace.collided = False, None, collided
    return trace


def test_a_failed_run_names_why_it_failed():
    moving = np.full(80, 2.0)
    assert run_record(_failed_trace(moving))["failure"] == "timeout"
    # standing still (below 0.3 m/s) through the last 3 s of the run is a stall; 2.9 s of it is not
    stopped = np.concatenate([np.full(49, 2.0), np.full(31, 0.1)])
    assert run_record(_failed_trace(stopped))["failure"] == "stall"
    almost = np.concatenate([np.full(51, 2.0), np.full(29, 0.1)])
    assert run_record(_failed_trace(almost))["failure"] == "timeout"
    assert run_record(_failed_trace(stopped, collided=True))["failure"] == "collision"
    assert run_record(_straight_trace(offset=0.0, speed=4.0))["failure"] is None


def test_the_exp3_summary_counts_failures_by_reason():
    from afsp.experiments.exp3 import summarize

    base = {"scenario": "paper-s1", "method": "mpc", "collisions": 0, "ftime": None, "tlen": 60.0, "avg_ld": 1.0,
            "svar": 0.5, "mlat": 3.0}
    records = [{**base, "success": False, "failure": "stall"}, {**base, "success": False, "failure": "stall"},
               {**base, "success": False, "failure": "timeout"}, {**base, "success": True, "failure": None,
                                                                   "ftime": 20.0}]
    (row,) = summarize(records)
    assert row["success"] == 1 and row["runs"] == 4
    assert row["failures"] == {"collision": 0, "stall": 2, "timeout": 1}
    assert row["ftime"] == 20.0  # FTime over the successful run only
