"""LTV-MPC: closed-loop tracking, obstacle clearance, fallback, fixed sparsity pattern, hard input limits."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import osqp
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import afsp.control.mpc as mpc_module
from afsp.control import (
    LTVMPC,
    MPCConfig,
    ObstacleCircle,
    VehicleParams,
    bicycle_step,
    circles_for_box,
    horizon_reference,
    lane_change_reference,
    lane_keeping_reference,
)
from afsp.scenario import Reference
from afsp.scenario.state import Control, VehicleState

SPEED = 4.2
PARAMS = VehicleParams()


def closed_loop(ref, state, obstacles=(), steps=200, config=None, move=None):
    """Run the MPC at 10 Hz against the bicycle integrated at 20 Hz (a finer plant than the MPC's model)."""
    # No real-time limit: these tests check what the controller does, which a loaded machine must not change.
    mpc = LTVMPC(PARAMS, config or MPCConfig(time_limit=5.0, side_rule="commit"))
    prev = None
    rows, sols = [], []
    obs = list(obstacles)
    for _ in range(steps):
        sol = mpc.solve(state, ref, obs, prev)
        sols.append(sol)
        rows.append((state.x, state.y, state.psi, state.v, sol.accel, sol.steer))
        prev = sol.control
        for _sub in range(2):
            state = bicycle_step(state, prev, 0.05, PARAMS)
        if move is not None:
            obs = move(obs)
    return np.array(rows), sols, mpc


def point_to_body_distance(px, py, x, y, psi, length=5.0, width=2.0):
    """Distance from a point to the ego's rectangle (0 inside)."""
    dx, dy = px - x, py - y
    lon = np.cos(psi) * dx + np.sin(psi) * dy
    lat = -np.sin(psi) * dx + np.cos(psi) * dy
    ex = np.maximum(np.abs(lon) - length / 2, 0.0)
    ey = np.maximum(np.abs(lat) - width / 2, 0.0)
    return np.hypot(ex, ey)


# ----------------------------------------------------------------------------------- reference sampling


def test_horizon_reference_projects_and_advances_by_reference_speed():
    ref = lane_keeping_reference(VehicleState(0, 0, 0, 0), lane_y=0.0, speed=4.0, length=10.0)
    href = horizon_reference(VehicleState(3.2, 0.7, 0.0, 1.0), ref, horizon=15, dt=0.2)
    assert href.shape == (16, 5)
    # first point is the foot of the perpendicular; then 0.8 m per step, extended straight past x = 10
    np.testing.assert_allclose(href[:, 0], 3.2 + 0.8 * np.arange(16), atol=1e-9)
    np.testing.assert_allclose(href[:, 1], 0.0, atol=1e-12)
    np.testing.assert_allclose(href[:, 4], 4.0)


def test_horizon_reference_heading_is_unwrapped_towards_the_ego():
    ref = lane_keeping_reference(VehicleState(0, 0, 0, 0), 0.0, 4.0)
    href = horizon_reference(VehicleState(0.0, 0.0, 2 * math.pi + 0.1, 4.0), ref, 15, 0.2)
    np.testing.assert_allclose(href[:, 2], 2 * math.pi)


def test_reference_of_wrong_shape_is_rejected_with_the_field_name():
    with pytest.raises(ValueError, match="reference"):
        Reference(np.zeros((10, 4)))
    with pytest.raises(ValueError, match="finite"):
        Reference(np.full((10, 5), np.nan))
    with pytest.raises(TypeError, match="Reference"):
        LTVMPC().solve(VehicleState(0, 0, 0, 4), np.zeros((10, 5)), [])


# ------------------------------------------------------------------------------------------ tracking


def test_tracks_a_straight_lane_from_an_offset():
    ref = lane_keeping_reference(VehicleState(0, 0, 0, SPEED), 0.0, SPEED, length=200.0)
    log, sols, mpc = closed_loop(ref, VehicleState(0.0, 0.5, 0.0, SPEED), steps=150)
    y, v = log[:, 1], log[:, 3]
    assert np.abs(y[50:]).max() < 0.05  # settled within 5 s
    assert np.abs(y[100:]).max() < 0.01  # steady lateral error
    assert np.abs(v[100:] - SPEED).max() < 0.02
    assert mpc.failures == 0 and not any(s.used_fallback for s in sols)


def test_reaches_the_reference_speed_from_standstill():
    ref = lane_keeping_reference(VehicleState(0, 0, 0, 0), 0.0, SPEED, length=200.0)
    log, _, _ = closed_loop(ref, VehicleState(0.0, 0.0, 0.0, 0.0), steps=120)
    assert np.abs(log[80:, 3] - SPEED).max() < 0.05
    assert log[:, 4].max() <= PARAMS.accel_max + 1e-12


def test_tracks_a_three_metre_lane_change():
    # the reference changes lane between x = 15 and x = 40
    ref = lane_change_reference(0.0, 3.0, 15.0, 25.0, SPEED)
    log, sols, mpc = closed_loop(ref, VehicleState(0.0, 0.0, 0.0, SPEED), steps=250)
    x, y = log[:, 0], log[:, 1]
    err = np.abs(y - np.interp(x, ref.x, ref.y))
    assert err.max() < 0.15
    in_new_lane = np.abs(y - 3.0) < 0.1
    assert in_new_lane.any() and x[np.argmax(in_new_lane)] < 45.0
    assert np.all(np.abs(y[x > 50.0] - 3.0) < 0.05)
    assert np.abs(log[:, 3] - SPEED).max() < 0.3
    assert mpc.failures == 0


# ------------------------------------------------------------------------------------------ obstacles


def test_passes_a_stopped_obstacle_centred_on_the_reference():
    # no road edges: the room is unbounded on both sides, so it commits to one (left on a tie) and swerves
    ref = lane_keeping_reference(VehicleState(0, 0, 0, SPEED), 0.0, SPEED, length=200.0)
    obs = ObstacleCircle(25.0, 0.0, 1.0)
    log, _, _ = closed_loop(ref, VehicleState(0.0, 0.0, 0.0, SPEED), [obs], steps=200)
    gap = point_to_body_distance(obs.x, obs.y, log[:, 0], log[:, 1], log[:, 2])
    assert gap.min() >= obs.radius + 0.2  # no penetration, with margin
    assert log[-1, 0] > 60.0  # it went past instead of stopping behind it
    assert log[np.argmin(np.abs(log[:, 0] - obs.x)), 1] > obs.radius + 1.0  # on the left
    assert abs(log[-1, 1]) < 0.1  # and came back to the lane


@pytest.mark.parametrize("rule", ["commit", "reference"])
def test_stops_before_an_obstacle_that_fills_the_road(rule):
    ref = lane_keeping_reference(VehicleState(0, 0, 0, SPEED), 0.0, SPEED, length=200.0)
    wall = [ObstacleCircle(25.0, y, 1.0) for y in (-3.0, -1.5, 0.0, 1.5, 3.0)]
    mpc = LTVMPC(PARAMS, MPCConfig(side_rule=rule))
    state, prev, rows = VehicleState(0.0, 0.0, 0.0, SPEED), None, []
    for _ in range(150):
        sol = mpc.solve(state, ref, wall, prev, road=(-3.5, 3.5))
        rows.append((state.x, state.y, state.psi, state.v))
        prev = sol.control
        for _sub in range(2):
            state = bicycle_step(state, prev, 0.05, PARAMS)
    log = np.array(rows)
    for obs in wall:
        gap = point_to_body_distance(obs.x, obs.y, log[:, 0], log[:, 1], log[:, 2])
        assert gap.min() >= obs.radius + 0.2
    assert log[:, 0].max() < 25.0  # it never got past the wall
    if rule == "commit":  # the look-ahead rule sees that no side is passable and holds still; the default rule,
        # deciding on its horizon's cost only, backs away slowly instead (the simulators clip reversing)
        assert abs(log[-1, 3]) < 0.05  # it stopped
        assert log[:, 3].min() > -0.05  # and it does not reverse


@pytest.mark.parametrize("offset", [0.3, -0.4])
def test_passes_a_stopped_obstacle_slightly_off_the_reference(offset):
    ref = lane_keeping_reference(VehicleState(0, 0, 0, SPEED), 0.0, SPEED, length=200.0)
    obs = ObstacleCircle(25.0, offset, 1.0)
    log, _, _ = closed_loop(ref, VehicleState(0.0, 0.0, 0.0, SPEED), [obs], steps=200)
    gap = point_to_body_distance(obs.x, obs.y, log[:, 0], log[:, 1], log[:, 2])
    assert gap.min() >= obs.radius + 0.2
    assert log[-1, 0] > 60.0  # it went past
    assert np.sign(log[np.argmin(np.abs(log[:, 0] - obs.x)), 1]) == -np.sign(offset)  # on the free side
    assert abs(log[-1, 1]) < 0.1  # and came back to the lane


def test_follows_a_slower_car_without_collision():
    ref = lane_keeping_reference(VehicleState(0, 0, 0, SPEED), 0.0, SPEED, length=200.0)
    car = circles_for_box(15.0, 0.0, 0.0, 4.5, 1.8, inflate=1.1, speed=1.5)

    def move(obs):
        return [ObstacleCircle(o.x + 0.1 * o.vx, o.y, o.radius, o.vx, o.vy) for o in obs]

    log, _, _ = closed_loop(ref, VehicleState(0.0, 0.0, 0.0, SPEED), car, steps=200, move=move)
    t = 0.1 * np.arange(log.shape[0])
    car_x = 15.0 + 1.5 * t
    bumper_gap = (car_x - 4.5 / 2) - (log[:, 0] + 2.5)
    assert bumper_gap.min() > 0.3
    assert abs(log[-50:, 3].mean() - 1.5) < 0.3  # settles to the leader's speed


def test_more_obstacles_than_slots_keeps_the_nearest():
    ref = lane_keeping_reference(VehicleState(0, 0, 0, SPEED), 0.0, SPEED, length=200.0)
    far = [ObstacleCircle(80.0 + 3 * i, 9.0, 0.5) for i in range(12)]
    near = ObstacleCircle(12.0, 0.0, 1.0)
    log, sols, _ = closed_loop(ref, VehicleState(0.0, 0.0, 0.0, SPEED), far + [near],
                               steps=80, config=MPCConfig(max_obstacles=4, side_rule="commit", time_limit=5.0))
    gap = point_to_body_distance(near.x, near.y, log[:, 0], log[:, 1], log[:, 2])
    assert gap.min() >= near.radius + 0.2
    # an obstacle dead ahead makes the QP degenerate; an occasional iteration-limit fallback is allowed
    assert sum(s.used_fallback for s in sols) <= 4


def test_circles_cover_the_box():
    rng = np.random.default_rng(3)
    for heading in (0.0, 0.7, math.pi / 2):
        circles = circles_for_box(10.0, -2.0, heading, 4.5, 1.8)
        assert len(circles) == 3
        lon = rng.uniform(-2.25, 2.25, 3000)
        lat = rng.uniform(-0.9, 0.9, 3000)
        px = 10.0 + lon * math.cos(heading) - lat * math.sin(heading)
        py = -2.0 + lon * math.sin(heading) + lat * math.cos(heading)
        inside = np.zeros(px.size, dtype=bool)
        for c in circles:
            inside |= np.hypot(px - c.x, py - c.y) <= c.radius + 1e-12
        assert inside.all()
    assert len(circles_for_box(0, 0, 0, 1.0, 1.0)) == 1
    moving = circles_for_box(0, 0, math.pi / 2, 4.0, 2.0, speed=2.0)
    assert all(abs(c.vx) < 1e-12 and c.vy == pytest.approx(2.0) for c in moving)
    bigger = circles_for_box(0, 0, 0, 4.0, 2.0, inflate=1.5)[0].radius
    assert bigger > circles_for_box(0, 0, 0, 4.0, 2.0)[0].radius


# ------------------------------------------------------------------------------------------ fallback


def _failed_result(*_args, **_kwargs):
    info = SimpleNamespace(status="maximum iterations reached",
                           status_val=osqp.SolverStatus.OSQP_MAX_ITER_REACHED, iter=4000)
    return SimpleNamespace(x=np.full(10, np.nan), y=None, info=info)


def test_fallback_without_a_plan_brakes_to_a_stop_with_bounded_controls(monkeypatch):
    mpc = LTVMPC()
    monkeypatch.setattr(mpc._solver, "solve", _failed_result)
    ref = lane_keeping_reference(VehicleState(0, 0, 0, SPEED), 0.0, SPEED)
    state, prev = VehicleState(0.0, 0.0, 0.0, SPEED), Control(0.0, 0.1)
    speeds = []
    for _ in range(80):
        sol = mpc.solve(state, ref, [], prev)
        assert sol.used_fallback and sol.status.startswith("fallback-stop") and sol.reason
        assert -PARAMS.comfort_decel - 1e-9 <= sol.accel <= 1e-12
        assert abs(sol.accel - prev.accel) <= PARAMS.jerk_max * 0.1 + 1e-9 or state.v < 0.5
        assert abs(sol.steer) <= abs(prev.steer) + 1e-12
        prev = sol.control
        state = bicycle_step(state, prev, 0.1)
        speeds.append(state.v)
    assert speeds[-1] == pytest.approx(0.0, abs=1e-6)
    assert min(speeds) > -1e-6
    assert abs(prev.steer) < 1e-12
    assert mpc.failures == 80 and mpc.fallbacks == 80


def test_fallback_with_a_plan_replays_it_shifted_then_stops(monkeypatch):
    mpc = LTVMPC()
    ref = lane_change_reference(0.0, 3.0, 5.0, 20.0, SPEED)
    state, prev = VehicleState(0.0, 0.0, 0.0, SPEED), None
    for _ in range(20):
        good = mpc.solve(state, ref, [], prev)
        prev = good.control
        state = bicycle_step(state, prev, 0.1)
    assert not good.used_fallback
    monkeypatch.setattr(mpc._solver, "solve", _failed_result)
    plan = good.inputs
    first = mpc.solve(state, ref, [], prev)  # 0.1 s after the plan: still inside its first 0.2 s step
    assert first.used_fallback and first.status.startswith("fallback-plan")
    np.testing.assert_allclose([first.accel, first.steer], plan[0], atol=1e-12)
    second = mpc.solve(state, ref, [], first.control)  # 0.2 s after: the plan's second input
    np.testing.assert_allclose([second.accel, second.steer], plan[1], atol=1e-12)
    last = second
    for _ in range(30):
        last = mpc.solve(state, ref, [], last.control)
    assert last.status.startswith("fallback-stop")


def test_fallback_on_solver_exception_and_on_tiny_time_limit(monkeypatch):
    ref = lane_keeping_reference(VehicleState(0, 0, 0, SPEED), 0.0, SPEED)
    state = VehicleState(0.0, 0.0, 0.0, SPEED)
    mpc = LTVMPC()

    def boom(*_a, **_k):
        raise RuntimeError("solver exploded")

    monkeypatch.setattr(mpc._solver, "solve", boom)
    sol = mpc.solve(state, ref, [], Control(0.0, 0.0))
    assert sol.used_fallback and "exploded" in sol.reason and mpc.failures == 1
    assert sol.accel <= 0.0 and abs(sol.steer) <= PARAMS.steer_max

    tiny = LTVMPC(PARAMS, MPCConfig(time_limit=1e-9))
    sol = tiny.solve(state, ref, [ObstacleCircle(10.0, 0.0, 1.0)], Control(0.0, 0.0))
    assert sol.used_fallback and tiny.failures == 1
    assert PARAMS.accel_min <= sol.accel <= 0.0


def test_non_finite_state_falls_back_without_raising():
    mpc = LTVMPC()
    ref = lane_keeping_reference(VehicleState(0, 0, 0, SPEED), 0.0, SPEED)
    sol = mpc.solve(VehicleState(float("nan"), 0.0, 0.0, SPEED), ref, [], None)
    assert sol.used_fallback and math.isfinite(sol.accel) and math.isfinite(sol.steer)


# ------------------------------------------------------------------------------------------ sparsity pattern


def test_sparsity_pattern_is_fixed_across_solves(monkeypatch):
    mpc = LTVMPC()
    nnz_p, nnz_a = mpc.pattern_nnz
    calls = []
    real_update = mpc_module.checked_update  # every data update of the workspace goes through it

    def spy(solver, **kwargs):
        calls.append({k: (None if v is None else np.asarray(v).size) for k, v in kwargs.items()})
        return real_update(solver, **kwargs)

    monkeypatch.setattr(mpc_module, "checked_update", spy)
    monkeypatch.setattr(mpc._solver, "setup", lambda *a, **k: pytest.fail("setup called again"))
    ref = lane_change_reference(0.0, 3.0, 5.0, 20.0, SPEED)
    scenes = [[], [ObstacleCircle(8.0, 0.0, 1.0)], [ObstacleCircle(6.0 + i, 4.0, 0.5) for i in range(10)],
              [ObstacleCircle(6.0 + i, -4.0, 0.5) for i in range(14)], []]
    state, prev = VehicleState(0.0, 0.0, 0.0, 0.0), None
    for i, scene in enumerate(scenes * 3):
        sol = mpc.solve(state, ref, scene, prev, road=(-1.5, 4.5) if i % 2 else None)
        prev = sol.control
        state = bicycle_step(state, prev, 0.1)
    assert len(calls) >= len(scenes) * 3
    for c in calls:
        assert set(c) <= {"q", "l", "u", "Px", "Ax"}
        assert c["Px"] == nnz_p and c["Ax"] == nnz_a
    # the workspace still holds the pattern it was built with
    assert mpc._solver._derivative_cache["A"].nnz == nnz_a
    assert mpc._solver._derivative_cache["P"].nnz == nnz_p


# ------------------------------------------------------------------------------------------ hard limits


def _check_limits(inputs, prev, config):
    p = PARAMS
    assert np.all(inputs[:, 0] >= p.accel_min - 1e-9) and np.all(inputs[:, 0] <= p.accel_max + 1e-9)
    assert np.all(np.abs(inputs[:, 1]) <= p.steer_max + 1e-9)
    if prev is not None:
        assert abs(inputs[0, 0] - prev.accel) <= p.jerk_max * config.control_period + 1e-9
        assert abs(inputs[0, 1] - prev.steer) <= p.steer_rate_max * config.control_period + 1e-9
    d = np.diff(inputs, axis=0)
    assert np.all(np.abs(d[:, 0]) <= p.jerk_max * config.dt + 1e-9)
    assert np.all(np.abs(d[:, 1]) <= p.steer_rate_max * config.dt + 1e-9)


def test_rate_limit_binds_when_far_below_the_reference_speed():
    mpc = LTVMPC()
    ref = lane_keeping_reference(VehicleState(0, 0, 0, 0), 0.0, 10.0)
    sol = mpc.solve(VehicleState(0.0, 0.0, 0.0, 0.0), ref, [], Control(0.0, 0.0))
    assert sol.accel == pytest.approx(PARAMS.jerk_max * 0.1, abs=1e-3)  # wants more, the jerk bound caps it
    _check_limits(sol.inputs, Control(0.0, 0.0), mpc.config)


_MPC = LTVMPC()


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    y=st.floats(-2.0, 2.0), psi=st.floats(-0.5, 0.5), v=st.floats(0.0, 8.0),
    a_prev=st.floats(-5.0, 3.0), d_prev=st.floats(-0.6, 0.6), dy=st.floats(-3.0, 3.0),
    v_ref=st.floats(0.0, 8.0), obs_x=st.floats(3.0, 20.0), obs_y=st.floats(-3.0, 3.0),
    with_obstacle=st.booleans(),
)
def test_planned_inputs_respect_bounds_and_rate_limits(y, psi, v, a_prev, d_prev, dy, v_ref, obs_x, obs_y,
                                                        with_obstacle):
    _MPC.reset()
    ref = lane_change_reference(0.0, dy, 5.0, 20.0, v_ref)
    prev = Control(a_prev, d_prev)
    obstacles = [ObstacleCircle(obs_x, obs_y, 0.8)] if with_obstacle else []
    sol = _MPC.solve(VehicleState(0.0, y, psi, v), ref, obstacles, prev)
    assert sol.inputs.shape == (15, 2) and sol.predicted.shape == (16, 4)
    assert np.all(np.isfinite(sol.inputs))
    _check_limits(sol.inputs, prev, _MPC.config)
