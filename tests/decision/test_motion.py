"""Decisions with motion: the predicted lane model, overtake-or-follow, verification at the predicted times and
the v2 and v3 prompts. Scenes are built by hand; expected values are worked out from the rule text."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from afsp.decision import (
    DecisionRequest,
    DrivePlan,
    LLMDecisionMaker,
    PromptBuilder,
    RulesConfig,
    RulesDecisionMaker,
    Style,
    VerifyConfig,
    verify_plan,
)
from afsp.decision.prompts import load_examples, resolve_version, template_text
from afsp.decision.scene import Geometry, LaneModel, PerceivedObject, RoadContext, encounter
from afsp.perception import TopologyGraph, TopologyNode
from afsp.scenario import Directive, load_scenario

R, K, L = Directive.RIGHT, Directive.KEEP, Directive.LEFT
V = 4.2  # target = ego speed in every scene [m/s]


def node(forward: float, left: float, rel: float | None = None, category: str = "vehicle") -> TopologyNode:
    """An object at (forward, left) [m] of the ego centre with a relative speed [m/s] (None: at rest)."""
    return TopologyNode.from_polar(category, (400, 400, 600, 600), math.hypot(forward, left),
                                   math.atan2(left, forward), rel)


def request(*nodes: TopologyNode, lanes: int = 2, ego_lane: int = 1, goal_lane: int = 1,
            goal: float = 85.0) -> DecisionRequest:
    return DecisionRequest(topology=TopologyGraph(nodes=nodes), ego_lane=ego_lane, lanes=lanes, lane_width=3.0,
                           goal_lane=goal_lane, goal_distance=goal, target_speed=V, ego_speed=V)


def decide(*nodes: TopologyNode, config: RulesConfig | None = None, **road):
    return RulesDecisionMaker(config).decide(request(*nodes, **road))


# Lane 1 is the ego lane, lane 0 its right neighbour (3 m to the right).
SLOW_LEAD = node(20.0, 0.0, 2.5 - V)  # 2.5 m/s over the ground, 20 m ahead


# ---- the predicted lane model ----

def test_a_slow_lead_occupies_the_stretch_where_the_ego_catches_up():
    # h_behind = 4.5/2 + 5/2 + 1 + 1.5 s * 4.2 = 12.05, h_ahead = 2.25 + 2.5 + 1 + 1.0 s * 2.5 = 8.25,
    # k = 4.2 / (4.2 - 2.5): ego positions k * (20 - 12.05, 20 + 8.25).
    model = LaneModel(request(SLOW_LEAD).topology, request(SLOW_LEAD).road())
    lead = model.objects[0]
    assert lead.speed == pytest.approx(2.5)
    k = 4.2 / 1.7
    assert model.span(lead) == pytest.approx((k * 7.95, k * 28.25), abs=1e-9)
    assert model.free[1][0] == pytest.approx((-math.inf, k * 7.95))


def test_a_car_met_beyond_the_prediction_horizon_occupies_nothing():
    # The slow lead is met from k * 7.95 = 19.6 m on, at 4.2 m/s after 4.7 s: within 8 s, beyond 4 s.
    for horizon, met in ((8.0, True), (4.0, False)):
        road = request(SLOW_LEAD).road()
        model = LaneModel(request(SLOW_LEAD).topology, road, Geometry(prediction_horizon=horizon))
        assert (model.span(model.objects[0]) is not None) == met
    # Objects at rest are not predicted: a horizon does not hide them.
    static = node(60.0, 0.0)
    model = LaneModel(request(static).topology, request(static).road(), Geometry(prediction_horizon=1.0))
    assert model.span(model.objects[0]) == pytest.approx((60.0 - 5.75, 60.0 + 5.75))


def test_a_car_met_beyond_the_prediction_horizon_is_not_passed_either():
    # With 4 s (16.8 m of ego travel) the slow lead, reached from k * 14.25 = 35 m on, occupies nothing: keep the
    # lane. It is level with the ego only from k * (20 - 2.25) = 43.9 m on, beyond the horizon too, so the plan's
    # lateral clearance is not the -1.9 m of driving through it (which would make the style conservative).
    short = RulesConfig(geometry=Geometry(prediction_horizon=4.0))
    plan = decide(SLOW_LEAD, config=short).plan
    assert plan.directives == (K,) and plan.style is Style.NORMAL
    model = LaneModel(request(SLOW_LEAD).topology, request(SLOW_LEAD).road(), short.geometry)
    assert model.lateral_clearance(1, 0.0, 85.0) == math.inf


def test_objects_at_rest_keep_the_static_span_and_time_gaps_do_not_apply():
    static = node(20.0, 0.0)
    model = LaneModel(request(static).topology, request(static).road())
    assert model.span(model.objects[0]) == pytest.approx((20.0 - 5.75, 20.0 + 5.75))
    assert not model.moving


@settings(max_examples=300, deadline=None)
@given(st.floats(-60, 60), st.floats(0, 12), st.floats(0.5, 12), st.floats(0.5, 20), st.floats(0.5, 20),
       st.floats(0, 40))
def test_encounter_is_the_set_of_ego_positions_in_conflict(s, v_obj, v_ego, behind, ahead, t):
    """Brute force: at time t the ego is at v_ego*t, the object at s + v_obj*t; they conflict when the offset
    lies in (-behind, ahead). encounter() must give exactly those ego positions."""
    obj = PerceivedObject(0, "vehicle", s, 0.0, 4.5, 1.8, abs(s), 0.0, (0,), 0, v_obj)
    road = RoadContext(ego_lane=0, lanes=1, lane_width=3.0, goal_lane=0, goal_distance=100.0, ego_speed=v_ego,
                       plan_speed=v_ego)
    offset = v_ego * t - (s + v_obj * t)
    if min(abs(offset + behind), abs(offset - ahead)) < 1e-6 or abs(v_ego - v_obj) < 1e-5:
        return  # on the boundary, or the degenerate same-speed case covered below
    conflict = -behind < offset < ahead
    span = encounter(obj, road, behind, ahead)
    x = v_ego * t
    assert conflict == (span is not None and span[0] < x < span[1])


def test_at_the_ego_speed_an_object_is_met_only_if_already_too_close():
    road = RoadContext(ego_lane=0, lanes=1, lane_width=3.0, goal_lane=0, goal_distance=100.0, ego_speed=V,
                       plan_speed=V)
    near = PerceivedObject(0, "vehicle", 10.0, 0.0, 4.5, 1.8, 10.0, 0.0, (0,), 0, V)
    far = PerceivedObject(0, "vehicle", 30.0, 0.0, 4.5, 1.8, 30.0, 0.0, (0,), 0, V)
    assert encounter(near, road, 12.0, 8.0) == (-math.inf, math.inf)
    assert encounter(far, road, 12.0, 8.0) is None


# ---- overtake or follow (rules) ----

def test_slow_lead_and_a_free_neighbour_lane_overtake():
    result = decide(SLOW_LEAD)
    assert result.plan.directives == (R, K, L)
    assert result.verification.status.value == "verified"
    assert "moving at 2.5 m/s" in result.plan.reasoning and "1.7 m/s below" in result.plan.reasoning


def test_a_car_closing_from_behind_with_a_small_rear_time_gap_makes_the_ego_follow():
    # 6 m/s, 10 m behind in lane 0: bumper gap 10 - 2.25 - 2.5 = 5.25 m, 5.25 / 6 = 0.9 s < 1.0 s.
    closing = node(-10.0, -3.0, 6.0 - V)
    off = RulesConfig(faster_lane_gain=math.inf)
    result = decide(SLOW_LEAD, closing, config=off)
    assert result.plan.directives == (K,)
    assert "rear 0.9 s" in result.plan.reasoning and "follow the vehicle ahead" in result.plan.reasoning
    # With the speed incentive the follow decision lets it pass and then moves into lane 0, which has nothing
    # ahead (its speed is the target's, 1.7 m/s above the lead's): a KEEP, then the change.
    result = decide(SLOW_LEAD, closing)
    assert result.plan.directives == (K, R) and "lane 0 is faster" in result.plan.reasoning


def test_a_slower_car_behind_in_the_neighbour_lane_does_not_stop_the_overtake():
    assert decide(SLOW_LEAD, node(-10.0, -3.0, 2.0 - V)).plan.directives == (R, K, L)


def test_the_same_scene_at_rest_is_decided_as_a_static_scene():
    # Without speeds the car behind is ignored (it lies behind) and the lead is a parked car: pass it.
    static = decide(node(20.0, 0.0), node(-10.0, -3.0))
    assert static.plan.directives == (R, K, L) and "moving" not in static.plan.reasoning


@pytest.mark.parametrize("lead_speed", [V, 3.9, 5.0])
def test_a_lead_at_the_target_speed_or_within_the_follow_margin_is_followed(lead_speed):
    result = decide(node(20.0, 0.0, lead_speed - V))
    assert result.plan.directives == (K,) and result.plan.style is Style.NORMAL
    assert result.verification.status.value == "verified"


# ---- behind the ego's own lead, closer than the headway ----
# h_behind with the headway: 2.25 + 2.5 + 1 + 1.5 s * 4.2 = 12.05 m; without it 5.75 m.

@pytest.mark.parametrize("lead_speed", [V, 3.9, 5.0])
def test_a_followed_lead_closer_than_the_headway_is_followed_with_the_full_margins(lead_speed):
    # 9 m ahead: inside the 12.05 m headway, clear of the 5.75 m gap. The ego drops back to the headway; that is
    # following, not a reason for reduced margins and the conservative style.
    result = decide(node(9.0, 0.0, lead_speed - V))
    assert result.plan.directives == (K,) and result.plan.style is Style.NORMAL
    assert "reduced margins" not in result.plan.reasoning
    assert result.verification.status.value == "verified"


def test_a_slow_lead_closer_than_the_headway_is_overtaken_at_once():
    # 10 m ahead at 2.5 m/s: k = 4.2 / 1.7; it is reached at k * (10 - 5.75) = 10.5 m, past the 6 m a change
    # needs, so the ego lane stays free for one change: RIGHT now (no KEEP first), then back.
    lead = node(10.0, 0.0, 2.5 - V)
    model = LaneModel(request(lead).topology, request(lead).road())
    k = 4.2 / 1.7
    assert model.span(model.objects[0], lane=1) == pytest.approx((6.0, k * (10.0 + 8.25)), abs=1e-9)
    result = decide(lead)
    assert result.plan.directives == (R, K, L) and result.plan.style is Style.NORMAL
    assert result.verification.status.value == "verified"


def test_a_slow_lead_reached_within_one_change_length_is_followed():
    # 7 m ahead: reached at k * (7 - 5.75) = 3.1 m, before a 6 m change ends: no overtake; the ego follows it
    # (in the follow model it is reached only if closer than 5.75 m).
    lead = node(7.0, 0.0, 2.5 - V)
    model = LaneModel(request(lead).topology, request(lead).road())
    span = model.span(model.objects[0], lane=1)
    assert span[0] == pytest.approx(4.2 / 1.7 * 1.25)
    plan = decide(lead, config=RulesConfig(faster_lane_gain=math.inf)).plan
    assert plan.directives == (K,) and "follow the vehicle ahead" in plan.reasoning
    assert "reduced margins" not in plan.reasoning
    # The speed incentive: behind it (at its speed) the ego can still move into lane 0, free at the target
    # speed, and return in a later plan, since the goal 85 m ahead lies beyond the 8 s horizon.
    plan = decide(lead).plan
    assert plan.directives[-1] is R and "lane 0 is faster" in plan.reasoning
    assert "reduced margins" not in plan.reasoning


def test_a_slow_lead_outside_the_headway_keeps_its_full_span_in_the_own_lane():
    # 20 m ahead: the headway begins at k * 7.95 = 19.6 m > 6 m, nothing changes (the overtake test above).
    model = LaneModel(request(SLOW_LEAD).topology, request(SLOW_LEAD).road())
    assert model.span(model.objects[0], lane=1) == model.span(model.objects[0])


# ---- a goal beyond the prediction horizon ----
# Ego in lane 0, goal lane 1 (to its left); a car beside it in lane 1 at the ego's speed closes lane 1 for good.

def goal_left(*nodes: TopologyNode, goal: float) -> DecisionRequest:
    return DecisionRequest(topology=TopologyGraph(nodes=nodes), ego_lane=0, lanes=2, lane_width=3.0,
                           goal_lane=1, goal_distance=goal, target_speed=V, ego_speed=V)


BESIDE = node(2.0, 3.0, 0.0)


def test_a_goal_lane_closed_now_is_left_to_a_later_plan_when_the_goal_is_beyond_the_horizon():
    # 200 m at 4.2 m/s is 48 s, beyond the 8 s horizon: keep lane 0 with the full margins, return later.
    result = RulesDecisionMaker().decide(goal_left(BESIDE, goal=200.0))
    assert result.plan.directives == (K,) and result.plan.style is Style.NORMAL
    assert "return in a later plan" in result.plan.reasoning
    assert result.verification.status.value == "verified"


def test_within_the_horizon_the_goal_lane_is_still_required():
    # 30 m is 7.1 s: the goal lane must be reached, and it cannot be: keep the lane and slow down.
    result = RulesDecisionMaker().decide(goal_left(BESIDE, goal=30.0))
    assert result.plan.style is Style.CONSERVATIVE and "No lane-level path" in result.plan.reasoning


def test_a_path_into_the_goal_lane_still_goes_first_when_there_is_one():
    # Lane 1 has a car 40 m ahead at the ego's speed (never met): the change to the goal lane is taken.
    plan = RulesDecisionMaker().decide(goal_left(node(40.0, 3.0, 0.0), goal=200.0)).plan
    assert plan.directives[-1] is L and "later plan" not in plan.reasoning
    # The same road at rest (no motion, no horizon) is the static model: it reaches the goal lane as well.
    assert RulesDecisionMaker().decide(goal_left(node(40.0, 3.0), goal=200.0)).plan.directives[-1] is L


def test_the_follow_margin_is_a_named_option():
    # 0.7 m/s below the target: met over k * (7.95, 29.25) with k = 4.2 / 0.7 = 6, i.e. 47.7 to 175.5 m, from
    # 11.4 s on: beyond the default 8 s horizon, so these checks look to the goal.
    lead = node(20.0, 0.0, 3.5 - V)
    far = RulesConfig(geometry=Geometry(prediction_horizon=math.inf))
    # The change can wait (latest start 41.7 m >= keep_lead 20 m): a KEEP first.
    assert decide(lead, config=far, goal=200.0).plan.directives == (K, R, K, L)
    assert decide(lead, config=far, goal=85.0).plan.directives == (K,)  # no return to the goal lane before 85 m
    wide = RulesConfig(geometry=Geometry(follow_margin=1.0, prediction_horizon=math.inf))
    assert decide(lead, config=wide, goal=200.0).plan.directives == (K,)
    # With the default 8 s horizon nothing is met yet: keep the lane, a later plan decides.
    assert decide(lead, goal=200.0).plan.directives == (K,)


def test_the_rear_time_gap_is_a_named_option():
    # A car 7 m behind in lane 0 at the ego's speed keeps its offset: it blocks lane 0 for good when
    # 7 < 5.75 + rear_time_gap * 4.2, i.e. with the default 1.0 s (9.95 m), not with 0.2 s (6.59 m).
    beside = node(-7.0, -3.0, 0.0)
    assert decide(SLOW_LEAD, beside).plan.directives == (K,)
    short = RulesConfig(geometry=Geometry(rear_time_gap=0.2))
    assert decide(SLOW_LEAD, beside, config=short).plan.directives == (R, K, L)


# ---- verification at the predicted times ----

def verify(directives, *nodes, style=Style.NORMAL, relaxed=False, **road):
    """Verification with the full margins only (``relaxed``: with the default reduced ones as a second try)."""
    req = request(*nodes, **road)
    speed = {"normal": V, "conservative": 0.75 * V}[style.value]
    config = VerifyConfig() if relaxed else VerifyConfig(relaxed=None)
    return verify_plan(DrivePlan(directives=directives, style=style, reference_speed=speed), req.topology,
                       req.road(), req.target_speed, config=config)


GOAL_RIGHT = {"goal_lane": 0, "goal": 30.0}  # the change to lane 0 must happen before 30 m


def test_a_change_behind_a_car_at_the_ego_speed_needs_the_front_time_gap():
    # 10 m ahead in lane 0: bumper gap 5.25 m = 1.25 s at 4.2 m/s, below 1.5 s, and it stays so.
    assert verify((R,), node(10.0, -3.0), **GOAL_RIGHT).report.status.value == "verified"  # at rest: pass it
    same = verify((R,), node(10.0, -3.0, 0.0), **GOAL_RIGHT)
    assert same.rejected and "RIGHT #1" in same.report.reasons[0]
    # At 5.5 m/s it pulls away: offset -10 - 1.3 t reaches -12.05 at t = 1.58 s, ego at 6.6 m.
    assert verify((R,), node(10.0, -3.0, 1.3), **GOAL_RIGHT).report.status.value == "verified"
    # The reduced margins (1.0 s: 3.5 + 4.2 = 7.7 m < 10 m) accept it, driven conservatively.
    reduced = verify((R,), node(10.0, -3.0, 0.0), relaxed=True, **GOAL_RIGHT)
    assert reduced.report.status.value == "repaired" and reduced.plan.style is Style.CONSERVATIVE


def test_a_change_in_front_of_a_car_closing_from_behind_is_rejected():
    assert verify((R,), node(-10.0, -3.0), **GOAL_RIGHT).report.status.value == "verified"
    closing = verify((R,), node(-10.0, -3.0, 6.0 - V), **GOAL_RIGHT)
    assert closing.rejected
    assert verify((R,), node(-10.0, -3.0, 6.0 - V), relaxed=True, **GOAL_RIGHT).rejected


def test_verification_predicts_with_the_plans_own_speed():
    # A car 10 m ahead in lane 0 at 4.2 m/s: a conservative ego (3.15 m/s) falls back behind it and the front
    # gap 10 - 5.75 + 1.05 t reaches 1.5 s * 3.15 = 4.725 m at t = 0.45 s (ego at 1.4 m); at 4.2 m/s never.
    ahead = node(10.0, -3.0, 0.0)
    assert verify((R,), ahead, style=Style.CONSERVATIVE, **GOAL_RIGHT).report.status.value == "verified"
    assert verify((R,), ahead, style=Style.NORMAL, **GOAL_RIGHT).rejected


def test_keeping_behind_a_slow_lead_is_a_verified_plan():
    assert verify((K,), SLOW_LEAD).report.status.value == "verified"


# ---- the v2 prompt ----

def test_auto_asks_static_scenes_with_the_papers_prompt_unchanged():
    static = DecisionRequest.from_scenario(load_scenario("paper-s1"))
    assert resolve_version("auto", static) == "v1"
    assert PromptBuilder().build(static).messages == PromptBuilder("v1").build(static).messages
    assert PromptBuilder().build(static).version == "v1"


def test_auto_asks_moving_scenes_with_v3_that_explains_the_speeds():
    moving = request(SLOW_LEAD, node(-10.0, -3.0, 1.8))
    prompt = PromptBuilder().build(moving)
    assert prompt.version == "v3"
    system, last = prompt.messages[0]["content"], prompt.messages[-1]["content"]
    assert "1.5 s" in system and "closing from behind" in system and "driving planner" in system
    assert "at 4.2 m/s" in last and "speed: -1.7 m/s" in last and "relative to the ego" in last
    examples = [m["content"] for m in prompt.messages[1:-1] if m["role"] == "user"]
    assert examples and all("speed: " in e for e in examples)


def test_old_versions_stay_selectable_and_v2_inherits_what_it_does_not_redefine():
    moving = request(SLOW_LEAD)
    prompt = PromptBuilder("v1").build(moving)
    assert prompt.version == "v1" and "The ego is in lane 1." in prompt.messages[-1]["content"]
    for part in ("role.txt", "format_text.txt", "format_json.txt", "repair.txt"):
        assert template_text("v2", part) == template_text("v1", part)
    assert template_text("v2", "cot.txt") != template_text("v1", "cot.txt")
    with pytest.raises(ValueError, match="no template file prompts/v9_role.txt"):
        PromptBuilder("v9")


@pytest.mark.parametrize("version", ["v2", "v3"])
def test_motion_examples_come_from_moving_traffic_and_carry_the_rules_plans(version):
    examples = load_examples(version)
    moving = [e for e in examples if any(n.moving for n in e.request.topology.nodes)]
    assert len(moving) >= 3
    plans = {e.plan.directives for e in moving}
    assert (K,) in plans and any(len(p) > 1 for p in plans)  # both follow and overtake are shown
    for example in examples:
        derived = RulesDecisionMaker().plan(example.request)
        assert (derived.directives, derived.style) == (example.plan.directives, example.plan.style)


def test_v3_adds_the_speed_incentive_to_v2_and_shows_it_among_the_examples_asked():
    # v3 is v2 plus the follow decision's faster lane: its own chain of thought and examples, v2's request.
    assert template_text("v3", "request.txt") == template_text("v2", "request.txt")
    cot = template_text("v3", "cot.txt")
    assert "1 m/s faster" in cot and "1 m/s faster" not in template_text("v2", "cot.txt")
    # The incentive's example is a follow decision that changes lanes: no lane has the gaps to overtake the
    # lead, and without the incentive the same scene is a plain follow.
    off = RulesDecisionMaker(RulesConfig(faster_lane_gain=math.inf))
    shown = load_examples("v3")[:PromptBuilder().n_examples]
    incentive = [e for e in shown if e.plan.directives != off.plan(e.request).directives]
    assert len(incentive) == 1 and "is faster: move there and follow" in incentive[0].plan.reasoning
    # v2 stays selectable and asks as it did.
    moving = request(SLOW_LEAD)
    assert PromptBuilder("v2").build(moving).version == "v2"
    assert "1 m/s faster" not in PromptBuilder("v2").build(moving).messages[0]["content"]
    assert "1 m/s faster" in PromptBuilder().build(moving).messages[0]["content"]


class OneAnswer:
    name = "scripted"
    model = "m"

    def __init__(self) -> None:
        self.seen: list[list[dict[str, str]]] = []

    def complete(self, messages, *, json_mode=False, sample=0, **_):
        from afsp.decision import ChatReply

        self.seen.append(messages)
        return ChatReply(text="Reasoning: r\nDrive Plan: [KEEP]\nDrive Style: Normal", latency_s=0.0, model="m")


def test_the_llm_maker_records_the_version_it_asked_with():
    chat = OneAnswer()
    result = LLMDecisionMaker(chat).decide(request(SLOW_LEAD))
    assert result.prompt_version == "v3" and result.source == "llm"
    assert result.verification.status.value == "verified"  # following the slow lead is a safe plan
    assert LLMDecisionMaker(chat).decide(DecisionRequest.from_scenario(load_scenario("paper-s1"))
                                          ).prompt_version == "v1"


# ---- robustness on random moving scenes ----

moving_nodes = st.builds(node, st.floats(-60, 90), st.floats(-7, 7), st.none() | st.floats(-10, 10))


@settings(max_examples=120, deadline=None)
@given(st.lists(moving_nodes, max_size=8), st.integers(2, 4), st.data())
def test_random_moving_scenes_always_get_a_plan_and_static_ones_ignore_the_motion_code(nodes, lanes, data):
    ego_lane = data.draw(st.integers(0, lanes - 1))
    goal_lane = data.draw(st.integers(0, lanes - 1))
    req = request(*nodes, lanes=lanes, ego_lane=ego_lane, goal_lane=goal_lane)
    result = RulesDecisionMaker().decide(req)
    assert 1 <= len(result.plan.directives) <= 6
    assert result.plan.reasoning.startswith("Objects:")
    # Dropping every speed gives the static scene: no motion words, and the ego speed plays no part.
    static_nodes = tuple(n.model_copy(update={"speed": None}) for n in nodes)
    static = request(*static_nodes, lanes=lanes, ego_lane=ego_lane, goal_lane=goal_lane)
    plan = RulesDecisionMaker().plan(static)
    assert "moving" not in plan.reasoning and "Time gaps" not in plan.reasoning
    assert RulesDecisionMaker().plan(static.model_copy(update={"ego_speed": 0.0})) == plan


# ---- a lead stopped in the lane ----

def test_the_follow_model_does_not_follow_a_car_stopped_in_the_lane():
    # Stopped 20 m ahead (ground speed 0 < 0.5 m/s): in the follow model it occupies the ego lane as a parked car
    # would, from 20 - (2.25 + 2.5 + 1) = 14.25 m to 20 + 5.75 = 25.75 m (k = 1; no headway, as when followed).
    stopped = request(node(20.0, 0.0, -V))
    lane = LaneModel(stopped.topology, stopped.road(), follow=True).free[1]
    assert lane[0][1] == pytest.approx(14.25) and lane[1][0] == pytest.approx(25.75)
    # A lead still moving at 3 m/s is followed: the ego lane is free to the goal.
    moving = request(node(20.0, 0.0, 3.0 - V))
    assert LaneModel(moving.topology, moving.road(), follow=True).free[1] == [(-math.inf, math.inf)]


def test_behind_a_stopped_car_the_decision_is_no_plain_follow():
    # The neighbour lane's rear gap (a 6 m/s car 10 m behind: 0.9 s < 1.0 s) rules out a change at the full
    # margins; the follow model used to "follow" the stopped car (KEEP, normal style: standing behind it).
    result = decide(node(20.0, 0.0, -V), node(-10.0, -3.0, 6.0 - V))
    assert result.plan.directives != (K,) or result.plan.style is Style.CONSERVATIVE


# ---- the follow decision's speed incentive (RulesConfig.faster_lane_gain) ----
# Three lanes, 3 m wide, ego in lane 1; the goal 200 m ahead lies beyond the 8 s horizon (33.6 m at 4.2 m/s).
# Each neighbour has a car 13 m ahead: in the overtake model it is reached at once (13 m is inside the
# 12.05 m + change length it needs), so no lane has the gaps to overtake; in the follow model it is followed
# (13 m > the 12.05 m headway), so either change can be made behind it.

def three_lanes(*nodes: TopologyNode, ego_lane: int = 1) -> DecisionRequest:
    return DecisionRequest(topology=TopologyGraph(nodes=nodes), ego_lane=ego_lane, lanes=3, lane_width=3.0,
                           goal_lane=1, goal_distance=200.0, target_speed=V, ego_speed=V)


def test_the_follow_decision_moves_behind_a_car_at_least_the_gain_faster():
    own, left, right = node(20.0, 0.0, 2.5 - V), node(13.0, 3.0, 3.5 - V), node(13.0, -3.0, 2.5 - V)
    plan = RulesDecisionMaker().decide(three_lanes(own, left, right)).plan
    # Lane 2 ahead moves at 3.5 m/s, the ego lane at 2.5: 1.0 m/s faster, the default gain. The change can
    # start anywhere (latest start beyond keep_lead): a KEEP first.
    assert plan.directives == (K, L)
    assert "lane 2 3.5 m/s" in plan.reasoning and "lane 2 is faster" in plan.reasoning
    # Turned off, or with a gain the 1.0 m/s does not reach: stay behind the own lead.
    off = RulesConfig(faster_lane_gain=math.inf)
    assert RulesDecisionMaker(off).decide(three_lanes(own, left, right)).plan.directives == (K,)
    high = RulesConfig(faster_lane_gain=1.5)
    assert RulesDecisionMaker(high).decide(three_lanes(own, left, right)).plan.directives == (K,)


def test_the_follow_decision_does_not_return_to_a_goal_lane_the_gain_slower():
    # Ego in lane 2 behind a 3.5 m/s car; goal lane 1 has a 2.5 m/s car 13 m ahead (1.0 m/s slower).
    own, goal_lane_car = node(13.0, 0.0, 3.5 - V), node(13.0, -3.0, 2.5 - V)
    plan = RulesDecisionMaker().decide(three_lanes(own, goal_lane_car, ego_lane=2)).plan
    assert plan.directives == (K,) and "return in a later plan" in plan.reasoning
    # Without the incentive the goal lane comes first, slower or not.
    off = RulesConfig(faster_lane_gain=math.inf)
    back = RulesDecisionMaker(off).decide(three_lanes(own, goal_lane_car, ego_lane=2)).plan
    assert back.directives[-1] is R


def test_no_keep_before_a_change_the_ego_is_already_driving():
    # The named-option scene above: (K, R, K, L) with the ego on its lane centre. Half a metre to the right of it
    # (17 % of a lane) and heading right, the first change is under way: no KEEP before it.
    lead = node(20.0, 0.5, 3.5 - V)
    far = RulesConfig(geometry=Geometry(prediction_horizon=math.inf))
    moving = DecisionRequest(topology=TopologyGraph(nodes=(lead,)), ego_lane=1, lanes=2, lane_width=3.0,
                             goal_lane=1, goal_distance=200.0, target_speed=V, ego_speed=V, ego_offset=-0.5,
                             ego_heading=-0.01)
    assert RulesDecisionMaker(far).decide(moving).plan.directives == (R, K, L)
    # Heading back to the centre it is not changing lanes: the KEEP stays.
    back = moving.model_copy(update={"ego_heading": 0.01})
    assert RulesDecisionMaker(far).decide(back).plan.directives == (K, R, K, L)
