"""The rule-based maker on the built-in and random scenarios, and plan verification."""

from __future__ import annotations

import pytest

from afsp.decision import DecisionRequest, DrivePlan, RulesDecisionMaker, Style, VerifyConfig, verify_plan
from afsp.decision.prompts import load_examples
from afsp.decision.scene import Geometry
from afsp.perception import NoiseModel, OracleDetector
from afsp.planning import build_grid, plan_path, plan_scenario
from afsp.scenario import Directive, builtin_names, load_scenario
from afsp.scenario.generate import random_scenario

R, K, L = Directive.RIGHT, Directive.KEEP, Directive.LEFT


def mirrored(name: str):
    """The scenario reflected across the road's centre line (lane j ↔ lanes-1-j)."""
    scenario = load_scenario(name)
    top = (scenario.road.lanes - 1) * scenario.road.lane_width
    obstacles = []
    for o in scenario.obstacles:
        data = o.model_dump(exclude_none=True)
        if o.lane is not None:
            data["lane"] = scenario.road.lanes - 1 - o.lane
        else:
            data["y"] = top - o.y
        obstacles.append(data)
    lanes = scenario.road.lanes
    return scenario.with_changes(name="mirrored", obstacles=obstacles, guide=None,
                                 ego=scenario.ego.model_copy(update={"lane": lanes - 1 - scenario.ego.lane}),
                                 goal=scenario.goal.model_copy(update={"lane": lanes - 1 - scenario.goal.lane}))


@pytest.mark.parametrize("name", builtin_names())
def test_rules_plan_of_every_builtin_scenario_is_completed_by_the_planner(name):
    scenario = load_scenario(name)
    for seed in (0, 1):
        detector = OracleDetector(noise=NoiseModel(), seed=seed)
        result = RulesDecisionMaker().decide(DecisionRequest.from_scenario(scenario, detector))
        # The whole planning call: in a moving scene it follows a slower lead where no gap lets it pass.
        planned = plan_scenario(scenario, result.plan.directives).result
        assert planned.found and planned.complete, (name, result.plan.directives, planned.reason)
        assert result.plan.reasoning.startswith("Objects:")


def test_paper_s1_passes_on_the_free_lower_corridor():
    result = RulesDecisionMaker().decide(DecisionRequest.from_scenario(load_scenario("paper-s1")))
    assert result.plan.directives == (R, K, L)
    assert result.verification.status.value == "verified"
    assert "right (lane 0)" in result.plan.reasoning and "risk high" in result.plan.reasoning


def test_the_choice_follows_the_topology_not_the_name():
    scenario = mirrored("paper-s1")
    result = RulesDecisionMaker().decide(DecisionRequest.from_scenario(scenario))
    assert result.plan.directives == (L, K, R)
    assert plan_path(build_grid(scenario), result.plan.directives).complete


def test_an_empty_road_keeps_the_lane_at_aggressive_speed():
    scenario = load_scenario("paper-s1").with_changes(obstacles=[])
    plan = RulesDecisionMaker().plan(DecisionRequest.from_scenario(scenario))
    assert plan.directives == (K,) and plan.style is Style.AGGRESSIVE
    assert plan.reference_speed == pytest.approx(1.25 * scenario.target_speed)


def test_a_pedestrian_ahead_makes_the_style_conservative():
    scenario = load_scenario("paper-s1").with_changes(obstacles=[
        {"category": "pedestrian", "x": 25.0, "y": -1.2, "radius": 0.3}])
    plan = RulesDecisionMaker().plan(DecisionRequest.from_scenario(scenario))
    assert plan.style is Style.CONSERVATIVE and "pedestrian" in plan.reasoning


@pytest.mark.parametrize("seed", range(25))
def test_rules_plans_on_random_scenarios_are_completed(seed):
    scenario = random_scenario(seed)
    detector = OracleDetector(seed=seed)
    plan = RulesDecisionMaker().plan(DecisionRequest.from_scenario(scenario, detector))
    assert plan_path(build_grid(scenario), plan.directives).complete


def test_prompt_examples_carry_the_plans_the_rules_derive():
    examples = load_examples()
    assert len(examples) >= 3
    for example in examples:
        derived = RulesDecisionMaker().plan(example.request)
        assert derived.directives == example.plan.directives
        assert derived.style is example.plan.style
        assert example.request.topology.nodes  # a real topology, not an empty scene


# ---- verification ----

@pytest.fixture(scope="module")
def s1():
    return DecisionRequest.from_scenario(load_scenario("paper-s1"))


def check(request, directives, style=Style.NORMAL, speed=None):
    plan = DrivePlan(directives=directives, style=style,
                     reference_speed=speed if speed is not None else {"normal": 4.2, "conservative": 3.15,
                                                                       "aggressive": 5.25}[style.value])
    return verify_plan(plan, request.topology, request.road(), request.target_speed)


def test_a_sound_plan_is_verified_unchanged(s1):
    outcome = check(s1, (R, K, L))
    assert outcome.report.status.value == "verified" and outcome.plan.directives == (R, K, L)


def test_a_move_off_the_road_is_dropped_with_the_reason(s1):
    outcome = check(s1, (R, R, K, L))
    assert outcome.report.status.value == "repaired" and outcome.plan.directives == (R, K, L)
    assert outcome.report.repairs[0].action == "drop" and "lane -1" in outcome.report.repairs[0].reason


def test_a_change_into_an_occupied_lane_is_repaired_by_dropping_it(s1):
    # LEFT into lane 2 meets the cone 14 m ahead; without it the plan reads KEEP, RIGHT, ... LEFT.
    outcome = check(s1, (K, L, R, K, L))
    assert outcome.report.status.value == "repaired"
    assert outcome.plan.directives == (K, R, K, L)
    assert "LEFT" in outcome.report.reasons[0] or "RIGHT" in outcome.report.reasons[0]


def test_a_wrong_order_is_repaired_by_swapping(s1):
    # LEFT first runs into the cone in lane 2 before the ego could get back; RIGHT then LEFT passes.
    outcome = check(s1, (K, L, R))
    assert outcome.report.status.value == "repaired"
    assert outcome.plan.directives == (K, R, L)
    assert outcome.report.repairs[-1].action == "reorder"


def test_any_realizable_order_is_accepted(s1):
    # RIGHT, then LEFT back once the vehicles are passed, then KEEP: a different but valid plan.
    assert check(s1, (R, L, K)).report.status.value == "verified"


@pytest.mark.parametrize("directives", [(K,), (L, K, R), (R, K), (L, L, L)])
def test_plans_that_cannot_reach_the_goal_are_rejected(s1, directives):
    outcome = check(s1, directives)
    assert outcome.rejected and outcome.report.reasons
    assert outcome.plan.directives == directives


@pytest.mark.parametrize(("directives", "words"), [
    # paper-s1: the ego in lane 1 behind vehicles, the goal in lane 1, a cone in lane 2 about 14 m ahead.
    ((K,), ["goal lane 1", "vehicle"]),
    ((R, K), ["ends in lane 0", "not in the goal lane 1"]),
    ((L, K, R), ["RIGHT #3", "lanes 2 and 1", "nearest: traffic_cone"]),
])
def test_a_rejection_says_which_directive_which_lanes_and_which_object(s1, directives, words):
    # The reasons go back to the language model in the repair prompt: they must point at the right place.
    (reason,) = check(s1, directives).report.reasons
    for word in words:
        assert word in reason, reason


def test_a_failed_left_names_the_lanes_it_moves_between():
    # Mirrored paper-s1: the cone is in lane 0, so RIGHT, KEEP, LEFT fails at the LEFT back from lane 0 to 1
    # (the mirror image of LEFT, KEEP, RIGHT failing on paper-s1 at RIGHT #3 between lanes 2 and 1).
    (reason,) = check(DecisionRequest.from_scenario(mirrored("paper-s1")), (R, K, L)).report.reasons
    assert "LEFT #3" in reason and "lanes 0 and 1" in reason, reason


def test_a_swap_keeps_the_rest_of_the_plan(s1):
    # KEEP, LEFT, RIGHT, KEEP: no single drop passes; swapping #2 and #3 does, and the final KEEP stays.
    outcome = check(s1, (K, L, R, K))
    assert outcome.plan.directives == (K, R, L, K) and outcome.report.repairs[-1].action == "reorder"


def test_a_rejected_report_still_lists_the_off_road_drops(s1):
    report = check(s1, (L, L, L)).report
    assert report.status.value == "rejected" and [(r.action, r.index) for r in report.repairs] == [
        ("drop", 1), ("drop", 2)]


def test_a_repair_records_the_index_and_number_of_the_directive_it_changed(s1):
    outcome = check(s1, (K, L, R, K, L))
    dropped = outcome.report.repairs[-1]
    assert (dropped.action, dropped.index) == ("drop", 1) and dropped.reason.startswith("dropped LEFT #2: ")
    assert dropped.reason.endswith(outcome.report.reasons[0])  # and the problem it repaired
    swapped = check(s1, (K, L, R)).report.repairs[-1]
    assert (swapped.action, swapped.index) == ("reorder", 1) and swapped.reason.startswith("swapped #2 and #3: ")


def test_an_aggressive_style_near_a_vehicle_is_toned_down(s1):
    outcome = check(s1, (R, K, L), Style.AGGRESSIVE)
    assert outcome.plan.style is Style.NORMAL and outcome.plan.reference_speed == pytest.approx(4.2)
    assert outcome.report.repairs[0].action == "restyle"


def test_a_speed_that_does_not_suit_the_style_is_reset(s1):
    outcome = check(s1, (R, K, L), Style.NORMAL, speed=9.0)
    assert outcome.plan.reference_speed == pytest.approx(4.2)
    assert "does not suit" in outcome.report.repairs[0].reason


def test_verification_depends_only_on_its_arguments(s1):
    # Other verifications in between (another road, other plans) must not change the outcome, which stays the one
    # derived by hand in test_a_change_into_an_occupied_lane_is_repaired_by_dropping_it, nor touch the request.
    topology = s1.topology.model_copy(deep=True)
    check(DecisionRequest.from_scenario(mirrored("paper-s1")), (L, L, K, R))
    check(s1, (K, L, R))
    outcome = check(s1, (K, L, R, K, L))
    assert outcome.report.status.value == "repaired" and outcome.plan.directives == (K, R, K, L)
    assert s1.topology == topology


def test_a_move_off_the_top_edge_is_dropped_with_the_reason():
    # The mirror image of paper-s1 (three lanes, ego in lane 1, passes on the top lane 2): a second LEFT would
    # move into lane 3, which does not exist. Only the right edge is exercised by paper-s1 itself.
    request = DecisionRequest.from_scenario(mirrored("paper-s1"))
    road = request.road()
    assert (road.ego_lane, road.lanes) == (1, 3)
    outcome = check(request, (L, L, K, R))
    assert outcome.report.status.value == "repaired" and outcome.plan.directives == (L, K, R)
    assert outcome.report.repairs[0].action == "drop" and outcome.report.repairs[0].index == 1
    assert "lane 3, which does not exist" in outcome.report.repairs[0].reason
    reason = outcome.report.repairs[0].reason
    assert reason.startswith("LEFT #2 ") and "(lanes 0..2)" in reason


# No lane change fits in 500 m: with these as the normal margins every change fails, and the default margins play
# the part of the reduced ones. That isolates the documented fallback to reduced margins.
STRICT = Geometry(change_length=500.0)


def test_a_plan_that_passes_only_with_the_reduced_margins_is_kept_and_driven_conservatively(s1):
    plan = DrivePlan(directives=(R, K, L), style=Style.NORMAL, reference_speed=4.2)
    outcome = verify_plan(plan, s1.topology, s1.road(), s1.target_speed,
                          config=VerifyConfig(geometry=STRICT, relaxed=Geometry()))
    assert outcome.report.status.value == "repaired" and outcome.plan.directives == (R, K, L)
    assert outcome.plan.style is Style.CONSERVATIVE and outcome.plan.reference_speed == pytest.approx(0.75 * 4.2)
    assert "the plan passes only with the reduced margins" in outcome.report.reasons
    assert [r.action for r in outcome.report.repairs] == ["restyle"]


def test_with_the_reduced_margins_a_single_repair_is_still_tried(s1):
    # (K, L, R, K, L) needs its LEFT into the coned lane dropped even with the default margins.
    plan = DrivePlan(directives=(K, L, R, K, L), style=Style.CONSERVATIVE, reference_speed=3.15)
    outcome = verify_plan(plan, s1.topology, s1.road(), s1.target_speed,
                          config=VerifyConfig(geometry=STRICT, relaxed=Geometry()))
    assert outcome.report.status.value == "repaired" and outcome.plan.directives == (K, R, K, L)
    assert [r.action for r in outcome.report.repairs] == ["drop"] and outcome.plan.style is Style.CONSERVATIVE


def test_without_reduced_margins_such_a_plan_is_rejected(s1):
    plan = DrivePlan(directives=(R, K, L), style=Style.NORMAL, reference_speed=4.2)
    outcome = verify_plan(plan, s1.topology, s1.road(), s1.target_speed,
                          config=VerifyConfig(geometry=STRICT, relaxed=None))
    assert outcome.rejected and outcome.plan == plan
    assert any("no free stretch of 500 m" in r for r in outcome.report.reasons)
