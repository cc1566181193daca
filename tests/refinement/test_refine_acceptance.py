"""Acceptable(feedback) on hand-made feedback: each condition and its numbers."""

from __future__ import annotations

import pytest

from afsp.planning.refinement import AcceptanceRule, acceptable, judge


def obstacle(x: float, half: float = 2.25) -> dict:
    return {"index": 0, "category": "vehicle", "x": x, "y": 3.0, "rear": x - half, "front": x + half}


def directive(position: int, name: str, kind: str, distance: float | None, step: int, realized: bool = True,
              obstacle_x: float = 30.0) -> dict:
    return {"position": position, "directive": name, "realized": realized, "kind": kind,
            "step": step if realized else None, "cell": [step + 1, 0] if realized else None,
            "xy": [3.0 * (step + 1), 0.0] if realized else None,
            "obstacle": obstacle(obstacle_x) if distance is not None else None, "distance": distance,
            "clearance": 3.0}


def feedback(directives: list[dict], clearance: float | None = 2.0, overacts: int = 0, found: bool = True) -> dict:
    return {"trial": 1, "theta": [-5, 1, 5, 0.8], "guidance": [d["directive"] for d in directives],
            "found": found, "complete": all(d["realized"] for d in directives), "reason": "",
            "directives": directives, "min_clearance": clearance, "overacts": overacts, "contradictions": 0,
            "detours": 0, "categories": {}, "cost": 10.0, "artifact": None}


def good() -> list[dict]:
    return [directive(0, "right", "pass", 12.0, 2), directive(1, "keep", "keep", 5.0, 3),
            directive(2, "left", "return", 3.0, 12)]


def test_a_timely_complete_clear_path_is_acceptable():
    verdict = judge(feedback(good()))
    assert verdict.acceptable and verdict.violations == ()
    assert acceptable(feedback(good()))


@pytest.mark.parametrize(("lead", "ok"), [(20.0, True), (20.5, False), (0.0, True), (-0.5, False)])
def test_a_pass_must_trigger_within_twenty_metres_before_the_obstacle_rear(lead, ok):
    d = good()
    d[0] = directive(0, "right", "pass", lead, 2)
    verdict = judge(feedback(d))
    assert verdict.acceptable is ok
    if not ok:
        assert verdict.kinds() == ({"premature"} if lead > 0 else {"late"})
        assert verdict.violations[0].position == 0


@pytest.mark.parametrize(("gap", "ok"), [(2.0, True), (1.9, False), (-15.0, False), (40.0, True)])
def test_a_return_must_trigger_two_metres_past_the_obstacle_front(gap, ok):
    d = good()
    d[2] = directive(2, "left", "return", gap, 12)
    verdict = judge(feedback(d))
    assert verdict.acceptable is ok
    if not ok:
        assert verdict.kinds() == {"premature"}
        assert ("before the front" if gap < 0 else "past the front") in verdict.violations[0].message


def test_keep_and_merge_directives_have_no_timing_condition():
    d = [directive(0, "keep", "keep", 0.5, 0), directive(1, "left", "merge", 80.0, 4)]
    assert acceptable(feedback(d))


def test_a_missed_directive_is_not_acceptable():
    d = good()
    d[2] = directive(2, "left", "return", None, 0, realized=False)
    verdict = judge(feedback(d))
    assert not verdict.acceptable and verdict.kinds() == {"missed"}


def test_directives_out_of_order_are_not_acceptable():
    d = good()
    d[1] = directive(1, "keep", "keep", 5.0, 20)
    assert judge(feedback(d)).kinds() == {"order"}


@pytest.mark.parametrize(("clearance", "ok"), [(1.1, True), (1.09, False), (None, True)])
def test_clearance_must_stay_above_one_point_one_metre(clearance, ok):
    verdict = judge(feedback(good(), clearance=clearance))
    assert verdict.acceptable is ok
    if not ok:
        assert verdict.kinds() == {"clearance"}


def test_any_overact_is_not_acceptable_by_default_and_the_rule_is_configurable():
    assert judge(feedback(good(), overacts=1)).kinds() == {"overact"}
    assert acceptable(feedback(good(), overacts=1), AcceptanceRule(max_overacts=1))
    lenient = AcceptanceRule(pass_window=40.0)
    d = good()
    d[0] = directive(0, "right", "pass", 30.0, 2)
    assert not acceptable(feedback(d)) and acceptable(feedback(d), lenient)


def test_no_path_is_reported_as_such():
    verdict = judge(feedback([directive(0, "right", "pass", None, 0, realized=False)], found=False))
    assert verdict.kinds() == {"no_path"}


def test_a_verdict_names_the_directive_the_obstacle_and_the_numbers_a_refiner_acts_on():
    # The module docstring: "the verdict lists every violated condition with the directive and the numbers".
    d = good()
    d[0] = directive(0, "right", "pass", 25.0, 2)
    d[1] = directive(1, "keep", "keep", None, 3, realized=False)
    verdict = judge(feedback(d, clearance=0.8, overacts=2))
    by_kind = {v.kind: v for v in verdict.violations}
    assert set(by_kind) == {"missed", "premature", "clearance", "overact"}
    assert by_kind["missed"].position == 1 and "directive 2 (keep)" in by_kind["missed"].message
    premature = by_kind["premature"].message
    for part in ("directive 1 (right)", "25.0 m before the rear", "vehicle #0 at x=30.0", "window 20 m"):
        assert part in premature, premature
    assert "0.80 m" in by_kind["clearance"].message and "1.1 m" in by_kind["clearance"].message
    assert by_kind["overact"].message.startswith("2 OVERACT")
    data = verdict.to_json()
    assert data["acceptable"] is False
    assert [(v["kind"], v["position"]) for v in data["violations"]] == [
        (v.kind, v.position) for v in verdict.violations]
    assert all(v["message"] for v in data["violations"])


def test_the_rule_as_json_holds_the_documented_defaults():
    assert AcceptanceRule().to_json() == {"pass_window": 20.0, "return_margin": 2.0, "min_clearance": 1.1,
                                          "max_overacts": 0}
