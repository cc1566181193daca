"""MPC pieces the sampled mutation run of issue #19 found unchecked (``MUTATION_SAMPLE=20 scripts/mutation.sh mpc``).

Expected values from the documented rules: a horizon of at least 2 steps; a box covered by ceil(long / short)
discs, at most 3, on its long axis, each carrying the box's id; the counters ``stats`` reports.
"""

from __future__ import annotations

import math

import pytest

from afsp.control import LTVMPC, MPCConfig, circles_for_box, lane_keeping_reference
from afsp.scenario.state import VehicleState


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
    assert mpc.stats() == {"solves": 0, "failures": 0, "inaccurate": 0, "fallbacks": 0}
    state = VehicleState(0.0, 0.0, 0.0, 4.0)
    mpc.solve(state, lane_keeping_reference(state, 0.0, 4.0))
    stats = mpc.stats()
    assert set(stats) == {"solves", "failures", "inaccurate", "fallbacks"} and stats["solves"] == 1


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
                       side_reopen_slack=0.0, side_switch_margin=0.0)
    assert (config.horizon, config.side_recheck_solves, config.side_memory_solves) == (2, 1, 1)
