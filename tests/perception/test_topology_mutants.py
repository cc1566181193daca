"""The topology graph's node validation, quantisation edges, parser errors and networkx form.

Written for the mutation run of issue #19 (``scripts/mutation.sh topology``): the earlier tests go through the
parser and round trips; these pin the rules of :class:`TopologyNode` itself (what a node built in code accepts),
the non-finite inputs of the quantisers and the parser's remaining error branches, each from the documented
form (``distance`` on the 0.1 m grid, ``orientation`` on the 0.5° grid in (-180, 180], boxes of four integers
0..1000 with x1 <= x2 and y1 <= y2).
"""

from __future__ import annotations

import math

import pytest
from pydantic import ValidationError

from afsp.perception import TopologyGraph, TopologyNode, TopologyParseError, parse_topology
from afsp.perception.topology import parse_line, quantise_distance, quantise_orientation


@pytest.mark.parametrize("value", [math.inf, math.nan])
def test_a_non_finite_distance_is_refused(value):
    with pytest.raises(ValueError, match=r"^distance: expected a finite non-negative value in metres, got "):
        quantise_distance(value)


@pytest.mark.parametrize("value", [math.inf, -math.inf, math.nan])
def test_a_non_finite_orientation_is_refused(value):
    with pytest.raises(ValueError, match=r"^orientation: expected a finite angle in degrees, got "):
        quantise_orientation(value)


def test_a_zero_distance_is_allowed_and_others_round_to_the_nearest_tenth():
    assert quantise_distance(0.0) == 0.0
    assert quantise_distance(0.16) == 0.2 and quantise_distance(0.14) == 0.1


def test_orientations_just_right_of_ahead_are_plus_zero():
    # -0.2 deg rounds to 0; the text form must read "0.0", not "-0.0".
    value = quantise_orientation(-0.2)
    assert value == 0.0 and math.copysign(1.0, value) == 1.0
    assert f"{value:.1f}" == "0.0"


@pytest.mark.parametrize(("raw", "expected"), [(180.0, 180.0), (180.2, 180.0), (180.25, -179.5), (540.0, 180.0),
                                               (-180.0, 180.0), (-180.25, 180.0), (-180.3, 179.5), (720.5, 0.5)])
def test_orientation_wraps_into_minus_180_exclusive_to_180_inclusive(raw, expected):
    assert quantise_orientation(raw) == expected


def make(**changes) -> TopologyNode:
    fields = {"category": "vehicle", "box": (1, 2, 3, 4), "distance": 5.0, "orientation": 0.5, **changes}
    return TopologyNode(**fields)


@pytest.mark.parametrize(("changes", "message"), [
    ({"box": (1, 2, 3)}, "box: expected 4 integers [x1, y1, x2, y2], got 3"),
    ({"box": (1, 2, 3, 4, 5)}, "box: expected 4 integers [x1, y1, x2, y2], got 5"),
    ({"box": (4, 2, 3, 4)}, "box: expected x1 <= x2 and y1 <= y2, got [4, 2, 3, 4]"),
    ({"box": (1, 5, 3, 4)}, "box: expected x1 <= x2 and y1 <= y2, got [1, 5, 3, 4]"),
    ({"distance": 5.05}, "distance: expected a multiple of 0.1 m, got 5.05"),
    ({"orientation": 0.3}, "orientation: expected a multiple of 0.5 deg, got 0.3"),
    ({"category": "spaceship"}, "category: expected one of the"),
])
def test_a_node_off_the_documented_form_is_refused_naming_the_field(changes, message):
    with pytest.raises(ValidationError) as error:
        make(**changes)
    assert message in str(error.value)


@pytest.mark.parametrize("box", [(1, 2, 1, 2), (0, 0, 1000, 1000), (3, 3, 3, 9)])
def test_degenerate_and_full_frame_boxes_are_allowed(box):
    assert make(box=box).box == box


@pytest.mark.parametrize("box", [(-1, 2, 3, 4), (1, 2, 3, 1001)])
def test_box_coordinates_outside_0_to_1000_are_refused(box):
    with pytest.raises(ValidationError):
        make(box=box)


@pytest.mark.parametrize(("orientation", "ok"), [(180.0, True), (-180.0, False), (-179.5, True), (180.5, False)])
def test_the_orientation_range_is_half_open(orientation, ok):
    if ok:
        assert make(orientation=orientation).orientation == orientation
    else:
        with pytest.raises(ValidationError):
            make(orientation=orientation)


def test_values_near_the_grid_are_stored_as_the_grid_value():
    # A float a rounding error off the grid (0.1 + 0.2) is accepted and stored as the canonical grid value, so
    # nodes built from equal texts and from arithmetic compare equal.
    node = make(distance=0.1 + 0.2, orientation=-0.0)
    assert node.distance == 0.3 and node == make(distance=0.3, orientation=0.0)
    assert math.copysign(1.0, node.orientation) == 1.0
    assert make(orientation=1.5 + 1e-9).orientation == 1.5
    assert make(distance=12.3 - 1e-9).distance == 12.3


def test_from_polar_quantises_and_converts_radians_to_degrees():
    node = TopologyNode.from_polar("pedestrian", (0, 0, 1, 1), 7.26, math.radians(-30.2))
    assert (node.distance, node.orientation) == (7.3, -30.0)
    assert node.offset == pytest.approx((7.3 * math.cos(math.radians(-30.0)), 7.3 * math.sin(math.radians(-30.0))))


def test_the_networkx_form_is_a_star_from_the_ego_with_the_node_data():
    graph = TopologyGraph(nodes=(make(category="vehicle", box=(1, 2, 3, 4), distance=5.0, orientation=0.5),
                                 make(category="traffic_cone", box=(5, 6, 7, 8), distance=9.1, orientation=-3.0)))
    net = graph.to_networkx()
    assert set(net.nodes) == {"ego", 0, 1}
    assert set(net.edges) == {("ego", 0), ("ego", 1)}
    assert net.nodes[1] == {"category": "traffic_cone", "box": (5, 6, 7, 8)}
    assert net.edges["ego", 0] == {"distance": 5.0, "orientation": 0.5}
    assert net.edges["ego", 1] == {"distance": 9.1, "orientation": -3.0}
    assert TopologyGraph().to_networkx().number_of_nodes() == 1


def test_the_json_form_is_compact_and_versioned():
    graph = TopologyGraph(nodes=(make(),))
    assert graph.to_json() == ('{"version":1,"nodes":[{"category":"vehicle","box":[1,2,3,4],"distance":5.0,'
                               '"orientation":0.5}]}')
    assert graph.json_bytes == len(graph.to_json()) and graph.text_bytes == len(graph.to_text())


BOX = "<box>[[1, 2, 3, 4]]</box>"


@pytest.mark.parametrize(("line", "message"), [
    ("<ref>vehicle</ref>" + BOX + " distance: -1.0 m, orientation: 0.5 deg",
     "topology line 1: distance: expected a non-negative value, got -1.0"),
    ("<ref>vehicle</ref>" + BOX + " distance: 1.0 m, orientation: -180.0 deg",
     "topology line 1: orientation: expected a multiple of 0.5 in (-180, 180], got -180.0"),
    ("<ref>vehicle</ref><box>[[1, 2, x, 4]]</box> distance: 1.0 m, orientation: 0.5 deg",
     "topology line 1: box: expected 4 integers separated by ', ', got [[1, 2, x, 4]]"),
    ("<ref>vehicle</ref><box>[[1,2,3,4]]</box> distance: 1.0 m, orientation: 0.5 deg",
     "topology line 1: box: expected 4 integers separated by ', ', got [[1,2,3,4]]"),
    ("<ref>vehicle</ref><box>[[1, 9, 3, 4]]</box> distance: 1.0 m, orientation: 0.5 deg",
     "topology line 1: box: expected x1 <= x2 and y1 <= y2, got [1, 9, 3, 4]"),
    ("<ref>vehicle</ref><box>[[-1, 2, 3, 4]]</box> distance: 1.0 m, orientation: 0.5 deg",
     "topology line 1: box: expected coordinates in 0..1000, got [-1, 2, 3, 4]"),
    ("<ref>vehicle</ref>" + BOX + " distance: 1.0 m, orientation: 0.5 deg!",
     "topology line 1: expected ' distance: D.D m, orientation: A.A deg' after </box>, optionally followed by "
     "', speed: V.V m/s', got "
     "' distance: 1.0 m, orientation: 0.5 deg!'"),
    ("<ref>spaceship</ref>" + BOX, "topology line 1: unknown category 'spaceship'; expected one of the"),
    (" <ref>vehicle</ref>" + BOX, "topology line 1: expected it to start with <ref>category</ref>"),
    ("<ref>vehicle</ref> " + BOX, "topology line 1: expected <box>[[x1, y1, x2, y2]]</box> after </ref>"),
])
def test_each_parse_error_names_the_line_and_the_rule(line, message):
    with pytest.raises(TopologyParseError) as error:
        parse_line(line)
    assert str(error.value).startswith(message), str(error.value)


def test_parse_errors_count_lines_from_one():
    good = "<ref>vehicle</ref>" + BOX + " distance: 1.0 m, orientation: 0.5 deg"
    with pytest.raises(TopologyParseError, match="^topology line 3: "):
        parse_topology("\n".join([good, good, "junk"]))
    assert parse_line(good, 7) == make(distance=1.0)


def test_a_boundary_box_and_values_parse():
    line = "<ref>vehicle</ref><box>[[0, 0, 1000, 1000]]</box> distance: 0.0 m, orientation: 180.0 deg"
    assert parse_line(line) == make(box=(0, 0, 1000, 1000), distance=0.0, orientation=180.0)


def test_the_graph_reads_its_own_text_and_json_forms():
    line = "<ref>vehicle</ref><box>[[1, 2, 3, 4]]</box> distance: 5.0 m, orientation: 0.5 deg"
    graph = TopologyGraph.from_text(line + "\n" + line.replace("vehicle", "pedestrian"))
    assert [n.category for n in graph.nodes] == ["vehicle", "pedestrian"] and graph.nodes[0] == make()
    assert TopologyGraph.from_text("") == TopologyGraph()
    assert TopologyGraph.from_json(graph.to_json()) == graph
