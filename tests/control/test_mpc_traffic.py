"""LTV-MPC in moving traffic: constant-velocity prediction, no standstill when traffic passes, time headway."""

from __future__ import annotations

import math

import numpy as np
import pytest

from afsp.control import (
    LTVMPC,
    MPCConfig,
    VehicleParams,
    bicycle_step,
    circles_for_box,
    horizon_reference,
    lane_keeping_reference,
)
from afsp.control.bench import bench_mpc
from afsp.scenario.state import Control, VehicleState
from afsp.sim.bicycle import no_reverse_accel

PARAMS = VehicleParams()
LANE = 3.0


def drive(cars, *, lane_y=LANE, road=(-1.5, 4.5), seconds=30.0, config=None, speed=4.2, stop_x=None):
    """The MPC at 10 Hz on a plant at 20 Hz that, like the simulators, stops rather than reverses.

    ``cars``: (x0, y, speed, id) moving at constant velocity along +x. Returns rows (t, x, y, psi, v) and the
    smallest distance between the ego's box and any car's box, sampled at the cars' true positions."""
    mpc = LTVMPC(PARAMS, config or MPCConfig(time_limit=5.0))
    state, prev = VehicleState(0.0, lane_y, 0.0, speed), None
    rows, gap_min = [], math.inf
    for k in range(int(seconds * 10)):
        t = 0.1 * k
        scene = []
        for x0, y, v, ident in cars:
            scene += circles_for_box(x0 + v * t, y, 0.0, 4.5, 1.8, inflate=1.1, speed=v, obstacle_id=ident)
        ref = lane_keeping_reference(state, lane_y, speed, length=60.0)
        prev = mpc.solve(state, ref, scene, prev, road=road).control
        for _ in range(2):
            accel = no_reverse_accel(prev.accel, state.v, 0.05)
            state = bicycle_step(state, Control(accel, prev.steer), 0.05, PARAMS)
            state = VehicleState(state.x, state.y, state.psi, max(state.v, 0.0))
        t = 0.1 * (k + 1)
        rows.append((t, state.x, state.y, state.psi, state.v))
        for x0, y, v, _ in cars:
            gap_min = min(gap_min, box_gap(state, x0 + v * t, y))
        if stop_x is not None and state.x > stop_x:
            break
    return np.array(rows), gap_min


def box_gap(state, cx, cy, length=4.5, width=1.8):
    """Distance between the ego's rotated 5 x 2 box and an axis-aligned car box (sampled outline, 0 if touching)."""
    c, s = math.cos(state.psi), math.sin(state.psi)
    u = np.linspace(-2.5, 2.5, 26)
    w = np.linspace(-1.0, 1.0, 11)
    outline = np.concatenate([np.column_stack([u, np.full_like(u, 1.0)]), np.column_stack([u, np.full_like(u, -1.0)]),
                              np.column_stack([np.full_like(w, 2.5), w]), np.column_stack([np.full_like(w, -2.5), w])])
    px = state.x + c * outline[:, 0] - s * outline[:, 1]
    py = state.y + s * outline[:, 0] + c * outline[:, 1]
    ex = np.maximum(np.abs(px - cx) - length / 2, 0.0)
    ey = np.maximum(np.abs(py - cy) - width / 2, 0.0)
    return float(np.min(np.hypot(ex, ey)))


def test_horizon_reference_speed_cap_slows_the_steps():
    ref = lane_keeping_reference(VehicleState(0, 0, 0, 4.0), 0.0, 4.0, length=60.0)
    href = horizon_reference(VehicleState(0.0, 0.0, 0.0, 4.0), ref, horizon=10, dt=0.2, speed_cap=1.0)
    # 1 m/s for 0.2 s per step: 0.2 m apart (hand computation), speed column capped
    assert np.allclose(np.diff(href[:, 0]), 0.2)
    assert np.allclose(href[:, 4], 1.0)
    uncapped = horizon_reference(VehicleState(0.0, 0.0, 0.0, 4.0), ref, horizon=10, dt=0.2)
    assert np.allclose(np.diff(uncapped[:, 0]), 0.8) and np.allclose(uncapped[:, 4], 4.0)


@pytest.mark.parametrize("field,value", [("wait_standoff", -1.0), ("time_headway", 0.0), ("standstill_gap", -0.1)])
def test_traffic_options_are_validated(field, value):
    with pytest.raises(ValueError, match=field):
        MPCConfig(**{field: value})


def test_moving_obstacle_is_predicted_at_constant_velocity():
    """A car 9 m ahead at the ego's own speed stays 9 m ahead over the horizon: no braking. The same car parked
    (a one-lane road, so it cannot be passed) makes the ego brake at once."""
    state = VehicleState(0.0, 0.0, 0.0, 4.2)
    ref = lane_keeping_reference(state, 0.0, 4.2, length=60.0)
    road = (-1.5, 1.5)
    moving = LTVMPC(PARAMS, MPCConfig(time_limit=5.0)).solve(
        state, ref, circles_for_box(9.0 + 2.5 + 2.25, 0.0, 0.0, 4.5, 1.8, inflate=1.1, speed=4.2), road=road)
    parked = LTVMPC(PARAMS, MPCConfig(time_limit=5.0)).solve(
        state, ref, circles_for_box(9.0 + 2.5 + 2.25, 0.0, 0.0, 4.5, 1.8, inflate=1.1, speed=0.0), road=road)
    # moving: 4.2 m/s for 15 x 0.2 s = 12.6 m, unbraked; parked: the rear disc's edge is 13.75 - 2.94 m, so the
    # ego's centre must stay behind it by half its length and the safety distance (< 8 m), so it brakes now
    assert moving.predicted[-1, 0] == pytest.approx(12.6, abs=0.2) and moving.accel > -0.1
    assert parked.predicted[-1, 0] < 8.5 and parked.accel < -0.5


def test_no_standstill_when_a_car_overtakes_in_the_next_lane():
    """The issue's case: a stopped car ahead in the ego's lane of a two-lane road and a 6 m/s car coming from
    behind in the free lane. Before the fix the ego stopped 1.6 m behind the stopped car, too close to steer
    round it without reversing, and stood there for the rest of the run (40 s). Now it waits far enough back,
    lets the car pass and overtakes the stopped one."""
    cars = [(25.0, LANE, 0.0, 0), (-10.0, 0.0, 6.0, 1)]
    rows, gap = drive(cars, seconds=40.0, stop_x=55.0)
    assert rows[-1, 1] > 55.0, f"stuck at x = {rows[-1, 1]:.1f} m"
    standstill = 0.1 * np.sum(rows[:, 4] < 0.1)
    assert standstill < 10.0
    assert gap > 0.1


def test_a_stream_from_behind_is_waited_for_then_the_stopped_car_is_passed():
    cars = [(25.0, LANE, 0.0, 0)] + [(-10.0 - 20.0 * i, 0.0, 6.0, 1 + i) for i in range(4)]
    # the last car passes the stopped one at (25 + 70) / 6 = 15.8 s; the ego then has about 10 s to pass
    rows, gap = drive(cars, seconds=40.0, stop_x=55.0)
    assert rows[-1, 1] > 55.0 and rows[-1, 0] < 35.0
    assert gap > 0.1


def test_follows_a_lead_car_at_the_time_headway():
    """A 2.5 m/s car 10 m ahead on a one-lane road, target 4.2 m/s: the ego settles at the lead's speed with a
    bumper gap of at least time_headway * v = 1.5 s x 2.5 m/s = 3.75 m (plus the standstill gap)."""
    config = MPCConfig(time_limit=5.0, time_headway=1.5, standstill_gap=2.0)
    lead_x0 = 10.0 + 2.5 + 2.25
    rows, gap = drive([(lead_x0, 0.0, 2.5, 0)], lane_y=0.0, road=(-1.5, 1.5), seconds=30.0, config=config)
    late = rows[rows[:, 0] > 15.0]
    bumper = lead_x0 + 2.5 * late[:, 0] - 2.25 - (late[:, 1] + 2.5)
    assert np.all(np.abs(late[:, 4] - 2.5) < 0.1)
    assert np.min(bumper / late[:, 4]) >= 1.5 + 2.0 / 2.5 - 0.05
    assert gap > 1.0


def test_a_longer_headway_keeps_a_longer_gap():
    lead_x0 = 14.75
    gaps = []
    for headway in (1.5, 3.0):
        rows, _ = drive([(lead_x0, 0.0, 2.5, 0)], lane_y=0.0, road=(-1.5, 1.5), seconds=30.0,
                        config=MPCConfig(time_limit=5.0, time_headway=headway))
        gaps.append(lead_x0 + 2.5 * rows[-1, 0] - 2.25 - (rows[-1, 1] + 2.5))
    # steady state: gap = s0 + T v + c, so doubling T adds 1.5 s x 2.5 m/s = 3.75 m
    assert gaps[1] - gaps[0] == pytest.approx(3.75, abs=0.3)


def test_bench_reports_the_traffic_case_beside_the_static_ones():
    out = bench_mpc(solves=60, seed=3, time_limit=5.0)
    traffic = out["traffic"]
    for key in ("median_ms", "p99_ms", "episodes_finished", "passes", "min_clearance_m", "standstill_s",
                "min_time_headway_s", "fallbacks"):
        assert key in traffic
    assert 0.0 < traffic["median_ms"] <= traffic["p99_ms"] <= traffic["max_ms"]
    assert "blocked_lane" in out and "median_ms" in out
