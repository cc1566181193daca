"""Detector metrics on hand-made cases, and the lenient parsing of model output."""

import math

import pytest

from afsp.perception.topology import TopologyGraph, TopologyNode
from afsp.perception.vlm.inference import parse_lenient
from afsp.perception.vlm.metrics import MetricsAccumulator, angle_error, box_iou, match_nodes


def node(box, category="vehicle", distance=10.0, orientation=0.0):
    return TopologyNode(category=category, box=box, distance=distance, orientation=orientation)


def test_box_iou_of_identical_disjoint_and_half_shifted_boxes():
    assert box_iou((0, 0, 10, 10), (0, 0, 10, 10)) == 1.0
    assert box_iou((0, 0, 10, 10), (20, 20, 30, 30)) == 0.0
    # Shifted by half its width: intersection 50, union 150.
    assert box_iou((0, 0, 10, 10), (5, 0, 15, 10)) == pytest.approx(1 / 3)
    assert box_iou((0, 0, 0, 10), (0, 0, 0, 10)) == 0.0  # no area


def test_angle_error_wraps_across_180_degrees():
    assert angle_error(179.5, -179.5) == pytest.approx(1.0)
    assert angle_error(-10.0, 10.0) == pytest.approx(20.0)


def test_hungarian_matching_finds_the_global_optimum_where_greedy_would_not():
    # Greedy on the best pair would match p0-t0 (IoU 0.6) and leave p1 with nothing; the optimum pairs
    # p0-t1 and p1-t0 for a larger total IoU.
    true = [node((0, 0, 100, 100)), node((60, 0, 160, 100))]
    predicted = [node((25, 0, 125, 100)), node((0, 0, 90, 100))]
    frame = match_nodes(predicted, true)
    pairs = {(m.predicted, m.true) for m in frame.matches}
    assert pairs == {(0, 1), (1, 0)}
    assert frame.missed == () and frame.false_positives == ()


def test_accumulated_metrics_on_a_hand_made_frame():
    true = TopologyGraph(nodes=(node((0, 0, 100, 100), "vehicle", 10.0, 0.0),
                                node((500, 500, 600, 600), "traffic_cone", 20.0, 5.0),
                                node((800, 0, 900, 100), "barrier", 30.0, -5.0)))
    predicted = TopologyGraph(nodes=(node((0, 0, 100, 50), "vehicle", 10.4, 0.5),        # IoU 0.5
                                     node((500, 500, 600, 600), "barrel", 22.0, 4.0),    # IoU 1, wrong cat
                                     node((300, 300, 310, 310), "vehicle", 5.0, 0.0)))   # false positive
    acc = MetricsAccumulator(distance_threshold=1.0)
    acc.add(predicted, true, parse_errors=2)
    acc.add(TopologyGraph(), TopologyGraph())
    m = acc.result()
    assert (m.frames, m.true_objects, m.predicted_objects, m.matched) == (2, 3, 3, 2)
    assert m.bbox_iou == pytest.approx(0.75)
    assert m.category_error == pytest.approx(0.5)
    assert m.distance_error == pytest.approx((0.4 + 2.0) / 2)
    assert m.orientation_error == pytest.approx((0.5 + 1.0) / 2)
    assert m.distance_error_rate == pytest.approx(0.5)  # only the 2.0 m error is above 1 m
    assert m.recall == pytest.approx(2 / 3) and m.precision == pytest.approx(2 / 3)
    assert m.parse_errors == 2 and m.frames_with_parse_errors == 1


def test_metrics_of_a_detector_that_found_nothing_are_missing_not_zero():
    acc = MetricsAccumulator()
    acc.add(TopologyGraph(), TopologyGraph(nodes=(node((0, 0, 10, 10)),)))
    m = acc.result()
    assert m.matched == 0 and m.recall == 0.0
    assert math.isnan(m.bbox_iou) and m.to_dict()["bbox_iou"] is None


def test_lenient_parse_keeps_good_lines_and_counts_bad_ones():
    good = node((1, 2, 3, 4), "truck", 12.3, -4.5).to_line()
    text = f"  {good}\n<ref>spaceship</ref><box>[[1, 2, 3, 4]]</box> distance: 1.0 m, orientation: 0.0 deg\n\n" \
           "garbage \x17 45k\n"
    graph, errors = parse_lenient(text)
    assert [n.category for n in graph.nodes] == ["truck"]
    assert len(errors) == 2 and "unknown category" in errors[0]
    assert parse_lenient("") == (TopologyGraph(), [])
