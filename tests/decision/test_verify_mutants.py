"""Plan verification on small hand-made roads: the cases the mutation run of issue #19 found unchecked.

Each road is built from objects placed at given (s, lane) positions, so that which lanes an object occupies and
where follows from the documented lane model (:mod:`afsp.decision.scene`: a vehicle 4.5 m long occupies its own
lane over s ± (2.25 + 2.5 + 1) m with the default margins; lanes 4 m wide, so it occupies only its own). The
expected verdicts and the objects the reasons name are worked out from that by hand.
"""

from __future__ import annotations

import math

import pytest

from afsp.decision import DrivePlan, Style, verify_plan
from afsp.decision.scene import Geometry, LaneModel, RoadContext
from afsp.decision.verify import VerifyConfig, sequence_problem
from afsp.perception.topology import TopologyGraph, TopologyNode
from afsp.scenario import Directive

R, K, L = Directive.RIGHT, Directive.KEEP, Directive.LEFT
W = 4.0
SPEED = 4.0
SPEEDS = {Style.CONSERVATIVE: 3.0, Style.NORMAL: 4.0, Style.AGGRESSIVE: 5.0}  # 0.75, 1, 1.25 x 4 m/s


def node(category: str, s: float, lane: int, ego_lane: int) -> TopologyNode:
    """An object centred s metres ahead on the centre of ``lane`` (the ego on the centre of ``ego_lane``)."""
    left = (lane - ego_lane) * W
    return TopologyNode.from_polar(category, (0, 0, 1, 1), math.hypot(s, left), math.atan2(left, s))


def road(ego_lane: int, lanes: int, goal_lane: int, goal_distance: float) -> RoadContext:
    return RoadContext(ego_lane=ego_lane, lanes=lanes, lane_width=W, goal_lane=goal_lane, goal_distance=goal_distance)


def topology(ego_lane: int, *objects: tuple[str, float, int]) -> TopologyGraph:
    return TopologyGraph(nodes=tuple(node(c, s, lane, ego_lane) for c, s, lane in objects))


def verify(directives, rd: RoadContext, topo: TopologyGraph, style=Style.NORMAL, config=None):
    plan = DrivePlan(directives=directives, style=style, reference_speed=SPEEDS[style])
    return verify_plan(plan, topo, rd, SPEED, config=config)


# -- the ego's own lane occupied where it stands ------------------------------------------------------------------

def test_an_ego_lane_occupied_at_the_start_names_the_object_that_occupies_it():
    # A vehicle 5.5 m behind in the ego lane reaches to s = -5.5 + 5.75 = 0.25 m: over the ego's position.
    rd = road(ego_lane=1, lanes=3, goal_lane=1, goal_distance=40.0)
    topo = topology(1, ("vehicle", -5.5, 1), ("vehicle", 12.0, 2))
    reason = sequence_problem(LaneModel(topo, rd), (K,))
    assert reason == "the ego lane 1 is occupied where the ego stands by the vehicle at 5.5 m, +180.0 deg"
    # With the reduced margins (ego reach 1 m, gap 0.25 m) it ends at -2 m: the plan is kept, driven carefully.
    outcome = verify((K,), rd, topo)
    assert outcome.report.reasons == (reason, "the plan passes only with the reduced margins")
    assert outcome.plan.style is Style.CONSERVATIVE


def test_an_ego_lane_occupied_at_the_start_by_an_object_ahead_names_it():
    rd = road(ego_lane=0, lanes=2, goal_lane=0, goal_distance=40.0)
    reason = sequence_problem(LaneModel(topology(0, ("vehicle", 3.0, 0)), rd), (K,))
    assert reason == "the ego lane 0 is occupied where the ego stands by the vehicle at 3.0 m, +0.0 deg"


# -- reasons when no object is to blame -----------------------------------------------------------------------------

def test_a_change_off_the_road_on_an_empty_road_fails_without_naming_an_object():
    # sequence_problem does not drop off-road moves (verify_plan does that first): here nothing is in the way,
    # the lane moved into just does not exist, so no object can be named.
    rd = road(ego_lane=1, lanes=2, goal_lane=1, goal_distance=40.0)
    reason = sequence_problem(LaneModel(TopologyGraph(), rd), (K, L))
    assert reason == "LEFT #2: no free stretch of 6 m in lanes 1 and 2 at the point of change"


def test_a_plan_that_reaches_the_goal_lane_only_past_the_goal_is_refused_without_naming_an_object():
    # The goal is 4 m ahead in lane 1; a change from lane 0 takes 6 m, so the ego arrives past it. Nothing blocks.
    rd = road(ego_lane=0, lanes=2, goal_lane=1, goal_distance=4.0)
    reason = sequence_problem(LaneModel(TopologyGraph(), rd), (L,))
    assert reason == "the plan ends in goal lane 1 before an object that blocks it short of the goal"


def test_the_nearest_object_named_is_one_in_the_two_lanes_of_the_change():
    # LEFT from lane 1 into lane 2: lane 2 is walled off by trucks (8 m long, 8 m apart, each occupying s ± 7.5 m)
    # up to s = 49.5 m, and lane 1 ends at a vehicle at 60 m (occupied from 54.25 m), so no 6 m stretch is free in
    # both. A pedestrian stands right at the ego in lane 0, nearer than anything else but in neither lane of the
    # change; the nearest object in them is the first truck, at s = 2 m, 4 m to the left: 4.5 m, 63.5 deg.
    rd = road(ego_lane=1, lanes=3, goal_lane=2, goal_distance=30.0)
    trucks = [("truck", s, 2) for s in (2.0, 10.0, 18.0, 26.0, 34.0, 42.0)]
    topo = topology(1, ("pedestrian", 0.5, 0), *trucks, ("vehicle", 60.0, 1))
    model = LaneModel(topo, rd)
    assert [o.lanes for o in model.objects] == [(0,)] + [(2,)] * 6 + [(1,)]
    reason = sequence_problem(model, (L,))
    assert reason.startswith("LEFT #1: no free stretch of 6 m in lanes 1 and 2 at the point of change")
    assert reason.endswith("(nearest: truck at 4.5 m, +63.5 deg)"), reason


# -- repairs: a single directive cannot be dropped, two can ---------------------------------------------------------

def test_the_only_directive_of_a_plan_is_never_dropped():
    # A LEFT that ends in the wrong lane: dropping it would leave no directive at all, which is no plan.
    rd = road(ego_lane=0, lanes=2, goal_lane=0, goal_distance=30.0)
    outcome = verify((L,), rd, TopologyGraph())
    assert outcome.rejected and outcome.plan.directives == (L,)
    assert outcome.report.reasons == ("the plan ends in lane 1, not in the goal lane 0",)


def test_one_of_two_directives_is_dropped_when_that_suffices():
    rd = road(ego_lane=0, lanes=2, goal_lane=0, goal_distance=30.0)
    outcome = verify((L, K), rd, TopologyGraph())
    assert outcome.report.status.value == "repaired" and outcome.plan.directives == (K,)
    (repair,) = outcome.report.repairs
    assert (repair.action, repair.index) == ("drop", 0)
    assert repair.reason.startswith("dropped LEFT #1: the plan ends in lane 1")


def test_a_swap_after_two_equal_directives_is_found():
    # Lanes 0..2, ego and goal in lanes 0 and 1, lane 2 walled off by trucks (8 m long, 8 m apart: their occupied
    # spans overlap) up to beyond the goal. LEFT, LEFT, RIGHT needs lane 2: it fails. No single drop ends in lane 1
    # ((L, R) ends in 0, (L, L) in 2); swapping #2 and #3 gives LEFT, RIGHT, LEFT through lanes 1, 0, 1, which
    # passes. The directives before the swapped pair are equal, and that must not hide the pair.
    rd = road(ego_lane=0, lanes=3, goal_lane=1, goal_distance=40.0)
    topo = topology(0, *[("truck", s, 2) for s in (4.0, 12.0, 20.0, 28.0, 36.0, 44.0, 52.0)])
    assert sequence_problem(LaneModel(topo, rd), (L, R, L)) is None
    outcome = verify((L, L, R), rd, topo)
    assert outcome.report.status.value == "repaired" and outcome.plan.directives == (L, R, L)
    (repair,) = outcome.report.repairs
    assert (repair.action, repair.index) == ("reorder", 1) and repair.reason.startswith("swapped #2 and #3: ")


# -- the aggressive style and high-risk objects ---------------------------------------------------------------------

def aggressive(topo: TopologyGraph, rd: RoadContext):
    return verify((K,), rd, topo, style=Style.AGGRESSIVE)


def test_an_object_ahead_in_another_lane_leaves_the_aggressive_style():
    rd = road(ego_lane=1, lanes=3, goal_lane=1, goal_distance=20.0)
    outcome = aggressive(topology(1, ("vehicle", 15.0, 0), ("vehicle", 15.0, 2)), rd)
    assert outcome.report.status.value == "verified" and outcome.plan.style is Style.AGGRESSIVE


@pytest.mark.parametrize(("s", "toned_down"), [(30.0, True), (29.5, True), (30.5, False)])
def test_an_object_in_the_ego_lane_up_to_the_high_risk_distance_rules_out_the_aggressive_style(s, toned_down):
    # The goal 20 m ahead lies before the object's occupied span (from s - 5.75 m), so KEEP reaches it.
    rd = road(ego_lane=1, lanes=3, goal_lane=1, goal_distance=20.0)
    outcome = aggressive(topology(1, ("vehicle", s, 1)), rd)
    assert not outcome.rejected
    if toned_down:
        assert outcome.plan.style is Style.NORMAL and outcome.plan.reference_speed == pytest.approx(4.0)
        (repair,) = outcome.report.repairs
        assert repair.action == "restyle" and f"vehicle at {s:.1f} m" in repair.reason
    else:
        assert outcome.report.status.value == "verified" and outcome.plan.style is Style.AGGRESSIVE


def test_the_high_risk_distance_is_the_configured_one():
    rd = road(ego_lane=1, lanes=3, goal_lane=1, goal_distance=20.0)
    topo = topology(1, ("vehicle", 40.0, 1))
    assert aggressive(topo, rd).plan.style is Style.AGGRESSIVE
    near = verify((K,), rd, topo, style=Style.AGGRESSIVE, config=VerifyConfig(high_risk_distance=45.0))
    assert near.plan.style is Style.NORMAL


def test_an_object_behind_in_the_ego_lane_leaves_the_aggressive_style():
    # 12 m behind: its occupied span ends at -6.25 m, clear of the ego, and it is not ahead.
    rd = road(ego_lane=1, lanes=3, goal_lane=1, goal_distance=20.0)
    assert aggressive(topology(1, ("vehicle", -12.0, 1)), rd).plan.style is Style.AGGRESSIVE


def test_with_a_point_ego_an_object_just_ahead_is_a_threat_though_it_does_not_block():
    # With no ego reach and no gap a pedestrian (0.8 m) 0.5 m ahead occupies [0.1, 0.9] m: the ego at s = 0 is
    # free, a 0.05 m lane change is possible right away, and the pedestrian is 0 <= s <= 30 m ahead.
    rd = road(ego_lane=0, lanes=2, goal_lane=1, goal_distance=20.0)
    config = VerifyConfig(geometry=Geometry(gap=0.0, ego_reach=0.0, change_length=0.05), relaxed=None)
    outcome = verify((L,), rd, topology(0, ("pedestrian", 0.5, 0)), style=Style.AGGRESSIVE, config=config)
    assert not outcome.rejected and outcome.plan.style is Style.NORMAL


def test_the_nearest_object_is_measured_from_the_point_the_change_starts_from():
    # LEFT, LEFT from lane 0: the first change ends 6 m ahead in lane 1; the second, into lane 2, fails (lane 2
    # walled off by trucks up to s = 61.5 m, lane 1 ends at a vehicle at 60 m, and lane 0 at one at 70 m, so
    # that lane 1 beyond its vehicle cannot be reached either). Nearest to s = 6 m is the truck at s = 6 (8 m to
    # the left: 10.0 m, 53.0 deg), not the one at s = -1, which is nearer to the ego's start.
    rd = road(ego_lane=0, lanes=3, goal_lane=2, goal_distance=30.0)
    trucks = [("truck", s, 2) for s in (-1.0, 6.0, 14.0, 22.0, 30.0, 38.0, 46.0, 54.0)]
    topo = topology(0, *trucks, ("vehicle", 60.0, 1), ("vehicle", 70.0, 0))
    reason = sequence_problem(LaneModel(topo, rd), (L, L))
    assert reason.startswith("LEFT #2: no free stretch of 6 m in lanes 1 and 2"), reason
    assert reason.endswith("(nearest: truck at 10.0 m, +53.0 deg)"), reason


def test_a_plan_whose_every_directive_leaves_the_road_is_rejected():
    # Nothing is left to drive once the off-road RIGHT is dropped, though KEEP would reach the goal here.
    rd = road(ego_lane=0, lanes=2, goal_lane=0, goal_distance=30.0)
    outcome = verify((R,), rd, TopologyGraph())
    assert outcome.rejected and outcome.plan.directives == (R,)
    assert outcome.report.reasons[-1] == "no directive is left"
    assert [(r.action, r.index) for r in outcome.report.repairs] == [("drop", 0)]


def test_a_repair_found_only_with_the_reduced_margins_says_so_and_is_driven_conservatively():
    # paper-s1 with no lane change possible under the normal margins (500 m needed) and the default margins as
    # the reduced ones: (K, L, R, K, L) needs its LEFT into the coned lane 2 dropped even then.
    from afsp.decision import DecisionRequest
    from afsp.scenario import load_scenario

    s1 = DecisionRequest.from_scenario(load_scenario("paper-s1"))
    plan = DrivePlan(directives=(K, L, R, K, L), style=Style.NORMAL, reference_speed=4.2)
    outcome = verify_plan(plan, s1.topology, s1.road(), s1.target_speed,
                          config=VerifyConfig(geometry=Geometry(change_length=500.0), relaxed=Geometry()))
    assert outcome.report.status.value == "repaired" and outcome.plan.directives == (K, R, K, L)
    problem = outcome.report.reasons[0]
    assert "no free stretch of 500 m" in problem
    assert outcome.report.reasons[1:] == ("the plan passes only with the reduced margins",)
    drop, restyle = outcome.report.repairs
    assert (drop.action, drop.index) == ("drop", 1) and drop.reason == f"dropped LEFT #2: {problem}"
    assert restyle.action == "restyle" and outcome.plan.style is Style.CONSERVATIVE
    assert outcome.plan.reference_speed == pytest.approx(0.75 * 4.2)
