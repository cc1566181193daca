"""Acceptance judges what is driven: the smooth reference as well as the grid path (issue 14, item 3).

The references here are written by hand, so the expected clearances and trigger points are plain geometry.
"""

import numpy as np

from afsp.planning import ReferenceTrajectory, plan_scenario
from afsp.planning.refinement import build_feedback, judge
from afsp.scenario import Directive, load_scenario
from afsp.scenario.model import Obstacle

CAR = {"category": "vehicle", "length": 4.5, "width": 1.8}
"""A stopped car: its true footprint is 2.25 m long and 0.9 m wide either side of its centre."""


def scene(ego_lane: int, car_x: float, car_lane: int):
    base = load_scenario("paper-s1")
    return base.with_changes(obstacles=(Obstacle(x=car_x, lane=car_lane, **CAR),),
                             ego=base.ego.model_copy(update={"lane": ego_lane}),
                             goal=base.goal.model_copy(update={"lane": ego_lane}), guide=None)


def reference(x: np.ndarray, y: np.ndarray) -> ReferenceTrajectory:
    samples = np.column_stack([x, y, np.zeros_like(x), np.zeros_like(x), np.full_like(x, 4.2)])
    return ReferenceTrajectory(samples, max_curvature=0.11, transition_length=12.4)


def test_a_reference_passing_0_3_m_from_a_car_is_not_acceptable_though_the_grid_path_keeps_clear():
    scenario = scene(ego_lane=0, car_x=30.0, car_lane=1)
    planned = plan_scenario(scenario, vanilla=True)
    assert {j for _, j in planned.result.cells} == {0}
    x = np.arange(-5.0, 120.0, 0.5)
    # Lane 1's car spans y = 3 ± 0.9; a reference at y = 1.8 passes 3 - 0.9 - 1.8 = 0.3 m below it.
    drifting = reference(x, np.full_like(x, 1.8))
    feedback = build_feedback(planned.grid, planned.result, 1, reference=drifting)
    assert abs(feedback.min_clearance - 2.1) < 1e-6  # the grid path, lane 0 (y = 0): 3 - 0.9
    assert abs(feedback.reference_clearance - 0.3) < 1e-6
    verdict = judge(feedback)
    assert not verdict.acceptable and verdict.kinds() == {"clearance"}
    assert "reference clearance 0.30 m" in verdict.violations[0].message
    # The same through JSON, as the refiner's tools hand it on.
    assert judge(feedback.to_json()).kinds() == {"clearance"}
    # The reference the planner built for that path keeps the grid's clearance, and is acceptable.
    own = build_feedback(planned.grid, planned.result, 1, reference=planned.reference)
    assert abs(own.reference_clearance - 2.1) < 1e-6 and judge(own).acceptable


def test_a_pass_the_reference_completes_past_the_cars_rear_is_late():
    # The ego in lane 1 passes the car in lane 1 at x = 40 (rear 37.75) by the right.
    scenario = scene(ego_lane=1, car_x=40.0, car_lane=1)
    planned = plan_scenario(scenario, (Directive.RIGHT,))
    result = planned.result
    assert result.complete and planned.grid.goal[1] == 1
    grid_feedback = build_feedback(planned.grid, result, 1, reference=planned.reference)
    passing = grid_feedback.directives[0]
    assert passing.kind == "pass" and passing.distance >= 0.0
    # The planner's own reference is in lane 0 (y = 0) by the grid's trigger point: never later than it.
    assert passing.reference_distance >= passing.distance - 1e-9
    assert "late" not in judge(grid_feedback).kinds()
    x = np.arange(-5.0, 120.0, 0.5)
    # A reference that only gets down to y = 0 at x = 39.5, 1.75 m past the rear: a late pass.
    late = reference(x, np.interp(x, [27.5, 39.5], [3.0, 0.0]))
    feedback = build_feedback(planned.grid, result, 1, reference=late)
    assert abs(feedback.directives[0].reference_distance - (37.75 - 39.5)) < 1e-6
    verdict = judge(feedback)
    assert "late" in verdict.kinds()
    assert any("on the reference 1.8 m past the rear" in v.message for v in verdict.violations)
