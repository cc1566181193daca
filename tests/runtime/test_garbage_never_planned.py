"""A malformed decision answer (the ``garbage`` fault) must never reach the planner.

Written against the public surface only — :func:`afsp.runtime.run_closed_loop` and the run record of
:func:`afsp.experiments.metrics.run_record` — so that it survives a refactoring of the slow pipeline's internals:
a job whose answer failed the parser yields no plan, spends no planning or downlink stage, carries no θ, and the
vehicle never uses a cloud reference (z stays 0).
"""

from afsp.experiments.metrics import run_record
from afsp.runtime import FaultPlan, RunConfig, RuntimeConfig, TriggerConfig, run_closed_loop
from afsp.scenario import load_scenario
from afsp.stacks import StackConfig


def _record(faults: str) -> dict:
    runtime = RuntimeConfig(faults=FaultPlan.parse(faults), triggers=TriggerConfig(period_s=2.0))
    config = RunConfig(stack=StackConfig("afsp"), seed=0, simulator="kinematic", max_time=8.0, runtime=runtime)
    return run_record(run_closed_loop(load_scenario("paper-s1"), config))


def test_a_rejected_answer_is_never_planned():
    record = _record("garbage")
    jobs = record["slow_jobs"]
    assert jobs, "the run resolved no slow job: nothing was checked"
    for job in jobs:
        assert job["counted_fault"] == "garbage" and job["error"].startswith("garbage:"), job
        # The answer reached the decision stage and failed there: nothing after it ran.
        assert "decision" in job["stages"], job
        assert not {"planning", "downlink"} & set(job["stages"]), job
        assert job["theta"] is None, job
    assert record["plan"] is None and record["theta"] is None
    assert record["downlink_bytes"] == 0 and record["z_mean"] == 0.0 and record["cloud_first_used_s"] is None
    assert record["invalid_llm_answers"] == len(jobs)


def test_without_the_fault_the_same_run_plans_every_job():
    # The control case: the same set-up without garbage does reach planning, so the test above can fail.
    record = _record("")
    assert record["slow_jobs"]
    for job in record["slow_jobs"]:
        assert job["error"] is None and {"decision", "planning", "downlink"} <= set(job["stages"]), job
    assert record["plan"] is not None and record["downlink_bytes"] > 0 and record["z_mean"] > 0.0
