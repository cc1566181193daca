"""The asynchronous slow layer in the closed loop: latency, triggers, faults, bandwidth, wall clock."""

import math
from dataclasses import replace

import numpy as np
import pytest

from afsp.experiments.metrics import run_record
from afsp.planning import SemanticCosts
from afsp.runtime import (
    FaultPlan,
    LatencyModel,
    RunConfig,
    RuntimeConfig,
    TriggerConfig,
    run_closed_loop,
)
from afsp.scenario import ObjectState, load_scenario
from afsp.sim import make_simulator
from afsp.stacks import FAULT_KINDS, StackConfig

TIMING_KEYS = {"wall_s", "mpc_ms_median", "mpc_ms_p99", "step_ms_median", "step_ms_max", "missed_deadlines",
               "decision_latency_s"}
GUIDE = ("right", "keep", "left")


def _config(method="afsp", seed=0, max_time=45.0, **runtime) -> RunConfig:
    return RunConfig(stack=StackConfig(method), seed=seed, simulator="kinematic", max_time=max_time,
                     runtime=RuntimeConfig(**runtime))


def _strip(record: dict) -> dict:
    out = {k: v for k, v in record.items() if k not in TIMING_KEYS}
    out["slow_jobs"] = [{k: v for k, v in job.items() if k != "stages"} for job in record["slow_jobs"]]
    return out


def _check_the_job_stream(record: dict, period: float, step: float = 0.1) -> None:
    """What the slow layer's rules say about a run's jobs, independent of the seed's particular draws.

    One job in flight at a time, numbered in order; a job is usable (and then planned) exactly when it drew no
    fault; in simulated time it resolves at its observation time plus its latency, the sum of its stages; and once
    a job resolves after the period has elapsed since its request, the next request goes out at the very next
    control step."""
    jobs = record["slow_jobs"]
    requests = [(j["job"], j["observed_at"]) for j in jobs]
    requests += [(u["job"], u["requested_at"]) for u in record["slow_jobs_unresolved"]]
    assert [k for k, _ in requests] == list(range(len(requests)))
    assert {j["fault"] for j in jobs} >= {None, "garbage"}, "the seed must exercise both kinds of job"
    for job, (_, next_request) in zip(jobs, requests[1:], strict=False):
        assert job["ok"] == (job["fault"] is None) and job["counted_fault"] == job["fault"]
        if job["latency_s"] is None:  # a hung call: given up at the job timeout (12 s by default)
            assert job["fault"] == "timeout" and job["resolved_at"] == pytest.approx(job["observed_at"] + 12.0)
            continue
        assert job["latency_s"] == pytest.approx(sum(job["stages"].values()), abs=1e-5)
        assert job["resolved_at"] == pytest.approx(job["observed_at"] + job["latency_s"], abs=1e-5)
        assert ("planning" in job["stages"]) == job["ok"]
        assert next_request >= job["resolved_at"] - 1e-9  # at most one job in flight
        if job["resolved_at"] >= job["observed_at"] + period:
            assert next_request == pytest.approx(math.ceil(job["resolved_at"] / step - 1e-9) * step)
    assert record["faults"]["garbage"] == sum(j["fault"] == "garbage" for j in jobs) == record["invalid_llm_answers"]


def test_simulated_time_runs_with_latency_and_faults_are_deterministic_per_seed():
    scenario = load_scenario("paper-s1")
    runtime = dict(latency=LatencyModel.paper(), faults=FaultPlan.parse("timeout:0.3,garbage:0.3"),
                   triggers=TriggerConfig(period_s=3.0))
    first = run_record(run_closed_loop(scenario, _config(seed=4, **runtime)))
    again = run_record(run_closed_loop(scenario, _config(seed=4, **runtime)))
    other = run_record(run_closed_loop(scenario, _config(seed=5, **runtime)))
    _check_the_job_stream(first, period=3.0)
    assert _strip(first) == _strip(again)
    assert [j["latency_s"] for j in first["slow_jobs"]] != [j["latency_s"] for j in other["slow_jobs"]]


@pytest.mark.parametrize(("latency", "first_step"), [(1.0, 10), (0.35, 4), (2.0, 20)])
def test_a_result_with_latency_L_is_used_exactly_from_request_time_plus_L(latency, first_step):
    trace = run_closed_loop(load_scenario("paper-s1"), _config(latency=LatencyModel.fixed(latency), max_time=6.0))
    used = np.flatnonzero(trace.z > 0)
    assert used[0] == first_step
    assert trace.z[first_step - 1] == 0.0
    # The age the MPC sees at first use is the time since the observation of t = 0.
    assert trace.ref_age[first_step] == pytest.approx(first_step * 0.1)
    # Blend in: z climbs by 0.1 per step from the arrival and stays at 1 afterwards.
    assert trace.z[first_step] == pytest.approx(0.1) and trace.z[first_step + 4] == pytest.approx(0.5)
    assert np.all(trace.z[first_step + 9:] == 1.0)
    record = run_record(trace)
    assert record["cloud_first_used_s"] == pytest.approx(first_step * 0.1)
    assert record["slow_jobs"][0]["resolved_at"] == pytest.approx(latency)


def test_a_job_still_in_flight_when_the_run_ends_is_listed_as_unresolved():
    record = run_record(run_closed_loop(load_scenario("paper-s1"),
                                        _config(latency=LatencyModel.fixed(5.0), max_time=3.0)))
    assert record["slow_jobs"] == []
    assert record["slow_jobs_unresolved"] == [{"job": 0, "trigger": "start", "requested_at": 0.0}]
    answered = run_record(run_closed_loop(load_scenario("paper-s1"),
                                          _config(latency=LatencyModel.fixed(1.0), max_time=3.0)))
    assert answered["slow_jobs_unresolved"] == [] and len(answered["slow_jobs"]) == 1


def test_zero_latency_reproduces_the_papers_setting_reference_from_t0():
    trace = run_closed_loop(load_scenario("paper-s1"), _config(method="astar"))
    assert trace.z[0] == 1.0 and np.all(trace.z == 1.0)
    record = run_record(trace)
    assert record["cloud_first_used_s"] == 0.0 and len(record["slow_jobs"]) == 1
    assert record["reference_age_max_s"] == pytest.approx(trace.t[len(trace.z) - 1])


@pytest.mark.parametrize("scenario", ["paper-s1", "paper-s2", "paper-s3"])
@pytest.mark.parametrize("fault", FAULT_KINDS)
def test_every_fault_kind_keeps_the_run_collision_free_on_z0_and_is_counted(scenario, fault):
    record = run_record(run_closed_loop(load_scenario(scenario), _config(faults=FaultPlan.parse(fault),
                                                                         max_time=30.0)))
    assert record["collisions"] == 0 and record["min_clearance"] > 0.0
    assert record["z_mean"] == 0.0
    assert record["faults"][fault] >= 1 and set(record["faults"]) == {fault}
    assert record["faults"][fault] == sum(1 for j in record["slow_jobs"] if j["counted_fault"] == fault)
    if fault == "garbage":
        assert record["invalid_llm_answers"] == record["faults"]["garbage"]


def test_a_slow_layer_slower_than_the_job_timeout_counts_as_a_timeout():
    record = run_record(run_closed_loop(load_scenario("paper-s1"), _config(
        latency=LatencyModel.fixed(5.0), triggers=TriggerConfig(job_timeout_s=3.0), max_time=12.0)))
    assert record["faults"] == {"timeout": 2} and record["z_mean"] == 0.0
    assert [j["resolved_at"] for j in record["slow_jobs"]] == pytest.approx([3.0, 7.0])  # retry after 1 s


def test_uplink_bandwidth_and_rtt_delay_the_reference():
    latency = LatencyModel.zero().with_network(uplink_kbps=1.0, rtt_ms=200.0)
    record = run_record(run_closed_loop(load_scenario("paper-s1"), _config(latency=latency, max_time=10.0)))
    expected = record["slow_jobs"][0]["uplink_bytes"] * 8 / 1000.0 + 0.2  # the first job's own topology text
    assert record["slow_jobs"][0]["stages"]["uplink"] == pytest.approx(expected)
    # it arrives after exactly that delay (whether it is then followed depends on where the MPC has driven
    # meanwhile, which is not what this test is about)
    assert record["slow_jobs"][0]["resolved_at"] == pytest.approx(expected)


def test_no_more_jobs_in_flight_than_allowed():
    for limit in (1, 2):
        record = run_record(run_closed_loop(load_scenario("paper-s1"), _config(
            method="astar", latency=LatencyModel.fixed(2.0), max_time=12.0,
            triggers=TriggerConfig(period_s=0.5, max_in_flight=limit))))
        jobs = record["slow_jobs"]
        starts = [j["observed_at"] for j in jobs]
        for t in starts:
            assert sum(1 for j in jobs if j["observed_at"] <= t + 1e-9 < j["resolved_at"]) <= limit
        assert len(jobs) >= (5 if limit == 1 else 9)


class PopUp:
    """The kinematic simulator with one extra object that appears (is perceived) from ``at`` seconds on."""

    def __init__(self, obj: ObjectState, at: float) -> None:
        self.inner, self.obj, self.at = make_simulator("kinematic"), obj, at
        self.time = 0.0

    def reset(self, scenario, seed):
        state = self.inner.reset(scenario, seed)
        self.time = state.time
        return state

    def step(self, control):
        state = self.inner.step(control)
        self.time = state.time
        return state

    def objects(self):
        extra = [self.obj] if self.time >= self.at - 1e-9 else []
        return self.inner.objects() + extra

    @property
    def collided(self):
        return self.inner.collided

    def render(self, overlays=()):
        return self.inner.render(overlays)

    def close(self):
        self.inner.close()


def test_a_newly_seen_obstacle_blocks_the_reference_and_triggers_a_replan_around_it():
    scenario = load_scenario("paper-s1")
    blocker = ObjectState(99, "vehicle", 36.0, 0.0, 0.0, 0.0, 4.5, 1.8)
    base = _config(latency=LatencyModel.fixed(1.0))
    config = replace(base, stack=replace(base.stack, guide=tuple(scenario.guide)))
    plain = run_closed_loop(scenario, config)
    assert np.min(np.abs(np.interp(36.0, plain.plan.reference.x,
                                   plain.plan.reference.y))) < 0.5  # the path uses lane 0 there
    trace = run_closed_loop(scenario, config, simulator=PopUp(blocker, at=3.0))
    record = run_record(trace)
    assert [(j["trigger"], j["observed_at"]) for j in record["slow_jobs"]][:2] == [("start", 0.0), ("topology", 3.0)]
    assert trace.z[29] == 1.0 and np.all(trace.z[30:40] == 0.0)  # blocked: back to tau_local at once
    assert trace.z[40] == pytest.approx(0.1) and trace.z[49] == 1.0  # the new plan blends in from t = 4 s
    xs, ys = trace.states[:, 0], trace.states[:, 1]
    beside = np.abs(xs - 36.0) < 2.25 + 2.5
    assert np.all(np.abs(ys[beside]) > 1.9)  # it passes beside the new obstacle
    assert record["collisions"] == 0 and record["success"]


def test_refinement_is_part_of_the_afsp_slow_layer_and_recorded():
    # The paper's search, for which its case study's C_DELAY steps hold (drivable moves: docs/planner.md).
    paper = _config(max_time=3.0)
    paper = replace(paper, stack=replace(paper.stack, planner_moves="legacy"))
    record = run_record(run_closed_loop(load_scenario("paper-s1"), paper))
    assert record["refine_trials"] >= 2 and record["refine_accepted"] is True
    assert record["theta"][1] < 1.0  # C_DELAY lowered from θ0, as in the paper's case study
    assert record["slow_jobs"][0]["theta"] == record["theta"]
    base = _config(max_time=3.0)
    fixed = run_record(run_closed_loop(load_scenario("paper-s1"), replace(
        base, stack=replace(base.stack, theta=SemanticCosts(-5.0, 1.0, 5.0, 0.8)))))
    assert fixed["theta"] == [-5.0, 1.0, 5.0, 0.8] and fixed["refine_trials"] == 0


def test_the_topology_text_is_far_smaller_than_a_jpeg_of_the_same_moment():
    record = run_record(run_closed_loop(load_scenario("paper-s1"), _config(max_time=2.0)))
    assert 100 < record["uplink_bytes_per_decision"] < 2000
    assert record["jpeg_bytes_per_decision"] > 10 * record["uplink_bytes_per_decision"]


def test_wall_clock_keeps_its_period_while_a_slow_stage_sleeps_4_s():
    config = _config(clock="wall", latency=LatencyModel.zero().with_delay(4.0), max_time=6.5)
    trace = run_closed_loop(load_scenario("paper-s1"), config)
    record = run_record(trace)
    assert record["steps"] == 65
    # Waiting on the 4 s stage would make one step last >= 4000 ms; the 100 ms deadline count depends on how
    # busy the machine is, so it is not asserted (an idle 2-core machine gives 0 of 65).
    assert record["step_ms_max"] < 2000.0
    # The reference cannot be there before 4 s of real time have passed (step k starts at k * 100 ms). Whether
    # it is then followed depends on where τ_local has taken the ego meanwhile (it may be lost), not on timing.
    ready = [e["t"] for e in trace.slow.events if e["event"] == "ready"]
    assert np.all(trace.z[:40] == 0.0) and ready and 4.0 <= ready[0] < 6.5
    assert record["slow_jobs"][0]["stages"]["delay"] == 4.0


def test_wall_clock_run_ends_even_when_the_cloud_call_hangs():
    config = _config(clock="wall", faults=FaultPlan.parse("timeout"), max_time=2.5,
                     triggers=TriggerConfig(job_timeout_s=1.0))
    record = run_record(run_closed_loop(load_scenario("paper-s1"), config))
    assert record["faults"]["timeout"] >= 1 and record["z_mean"] == 0.0 and record["steps"] == 25
