"""Objects behind the start, past the road end or beside the road are observed, never an error (issue 15):
``planner_view`` keeps those whose footprint reaches the road (centre clamped onto it) and drops the rest."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from afsp.scenario import ObjectState, Scenario, VehicleState
from afsp.stacks.observation import Observation, on_road, planner_view

WORLD = Scenario.model_validate({
    "name": "offroad", "road": {"length": 100.0, "lanes": 3, "lane_width": 3.0},
    "ego": {"lane": 1, "x": 0.0, "speed": 4.0}, "goal": {"lane": 1, "x": 90.0}, "target_speed": 4.2,
    "obstacles": [{"category": "car", "x": 30.0, "lane": 1, "length": 5.0, "width": 2.0, "speed": 3.0}]})
# The road rectangle: x in [0, 100], y in [-1.5, 7.5].


def car(object_id: int, x: float, y: float, length: float = 5.0, width: float = 2.0, heading: float = 0.0):
    return ObjectState(object_id, "car", x, y, heading, 3.0, length, width)


def view(*objects: ObjectState) -> Scenario:
    return planner_view(WORLD, Observation(1.0, 10, VehicleState(4.0, 3.0, 0.0, 4.0), tuple(objects)), 1.0)


@pytest.mark.parametrize(("obj", "expected"), [
    (car(1, -15.0, 3.0), None),  # behind the start, wholly: rear bumper at -17.5, front at -12.5
    (car(1, -2.0, 3.0), (0.0, 3.0)),  # front bumper at 0.5: on the road, centre clamped to x = 0
    (car(1, 102.0, 0.0), (100.0, 0.0)),  # rear bumper at 99.5
    (car(1, 103.0, 0.0), None),  # rear bumper at 100.5
    (car(1, 50.0, 8.0), (50.0, 7.5)),  # right side at y = 7.0 < 7.5: clamped to the left edge
    (car(1, 50.0, 9.0), None),  # right side at 8.0, off the road
    (car(1, 50.0, -2.4), (50.0, -1.5)),  # left side at -1.4 > -1.5
    (car(1, 50.0, 3.0), (50.0, 3.0)),  # on the road: untouched
    (ObjectState(1, "traffic_cone", -0.2, 0.0, 0.0, 0.0, 0.6, 0.6, 0.3), (0.0, 0.0)),  # circle reaching x = 0.1
    (ObjectState(1, "traffic_cone", -0.4, 0.0, 0.0, 0.0, 0.6, 0.6, 0.3), None),
    (car(1, -3.0, 3.0, heading=1.5707963267948966), None),  # across the road: reaches x = -2 only
    (car(1, -0.5, 3.0, heading=1.5707963267948966), (0.0, 3.0)),  # reaches x = 0.5
])
def test_the_clamp_and_drop_rule(obj, expected):
    kept = on_road(obj, WORLD)
    if expected is None:
        assert kept is None
    else:
        assert (kept.x, kept.y) == pytest.approx(expected)
        assert (kept.length, kept.width, kept.speed, kept.object_id) == (obj.length, obj.width, obj.speed, 1)


def test_the_issue_scene_plans_instead_of_failing():
    # Before: "obstacles[2].x: expected a position on the road (0..100 m), got -15".
    scene = view(car(0, 38.0, 3.0), car(1, 40.0, 0.0), car(2, -15.0, 6.0), car(3, 130.0, 0.0), car(4, -2.0, 0.0))
    xs = sorted((o.x, o.y_world(3.0)) for o in scene.obstacles)
    assert xs == [(0.0, 0.0), (38.0, 3.0), (40.0, 0.0)]


def test_a_scenario_obstacle_that_left_the_road_is_dropped():
    scene = view(car(0, 160.0, 3.0))
    assert scene.obstacles == ()


@settings(max_examples=80, deadline=None)
@given(x=st.floats(-500, 600), y=st.floats(-30, 30), length=st.floats(0.5, 20), width=st.floats(0.5, 5),
       heading=st.floats(-3.1, 3.1))
def test_any_observed_object_gives_a_valid_scene(x, y, length, width, heading):
    scene = view(car(5, x, y, length, width, heading))
    assert all(0.0 <= o.x <= 100.0 and -1.5 <= o.y_world(3.0) <= 7.5 for o in scene.obstacles)


@pytest.mark.parametrize("turns", [-2, -1, 1, 2])
def test_an_ego_that_turned_full_circles_is_planned_from_its_heading_on_the_road(turns):
    # highway-env's heading is unwrapped; the scenario's ego heading must lie within +-2 pi (seed 7 of afsp
    # traffic: every re-plan after the ego's two turns was refused).
    heading = 0.1 + 2 * math.pi * turns
    seen = planner_view(WORLD, Observation(1.0, 10, VehicleState(4.0, 3.0, heading, 4.0), ()), 1.0)
    assert seen.ego.heading == pytest.approx(0.1)
