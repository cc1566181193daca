"""Ego-polar transform, quantisation, text/JSON forms and the parser."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from afsp.perception import (
    TopologyGraph,
    TopologyNode,
    TopologyParseError,
    ego_polar,
    parse_topology,
    quantise_distance,
    quantise_orientation,
)
from afsp.scenario.categories import CATEGORIES


def test_ego_polar_straight_offset_without_rotation():
    distance, bearing = ego_polar(10.0, 3.0, 0.0)
    assert distance == pytest.approx(math.sqrt(109.0))
    assert math.degrees(bearing) == pytest.approx(16.699, abs=1e-3)
    node = TopologyNode.from_polar("vehicle", (0, 0, 10, 10), distance, bearing)
    assert (node.distance, node.orientation) == (10.4, 16.5)


def test_ego_polar_rotates_the_world_offset_by_minus_psi():
    # Ego facing +y: a point 10 m along +y is straight ahead, a point along -x is on its left.
    d, a = ego_polar(0.0, 10.0, math.pi / 2)
    assert (d, math.degrees(a)) == pytest.approx((10.0, 0.0), abs=1e-9)
    d, a = ego_polar(-5.0, 0.0, math.pi / 2)
    assert (d, math.degrees(a)) == pytest.approx((5.0, 90.0), abs=1e-9)
    d, a = ego_polar(8 * math.cos(math.radians(30)), 8 * math.sin(math.radians(30)), math.radians(30))
    assert (d, math.degrees(a)) == pytest.approx((8.0, 0.0), abs=1e-9)
    # Right of the ego (negative y in its frame) gives a negative orientation.
    d, a = ego_polar(10.0, -10.0, 0.0)
    assert math.degrees(a) == pytest.approx(-45.0)


@pytest.mark.parametrize(("raw", "expected"), [(0.0, 0.0), (0.04, 0.0), (0.05, 0.1), (12.34, 12.3), (12.36, 12.4),
                                               (99.95, 100.0)])
def test_distance_is_quantised_to_a_tenth_of_a_metre(raw, expected):
    assert quantise_distance(raw) == expected


@pytest.mark.parametrize(("raw", "expected"), [(0.2, 0.0), (0.25, 0.5), (0.74, 0.5), (-0.2, 0.0), (-0.3, -0.5),
                                               (17.07, 17.0), (179.9, 180.0), (-179.9, 180.0), (-179.7, -179.5),
                                               (360.0, 0.0), (-90.0, -90.0)])
def test_orientation_is_quantised_to_half_degrees_in_the_half_open_range(raw, expected):
    assert quantise_orientation(raw) == expected


def test_negative_distance_is_rejected():
    with pytest.raises(ValueError, match="distance"):
        quantise_distance(-1.0)


def test_text_line_has_the_papers_form():
    node = TopologyNode(category="traffic_cone", box=(327, 537, 355, 573), distance=14.7, orientation=-17.5)
    assert node.to_line() == ("<ref>traffic_cone</ref><box>[[327, 537, 355, 573]]</box> "
                              "distance: 14.7 m, orientation: -17.5 deg")


def test_graph_text_json_and_byte_sizes():
    graph = TopologyGraph(nodes=(
        TopologyNode(category="vehicle", box=(477, 500, 523, 551), distance=22.0, orientation=0.0),
        TopologyNode(category="barrier", box=(1, 2, 3, 4), distance=40.2, orientation=6.5),
    ))
    text = graph.to_text()
    assert text.count("\n") == 1
    assert parse_topology(text) == graph
    assert TopologyGraph.from_json(graph.to_json()) == graph
    assert '"version":1' in graph.to_json()
    assert graph.text_bytes == len(text.encode()) and graph.json_bytes == len(graph.to_json().encode())
    net = graph.to_networkx()
    assert net.number_of_edges() == 2 and net.edges["ego", 1]["distance"] == 40.2


def test_empty_graph_round_trips_as_empty_text():
    assert TopologyGraph().to_text() == "" and parse_topology("") == TopologyGraph()


GOOD = "<ref>vehicle</ref><box>[[1, 2, 3, 4]]</box> distance: 5.0 m, orientation: 0.5 deg"


@pytest.mark.parametrize(("line", "reason"), [
    ("vehicle 5 m", "start with <ref>"),
    ("<ref>spaceship</ref><box>[[1, 2, 3, 4]]</box> distance: 5.0 m, orientation: 0.5 deg", "unknown category"),
    ("<ref>vehicle</ref> distance: 5.0 m, orientation: 0.5 deg", "expected <box>"),
    ("<ref>vehicle</ref><box>[[1, 2, 3]]</box> distance: 5.0 m, orientation: 0.5 deg", "4 integers"),
    ("<ref>vehicle</ref><box>[[1, 2, 3, 1001]]</box> distance: 5.0 m, orientation: 0.5 deg", "0..1000"),
    ("<ref>vehicle</ref><box>[[5, 2, 3, 4]]</box> distance: 5.0 m, orientation: 0.5 deg", "x1 <= x2"),
    ("<ref>vehicle</ref><box>[[1, 2, 3, 4]]</box> distance: 5.05 m, orientation: 0.5 deg", "distance: D.D m"),
    ("<ref>vehicle</ref><box>[[1, 2, 3, 4]]</box> distance: 5.0 m, orientation: 0.3 deg", "multiple of 0.5"),
    ("<ref>vehicle</ref><box>[[1, 2, 3, 4]]</box> distance: 5.0 m, orientation: 180.5 deg", "(-180, 180]"),
    (GOOD + " extra", "after </box>"),
    ("", "start with <ref>"),
])
def test_malformed_lines_are_rejected_with_the_reason(line, reason):
    with pytest.raises(TopologyParseError) as info:
        parse_topology(GOOD + "\n" + line)
    assert "line 2" in str(info.value) and reason in str(info.value)


boxes = st.tuples(st.integers(0, 1000), st.integers(0, 1000), st.integers(0, 1000), st.integers(0, 1000)).map(
    lambda b: (min(b[0], b[2]), min(b[1], b[3]), max(b[0], b[2]), max(b[1], b[3])))
nodes = st.builds(lambda c, b, d, o: TopologyNode(category=c, box=b, distance=d / 10, orientation=o / 2),
                  st.sampled_from(CATEGORIES), boxes, st.integers(0, 20000), st.integers(-359, 360))
graphs = st.lists(nodes, max_size=12).map(lambda ns: TopologyGraph(nodes=tuple(ns)))


@settings(max_examples=150, deadline=None)
@given(graphs)
def test_text_and_json_forms_round_trip_exactly(graph):
    text = graph.to_text()
    parsed = parse_topology(text)
    assert parsed == graph
    assert parsed.to_text() == text
    assert TopologyGraph.from_json(graph.to_json()) == graph


@settings(max_examples=100, deadline=None)
@given(st.floats(0, 500, allow_nan=False), st.floats(-720, 720, allow_nan=False))
def test_quantised_values_survive_the_text_form(distance, degrees):
    node = TopologyNode.from_polar("car", (0, 0, 1, 1), distance, math.radians(degrees))
    assert abs(node.distance - distance) <= 0.05 + 1e-9
    assert parse_topology(node.to_line()).nodes[0] == node
