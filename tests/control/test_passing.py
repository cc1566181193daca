"""Passing side selection and road edges: the pure-MPC baseline swerves around stopped cars on its lane.

Closed loop at 10 Hz against the bicycle integrated at 20 Hz on a 3-lane road (lanes 3 m wide at y = 0, 3, 6;
edges at y = -1.5 and 7.5); the lane-keeping reference stays in lane 1 at 4.2 m/s, so every swerve comes from
the obstacle constraints alone.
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
    lane_keeping_reference,
)
from afsp.control.mpc import FOLLOW
from afsp.scenario.state import Control, VehicleState

SPEED = 4.2
PARAMS = VehicleParams()
ROAD = (-1.5, 7.5)
LANE_Y = 3.0
RULE = "commit"
"""These tests pin down the look-ahead rule (``--mpc-side commit``); the default rule has its own below."""


def stopped_car(x: float, y: float, obstacle_id: int | None = None) -> list[ObstacleCircle]:
    return circles_for_box(x, y, 0.0, 4.5, 1.8, inflate=1.1, obstacle_id=obstacle_id)


def drive(obstacles, steps=200, road=ROAD, lane_y=LANE_Y, y0=LANE_Y, config=None):
    """Closed loop; returns the (steps, 4) states [x, y, psi, v] and the committed side of every obstacle."""
    # No real-time limit: these tests check what the controller does, which a loaded machine must not change.
    mpc = LTVMPC(PARAMS, config or MPCConfig(time_limit=5.0, side_rule=RULE))
    state, prev = VehicleState(0.0, y0, 0.0, SPEED), None
    states, sides = [], []
    for _ in range(steps):
        ref = lane_keeping_reference(state, lane_y, SPEED, length=60.0)
        sol = mpc.solve(state, ref, obstacles, prev, road=road)
        states.append((state.x, state.y, state.psi, state.v))
        sides.append(mpc.last_sides.copy())
        prev = sol.control
        for _sub in range(2):
            state = bicycle_step(state, prev, 0.05, PARAMS)
    return np.array(states), sides, mpc


def min_disc_clearance(states, obstacles):
    """Smallest gap [m] between the ego's footprint discs and the obstacle discs (negative = overlap)."""
    offsets, radius = PARAMS.footprint_circles(3)
    x, y, psi = states[:, 0:1], states[:, 1:2], states[:, 2:3]
    dx, dy = x + offsets * np.cos(psi), y + offsets * np.sin(psi)
    return min(float(np.min(np.hypot(dx - o.x, dy - o.y))) - o.radius - radius for o in obstacles)


def body_lateral_extent(states):
    """Lowest and highest y [m] any corner of the ego's 5 x 2 m body reaches."""
    half_l, half_w = PARAMS.length / 2, PARAMS.width / 2
    reach = half_w * np.abs(np.cos(states[:, 2])) + half_l * np.abs(np.sin(states[:, 2]))
    return float(np.min(states[:, 1] - reach)), float(np.max(states[:, 1] + reach))


def time_to(states, x):
    hit = np.flatnonzero(states[:, 0] >= x)
    return 0.1 * hit[0] if hit.size else math.inf


def committed_sides(sides, count):
    """The non-zero passing sides the MPC kept for the first ``count`` obstacles over the run."""
    return {int(s) for row in sides for s in row[:count] if s in (-1, 1)}


@pytest.mark.parametrize(("offset", "expected_side"), [(0.0, None), (0.4, -1), (-0.4, 1)])
def test_passes_a_stopped_car_in_its_lane_and_returns(offset, expected_side):
    car = stopped_car(20.0, LANE_Y + offset)
    states, sides, mpc = drive(car)
    assert min_disc_clearance(states, car) > 0.0  # the discs never overlap
    y_lo, y_hi = body_lateral_extent(states)
    assert ROAD[0] <= y_lo and y_hi <= ROAD[1]  # the body never leaves the road
    assert time_to(states, 60.0) <= 20.0
    beside = np.argmin(np.abs(states[:, 0] - 20.0))
    side_taken = int(np.sign(states[beside, 1] - (LANE_Y + offset)))
    assert abs(states[beside, 1] - LANE_Y) > 2.5  # it really swerved around it, by about a lane
    if expected_side is not None:  # a car offset to one side is passed on the other
        assert side_taken == expected_side
    # one committed side for the whole manoeuvre, and the one it drove on
    assert committed_sides(sides, len(car)) == {side_taken}
    after = states[:, 0] > 45.0
    assert after.any() and np.abs(states[after, 1] - LANE_Y).max() < 0.3  # back in its lane
    assert mpc.fallbacks <= 2


def test_passes_two_cars_side_by_side_through_the_free_lane():
    cars = stopped_car(20.0, 3.0) + stopped_car(20.0, 6.0)
    states, sides, _ = drive(cars)
    assert min_disc_clearance(states, cars) > 0.0
    y_lo, y_hi = body_lateral_extent(states)
    assert ROAD[0] <= y_lo and y_hi <= ROAD[1]
    assert time_to(states, 60.0) <= 20.0
    beside = np.argmin(np.abs(states[:, 0] - 20.0))
    assert states[beside, 1] < 0.5  # in lane 0
    assert states[:, 1].max() < 3.5  # never tried the blocked left side
    assert committed_sides(sides, len(cars)) == {-1}
    assert abs(states[-1, 1] - LANE_Y) < 0.3


def test_stops_without_collision_when_all_lanes_are_blocked():
    cars = stopped_car(20.0, 0.0) + stopped_car(20.0, 3.0) + stopped_car(20.0, 6.0)
    states, sides, _ = drive(cars, steps=150)
    assert min_disc_clearance(states, cars) > 0.0
    assert abs(states[-1, 3]) < 0.05  # stopped
    assert states[:, 3].min() > -0.05  # without reversing
    assert states[:, 0].max() + PARAMS.length / 2 < 20.0 - 2.25  # behind the cars' rear bumpers
    assert committed_sides(sides, len(cars)) == set()  # no side to pass on


def test_road_edges_bound_the_body_even_against_the_reference():
    # the reference lies beyond the left edge: the body stops at the edge (minus the margin)
    states, _, _ = drive([], steps=80, lane_y=9.0)
    cfg = MPCConfig(side_rule=RULE)
    y_max = ROAD[1] - PARAMS.width / 2 - cfg.road_margin
    assert states[:, 1].max() <= y_max + 0.05
    assert abs(states[-1, 1] - y_max) < 0.05
    free, _, _ = drive([], steps=80, lane_y=9.0, road=None)  # without a road it goes there
    assert abs(free[-1, 1] - 9.0) < 0.1


def test_road_given_in_the_config_is_the_default():
    mpc = LTVMPC(PARAMS, MPCConfig(road=ROAD, side_rule=RULE))
    state = VehicleState(0.0, 6.0, 0.0, SPEED)
    ref = lane_keeping_reference(state, 9.0, SPEED)
    sol = mpc.solve(state, ref, [], None)
    assert sol.predicted[:, 1].max() <= ROAD[1] - PARAMS.width / 2 - mpc.config.road_margin + 0.05


@pytest.mark.parametrize("road", [(3.0, 1.0), (0.0, float("nan")), (1.0,), "edge"])
def test_malformed_road_is_rejected_with_the_field_name(road):
    mpc = LTVMPC(PARAMS, MPCConfig(side_rule=RULE))
    state = VehicleState(0.0, 0.0, 0.0, SPEED)
    with pytest.raises(ValueError, match="road"):
        mpc.solve(state, lane_keeping_reference(state, 0.0, SPEED), [], None, road=road)
    with pytest.raises(ValueError, match="MPCConfig.road"):
        MPCConfig(road=road)


def _side_after(mpc, ego_y, car):
    state = VehicleState(5.0, ego_y, 0.0, SPEED)
    mpc.solve(state, lane_keeping_reference(state, LANE_Y, SPEED), car, Control(0.0, 0.0), road=ROAD)
    return set(mpc.last_sides[: len(car)].tolist())


def test_side_is_chosen_by_room_and_kept_by_memory():
    centred = stopped_car(20.0, LANE_Y)
    # equal room on both sides: the ego's own side decides
    assert _side_after(LTVMPC(PARAMS, MPCConfig(side_rule=RULE)), LANE_Y - 0.3, centred) == {-1}
    assert _side_after(LTVMPC(PARAMS, MPCConfig(side_rule=RULE)), LANE_Y + 0.3, centred) == {1}
    # once committed to the left, a small drift to the right does not flip it
    mpc = LTVMPC(PARAMS, MPCConfig(side_rule=RULE))
    assert _side_after(mpc, LANE_Y + 0.3, centred) == {1}
    assert _side_after(mpc, LANE_Y - 0.3, centred) == {1}
    # perception noise moves the car's discs a little: they are matched by position
    jittered = [ObstacleCircle(o.x + 0.3, o.y - 0.2, o.radius) for o in centred]
    assert _side_after(mpc, LANE_Y - 0.3, jittered) == {1}
    # unless the remembered side gets blocked: a car appears in lane 2 beside it
    assert _side_after(mpc, LANE_Y - 0.3, jittered + stopped_car(20.0, 6.0)) == {-1}
    # with ids the memory follows the id, even across a jump larger than the matching distance
    mpc = LTVMPC(PARAMS, MPCConfig(side_rule=RULE))
    assert _side_after(mpc, LANE_Y + 0.3, stopped_car(20.0, LANE_Y, obstacle_id=7)) == {1}
    assert _side_after(mpc, LANE_Y - 0.3, stopped_car(22.0, LANE_Y, obstacle_id=7)) == {1}
    # reset forgets
    mpc.reset()
    assert _side_after(mpc, LANE_Y - 0.3, stopped_car(22.0, LANE_Y, obstacle_id=7)) == {-1}


def test_obstacles_off_the_path_or_moving_keep_the_ordinary_normal():
    mpc = LTVMPC(PARAMS, MPCConfig(side_rule=RULE))
    # a stopped car in the lane beyond the next, well clear of the ego's corridor (a stopped car in the very next
    # lane is 3 m away, less than r_o + r_e + d0 = 3.09 m, so it does count: the ego keeps its distance from it)
    side_lane = stopped_car(20.0, LANE_Y - 4.0)
    assert _side_after(mpc, LANE_Y, side_lane) == {0}
    behind = stopped_car(-10.0, LANE_Y)  # already passed
    assert _side_after(LTVMPC(PARAMS, MPCConfig(side_rule=RULE)), LANE_Y, behind) == {0}
    moving = circles_for_box(20.0, LANE_Y, 0.0, 4.5, 1.8, inflate=1.1, speed=2.0)
    assert _side_after(LTVMPC(PARAMS, MPCConfig(side_rule=RULE)), LANE_Y, moving) == {FOLLOW}


@pytest.mark.parametrize("rule", ["commit", "reference"])
def test_a_moving_car_is_followed_only_when_it_is_on_a_collision_course(rule):
    # r_o + r_e = 2.59 m here: a car in the next lane 3 m away (2.8 m with the ego 0.2 m off its lane centre
    # towards it) passes beside the ego and keeps its ordinary constraint row; within 2.59 m it is followed.
    beside = circles_for_box(20.0, LANE_Y - 3.0, 0.0, 4.5, 1.8, inflate=1.1, speed=2.0)
    assert _side_after(LTVMPC(PARAMS, MPCConfig(side_rule=rule)), LANE_Y - 0.2, beside) == {0}
    close = circles_for_box(20.0, LANE_Y - 2.3, 0.0, 4.5, 1.8, inflate=1.1, speed=2.0)
    assert _side_after(LTVMPC(PARAMS, MPCConfig(side_rule=rule)), LANE_Y, close) == {FOLLOW}


# ---- the default rule (reference) --------------------------------------------------------------------------------

def body_gap(state_row, car_x: float, car_y: float, length: float = 4.5, width: float = 1.8) -> float:
    """Separating-axis gap [m] between the ego's body (a rotated box) and an axis-aligned car (< 0: overlap)."""
    x, y, psi = state_row[:3]
    c, s = math.cos(psi), math.sin(psi)
    corners = [(f, side) for f in (-1, 1) for side in (-1, 1)]
    ego = np.array([[x + f * 0.5 * PARAMS.length * c - side * 0.5 * PARAMS.width * s,
                     y + f * 0.5 * PARAMS.length * s + side * 0.5 * PARAMS.width * c] for f, side in corners])
    car = np.array([[car_x + f * 0.5 * length, car_y + side * 0.5 * width] for f, side in corners])
    gap = -math.inf
    for axis in (np.array([1.0, 0.0]), np.array([0.0, 1.0]), np.array([c, s]), np.array([-s, c])):
        a, b = ego @ axis, car @ axis
        gap = max(gap, b.min() - a.max(), a.min() - b.max())
    return gap


@pytest.mark.parametrize("rule", ["reference", "commit"])
def test_a_car_each_side_seen_too_close_to_pass_between_is_waited_behind(rule):
    """Parked cars in both neighbouring lanes, 4 m apart, each perceived 0.3 m towards the ego's free lane: the
    discs leave no room to pass between (both sides of the pair are off the road), so the MPC stays behind them.
    Under the reference rule it used to solve for each side of the pair and drive into the gap within its
    horizon, weaving and stopping beside the first car (and, in a generated scene, hitting it)."""
    true_cars = [(30.0, 0.0), (34.0, 6.0)]
    seen = stopped_car(30.0, 0.3, obstacle_id=1) + stopped_car(34.0, 5.7, obstacle_id=2)
    states, sides, _ = drive(seen, steps=300, config=MPCConfig(time_limit=5.0, side_rule=rule))
    gaps = [body_gap(row, cx, cy) for row in states for cx, cy in true_cars]
    assert min(gaps) > 0.5
    assert states[:, 0].max() + 0.5 * PARAMS.length < 30.0 - 2.25 - 1.0  # stopped a metre or more behind the car
    assert np.abs(states[:, 1] - LANE_Y).max() < 0.1  # no swerve towards a gap that is not there
    assert any((s == FOLLOW).any() for s in sides)


def test_the_reference_rule_passes_between_cars_that_leave_room():
    """The same pair seen where it is: the lane between them is open and the ego drives through without a swerve."""
    true_cars = [(30.0, 0.0), (34.0, 6.0)]
    seen = stopped_car(30.0, 0.0, obstacle_id=1) + stopped_car(34.0, 6.0, obstacle_id=2)
    states, _, _ = drive(seen, steps=160, config=MPCConfig(time_limit=5.0, side_rule="reference"))
    assert states[-1, 0] > 60.0
    assert min(body_gap(row, cx, cy) for row in states for cx, cy in true_cars) > 0.5
    assert np.abs(states[:, 1] - LANE_Y).max() < 0.1


def _trial_sides(mpc, obstacles):
    """The sides the reference rule solved the QP for on one step (one solve: the side was not undecided)."""
    tried = []
    original = mpc._passes

    def passes(state, st, href, obs, sides, *rest, **kw):
        tried.append(tuple(int(s) for s in sides[: len(obstacles)]))
        return original(state, st, href, obs, sides, *rest, **kw)

    mpc._passes = passes
    state = VehicleState(5.0, LANE_Y, 0.0, SPEED)
    mpc.solve(state, lane_keeping_reference(state, LANE_Y, SPEED), obstacles, Control(0.0, 0.0), road=ROAD)
    return tried


def test_a_parked_car_beside_closes_that_side_but_a_passing_one_does_not():
    """Reference rule: a stopped car in the ego's lane with a parked car beside it in lane 2 has one open side
    (right), taken without trying the other; with the car beside it *driving* (6 m/s, gone in a second) both
    sides stay open and are decided by the two solves, whose horizon predicts where that car goes."""
    stopped = stopped_car(20.0, LANE_Y, obstacle_id=1)
    parked = stopped_car(20.0, 6.0, obstacle_id=2)
    moving = circles_for_box(20.0, 6.0, 0.0, 4.5, 1.8, inflate=1.1, speed=6.0, obstacle_id=2)
    config = MPCConfig(time_limit=5.0, side_rule="reference")
    one = _trial_sides(LTVMPC(PARAMS, config), stopped + parked)
    assert len(one) == 1 and set(one[0][:3]) == {-1}
    both = _trial_sides(LTVMPC(PARAMS, config), stopped + moving)
    assert {trial[0] for trial in both} >= {1, -1}
