"""Latency models, the network model, fault plans and the z_t switching rule, in isolation."""

import math

import numpy as np
import pytest

from afsp.runtime import FaultPlan, LatencyModel, NetworkModel, StageLatency, Status, SwitchingConfig
from afsp.runtime.switching import ZSwitch
from afsp.stacks import FaultKind


def test_the_paper_model_samples_the_papers_mean_llm_latency_reproducibly():
    model = LatencyModel.paper()
    draws = [model.decision.latency(0.001, rng) for rng in [np.random.default_rng(7)] for _ in range(4000)]
    assert np.mean(draws) == pytest.approx(4.13, rel=0.03)
    assert np.std(draws) / np.mean(draws) == pytest.approx(0.25, rel=0.1)
    again = [model.decision.latency(0.001, np.random.default_rng(3)) for _ in range(2)]
    assert again[0] == again[1]


def test_measured_stages_take_the_measured_time_and_fixed_ones_ignore_it():
    rng = np.random.default_rng(0)
    assert StageLatency("measured").latency(0.37, rng) == 0.37
    assert StageLatency("fixed", 2.0).latency(0.37, rng) == 2.0
    assert not LatencyModel.measured().deterministic and LatencyModel.paper().deterministic


def test_uplink_latency_is_bytes_over_bandwidth_plus_rtt():
    net = NetworkModel(uplink_bps=8000.0, downlink_bps=80000.0, rtt_s=0.05)
    assert net.uplink_s(1000) == pytest.approx(1.0 + 0.05)
    assert net.downlink_s(1000) == pytest.approx(0.1)
    slow = LatencyModel.zero().with_network(uplink_kbps=2.0, rtt_ms=100.0)
    assert slow.network.uplink_s(500) == pytest.approx(500 * 8 / 2000 + 0.1)


@pytest.mark.parametrize(("text", "fixed"), [("zero", 0.0), ("2.5", 2.5), ("paper", 0.0)])
def test_latency_names_and_numbers_parse(text, fixed):
    assert LatencyModel.parse(text).fixed_s == fixed
    assert LatencyModel.parse(text).with_delay(4.0).fixed_s == fixed + 4.0


@pytest.mark.parametrize("text", ["fast", "-1", "nan"])
def test_bad_latencies_name_the_option(text):
    with pytest.raises(ValueError, match="--latency"):
        LatencyModel.parse(text)


def test_fault_plans_parse_kinds_and_probabilities_and_draw_per_seed():
    plan = FaultPlan.parse("timeout:0.5,planner-fail")
    assert plan.kinds == ("timeout", "planner-fail")
    draws = [plan.draw(np.random.default_rng(s)) for s in range(200)]
    assert set(draws) == {FaultKind.TIMEOUT, FaultKind.PLANNER_FAIL}
    assert 70 < sum(d is FaultKind.TIMEOUT for d in draws) < 130
    assert FaultPlan.parse("garbage").draw(np.random.default_rng(1)) is FaultKind.GARBAGE
    assert FaultPlan.parse(None).draw(np.random.default_rng(1)) is None


@pytest.mark.parametrize(("text", "message"), [("explode", "--fault"), ("drop:2", "probability"),
                                               ("drop,drop", "twice"), ("drop:x", "probability")])
def test_bad_fault_specs_are_refused(text, message):
    with pytest.raises(ValueError, match=message):
        FaultPlan.parse(text)


def test_z_starts_at_one_when_the_reference_is_ready_ramps_in_and_drops_at_once():
    ready = ZSwitch(SwitchingConfig(), 0.1)
    assert ready.update(Status.VALID) == 1.0
    assert ready.update(Status.BLOCKED) == 0.0
    ramp = [ready.update(Status.VALID) for _ in range(10)]
    assert ramp[0] == pytest.approx(0.1) and ramp[4] == pytest.approx(0.5) and ramp[-1] == 1.0
    assert ready.update(Status.STALE) == pytest.approx(0.9)
    assert ready.update(None) == 0.0
    late = ZSwitch(SwitchingConfig(blend_in_s=0.5), 0.1)
    assert late.update(None) == 0.0
    assert [late.update(Status.VALID) for _ in range(5)][-1] == 1.0
    assert not math.isnan(late.z)
