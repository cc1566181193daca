"""The lane-following prediction (``grid.prediction: lane-following``): a vehicle changing lanes ends at the
centre of the lane it enters and drives along it from there, instead of crossing the road at constant velocity."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import ValidationError
from test_space_time import _inside

from afsp.planning import build_grid, plan_scenario
from afsp.planning.grid import DEFAULT_PREDICTION, LaneCentres, Prediction, predicted_pose
from afsp.planning.reference import Lead
from afsp.planning.scenario_plan import lead_of, lead_vehicle
from afsp.scenario import Scenario

LANES = LaneCentres(0.0, 4.0, 3)  # centres at 0, 4 and 8 m
EXACT = Prediction(0.0, 0.0, 0.0, 0.0, horizon=math.inf)


@pytest.mark.parametrize(("y", "vy", "expected"), [
    (4.8, 1.0, 8.0),    # moving away from lane 1's centre: a change to lane 2 has begun
    (5.2, -1.0, 4.0),   # moving towards lane 1's centre: a change into lane 1 is ending
    (6.5, 1.0, 8.0),    # past half-way to lane 2, towards its centre
    (4.0, -1.0, 0.0),   # on a centre, moving: the next lane in its direction
    (8.5, 1.0, None),   # beyond the outer centre, heading off the road: no centre left
    (0.0, -1.0, None),  # on the outer centre, heading off the road
    (4.8, 0.2, None),   # sideways slower than min_lateral_speed (0.3 m/s): no lane change
])
def test_the_lane_a_vehicle_heads_for(y, vy, expected):
    assert LANES.target(y, vy, DEFAULT_PREDICTION.min_lateral_speed) == expected


def test_a_lane_change_ends_at_the_centre_and_goes_on_along_the_lane():
    speed, heading = 20.0, math.asin(1.0 / 20.0)  # 1 m/s sideways, towards lane 2 (8 m): 3.2 s to go
    vx = speed * math.cos(heading)
    x, y, h = predicted_pose(10.0, 4.8, heading, speed, 1.0, DEFAULT_PREDICTION, LANES)
    assert (x, y, h) == pytest.approx((10.0 + vx, 5.8, heading))
    x, y, h = predicted_pose(10.0, 4.8, heading, speed, 5.0, DEFAULT_PREDICTION, LANES)
    assert (x, y, h) == pytest.approx((10.0 + 5 * vx, 8.0, 0.0))
    # Constant velocity (no lanes) crosses on: 4.8 + 5 * 1 = 9.8 m, beyond the road's last centre.
    assert predicted_pose(10.0, 4.8, heading, speed, 5.0, DEFAULT_PREDICTION)[1] == pytest.approx(9.8)
    # A vehicle not moving sideways keeps its lateral position, a slight heading or not.
    assert predicted_pose(0.0, 4.1, 0.01, 25.0, 8.0, DEFAULT_PREDICTION, LANES)[1] == 4.1
    assert predicted_pose(0.0, 4.1, 0.01, 25.0, 8.0, DEFAULT_PREDICTION)[1] == pytest.approx(4.1 + 2.0, abs=0.01)


@settings(max_examples=200, deadline=None)
@given(st.floats(-1.0, 9.0), st.floats(-0.4, 0.4), st.floats(0.0, 35.0), st.floats(0.0, 12.0))
def test_lane_following_moves_as_far_along_and_never_further_across(y, heading, speed, t):
    cv = predicted_pose(5.0, y, heading, speed, t, DEFAULT_PREDICTION)
    lf = predicted_pose(5.0, y, heading, speed, t, DEFAULT_PREDICTION, LANES)
    assert lf[0] == cv[0]
    assert abs(lf[1] - y) <= abs(cv[1] - y) + 1e-12
    assert (lf[1] - y) * (cv[1] - y) >= 0.0  # the same way sideways, if at all
    if lf[2] == 0.0 and heading != 0.0:  # it has ended a lane change: it is on a centre
        assert lf[1] in (0.0, 4.0, 8.0)


def scene(*obstacles: dict, prediction: str, lanes: int = 3, speed: float = 6.0) -> Scenario:
    return Scenario.model_validate({
        "name": "cut-in", "road": {"length": 120.0, "lanes": lanes, "lane_width": 3.0},
        "ego": {"lane": 0, "x": 0.0, "speed": speed}, "goal": {"lane": 0, "x": 90.0}, "target_speed": speed,
        "grid": {"prediction": prediction}, "obstacles": list(obstacles)})


# A 3 m/s car in lane 1 (y = 3 m), 30 m ahead, turning into the ego's lane 0: heading -0.3 rad, so 0.887 m/s
# sideways (there in 3.38 s) and 2.866 m/s along the road.
CUT_IN = {"category": "vehicle", "x": 30.0, "lane": 1, "length": 4.5, "width": 1.8, "speed": 3.0, "heading": -0.3}


def test_a_car_cutting_in_blocks_the_ego_lane_where_the_ego_catches_up_with_it():
    # The ego (6 m/s, rows 3 m) reaches row i at t = 0.5 i; the car is then in lane 0 at x = 30 + 1.433 i (from
    # t = 3.38 s, row 7 on). Row i's drivable line [3i - 1.5, 3i + 1.5] overlaps its box (half length 2.475 m
    # inflated, + 1.0 m ego half width + 0.75 m it covers in half a row): |1.567 i - 30| < 5.725 -> rows 16..22.
    lf = build_grid(scene(CUT_IN, prediction="lane-following"), prediction=EXACT)
    assert [i for i in range(lf.rows) if lf.blocked[i, 0]] == list(range(16, 23))
    # At constant velocity it is predicted to cross lane 0 long before the ego gets there (t = 3.4 s at x = 40 m,
    # the ego at 20 m) and to leave the road: lane 0 stays free.
    cv = build_grid(scene(CUT_IN, prediction="constant-velocity"), prediction=EXACT)
    assert not cv.blocked[:, 0].any()


def test_a_map_shift_moves_the_cells_not_the_lanes_the_car_settles_in():
    # The planner's map 1 m to the left: the car cutting in still ends at the world's lane 0 centre (y = 0) and is
    # still the lead; the cells it blocks move with the map.
    shifted = scene(CUT_IN, prediction="lane-following").with_changes(perturbation={"map_shift": [0.0, 1.0]})
    assert lead_of(shifted, 0).target_y == 0.0 and lead_vehicle(shifted, 6.0) == (0, 3.0)


def test_the_car_cutting_in_is_the_lead_only_under_lane_following():
    lf, cv = scene(CUT_IN, prediction="lane-following"), scene(CUT_IN, prediction="constant-velocity")
    assert lead_vehicle(lf, 6.0) == (0, 3.0)
    assert lead_vehicle(cv, 6.0) is None  # its centre is in lane 1 now
    lead = lead_of(lf, 0)
    assert lead.target_y == 0.0 and lead_of(cv, 0).target_y is None
    assert lead.center_y(1.0) == pytest.approx(3.0 - 3.0 * math.sin(0.3))
    assert lead.center_y(10.0) == 0.0  # it stays in lane 0
    leaving = Lead(10.0, 0.0, 3.0, 0.3, target_y=3.0)
    assert leaving.center_y(100.0) == 3.0


def test_following_the_car_cutting_in():
    # A second 3 m/s car in lane 1, 6 m behind the one cutting in, blocks lane 1 over rows 13..19 (as above:
    # |1.5 i - 24| < 5.725) while the car cutting in blocks lane 0 over rows 16..22: no way past, so the plan
    # follows the car cutting in at its speed. At constant velocity that car is no lead (it crosses lane 0 and
    # leaves the road), yet its grown box, tilted across lane 0, still cuts row 15 there: no plan at all.
    beside = {"category": "vehicle", "x": 24.0, "lane": 1, "length": 4.5, "width": 1.8, "speed": 3.0}
    lf = plan_scenario(scene(CUT_IN, beside, prediction="lane-following", lanes=2), vanilla=True)
    assert lf.result.complete and "following vehicle 0" in lf.result.reason
    assert lf.grid.planned_speed == pytest.approx(3.0)
    cv = plan_scenario(scene(CUT_IN, beside, prediction="constant-velocity", lanes=2), vanilla=True)
    assert not cv.result.found and cv.reference is None


def test_the_scenario_key_is_checked():
    with pytest.raises(ValidationError, match="prediction"):
        scene(prediction="kalman")
    assert Scenario.model_validate({"name": "x", "road": {"length": 50.0, "lanes": 2}, "ego": {"lane": 0},
                                    "goal": {"lane": 0, "x": 40.0},
                                    "target_speed": 4.0}).grid.prediction == "constant-velocity"


def _settled(y: float, vy: float, t: float, centres: list[float]) -> tuple[float, bool]:
    """The spec, written out independently: sideways at vy until the first centre strictly ahead in the
    direction of motion (none: no sideways motion at all); (y at t, whether it has arrived)."""
    if abs(vy) < 0.3:
        return y, False
    ahead = [c for c in centres if (c - y) * vy > 0]
    if not ahead:
        return y, False
    target = min(ahead, key=lambda c: abs(c - y))
    if abs(vy) * t >= abs(target - y):
        return target, True
    return y + vy * t, False


@st.composite
def cut_in_scenes(draw):
    lanes = draw(st.integers(2, 3))
    cars = []
    for _ in range(draw(st.integers(1, 3))):
        cars.append({"category": "vehicle", "x": draw(st.floats(8.0, 60.0)), "lane": draw(st.integers(0, lanes - 1)),
                     "length": 4.5, "width": 1.8, "speed": draw(st.sampled_from([1.0, 2.0, 3.0, 5.0])),
                     "heading": draw(st.sampled_from([-0.3, -0.15, 0.0, 0.15, 0.3]))})
    world = scene(*cars, prediction="lane-following", lanes=lanes, speed=draw(st.sampled_from([3.0, 4.2, 6.0])))
    return world.with_changes(ego=world.ego.model_copy(update={"lane": draw(st.integers(0, lanes - 1))}),
                              goal=world.goal.model_copy(update={"x": 60.0}))


@settings(max_examples=40, deadline=None)
@given(cut_in_scenes())
def test_no_cell_of_a_returned_path_is_occupied_at_its_arrival_time_under_lane_following(world):
    plan = plan_scenario(world, vanilla=True, prediction=EXACT)
    if not plan.result.found:
        return
    grid = plan.grid
    dt = grid.cell_length / grid.planned_speed
    centres = [j * 3.0 for j in range(world.road.lanes)]
    for i, j in plan.result.cells[1:]:
        cx, cy = grid.cell_center(i, j)
        t = i * dt
        for o in world.obstacles:
            y, arrived = _settled(o.y_world(3.0), o.speed * math.sin(o.heading), t, centres)
            heading = 0.0 if arrived else o.heading
            half_length, half_width = o.length * 0.55 + 1.0, o.width * 0.55 + 1.0
            ox = o.x + o.speed * math.cos(o.heading) * t
            for px in np.linspace(cx - 1.5, cx + 1.5, 13):
                assert not _inside(ox, y, heading, half_length, half_width, px, cy), (i, j, o)
