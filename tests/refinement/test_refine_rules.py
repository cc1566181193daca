"""The offline refiner: the paper's case study, the warm start from memory, and its adjustment rules."""

from __future__ import annotations

import pytest

from afsp.planning.refinement import Memory, RulesRefiner, ToolBox, TrialFeedback, judge, propose, refine_theta
from afsp.planning.semantic_astar import PlannerParams, SemanticCosts
from afsp.scenario import load_scenario
from afsp.scenario.model import Directive

GUIDE = (Directive.RIGHT, Directive.KEEP, Directive.LEFT)
PAPER_SEARCH = PlannerParams(legacy=True)
"""The paper's search (one-row moves): its refinement case study, C_DELAY 1 -> 0.5 -> 0.3, is stated for it."""


def test_case_study_lowers_c_delay_step_by_step_until_acceptable_then_saves(tmp_path):
    memory = Memory.open(tmp_path / "m.sqlite")
    outcome = refine_theta(load_scenario("refine-case"), refiner="rules", memory=memory, planner=PAPER_SEARCH)
    assert [t.theta.c_delay for t in outcome.trials] == [1.0, 0.5, 0.3]  # the paper: 1 -> 0.5 -> 0.3
    assert [t.acceptable for t in outcome.trials] == [False, False, True]
    for t in outcome.trials:
        assert (t.theta.c_corr, t.theta.c_wrong, t.theta.c_over) == (-5.0, 5.0, 0.8)
    first = outcome.trials[0]
    # theta0 follows the sequence (all realized, in order) but returns left long before passing the first car.
    assert first.feedback["complete"] is True
    left = first.feedback["directives"][2]
    assert left["kind"] == "return" and left["distance"] < 0 and left["obstacle"]["index"] == 0
    assert "premature" in {v["kind"] for v in first.violations}
    assert first.next_theta == SemanticCosts(-5.0, 0.5, 5.0, 0.8) and "lower C_DELAY 1 -> 0.5" in first.why
    last = outcome.trials[-1]
    assert last.feedback["directives"][2]["obstacle"]["index"] == 1  # returns after the second car
    assert last.feedback["overacts"] == 0 and last.next_theta is None
    assert outcome.accepted and outcome.theta == SemanticCosts(-5.0, 0.3, 5.0, 0.8)
    assert outcome.saved and outcome.warm_start["source"] == "default"
    data = outcome.to_json()
    assert {"accepted", "theta", "saved", "trials"} <= set(data)
    assert [set(t) >= {"trial", "theta", "acceptable", "feedback"} for t in data["trials"]] == [True] * 3
    rows = memory.rows(accepted=True)
    assert len(rows) == 1 and rows[0].theta == (-5.0, 0.3, 5.0, 0.8) and rows[0].source == "rules"

    second = refine_theta(load_scenario("refine-case"), refiner="rules", memory=memory, planner=PAPER_SEARCH)
    assert second.warm_start["source"] == "memory"
    assert len(second.trials) == 1 and second.trials[0].acceptable
    assert second.theta == SemanticCosts(-5.0, 0.3, 5.0, 0.8)


def test_with_drivable_moves_the_case_study_returns_after_the_corridor_in_fewer_steps():
    # With lane changes that span the rows the reference needs, theta0 no longer returns before the first car:
    # it returns between the two cars (12.8 m before the second one's rear) and weaves round the second through
    # the upper lane. That return comes before the blocked corridor ends, so it is premature (acceptance,
    # condition 3), and lowering C_DELAY -- the paper's remedy -- keeps the path in the lower corridor.
    outcome = refine_theta(load_scenario("refine-case"), refiner="rules")
    first, last = outcome.trials[0], outcome.trials[-1]
    left = first.feedback["directives"][2]
    assert left["kind"] == "return" and 0 < left["ahead"] < 20.0
    assert any(v["kind"] == "premature" and "corridor" in v["message"] for v in first.violations)
    assert first.feedback["overacts"] == 1 and "lower C_DELAY 1 -> 0.5" in first.why
    delays = [t.theta.c_delay for t in outcome.trials]
    assert delays == sorted(delays, reverse=True) and delays[0] == 1.0 and len(delays) >= 2
    assert outcome.accepted and [t.acceptable for t in outcome.trials][-1] and not any(
        t.acceptable for t in outcome.trials[:-1])
    assert last.feedback["directives"][2]["obstacle"]["index"] == 1  # returns after the second car
    assert last.feedback["directives"][2]["ahead"] is None and last.feedback["overacts"] == 0


def test_the_warm_start_carries_over_to_a_similar_scene(tmp_path):
    memory = Memory.open(tmp_path / "m.sqlite")
    refine_theta(load_scenario("refine-case"), memory=memory, planner=PAPER_SEARCH)
    outcome = refine_theta(load_scenario("paper-s1"), memory=memory, planner=PAPER_SEARCH)
    assert outcome.warm_start["neighbour"]["scene"] == "refine-case"
    # The first trial starts from the neighbour's accepted theta, not from theta0. (paper-s1 itself is then not
    # accepted: its smooth reference passes 1.06 m from the second car, below the 1.1 m clearance.)
    assert outcome.trials[0].theta == SemanticCosts(-5.0, 0.3, 5.0, 0.8)


def test_without_memory_nothing_is_saved_and_max_retries_bounds_the_trials():
    outcome = refine_theta(load_scenario("refine-case"), max_retries=1, planner=PAPER_SEARCH)
    assert len(outcome.trials) == 2 and not outcome.accepted and not outcome.saved
    assert "1 retries" in outcome.stop_reason
    assert outcome.theta in {t.theta for t in outcome.trials}
    with pytest.raises(ValueError, match="guide"):
        refine_theta(load_scenario("exp2").model_copy(update={"guide": None}))


def feedback_with(**changes) -> TrialFeedback:
    base = {"trial": 1, "theta": [-5.0, 1.0, 5.0, 0.8], "guidance": ["right", "left"], "found": True,
            "complete": True, "reason": "", "min_clearance": 2.0, "overacts": 0, "contradictions": 0,
            "detours": 0, "categories": {}, "cost": 1.0, "artifact": None,
            "directives": [
                {"position": 0, "directive": "right", "realized": True, "kind": "pass", "step": 2,
                 "cell": [3, 0], "xy": [9.0, 0.0], "distance": 10.0, "clearance": 3.0,
                 "obstacle": {"index": 0, "category": "vehicle", "x": 21, "y": 3, "rear": 19, "front": 23}},
                {"position": 1, "directive": "left", "realized": True, "kind": "return", "step": 9,
                 "cell": [10, 1], "xy": [30.0, 3.0], "distance": 7.0, "clearance": 3.0,
                 "obstacle": {"index": 0, "category": "vehicle", "x": 21, "y": 3, "rear": 19, "front": 23}}]}
    base.update(changes)
    return TrialFeedback.from_json(base)


def next_theta(f: TrialFeedback, tried=()):
    theta, why = propose(f, judge(f), set(tried) | {tuple(f.theta)})
    return theta, why


def test_rules_map_each_diagnosis_to_its_knob():
    ok = feedback_with()
    assert judge(ok).acceptable
    overact, why = next_theta(feedback_with(overacts=2))
    assert overact == SemanticCosts(-5.0, 1.0, 5.0, 1.0) and "raise C_OVER 0.8 -> 1" in why
    missed_directives = feedback_with(complete=False, directives=[
        dict(feedback_with().to_json()["directives"][0]),
        {"position": 1, "directive": "left", "realized": False, "kind": "return"}])
    missed, why = next_theta(missed_directives)
    assert missed == SemanticCosts(-8.0, 1.0, 5.0, 0.8) and "|C_CORR|" in why
    late_dirs = feedback_with().to_json()["directives"]
    late_dirs[0]["distance"] = -1.0
    late, _ = next_theta(feedback_with(directives=late_dirs))
    assert late == SemanticCosts(-5.0, 2.0, 5.0, 0.8)
    tight, _ = next_theta(feedback_with(min_clearance=0.5, contradictions=1))
    assert tight == SemanticCosts(-5.0, 1.0, 8.0, 0.8)
    tight_detour, _ = next_theta(feedback_with(min_clearance=0.5, detours=2))
    assert tight_detour == SemanticCosts(-5.0, 1.0, 3.0, 0.8)


def test_rules_skip_tried_thetas_respect_bounds_and_stop_without_a_path():
    premature_dirs = feedback_with().to_json()["directives"]
    premature_dirs[1]["distance"] = -10.0
    f = feedback_with(directives=premature_dirs, theta=[-5.0, 0.05, 5.0, 0.8])
    theta, why = next_theta(f)
    assert theta is None and "no untried adjustment" in why  # C_DELAY is at its lower bound 0.05
    f = feedback_with(directives=premature_dirs, overacts=1)
    theta, _ = next_theta(f, tried={(-5.0, 0.5, 5.0, 0.8)})
    assert theta == SemanticCosts(-5.0, 1.0, 5.0, 1.0)  # lowering C_DELAY was tried: next diagnosis
    nopath = feedback_with(found=False, complete=False)
    theta, why = next_theta(nopath)
    assert theta is None and "no collision-free path" in why


def test_one_refiner_reused_across_scenes_still_follows_the_papers_case_study():
    # A refiner used on another scene first (paper-s2 walks C_DELAY further down) must carry nothing over: on
    # refine-case it must again take the paper's steps C_DELAY 1 -> 0.5 -> 0.3, accepting only the last.
    refiner = RulesRefiner()
    refiner.refine(ToolBox(load_scenario("paper-s2"), GUIDE, planner=PAPER_SEARCH))
    outcome = refiner.refine(ToolBox(load_scenario("refine-case"), GUIDE, planner=PAPER_SEARCH))
    assert [t.theta for t in outcome.trials] == [SemanticCosts(-5.0, d, 5.0, 0.8) for d in (1.0, 0.5, 0.3)]
    assert [t.acceptable for t in outcome.trials] == [False, False, True]
