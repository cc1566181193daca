"""The MPC at 25 m/s (issue #15 item 8): it keeps control when its reference is much slower than the ego.

``afsp traffic --config '{}' --stacks afsp --seed 7`` turned the ego through two full circles and over the road
edge (heading 0 -> 12.6 rad within 10 s, no car near): the planner's references ran at 14.7 and then 11 m/s
and the MPC's headway cap at 8 m/s while the ego drove 21-25 m/s. ``tests/fixtures/highway_seed7_mpc.json``
holds that episode's first three references and the cars near the ego, and :func:`drive` replays them on the
kinematic bicycle at 20 Hz, saturated as the highway adapter does (docs/mpc.md, "High speed").
"""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from afsp.control import (
    LTVMPC,
    MPCConfig,
    VehicleParams,
    bicycle_step,
    circles_for_box,
    horizon_reference,
)
from afsp.control.bench import lane_change_reference
from afsp.experiments.traffic import highway_mpc_config
from afsp.scenario import Reference
from afsp.scenario.state import Control, VehicleState
from afsp.sim.bicycle import no_reverse_accel, saturate

PARAMS = VehicleParams()
ROAD = (-2.0, 14.0)
"""highway-v0's four 4 m lanes in our frame (lane 0 centred on y = 0)."""
SEED7 = json.loads((Path(__file__).parent.parent / "fixtures" / "highway_seed7_mpc.json").read_text())
DRIVEN = {"guard only (default MPCConfig)": MPCConfig(time_limit=5.0, max_obstacles=24),
          "afsp traffic (highway_mpc_config)": replace(highway_mpc_config(), time_limit=5.0)}


def _reference(rows) -> Reference:
    a = np.array(rows, dtype=float)
    return Reference.from_columns(a[:, 0], a[:, 1], a[:, 2], a[:, 3], a[:, 4])


def drive(config: MPCConfig, schedule, cars, seconds: float, speed: float = 25.0):
    """The MPC at 10 Hz from (0, 0) at ``speed`` along +x; ``schedule`` = [(first step, Reference)], ``cars`` =
    [(x0, y, speed)] at constant velocity (5 x 2 m, seen x1.1 as the closed loop does). Returns the states after
    each step (x, y, psi, v) and every solution."""
    mpc = LTVMPC(PARAMS, config)
    state, prev = VehicleState(0.0, 0.0, 0.0, speed), None
    rows, solutions, reference = [], [], None
    starts = dict(schedule)
    for k in range(int(round(seconds * 10))):
        reference = starts.get(k, reference)
        t = 0.1 * k
        scene = [c for i, (x0, y, v) in enumerate(cars)
                 for c in circles_for_box(x0 + v * t, y, 0.0, 5.0, 2.0, inflate=1.1, speed=v, obstacle_id=i)]
        solution = mpc.solve(state, reference, scene, prev, road=ROAD)
        prev = solution.control
        solutions.append(solution)
        accel, steer = saturate(prev)
        for _ in range(2):
            state = bicycle_step(state, Control(no_reverse_accel(accel, state.v, 0.05), steer), 0.05, PARAMS)
        rows.append((state.x, state.y, state.psi, state.v))
    return np.array(rows), solutions


def seed7(config: MPCConfig):
    schedule = [(r["from_step"], _reference(r["rows"])) for r in SEED7["references"]]
    return drive(config, schedule, SEED7["cars"], seconds=10.0)


def steepest(rows) -> float:
    return float(np.max(np.abs(np.array(rows)[:, 2])))


@pytest.mark.slow
@pytest.mark.parametrize("config", DRIVEN.values(), ids=DRIVEN.keys())
def test_seed7_the_ego_follows_its_references_instead_of_turning_off_the_road(config):
    # Before: heading up to 6.7 rad, over the left road edge, dozens of fallbacks.
    rows, solutions = seed7(config)
    path_heading = max(steepest(r["rows"]) for r in SEED7["references"])
    assert np.max(np.abs(rows[:, 2])) < path_heading + 0.1
    half_width = 0.5 * PARAMS.width
    assert ROAD[0] + half_width < rows[:, 1].min() and rows[:, 1].max() < ROAD[1] - half_width
    assert not any(s.used_fallback for s in solutions)


@pytest.mark.slow
def test_seed7_with_reachable_reference_points_no_plan_turns_a_quarter_circle():
    # A lane change at 25 m/s turns by a tenth of a radian; before, the 3 s predictions curled through 2 pi.
    _, solutions = seed7(DRIVEN["afsp traffic (highway_mpc_config)"])
    turns = [np.ptp(np.unwrap(s.predicted[:, 2])) for s in solutions]
    assert max(turns) < math.pi / 2


@pytest.mark.slow
@pytest.mark.parametrize(("speed", "reference_speed"), [(25.0, 8.0), (25.0, 11.0), (25.0, 14.7), (10.0, 25.0),
                                                         (5.0, 25.0)])
def test_a_lane_change_reference_far_off_the_ego_speed_is_driven_without_weaving(speed, reference_speed):
    # An 85 m lane change (the planner's length at 25 m/s) whose speed is a follow speed or the headway cap, or
    # that the ego joins from a slow start. Before (reachable_reference off): headings up to 0.37 rad at 25 ->
    # 8 m/s, 3 s predictions turning by 1.5-2.0 rad.
    reference = lane_change_reference(0.0, 4.0, 10.0, 85.0, reference_speed, x_max=600.0)
    rows, solutions = drive(DRIVEN["afsp traffic (highway_mpc_config)"], [(0, reference)], [], seconds=8.0,
                            speed=speed)
    path_heading = float(np.max(np.abs(reference.heading)))
    assert np.max(np.abs(rows[:, 2])) < path_heading + 0.03
    assert max(np.ptp(np.unwrap(s.predicted[:, 2])) for s in solutions) < 2 * path_heading
    assert rows[-1, 1] == pytest.approx(4.0, abs=0.1)
    assert rows[-1, 3] == pytest.approx(reference_speed, abs=1.0)


def envelope(v0: float, accel: float, t: float, substeps: int = 2000) -> float:
    """Distance covered in ``t`` seconds from ``v0`` at a constant ``accel`` (negative: braking, until stopped),
    by a fine time integration."""
    dt, s, v = t / substeps, 0.0, v0
    for _ in range(substeps):
        v_next = v + accel * dt
        if v_next < 0.0:
            s, v = s + 0.5 * v * v / -accel, 0.0
            continue
        s, v = s + 0.5 * (v + v_next) * dt, v_next
    return s


@settings(max_examples=40, deadline=None)
@given(v_ego=st.floats(0.0, 35.0), v_ref=st.floats(0.0, 35.0), decel=st.floats(1.0, 8.0),
       accel=st.floats(1.0, 5.0), x_ego=st.floats(-5.0, 40.0))
def test_reachable_reference_points_lie_between_the_braking_and_the_acceleration_envelope(v_ego, v_ref, decel,
                                                                                          accel, x_ego):
    reference = Reference.from_columns(np.arange(-10.0, 300.0, 0.5), 1.0, 0.0, 0.0, v_ref)
    state = VehicleState(x_ego, 1.3, 0.0, v_ego)
    plain = horizon_reference(state, reference, 15, 0.2)
    reach = horizon_reference(state, reference, 15, 0.2, decel=decel, accel=accel)
    low = np.array([x_ego + envelope(v_ego, -decel, 0.2 * k) for k in range(16)])
    high = np.array([x_ego + envelope(v_ego, accel, 0.2 * k) for k in range(16)])
    assert np.all(reach[:, 0] >= low - 1e-6) and np.all(reach[:, 0] <= high + 1e-6)
    # only points out of reach move, and only onto the envelope
    np.testing.assert_allclose(reach[:, 0], np.clip(plain[:, 0], low, high), atol=1e-6)
    np.testing.assert_array_equal(reach[:, 1:], plain[:, 1:])  # straight path: y, heading, curvature, speed kept
    if -0.5 * decel * 0.2 <= v_ref - v_ego <= 0.5 * accel * 0.2:  # within half a step's speed change: all reachable
        np.testing.assert_array_equal(reach, plain)


def test_reachable_reference_is_off_by_default_and_on_in_afsp_traffic():
    # The static scenes keep their recorded behaviour (tests/runtime/test_stack_regression.py).
    assert MPCConfig().reachable_reference is False
    assert highway_mpc_config().reachable_reference is True
