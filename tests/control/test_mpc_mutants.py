"""MPC pieces the sampled mutation runs of issue #19 found unchecked (``MUTATION_SAMPLE=20 scripts/mutation.sh mpc``).

Expected values from the documented rules: a horizon of at least 2 steps; a box covered by ceil(long / short)
discs, at most 3, on its long axis, each carrying the box's id; the counters ``stats`` reports; the horizon
reference (projection, steps of ``v_ref * dt``, linear interpolation, extension past the end, speed cap); the
fallback (the last plan shifted by the elapsed time, then a jerk-limited stop that never reverses). The QP
itself is checked against an independent build in ``test_mpc_qp.py``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from afsp.control import (
    LTVMPC,
    MPCConfig,
    ObstacleCircle,
    VehicleParams,
    bicycle_step,
    circles_for_box,
    horizon_reference,
    lane_keeping_reference,
)
from afsp.control.passing import FOLLOW
from afsp.scenario import Reference
from afsp.scenario.state import Control, VehicleState


def test_the_shortest_horizon_is_two_steps():
    assert MPCConfig(horizon=2).horizon == 2
    with pytest.raises(ValueError, match="horizon"):
        MPCConfig(horizon=1)


@pytest.mark.parametrize(("length", "width", "count"), [(1.0, 1.0, 1), (1.9, 1.0, 2), (3.0, 1.0, 3), (12.0, 2.5, 3),
                                                        (1.0, 4.0, 3)])
def test_a_box_gets_ceil_long_over_short_discs_capped_at_three(length, width, count):
    discs = circles_for_box(0.0, 0.0, 0.0, length, width)
    assert len(discs) == count
    long_side, short_side = max(length, width), min(length, width)
    # equal discs covering equal segments of the long side: radius = half the segment's diagonal
    assert discs[0].radius == pytest.approx(math.hypot(long_side / count / 2, short_side / 2))


def test_a_long_bus_is_covered_by_three_discs_along_its_heading_with_its_id():
    discs = circles_for_box(10.0, 2.0, math.pi / 2, 12.0, 2.5, speed=3.0, obstacle_id=7)
    assert [d.obstacle_id for d in discs] == [7, 7, 7]
    assert [d.x for d in discs] == pytest.approx([10.0, 10.0, 10.0])
    assert [d.y for d in discs] == pytest.approx([-2.0, 2.0, 6.0])  # centres of the three 4 m segments
    assert [(d.vx, d.vy) for d in discs][0] == pytest.approx((0.0, 3.0))


def test_stats_count_the_solves():
    mpc = LTVMPC(config=MPCConfig(time_limit=5.0))
    assert mpc.stats() == {"solves": 0, "failures": 0, "inaccurate": 0, "fallbacks": 0, "guard_rejections": 0}
    state = VehicleState(0.0, 0.0, 0.0, 4.0)
    mpc.solve(state, lane_keeping_reference(state, 0.0, 4.0))
    stats = mpc.stats()
    assert set(stats) == {"solves", "failures", "inaccurate", "fallbacks", "guard_rejections"} and stats["solves"] == 1


@pytest.mark.parametrize(("field", "value", "names"), [
    ("horizon", 1, "MPCConfig.horizon"),
    ("dt", 0.0, "MPCConfig.dt/control_period"), ("control_period", -0.1, "MPCConfig.dt/control_period"),
    ("max_obstacles", -1, "MPCConfig.max_obstacles/ego_circles"),
    ("ego_circles", 0, "MPCConfig.max_obstacles/ego_circles"),
    ("time_limit", 0.0, "MPCConfig.time_limit/max_iter"), ("max_iter", 0, "MPCConfig.time_limit/max_iter"),
    ("cold_start_iterations", 0, "MPCConfig.cold_start_iterations"),
    ("road_margin", -0.1, "MPCConfig.road_margin/road_slack_*"),
    ("road_slack_weight", -1.0, "MPCConfig.road_margin/road_slack_*"),
    ("road_slack_quadratic", -1.0, "MPCConfig.road_margin/road_slack_*"),
    ("pass_speed_max", -1.0, "MPCConfig.pass_speed_max/side_match_distance/side_room_tie"),
    ("side_match_distance", -1.0, "MPCConfig.pass_speed_max/side_match_distance/side_room_tie"),
    ("side_room_tie", -1.0, "MPCConfig.pass_speed_max/side_match_distance/side_room_tie"),
    ("side_memory_solves", 0, "MPCConfig.side_memory_solves"),
    ("side_recheck_solves", 0, "MPCConfig.side_recheck_solves/side_reopen_slack/side_switch_margin"),
    ("side_reopen_slack", -1.0, "MPCConfig.side_recheck_solves/side_reopen_slack/side_switch_margin"),
    ("side_switch_margin", float("nan"), "MPCConfig.side_recheck_solves/side_reopen_slack/side_switch_margin"),
    ("side_rule", "sideways", "--mpc-side"),
])
def test_each_bad_mpc_setting_is_refused_alone_naming_it(field, value, names):
    # One field out of range at a time, every other at its default: each check must fire on its own.
    with pytest.raises(ValueError) as error:
        MPCConfig(**{field: value})
    assert str(error.value).startswith(names + ":"), str(error.value)


def test_every_mpc_setting_may_sit_at_its_documented_minimum():
    config = MPCConfig(horizon=2, max_obstacles=0, ego_circles=1, max_iter=1, cold_start_iterations=1,
                       road_margin=0.0, road_slack_weight=0.0, road_slack_quadratic=0.0, pass_speed_max=0.0,
                       side_match_distance=0.0, side_room_tie=0.0, side_memory_solves=1, side_recheck_solves=1,
                       side_reopen_slack=0.0, side_switch_margin=0.0, wait_standoff=0.0, standstill_gap=0.0)
    assert (config.horizon, config.side_recheck_solves, config.side_memory_solves) == (2, 1, 1)


# ----------------------------------------------------------------------------- horizon reference (documented rule)


@pytest.mark.parametrize("start", [0.2, 1.0])  # inside the first segment, and further on
def test_horizon_reference_advances_by_the_local_reference_speed_and_interpolates_every_column(start):
    # Along x with a speed of 2 + x/10 m/s and a (made-up) curvature column x/100: each step advances by the
    # speed where it starts, and every column is read off linearly at the reached arc length.
    x = np.arange(0.0, 30.0, 0.5)
    ref = Reference.from_columns(x, 0.0, 0.0, x / 100.0, 2.0 + x / 10.0)
    href = horizon_reference(VehicleState(start, 0.4, 0.0, 3.0), ref, horizon=5, dt=0.2)
    s = [start]
    for _ in range(5):
        s.append(s[-1] + (2.0 + s[-1] / 10.0) * 0.2)
    np.testing.assert_allclose(href[:, 0], s, atol=1e-9)
    np.testing.assert_allclose(href[:, 3], np.array(s) / 100.0, atol=1e-9)
    np.testing.assert_allclose(href[:, 4], 2.0 + np.array(s) / 10.0, atol=1e-9)


def test_horizon_reference_past_the_end_continues_along_the_last_heading():
    # A 3 m segment at 0.5 rad, 5 m/s, 0.2 s steps: 1 m per step, the last 2 points beyond its end.
    d = np.array([math.cos(0.5), math.sin(0.5)])
    pts = np.outer([0.0, 1.5, 3.0], d)
    ref = Reference.from_columns(pts[:, 0], pts[:, 1], 0.5, 0.0, 5.0)
    href = horizon_reference(VehicleState(0.0, 0.0, 0.5, 5.0), ref, horizon=5, dt=0.2)
    np.testing.assert_allclose(href[:, :2], np.outer(np.arange(6.0), d), atol=1e-9)
    np.testing.assert_allclose(href[:, 2], 0.5)


def test_horizon_reference_skips_repeated_points_and_refuses_a_single_point():
    x = np.array([0.0, 1.0, 1.0, 2.0, 3.0, 4.0])
    ref = Reference.from_columns(x, 0.0, 0.0, 0.0, 2.0)
    clean = Reference.from_columns(np.array([0.0, 1.0, 2.0, 3.0, 4.0]), 0.0, 0.0, 0.0, 2.0)
    state = VehicleState(1.0, 0.5, 0.0, 2.0)
    np.testing.assert_allclose(horizon_reference(state, ref, 4, 0.2), horizon_reference(state, clean, 4, 0.2))
    assert np.all(np.isfinite(horizon_reference(state, ref, 4, 0.2)))
    with pytest.raises(ValueError, match="two distinct points"):
        horizon_reference(state, Reference.from_columns(np.ones(4), 0.0, 0.0, 0.0, 2.0), 4, 0.2)


def test_horizon_reference_projects_onto_the_nearest_segment_of_a_bent_path():
    # An L-shaped path: (0,0) -> (10,0) -> (10,10). The ego at (9, 4) is nearest to the second leg (1 m away),
    # at arc length 10 + 4.
    ref = Reference.from_columns(np.array([0.0, 10.0, 10.0]), np.array([0.0, 0.0, 10.0]),
                                 np.array([0.0, 0.0, math.pi / 2]), 0.0, 1.0)
    href = horizon_reference(VehicleState(9.0, 4.0, math.pi / 2, 1.0), ref, 2, 1.0)
    np.testing.assert_allclose(href[:, :2], [[10.0, 4.0], [10.0, 5.0], [10.0, 6.0]], atol=1e-9)


@pytest.mark.parametrize(("cap", "step", "speed"), [(2.0, 0.4, 2.0), (-1.0, 0.0, 0.0), (9.0, 0.8, 4.0)])
def test_horizon_reference_speed_cap_bounds_the_steps_and_the_speed(cap, step, speed):
    ref = lane_keeping_reference(VehicleState(0, 0, 0, 0), 0.0, 4.0)
    href = horizon_reference(VehicleState(0.0, 0.0, 0.0, 4.0), ref, 6, 0.2, speed_cap=cap)
    np.testing.assert_allclose(np.diff(href[:, 0]), step, atol=1e-12)
    np.testing.assert_allclose(href[:, 4], speed)


def test_horizon_reference_heading_is_shifted_down_to_the_ego_too():
    ref = lane_keeping_reference(VehicleState(0, 0, 0, 0), 0.0, 4.0)
    href = horizon_reference(VehicleState(0.0, 0.0, -2 * math.pi - 0.1, 4.0), ref, 3, 0.2)
    np.testing.assert_allclose(href[:, 2], -2 * math.pi)


# ----------------------------------------------------------------------------------- fallback (documented rule)


def _project(inputs, prev, params, period, dt):
    """Clip a plan into the bounds and, step by step, the rate limits (the first against ``prev``)."""
    out, last = [], np.array([prev.accel, prev.steer])
    rate = np.array([params.jerk_max, params.steer_rate_max])
    lo, hi = np.array([params.accel_min, -params.steer_max]), np.array([params.accel_max, params.steer_max])
    for k, u in enumerate(inputs):
        step = rate * (period if k == 0 else dt)
        last = np.clip(u, np.maximum(lo, last - step), np.minimum(hi, last + step))
        out.append(last)
    return np.array(out)


def test_a_fallback_replays_the_last_plan_shifted_by_the_time_since_it_was_made():
    params, cfg = VehicleParams(), MPCConfig(time_limit=5.0)
    state = VehicleState(0.0, 0.8, 0.0, 4.0)
    path = lane_keeping_reference(state, 0.0, 6.0)
    mpc = LTVMPC(params, cfg)
    plan = mpc.solve(state, path).inputs
    broken = VehicleState(float("nan"), 0.8, 0.0, 4.0)  # a non-finite state: no QP, the fallback
    prev = Control(*plan[0])
    first = mpc.solve(broken, path, previous_control=prev)  # 0.1 s on: still the plan's first step
    assert first.used_fallback and first.status == "fallback-plan" and first.reason == "non-finite state or reference"
    np.testing.assert_allclose(first.inputs, _project(plan, prev, params, cfg.control_period, cfg.dt), atol=1e-12)
    assert first.predicted.shape == (cfg.horizon + 1, 4) and np.isnan(first.predicted).all()
    second = mpc.solve(broken, path, previous_control=first.control)  # 0.2 s on: one step on, then a brake
    shifted = np.vstack([plan[1:], [[-params.comfort_decel, 0.0]]])
    np.testing.assert_allclose(second.inputs, _project(shifted, first.control, params, cfg.control_period, cfg.dt),
                               atol=1e-12)
    last = second
    for _ in range(27):  # 2.9 s on: only the plan's last step is left
        last = mpc.solve(broken, path, previous_control=last.control)
    assert last.status == "fallback-plan"
    used_up = mpc.solve(broken, path, previous_control=last.control)  # 3.0 s on: the plan is used up
    assert used_up.status == "fallback-stop"
    assert mpc.stats()["fallbacks"] == 30 and mpc.stats()["solves"] == 31


def test_the_fallback_stop_ramps_the_brake_by_the_jerk_bound_and_straightens_the_wheels():
    # From (0.5 m/s^2, 0.2 rad): 0.1 s to the first command (-0.6 and -0.08 at most), then 0.2 s per step
    # (-1.2 and -0.16 at most) down to the comfortable -3 m/s^2 and straight wheels.
    mpc = LTVMPC()
    state = VehicleState(float("nan"), 0.0, 0.0, 4.0)
    sol = mpc.solve(state, lane_keeping_reference(VehicleState(0, 0, 0, 0), 0.0, 4.0),
                    previous_control=Control(0.5, 0.2))
    assert sol.status == "fallback-stop" and sol.used_fallback
    np.testing.assert_allclose(sol.inputs[:5], [[-0.1, 0.12], [-1.3, 0.0], [-2.5, 0.0], [-3.0, 0.0], [-3.0, 0.0]],
                               atol=1e-12)


def test_the_fallback_stop_never_reverses_from_a_crawl():
    # At 0.2 m/s after full braking: the jerk bound alone would allow -2.4 m/s^2 over 0.1 s, which reverses;
    # the command brakes to a stop instead (-2 m/s^2).
    mpc = LTVMPC()
    sol = mpc.solve(VehicleState(0.0, float("inf"), 0.0, 0.2),
                    lane_keeping_reference(VehicleState(0, 0, 0, 0), 0.0, 4.0), previous_control=Control(-3.0, 0.0))
    assert sol.accel == pytest.approx(-2.0, abs=1e-12) and sol.steer == 0.0


def test_a_fallback_is_logged_with_its_kind_and_reason(caplog):
    mpc = LTVMPC()
    with caplog.at_level("INFO", logger="afsp.control.mpc"):
        mpc.solve(VehicleState(float("nan"), 0.0, 0.0, 4.0), lane_keeping_reference(VehicleState(0, 0, 0, 0), 0.0, 4.0))
    records = [r for r in caplog.records if getattr(r, "kind", None)]
    assert [(r.kind, r.reason) for r in records] == [("fallback-stop", "non-finite state or reference")]


@pytest.mark.parametrize("road", [(1.0, 1.0), (2.0, -2.0)])
def test_a_road_without_width_is_refused(road):
    # y_min < y_max strictly: edges that coincide leave no road
    with pytest.raises(ValueError, match="y_min < y_max"):
        MPCConfig(road=road)
    state = VehicleState(0.0, 0.0, 0.0, 4.0)
    with pytest.raises(ValueError, match="road"):
        LTVMPC().solve(state, lane_keeping_reference(state, 0.0, 4.0), road=road)


def test_horizon_reference_past_a_bend_at_the_end_continues_along_the_final_heading():
    # (0,0) -> (2,0) -> (2,2), the last leg heading +y: 1 m per step from x = 1; past the end (s = 4) the
    # points continue straight up, not along the first leg's heading.
    ref = Reference.from_columns(np.array([0.0, 2.0, 2.0]), np.array([0.0, 0.0, 2.0]),
                                 np.array([0.0, 0.0, math.pi / 2]), 0.0, 5.0)
    href = horizon_reference(VehicleState(1.0, 0.0, 0.0, 5.0), ref, horizon=5, dt=0.2)
    np.testing.assert_allclose(href[:, :2], [[1, 0], [2, 0], [2, 1], [2, 2], [2, 3], [2, 4]], atol=1e-9)


def _drive(mpc, state, path, obstacles, steps, road=None):
    """Closed loop at the control period; the solutions and the sides each solve kept."""
    sols, sides, prev = [], [], None
    for _ in range(steps):
        sol = mpc.solve(state, path, obstacles, prev, road=road)
        sols.append(sol)
        sides.append(mpc.last_sides.tolist())
        prev = sol.control
        state = bicycle_step(state, prev, mpc.config.control_period)
    return sols, sides


def test_a_wall_across_the_road_is_followed_by_a_solved_plan():
    # side_rule "reference": 8 m before a wall across the road neither side can be passed within the horizon,
    # so the MPC stays behind (FOLLOW) and solves once more for that: a real plan, not the fallback.
    state = VehicleState(17.0, 0.0, 0.0, 1.0)
    wall = [ObstacleCircle(25.0, y, 1.0) for y in (-3.0, -1.5, 0.0, 1.5, 3.0)]
    sols, sides = _drive(LTVMPC(config=MPCConfig(time_limit=5.0)), state, lane_keeping_reference(state, 0.0, 4.2),
                         wall, 5, road=(-3.5, 3.5))
    assert not any(s.used_fallback for s in sols), [s.reason for s in sols if s.used_fallback]
    assert all(row[1:4] == [FOLLOW] * 3 for row in sides)  # the three discs in the ego's corridor


@pytest.mark.parametrize("passes", [1, 2])
def test_a_decided_side_is_compared_again_and_kept_without_falling_back(passes):
    # side_rule "reference": a stopped obstacle 14 m ahead, 0.4 m right of the reference; the side decided
    # first (left, the clearly cheaper one: test_mpc_qp.py) is compared with the other every
    # side_recheck_solves solves and kept.
    state = VehicleState(0.0, 0.0, 0.0, 4.0)
    obstacle = [ObstacleCircle(14.0, -0.4, 1.0)]
    sols, sides = _drive(LTVMPC(config=MPCConfig(time_limit=5.0, cold_start_iterations=passes)), state,
                         lane_keeping_reference(state, 0.0, 4.0), obstacle, 30)
    assert not any(s.used_fallback for s in sols), [s.reason for s in sols if s.used_fallback]
    decided = [row[0] for row in sides if row and row[0] in (1, -1)]
    assert len(decided) >= 2 * MPCConfig().side_recheck_solves and set(decided) == {1}


def test_a_reference_side_that_needs_slack_is_given_up_without_falling_back():
    # side_rule "reference": the reference (y = 3) runs left of a stopped obstacle near the left road edge,
    # through a gap narrower than the car; the plan on that side needs slack, so the reference's side is
    # refused and decided by cost instead (a refusal happens in this scene) — by solved plans throughout.
    state = VehicleState(0.0, 1.5, 0.0, 4.0)
    obstacle = [ObstacleCircle(10.0, 1.0, 1.2, obstacle_id=0)]
    sols, _ = _drive(LTVMPC(config=MPCConfig(time_limit=5.0)), state, lane_keeping_reference(state, 3.0, 4.0),
                     obstacle, 20, road=(-3.5, 3.5))
    assert not any(s.used_fallback for s in sols), [s.reason for s in sols if s.used_fallback]


def test_before_the_first_solve_nothing_is_constrained():
    mpc = LTVMPC()
    assert mpc.last_sides.shape == (0,) and mpc.last_obstacles.shape == (0, 5)
    assert mpc.last_speed_cap == math.inf


def test_an_inflated_box_gets_discs_for_its_inflated_size():
    # 4 x 2 inflated by 1.5: 6 x 3, so 2 discs of radius hypot(1.5, 1.5), centred 1.5 m either side
    discs = circles_for_box(0.0, 0.0, 0.0, 4.0, 2.0, inflate=1.5)
    assert [d.x for d in discs] == pytest.approx([-1.5, 1.5])
    assert discs[0].radius == pytest.approx(math.hypot(1.5, 1.5))


def test_a_solver_failure_falls_back_naming_the_solver_status():
    # One OSQP iteration cannot converge: the step falls back (no plan yet: the stop) and says why.
    mpc = LTVMPC(config=MPCConfig(max_iter=1, time_limit=5.0))
    state = VehicleState(0.0, 0.5, 0.0, 4.0)
    sol = mpc.solve(state, lane_keeping_reference(state, 0.0, 4.0))
    assert sol.used_fallback and sol.reason == "osqp status: maximum iterations reached"
    assert sol.status == "fallback-stop (maximum iterations reached)"
    assert isinstance(sol.solve_ms, float) and 0.0 < sol.solve_ms <= sol.total_ms
    assert mpc.stats()["failures"] == 1 and mpc.stats()["fallbacks"] == 1


def test_a_solved_step_reports_its_solve_and_total_time():
    mpc = LTVMPC(config=MPCConfig(time_limit=5.0))
    state = VehicleState(0.0, 0.5, 0.0, 4.0)
    sol = mpc.solve(state, lane_keeping_reference(state, 0.0, 4.0))
    assert not sol.used_fallback and 0.0 < sol.solve_ms <= sol.total_ms
