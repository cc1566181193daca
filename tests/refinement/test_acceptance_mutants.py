"""Acceptance verdicts in full: the numbers, positions and words a refiner (or a person) reads, written out by
hand from the rule (tests that close the mutation survivors of ``acceptance.py``; docs/testing.md)."""

from __future__ import annotations

from test_refine_acceptance import directive, feedback, good

from afsp.planning.refinement import judge


def only(verdict):
    assert len(verdict.violations) == 1, verdict.violations
    return verdict.violations[0]


def test_a_late_pass_says_how_far_past_the_rear_as_a_positive_distance():
    d = good()
    d[0] = directive(0, "right", "pass", -1.5, 2)
    v = only(judge(feedback(d)))
    assert (v.kind, v.position) == ("late", 0)
    assert v.message == "directive 1 (right) triggered 1.5 m past the rear of vehicle #0 at x=30.0"


def test_an_early_return_says_how_far_before_the_front_and_names_its_directive():
    d = good()
    d[2] = directive(2, "left", "return", -4.0, 12)
    v = only(judge(feedback(d)))
    assert (v.kind, v.position) == ("premature", 2)
    assert v.message == ("directive 3 (left) returned 4.0 m before the front of vehicle #0 at x=30.0 "
                         "(needs >= 2 m past it)")


def test_the_same_timing_on_the_reference_says_so():
    d = good()
    d[2]["reference_distance"] = 0.5
    v = only(judge(feedback(d)))
    assert v.message == ("directive 3 (left) returned on the reference 0.5 m past the front of vehicle #0 at "
                         "x=30.0 (needs >= 2 m past it)")


def test_an_order_violation_and_a_path_clearance_are_worded():
    d = good()
    d[1]["step"], d[2]["step"] = 12, 3  # keep after left
    kinds = {v.kind: v for v in judge(feedback(d, clearance=0.8)).violations}
    assert kinds["order"].message == "directives were realized out of order"
    assert kinds["clearance"].message == "path clearance 0.80 m is below 1.1 m"


def test_a_return_into_a_lane_blocked_again_within_the_window_is_premature():
    d = good()
    d[2]["ahead"] = 12.8
    v = only(judge(feedback(d)))
    assert (v.kind, v.position) == ("premature", 2)
    assert v.message == ("directive 3 (left) returned 12.8 m before the next obstacle of the lane it returns to "
                         "(window 20 m): the corridor has not ended")
    d[2]["ahead"] = 20.0  # at the window's edge the corridor has ended
    assert judge(feedback(d)).acceptable
