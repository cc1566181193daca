"""Run-record metrics with traffic (issue 15), each against a hand computation on a synthetic trace, and the
runtime defaults that moving scenes get (periodic re-planning, the failure reason printed)."""

from __future__ import annotations

import math
import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest

from afsp.control import MPCConfig, VehicleParams
from afsp.experiments.metrics import (
    lane_changes,
    lead_gaps,
    min_time_headway,
    min_time_to_collision,
    run_record,
    traffic_metrics,
)
from afsp.runtime import RunConfig, run_closed_loop
from afsp.runtime.closed_loop import clearances
from afsp.runtime.config import TriggerConfig
from afsp.scenario import ObjectState, Scenario, load_scenario
from afsp.stacks import StackConfig


def car(x, y, speed=0.0, length=4.0, width=2.0, object_id=0, heading=0.0):
    return ObjectState(object_id, "car", x, y, heading, speed, length, width)


# Ego 5 m x 2 m. Each row: ego (x, y, psi, v) and the objects at that step.
STATES = np.array([
    [0.0, 0.0, 0.0, 4.0],
    [1.0, 0.0, 0.0, 5.0],
    [2.0, 1.5, 0.0, 2.0],
    [3.0, 3.0, 0.0, 0.05],
    [4.0, 0.4, 0.0, 3.0],
])
OBJECTS = [
    (car(20.0, 0.5, 2.0),),  # gap 20 - 0 - 4.5 = 15.5; headway 15.5 / 4; closing 2: TTC 7.75
    (car(18.0, 0.0, 1.0), car(-5.0, 0.0, 9.0)),  # gap 12.5: headway 2.5; closing 4: TTC 3.125 (car behind: no lead)
    (car(12.0, 0.0, 3.0), car(8.0, 4.0)),  # |dy| 1.5 < 2: gap 5.5, headway 2.75, opening; dy 2.5: not a lead
    (car(10.0, 3.0),),  # gap 2.5 but 0.05 m/s: no headway; closing 0.05: TTC 50
    (),  # nothing ahead
]


def test_lead_gaps_by_hand():
    gaps, speeds = lead_gaps(STATES, OBJECTS, 5.0, 2.0)
    np.testing.assert_allclose(gaps[:4], [15.5, 12.5, 5.5, 2.5])
    np.testing.assert_allclose(speeds[:4], [2.0, 1.0, 3.0, 0.0])
    assert np.isnan(gaps[4]) and np.isnan(speeds[4])


def test_overlapping_lead_has_gap_zero():
    gaps, _ = lead_gaps(np.array([[0.0, 0.0, 0.0, 3.0]]), [(car(3.0, 0.5),)], 5.0, 2.0)
    assert gaps[0] == 0.0


def test_headway_and_ttc_by_hand():
    gaps, speeds = lead_gaps(STATES, OBJECTS, 5.0, 2.0)
    assert min_time_headway(STATES, gaps) == pytest.approx(2.5)  # min(3.875, 2.5, 2.75)
    assert min_time_to_collision(STATES, gaps, speeds) == pytest.approx(3.125)  # min(7.75, 3.125, 50)
    assert min_time_headway(STATES[4:], gaps[4:]) is None
    assert min_time_to_collision(STATES[2:3], gaps[2:3], speeds[2:3]) is None  # the lead pulls away


def test_lane_changes_with_hysteresis():
    # W = 3: lane 0; 1.5 is not 2.25 from lane 0's centre; 3.0 is: lane 1; 0.4 is 2.6 from 3: lane 0 again.
    assert lane_changes(STATES[:, 1], 3.0, 3) == 2
    assert lane_changes(np.array([0.0, 1.6, 2.2, 1.0, 0.0]), 3.0, 3) == 0  # a wobble over the line, no change
    assert lane_changes(np.array([0.0, 3.0, 6.0]), 3.0, 3) == 2
    assert lane_changes(np.array([0.0, 9.0]), 3.0, 3) == 1  # clipped to the last lane: one change of lane index


def test_traffic_metrics_on_the_synthetic_trace():
    scenario = Scenario.model_validate({"name": "m", "road": {"length": 200.0, "lanes": 3},
                                        "ego": {"lane": 0, "x": 0.0}, "goal": {"lane": 0, "x": 100.0},
                                        "target_speed": 4.0})
    trace = SimpleNamespace(scenario=scenario, states=STATES, objects=OBJECTS)
    metrics = traffic_metrics(trace)
    assert metrics == {"min_time_headway_s": pytest.approx(2.5), "min_ttc_s": pytest.approx(3.125),
                       "mean_speed": pytest.approx((4 + 5 + 2 + 0.05 + 3) / 5), "lane_changes": 2,
                       "progress_m": pytest.approx(4.0), "progress": pytest.approx(0.04)}
    assert metrics["mean_speed"] != STATES[:, 3].max()


def test_clearance_is_time_aligned():
    # Ego 6 m x 2 m: discs at -2, 0, 2 m with radius sqrt(2). A car (a 1 m circle) drives alongside 4 m to the
    # left, 30 m ahead of the ego's centre at every step: the nearest disc is always the front one, 28 m behind.
    params = VehicleParams(length=6.0, width=2.0)
    states = np.array([[10.0 * k, 0.0, 0.0, 10.0] for k in range(4)])
    objects = [(ObjectState(0, "traffic_cone", 10.0 * k + 30.0, 4.0, 0.0, 10.0, 1.0, 1.0, 0.5),) for k in range(4)]
    expected = math.hypot(28.0, 4.0) - 0.5 - math.sqrt(2.0)
    np.testing.assert_allclose(clearances(states, objects, params), [expected] * 4)
    # Against the t = 0 position (what the record used to do), the ego would have "passed" the car at step 3:
    frozen = clearances(states, [objects[0]] * 4, params)
    assert frozen.min() == pytest.approx(math.hypot(0.0, 4.0) - 0.5 - math.sqrt(2.0))


def test_effective_replanning_period():
    assert TriggerConfig().effective_period(moving=False) is None
    assert TriggerConfig().effective_period(moving=True) == 1.0
    assert TriggerConfig(period_s=2.5).effective_period(moving=False) == 2.5
    assert TriggerConfig(period_s=0.0).effective_period(moving=True) is None
    with pytest.raises(ValueError, match="--replan-period"):
        TriggerConfig(period_s=-1.0)


@pytest.mark.slow
def test_a_moving_scene_replans_periodically_and_records_its_traffic_metrics(tmp_path, monkeypatch):
    monkeypatch.setenv("AFSP_MEMORY", str(tmp_path / "mem"))
    config = RunConfig(stack=StackConfig("afsp"), simulator="kinematic", max_time=3.5,
                       mpc=MPCConfig(time_limit=5.0))
    trace = run_closed_loop(load_scenario("moving-lead"), config)
    record = run_record(trace)
    triggers = [e["trigger"] for e in trace.slow.events if e["event"] == "request"]
    assert record["replan_period_s"] == 1.0 and triggers.count("period") >= 2, triggers
    assert len(trace.objects) == len(trace.t)
    # The slow IDM car is the lead at the start: 20 m centre to centre, 4.5 + 5 m of cars.
    assert trace.objects[0][0].x == pytest.approx(20.0)
    # The headway to it, recomputed from the trace: bumper gap (2.5 + 2.25 m of half lengths) over the ego's
    # speed along the road, while it overlaps the ego laterally (half widths 1.0 + 0.9 m) and is ahead. The plan
    # follows it at its speed, so the headway stays above 1.5 s here.
    headways = [(objs[0].x - row[0] - 4.75) / (row[3] * np.cos(row[2]))
                for row, objs in zip(trace.states, trace.objects, strict=True)
                if abs(objs[0].y - row[1]) < 1.9 and objs[0].x > row[0] and row[3] * np.cos(row[2]) > 0.1]
    assert record["min_time_headway_s"] == pytest.approx(min(headways), abs=1e-6)
    assert min(headways) > 1.5
    for key in ("min_ttc_s", "mean_speed", "lane_changes", "progress_m", "progress"):
        assert key in record


@pytest.mark.slow
def test_the_cli_names_why_a_failed_run_failed():
    # Pure MPC keeps its lane behind the 2.5 m/s car: 5 s get it nowhere near the goal at 130 m.
    result = subprocess.run([sys.executable, "-m", "afsp.cli.main", "run", "-s", "moving-lead", "-m", "mpc",
                             "--sim", "kinematic", "--max-time", "5"], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    first = result.stdout.splitlines()[0]
    assert "FAILED (timeout: goal not reached within --max-time 5 s)" in first, first
    assert "mean_speed" in result.stdout and "min_time_headway_s" in result.stdout
