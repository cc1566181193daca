"""The built-in scenarios where intent matters (issue 14): they load, the guided plan realizes its guide, and
on intent-right the guided path takes the right pass, never the dead-end left lane."""

import pytest

from afsp.decision import DecisionRequest, make_decision_maker
from afsp.planning import plan_scenario
from afsp.scenario import Directive, builtin_names, load_scenario


@pytest.mark.parametrize("name", ["intent-5lane", "intent-right"])
def test_intent_scenarios_are_built_in_and_their_guide_is_realized(name):
    assert name in builtin_names()
    scenario = load_scenario(name)
    plan = plan_scenario(scenario)
    assert plan.result.complete and plan.reference is not None


def test_intent_right_guided_path_passes_on_the_right_and_the_rules_decider_says_so():
    scenario = load_scenario("intent-right")
    lanes = [j for _, j in plan_scenario(scenario).result.cells]
    assert 2 not in lanes and 0 in lanes
    decided = make_decision_maker("rules").decide(DecisionRequest.from_scenario(scenario))
    assert decided.plan.directives[0] is Directive.RIGHT


def test_intent_5lane_guided_path_uses_an_outer_corridor():
    scenario = load_scenario("intent-5lane")
    lanes = [j for _, j in plan_scenario(scenario).result.cells]
    assert 4 in lanes or 0 in lanes
