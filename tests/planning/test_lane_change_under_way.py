"""Re-planning while the ego changes lanes: the plan continues the change from where the ego is on it.

Expectations come from the quintic step the docs define, S(ξ) = 10ξ³ − 15ξ⁴ + 6ξ⁵ over D = D₀ at the speed
(docs/planner.md): a car on the step is W·S(ξ) across with heading atan(W·S'(ξ)/D), computed here by hand.
"""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.optimize import brentq

from afsp.planning import LaneGrid, Move, SemanticCosts, lane_sequence_reference, plan_scenario
from afsp.planning.reference import lane_change_under_way
from afsp.planning.scenario_plan import Tracking, ego_lane_change
from afsp.planning.semantic_astar import LaneChangeUnderWay
from afsp.scenario import Directive, VehicleState, load_scenario
from afsp.scenario.model import Obstacle
from afsp.stacks.observation import tracking_of


def step(xi: float) -> tuple[float, float]:
    """S(ξ), S'(ξ)."""
    return 10 * xi**3 - 15 * xi**4 + 6 * xi**5, 30 * xi**2 * (1 - xi) ** 2


def length(width: float, speed: float) -> float:
    """D₀ = sqrt((10/√3)·W/κ_max) with κ_max = min(2/v², 0.2)."""
    return math.sqrt(10 / math.sqrt(3) * width / min(2.0 / speed**2, 0.2))


@given(st.floats(0.2, 0.499), st.sampled_from([3.0, 4.0]), st.sampled_from([4.2, 12.0, 25.0]),
       st.sampled_from([1, -1]))
def test_a_car_on_the_step_is_found_where_it_is_on_it(xi, width, speed, side):
    s, ds = step(xi)
    heading = side * math.atan(width * ds / length(width, speed))
    done = lane_change_under_way(side * width * s, heading, width, speed)
    assert done == pytest.approx(xi, abs=1e-6)


@pytest.mark.parametrize(("offset", "heading", "why"), [
    (0.1, 0.05, "5 % of a lane is tracking error"),
    (0.8, -0.05, "heading back to the lane centre: finishing a change into this lane"),
    (0.8, 0.0, "parallel to the lane"),
    (0.8, 0.003, "far flatter than the step there"),
    (2.1, 0.05, "past half a lane: in the next lane already"),
])
def test_a_car_that_is_not_changing_lanes_is_not_taken_for_one(offset, heading, why):
    assert lane_change_under_way(offset, heading, 4.0, 25.0) is None, why


def test_the_under_way_fraction_is_checked():
    with pytest.raises(ValueError, match="done"):
        LaneChangeUnderWay(Move.FL, 0.5)
    with pytest.raises(ValueError, match="FL or FR"):
        LaneChangeUnderWay(Move.F, 0.2)


def highway_grid(rows: int = 40) -> LaneGrid:
    return LaneGrid(rows=rows, lanes=3, cell_length=12.5, lane_width=4.0, origin_x=100.0, lateral_offset=0.0,
                    start=(0, 0), goal=(rows - 1, 1), blocked=np.zeros((rows, 3), dtype=bool), obstacles=(),
                    inflated=(), ego_half_width=1.0, cell_clearance=np.full((rows, 3), 5.0))


@pytest.mark.parametrize("xi", [0.15, 0.3, 0.45])
def test_the_continued_step_passes_through_the_car_with_its_slope(xi):
    grid = highway_grid()
    d = length(4.0, 25.0)
    ref = lane_sequence_reference(grid, [0] * 3 + [1] * 37, 25.0, under_way=xi)
    s, ds = step(xi)
    assert np.interp(grid.origin_x, ref.x, ref.y) == pytest.approx(4.0 * s, abs=0.01)
    assert np.interp(grid.origin_x, ref.x, ref.heading) == pytest.approx(math.atan(4.0 * ds / d), abs=2e-3)
    # It ends in the new lane (1 - ξ) of a step later, never back at the old lane's centre ahead of the car.
    assert np.all(ref.y[ref.x >= grid.origin_x] >= 4.0 * s - 0.02)
    assert ref.y[ref.x >= grid.origin_x + (1.0 - xi) * d + 1.0].min() == pytest.approx(4.0, abs=1e-6)


def mid_change(xi: float, heading_scale: float = 1.0):
    """The 3-lane open road of the traffic scenes with the ego ξ of the way into a change to lane 1 at speed."""
    scenario = load_scenario("paper-s1")
    width, speed = scenario.road.lane_width, scenario.target_speed
    s, ds = step(xi)
    ego = scenario.ego.model_copy(update={
        "lane": 0, "y": width * s, "heading": heading_scale * math.atan(width * ds / length(width, speed)),
        "speed": speed})
    return scenario.with_changes(ego=ego, obstacles=(), guide=None,
                                 goal=scenario.goal.model_copy(update={"lane": 1}))


def test_a_plan_made_during_the_change_continues_it_from_the_car():
    scenario = mid_change(0.35)
    planned = plan_scenario(scenario)
    ref, ego = planned.reference, scenario.ego
    assert planned.result.moves[0] is Move.FL and planned.result.under_way == pytest.approx(0.35, abs=1e-6)
    assert np.interp(ego.x, ref.x, ref.y) == pytest.approx(ego.y, abs=0.01)
    assert np.interp(ego.x, ref.x, ref.heading) == pytest.approx(ego.heading, abs=0.01)


def test_a_car_only_drifting_off_centre_gets_a_plan_from_the_lane_centre():
    scenario = mid_change(0.35, heading_scale=0.1)
    planned = plan_scenario(scenario)
    ref = planned.reference
    assert planned.result.under_way == 0.0
    assert np.interp(scenario.ego.x, ref.x, ref.y) == pytest.approx(planned.grid.lane_y(0), abs=1e-6)


# ---- the reference the ego tracks (Tracking), and a change the directives ask for is continued ----

def test_a_reference_already_changing_lanes_is_continued_though_the_car_has_not_moved_yet():
    # The car is on its lane centre, heading straight; the reference it follows is 0.1 m to its left, heading
    # left: ξ = S⁻¹(0.1 / W) of the way through. Judged from the pose alone there is no change under way.
    scenario = mid_change(0.35).with_changes(
        ego=mid_change(0.35).ego.model_copy(update={"y": 0.0, "heading": 0.0}))
    grid = plan_scenario(scenario).grid
    assert ego_lane_change(scenario, grid, scenario.target_speed) is None
    tracked = ego_lane_change(scenario, grid, scenario.target_speed, tracking=Tracking(0.1, 0.01))
    width = scenario.road.lane_width
    expected = brentq(lambda xi: step(xi)[0] - 0.1 / width, 0.0, 0.5)
    assert tracked.move is Move.FL and tracked.done == pytest.approx(expected, abs=1e-6)
    # A reference heading back to the lane centre, or one within 0.5 % of a lane of it, is not changing lanes.
    assert ego_lane_change(scenario, grid, scenario.target_speed, tracking=Tracking(0.1, -0.01)) is None
    assert ego_lane_change(scenario, grid, scenario.target_speed, tracking=Tracking(0.004 * width, 0.01)) is None


def test_tracking_reads_the_reference_at_the_ego():
    grid = highway_grid()
    ref = lane_sequence_reference(grid, [0] * 3 + [1] * 37, 25.0)
    i = int(np.argmax(ref.y > 1.0))
    ego = VehicleState(x=float(ref.x[i]), y=0.4, psi=0.0, v=25.0)
    seen = tracking_of(ref, ego)
    assert seen.dy == pytest.approx(ref.y[i] - 0.4) and seen.heading == pytest.approx(ref.heading[i])
    assert tracking_of(ref, VehicleState(x=float(ref.x[0]) - 1.0, y=0.0, psi=0.0, v=25.0)) is None


def test_a_change_under_way_that_the_first_directive_asks_for_is_continued():
    # A 3-lane road at rest, goal lane 0, [LEFT]: every row in lane 1 pays the goal-lane deviation (0.05 W) and
    # the continued change's shorter chord costs more than a whole one, so with a small C_DELAY (0.05, the
    # refiner's lowest rung) steering the car back from 35 % into its change and changing a row later is the
    # cheaper path (it was the path before changes under way were continued).
    scenario = mid_change(0.35).with_changes(goal=mid_change(0.35).goal.model_copy(update={"lane": 0}))
    lazy = SemanticCosts(c_delay=0.05)
    planned = plan_scenario(scenario, (Directive.LEFT,), lazy)
    assert planned.result.moves[0] is Move.FL and planned.result.under_way == pytest.approx(0.35, abs=1e-6)
    # When the target lane is closed where the change would end, the change is left and a new one made later.
    blocked = scenario.with_changes(obstacles=(Obstacle(category="barrier", x=scenario.ego.x + 20.0, y=3.0,
                                                        length=30.0, width=1.0),))
    later = plan_scenario(blocked, (Directive.LEFT,), lazy)
    assert later.result.found and later.result.under_way == 0.0


def test_without_a_directive_for_it_the_change_under_way_stays_an_option():
    # The same car with [KEEP] alone, or a KEEP before the other way: the search may take it back.
    scenario = mid_change(0.35).with_changes(goal=mid_change(0.35).goal.model_copy(update={"lane": 0}))
    for directives in ((Directive.KEEP,), (Directive.KEEP, Directive.RIGHT)):
        planned = plan_scenario(scenario, directives, SemanticCosts(c_delay=0.05))
        assert planned.result.found and planned.result.under_way == 0.0, directives
        assert planned.result.directives == directives


def test_a_keep_before_the_change_under_way_was_driven_and_the_change_is_continued():
    # [KEEP, LEFT] while the car is 35 % into a change to the left: the KEEP came before the change began (the
    # decision re-planned while the change started), so the change is continued as for [LEFT]. Searched as given,
    # the KEEP steered the car back to its lane centre on every re-plan and the change was never driven.
    scenario = mid_change(0.35).with_changes(goal=mid_change(0.35).goal.model_copy(update={"lane": 0}))
    planned = plan_scenario(scenario, (Directive.KEEP, Directive.LEFT), SemanticCosts(c_delay=0.05))
    assert planned.result.complete and planned.result.directives == (Directive.LEFT,)
    assert planned.result.moves[0] is Move.FL and planned.result.under_way == pytest.approx(0.35, abs=1e-6)
    at_rest = plan_scenario(mid_change(0.0), (Directive.KEEP, Directive.LEFT), SemanticCosts(c_delay=0.05))
    assert at_rest.result.directives == (Directive.KEEP, Directive.LEFT) and at_rest.result.moves[0] is Move.F
