"""Ours <-> CARLA frame and the scenario's lanes on a town's straight stretch (no carla package needed)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st
from test_carla_double import LaneType, Road, Waypoint

from afsp.sim.carla.frame import RoadFrame, StretchError, along, check_stretch, find_stretch, frame_at, left_lane


def is_driving(wp) -> bool:
    return wp.lane_type == LaneType.Driving


def test_our_left_is_carla_negative_y_on_a_road_along_carla_x() -> None:
    frame = RoadFrame(100.0, 50.0, 0.0, yaw_deg=0.0)
    assert frame.to_carla(10.0, 3.0) == pytest.approx((110.0, 47.0))


def test_a_road_along_carla_y_has_its_left_towards_carla_plus_x() -> None:
    # CARLA yaw 90 deg faces +y; turning left (anticlockwise seen from above, y down) faces +x.
    frame = RoadFrame(100.0, 50.0, 0.0, yaw_deg=90.0)
    assert frame.to_carla(10.0, 0.0) == pytest.approx((100.0, 60.0))
    assert frame.to_carla(0.0, 3.0) == pytest.approx((103.0, 50.0))


def test_a_left_heading_is_a_smaller_carla_yaw() -> None:
    frame = RoadFrame(0.0, 0.0, 0.0, yaw_deg=20.0)
    assert frame.heading_to_carla(0.1) == pytest.approx(20.0 - math.degrees(0.1))
    assert frame.heading_from_carla(20.0 - math.degrees(0.1)) == pytest.approx(0.1)


def test_lateral_scale_puts_lane_centres_on_carla_lane_centres() -> None:
    frame = RoadFrame(0.0, 0.0, 0.0, yaw_deg=0.0, lateral_scale=3.5 / 3.0)
    for j in range(4):
        assert frame.to_carla(0.0, 3.0 * j) == pytest.approx((0.0, -3.5 * j))
    # Along the road nothing is scaled, and headings along it stay along it.
    assert frame.to_carla(42.0, 0.0) == pytest.approx((42.0, 0.0))
    assert frame.heading_from_carla(0.0) == pytest.approx(0.0)
    assert abs(frame.heading_from_carla(180.0)) == pytest.approx(math.pi)


@given(ox=st.floats(-500, 500), oy=st.floats(-500, 500), yaw=st.floats(-180, 180), scale=st.floats(0.7, 1.5),
       x=st.floats(-200, 200), y=st.floats(-20, 20), psi=st.floats(-3.1, 3.1))
def test_the_map_and_its_inverse_agree(ox, oy, yaw, scale, x, y, psi) -> None:
    frame = RoadFrame(ox, oy, 0.0, yaw, scale)
    back = frame.from_carla(*frame.to_carla(x, y))
    assert back == pytest.approx((x, y), abs=1e-6)
    assert math.remainder(frame.heading_from_carla(frame.heading_to_carla(psi)) - psi, 2 * math.pi) \
        == pytest.approx(0.0, abs=1e-9)


def test_velocity_of_a_forward_heading_is_along_the_road() -> None:
    frame = RoadFrame(0.0, 0.0, 0.0, yaw_deg=30.0)
    vx, vy = frame.velocity_to_carla(2.0, 0.0)
    assert (vx, vy) == pytest.approx((2.0 * math.cos(math.radians(30)), 2.0 * math.sin(math.radians(30))))
    assert frame.forward_speed(vx, vy, 30.0) == pytest.approx(2.0)
    assert frame.forward_speed(vx, vy, 210.0) == pytest.approx(-2.0)


def test_scenario_lane_j_at_x_is_the_carla_lane_j_to_the_left_at_distance_x() -> None:
    road = Road(yaw=30.0, lane_width=3.5)
    start = Waypoint(road, 0, 100.0)
    frame = frame_at(start, scenario_lane_width=3.0)
    for x in (-20.0, 0.0, 12.5, 80.0):
        base = along(start, x, frame.yaw_deg)
        for j in range(3):
            wp = left_lane(base, j, lambda w: w.lane_id < 0, is_driving)
            loc = wp.transform.location
            assert frame.to_carla(x, 3.0 * j) == pytest.approx((loc.x, loc.y), abs=1e-9)


def test_a_straight_road_with_enough_lanes_passes_the_check() -> None:
    road = Road(lanes=3)
    start = Waypoint(road, 0, 50.0)
    check_stretch(start, frame_at(start, 3.0), 3, -20.0, 120.0, 3.0, is_driving)


@pytest.mark.parametrize(("road", "lanes", "reason"), [
    (Road(lanes=2), 3, "no driving lane 2"),           # the third lane would be the oncoming one
    (Road(length=100.0), 3, "lane ends"),
    (Road(bend_after=90.0), 3, "off a straight road"),
])
def test_an_unsuitable_stretch_is_rejected_with_the_reason(road, lanes, reason) -> None:
    start = Waypoint(road, 0, 30.0)
    with pytest.raises(StretchError, match=reason):
        check_stretch(start, frame_at(start, 3.0), lanes, -20.0, 120.0, 3.0, is_driving)


def test_the_search_skips_unsuitable_starts_and_explains_when_none_fits() -> None:
    road = Road(lanes=4)
    candidates = [Waypoint(road, -1, 40.0), Waypoint(road, 2, 40.0), Waypoint(road, 0, 10.0),
                  Waypoint(road, 0, 40.0)]
    start, frame = find_stretch(candidates, 3, 3.0, -20.0, 120.0, is_driving)
    assert (start.k, start.s) == (0, 40.0)  # sidewalk, a lane without two to its left, too close to the start
    with pytest.raises(StretchError, match="none of 3 candidate"):
        find_stretch(candidates[:3], 3, 3.0, -20.0, 120.0, is_driving)
