"""The plan guard (``MPCConfig.plan_slack_limit``): an accepted plan that eats more than the safety distance of an
obstacle's clearance within its first second is a fault, refused and counted, and the fallback is used.

The scene: a wall of stopped discs across a 7 m road, the ego at 10 m/s. From 8 m the car cannot stop in front of
it (10 m/s needs 8.3 m at full braking, and the clearance asks for 2.6 m from each disc centre), so every plan
needs metres of slack within its first second; from 16 m it can start braking, and only later steps of the plan
need slack. No real-time limit, so no outcome depends on the machine's load.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from afsp.control import LTVMPC, MPCConfig, ObstacleCircle, VehicleParams, lane_keeping_reference
from afsp.scenario.state import VehicleState

SPEED = 10.0
ROAD = (-3.5, 3.5)
START = VehicleState(0.0, 0.0, 0.0, SPEED)
REF = lane_keeping_reference(START, 0.0, SPEED, length=300.0)


def wall(x: float) -> list[ObstacleCircle]:
    return [ObstacleCircle(x, y, 1.0) for y in (-3.0, -1.5, 0.0, 1.5, 3.0)]


def controller(**overrides) -> LTVMPC:
    return LTVMPC(VehicleParams(), MPCConfig(time_limit=5.0, **overrides))


def test_the_guard_is_on_by_default_at_the_safety_distance():
    cfg = MPCConfig()
    assert math.isfinite(cfg.plan_slack_limit) and cfg.plan_slack_limit == cfg.safety_distance
    assert cfg.plan_slack_time == pytest.approx(1.0)


def test_a_plan_into_the_wall_is_refused_counted_and_replaced_by_braking():
    unguarded = controller(plan_slack_limit=math.inf)
    sol = unguarded.solve(START, REF, wall(8.0), None, road=ROAD)
    # the scene really makes the optimum drive into the wall: without the guard that plan is the command
    assert not sol.used_fallback and unguarded.last_slack > 1.0

    mpc = controller()
    sol = mpc.solve(START, REF, wall(8.0), None, road=ROAD)
    assert sol.used_fallback and sol.status.startswith("fallback-stop")
    assert "plan slack" in sol.reason and "limit 0.5 m" in sol.reason
    assert mpc.guard_rejections == 1 and mpc.fallbacks == 1
    assert mpc.failures == 0  # the solver did not fail; the plan did
    assert mpc.stats()["guard_rejections"] == 1
    assert math.isnan(mpc.last_slack)
    assert sol.accel < 0.0 and np.all(sol.inputs[1:, 0] < 0.0)  # it brakes


def test_a_plan_that_keeps_the_bound_in_its_first_second_is_accepted():
    mpc = controller()
    sol = mpc.solve(START, REF, wall(16.0), None, road=ROAD)
    # slack only in the plan's later steps (it is replanned before it gets there)
    assert not sol.used_fallback and mpc.guard_rejections == 0
    assert mpc.last_slack > mpc.config.plan_slack_limit


def test_a_looser_limit_accepts_the_same_plan():
    sol = controller(plan_slack_limit=100.0).solve(START, REF, wall(8.0), None, road=ROAD)
    assert not sol.used_fallback


def test_the_fallback_replays_the_last_plan_only_while_its_next_second_keeps_the_bound():
    mpc = controller()
    good = mpc.solve(START, REF, wall(16.0), None, road=ROAD)
    assert not good.used_fallback and mpc.last_slack > mpc.config.plan_slack_limit
    kinds = []
    for _ in range(12):  # the wall jumps to 8 m: every plan is refused, the shifted plan ages 0.1 s a solve
        sol = mpc.solve(START, REF, wall(8.0), good.control, road=ROAD)
        assert sol.used_fallback and "plan slack" in sol.reason and math.isfinite(sol.accel)
        kinds.append(sol.status.split(" ")[0])
    assert kinds[0] == "fallback-plan"
    # the last plan needed slack from its 7th step (1.2 s): once its next second reaches that step it is no safe
    # reference any more, long before it runs out (3 s, 30 solves), and the fallback brakes
    assert "fallback-stop" in kinds, kinds
    first_stop = kinds.index("fallback-stop")
    assert 1 <= first_stop <= 6
    assert all(k == "fallback-stop" for k in kinds[first_stop:])
    assert mpc.guard_rejections == 12 and mpc.failures == 0


@pytest.mark.parametrize("field, value", [("plan_slack_limit", -0.1), ("plan_slack_limit", math.nan),
                                          ("plan_slack_time", 0.0)])
def test_bad_guard_settings_are_refused_naming_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        MPCConfig(**{field: value})


def moving_wall(x: float, vx: float) -> list[ObstacleCircle]:
    return [ObstacleCircle(x, y, 1.0, vx, 0.0) for y in (-3.0, -1.5, 0.0, 1.5, 3.0)]


def test_only_obstacles_at_rest_count_for_the_guard():
    # The same wall moving at 2 m/s: the plan still needs metres of slack in its first second, but braking is no
    # safer from a moving car than the QP's least-slack plan, so it is the command (refusing it drove AFSP into a
    # car on highway-v0).
    mpc = controller()
    sol = mpc.solve(START, REF, moving_wall(8.0, 2.0), None, road=ROAD)
    assert not sol.used_fallback and mpc.guard_rejections == 0
    assert mpc.last_slack > mpc.config.plan_slack_limit
    # Creeping slower than 0.1 m/s is at rest: refused as the parked wall is.
    creeping = controller()
    assert creeping.solve(START, REF, moving_wall(8.0, 0.05), None, road=ROAD).used_fallback
    assert creeping.guard_rejections == 1
