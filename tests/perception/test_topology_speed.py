"""The relative-speed extension of the topology text: form, bounds, round trips and the detector's speeds."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from afsp.perception import (
    NoiseModel,
    OracleDetector,
    TopologyGraph,
    TopologyNode,
    TopologyParseError,
    ego_from_scenario,
    objects_from_scenario,
    parse_topology,
    quantise_speed,
)
from afsp.scenario import VehicleState, builtin_names, load_scenario
from afsp.scenario.categories import CATEGORIES

OLD = "<ref>vehicle</ref><box>[[477, 500, 523, 551]]</box> distance: 22.0 m, orientation: 0.0 deg"


def test_old_text_parses_to_a_node_at_rest_and_serialises_unchanged():
    graph = parse_topology(OLD)
    assert graph.nodes[0].speed is None and not graph.nodes[0].moving
    assert graph.to_text() == OLD
    # The JSON form of a node at rest has no speed key: byte for byte what it was before the extension.
    assert graph.to_json() == ('{"version":1,"nodes":[{"category":"vehicle","box":[477,500,523,551],'
                               '"distance":22.0,"orientation":0.0}]}')
    assert "speed" not in graph.to_networkx().edges["ego", 0]


def test_a_moving_node_writes_its_relative_speed_after_the_orientation():
    node = TopologyNode(category="vehicle", box=(477, 500, 523, 551), distance=22.0, orientation=0.0, speed=-1.7)
    assert node.to_line() == OLD + ", speed: -1.7 m/s"
    assert parse_topology(node.to_line()).nodes[0] == node
    assert TopologyGraph.from_json(TopologyGraph(nodes=(node,)).to_json()).nodes[0] == node
    assert TopologyGraph(nodes=(node,)).to_networkx().edges["ego", 0]["speed"] == -1.7
    # Moving at the ego's speed is not the same as at rest.
    same = parse_topology(OLD + ", speed: 0.0 m/s").nodes[0]
    assert same.speed == 0.0 and same.moving


@pytest.mark.parametrize(("raw", "expected"), [(0.0, 0.0), (-1.74, -1.7), (-1.75, -1.7), (-1.76, -1.8),
                                               (2.449, 2.4), (2.45, 2.5), (-0.04, 0.0), (119.96, 120.0)])
def test_speed_is_quantised_half_up_to_a_tenth(raw, expected):
    assert quantise_speed(raw) == expected


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, 120.2, -500.0])
def test_non_finite_or_out_of_range_speeds_are_rejected(bad):
    with pytest.raises(ValueError, match="speed"):
        quantise_speed(bad)
    with pytest.raises(ValueError, match="speed"):
        TopologyNode(category="car", box=(0, 0, 1, 1), distance=1.0, orientation=0.0, speed=bad)


def test_off_grid_speed_is_rejected():
    with pytest.raises(ValueError, match="multiple of 0.1 m/s"):
        TopologyNode(category="car", box=(0, 0, 1, 1), distance=1.0, orientation=0.0, speed=1.25)


@pytest.mark.parametrize(("tail", "reason"), [
    (", speed: 1.75 m/s", "after </box>"),
    (", speed: 1.7 km/h", "after </box>"),
    (", speed: nan m/s", "after </box>"),
    (", speed: +1.7 m/s", "after </box>"),
    (" speed: 1.7 m/s", "after </box>"),
    (", speed: 130.0 m/s", "within ±120 m/s"),
    (", speed: -999.9 m/s", "within ±120 m/s"),
])
def test_malformed_speeds_are_one_line_errors_naming_the_line(tail, reason):
    with pytest.raises(TopologyParseError) as info:
        parse_topology(OLD + "\n" + OLD + tail)
    message = str(info.value)
    assert "line 2" in message and reason in message and "\n" not in message


def _line(category: str, box: tuple[int, int, int, int], decimetres: int, half_degrees: int,
          speed_tenths: int | None) -> str:
    """The text form written out by hand from integer grid steps (independent of ``to_line``)."""
    x1, y1, x2, y2 = box
    distance = f"{decimetres // 10}.{decimetres % 10}"
    orientation = f"{'-' if half_degrees < 0 else ''}{abs(half_degrees) // 2}.{5 * (abs(half_degrees) % 2)}"
    text = (f"<ref>{category}</ref><box>[[{x1}, {y1}, {x2}, {y2}]]</box> distance: {distance} m, "
            f"orientation: {orientation} deg")
    if speed_tenths is not None:
        text += f", speed: {'-' if speed_tenths < 0 else ''}{abs(speed_tenths) // 10}.{abs(speed_tenths) % 10} m/s"
    return text


boxes = st.tuples(st.integers(0, 1000), st.integers(0, 1000), st.integers(0, 1000), st.integers(0, 1000)).map(
    lambda b: (min(b[0], b[2]), min(b[1], b[3]), max(b[0], b[2]), max(b[1], b[3])))
lines = st.builds(_line, st.sampled_from(CATEGORIES), boxes, st.integers(0, 20000), st.integers(-359, 360),
                  st.none() | st.integers(-1200, 1200))


@settings(max_examples=200, deadline=None)
@given(st.lists(lines, max_size=10))
def test_text_to_graph_to_text_is_the_identity(text_lines):
    text = "\n".join(text_lines)
    graph = parse_topology(text)
    assert graph.to_text() == text
    assert TopologyGraph.from_json(graph.to_json()) == graph


@settings(max_examples=200, deadline=None)
@given(st.floats(0, 300, allow_nan=False), st.floats(-179, 179, allow_nan=False),
       st.none() | st.floats(-120, 120, allow_nan=False))
def test_graph_to_text_to_graph_keeps_the_speed_within_a_tenth(distance, degrees, speed):
    node = TopologyNode.from_polar("vehicle", (0, 0, 10, 10), distance, math.radians(degrees), speed)
    back = parse_topology(TopologyGraph(nodes=(node,)).to_text()).nodes[0]
    assert back == node
    if speed is None:
        assert back.speed is None
    else:
        assert abs(back.speed - speed) <= 0.05 + 1e-9


def test_the_detector_reports_relative_speeds_of_moving_objects_only():
    scenario = load_scenario("paper-s1").with_changes(obstacles=[
        {"category": "vehicle", "x": 20.0, "lane": 1, "length": 4.5, "width": 1.8, "speed": 2.5},
        {"category": "vehicle", "x": 40.0, "lane": 0, "length": 4.5, "width": 1.8, "speed": 6.0},
        {"category": "traffic_cone", "x": 14.0, "y": 7.45, "radius": 0.3},
        # Oncoming on the left lane: heading pi, 3 m/s over the ground.
        {"category": "vehicle", "x": 60.0, "lane": 2, "length": 4.5, "width": 1.8, "speed": 3.0,
         "heading": math.pi},
    ])
    detector = OracleDetector(noise=NoiseModel.none())
    ego = VehicleState(0.0, scenario.ego_y, 0.0, 4.2)
    graph = detector.detect(objects_from_scenario(scenario), ego)
    by_distance = {round(n.offset[0]): n.speed for n in graph.nodes}
    # Hand computation: v_obj * cos(heading) - v_ego.
    assert by_distance == {14: None, 20: -1.7, 40: 1.8, 60: -7.2}


@pytest.mark.parametrize("name", builtin_names())
def test_static_builtin_scenes_carry_no_speed(name):
    scenario = load_scenario(name)
    if scenario.moving:
        pytest.skip(f"{name} has moving traffic")
    graph = OracleDetector(noise=NoiseModel.none()).detect(objects_from_scenario(scenario),
                                                           ego_from_scenario(scenario))
    assert graph.nodes and all(n.speed is None for n in graph.nodes)
    assert "speed" not in graph.to_text() and "speed" not in graph.to_json()
