"""What the search realizes is what the reference drives (issue 14, item 1)."""

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from afsp.planning import PlannerParams, ReferenceParams, SemanticCosts, plan_scenario
from afsp.planning.reference import drivable_speed, transition_length, transition_rows
from afsp.scenario import Directive, load_scenario
from afsp.scenario.generate import random_scenario

TOLERANCE = 0.02
"""[m] how close to a lane centre counts as being in that lane (samples are up to 0.5 m apart)."""


def lateral_at(ref, x: float) -> float:
    return float(np.interp(x, ref.x, ref.y))


def reaches(ref, y_target: float, x_from: float, x_to: float) -> bool:
    """Whether the reference's lateral position is at ``y_target`` somewhere in [x_from, x_to]."""
    inside = (ref.x >= x_from - 1e-9) & (ref.x <= x_to + 1e-9)
    return bool(np.any(np.abs(ref.y[inside] - y_target) <= TOLERANCE))


def test_transition_rows_cover_the_reference_step():
    # DESIGN §4: D₀ ≈ 12.4 m for 3 m lanes at 4.2 m/s, so a change over 3 m rows spans 5 of them (15 m).
    assert transition_length(3.0, 4.2) == pytest.approx(12.36, abs=0.01)
    assert transition_rows(3.0, 3.0, 4.2) == 5
    # At 1 m/s the vehicle bound (0.2 /m) limits the curvature: D₀ = sqrt(5.77 · 3 / 0.2) = 9.3 m: 4 rows of
    # 3 m, 2 rows of 5 m.
    assert transition_rows(3.0, 3.0, 1.0) == 4 and transition_rows(5.0, 3.0, 1.0) == 2
    # At 15 m/s: κ_max = 2/225, D₀ = sqrt(5.77 · 3 / (2/225)) = 44.1 m -> 15 rows (45 m).
    assert transition_rows(3.0, 3.0, 15.0) == 15
    # A gentler lateral-acceleration bound lengthens the change: D₀ = sqrt(5.77 · 3 · 4.2² / 1) = 17.5 m.
    assert transition_rows(3.0, 3.0, 4.2, ReferenceParams(max_lateral_accel=1.0)) == 6
    # 4 rows (12 m) are drivable up to v with 5.77 · 3 / 12² = 2 / v²; 3 rows (9 m) would need κ > 0.2 /m.
    assert drivable_speed(4, 3.0, 3.0) == pytest.approx(4.0777, abs=1e-4)
    assert drivable_speed(3, 3.0, 3.0) is None
    with pytest.raises(ValueError, match="speed"):
        transition_rows(3.0, 3.0, 0.0)
    with pytest.raises(ValueError, match="transition_rows"):
        PlannerParams(transition_rows=0)


@st.composite
def scenes(draw):
    lanes = draw(st.integers(2, 4))
    scenario = random_scenario(draw(st.integers(0, 10_000)), length=draw(st.sampled_from([70.0, 100.0, 130.0])),
                               lanes=lanes, n_obstacles=draw(st.integers(0, 6)))
    guide = tuple(draw(st.lists(st.sampled_from(list(Directive)), min_size=1, max_size=3)))
    theta = SemanticCosts(draw(st.sampled_from([-5.0, -2.0])), draw(st.sampled_from([1.0, 0.3])), 5.0, 0.8)
    speed = draw(st.floats(2.0, 9.0))
    return scenario, guide, theta, speed


@settings(max_examples=60, deadline=None)
@given(scenes())
def test_every_realized_directive_shows_in_the_reference(scene):
    scenario, guide, theta, speed = scene
    planned = plan_scenario(scenario, guide, theta, speed=speed)
    # The last resort (one-row moves where no drivable path exists at all) promises nothing; it says so.
    assume(planned.result.found and planned.result.speed is not None)
    grid, ref, result = planned.grid, planned.reference, planned.result
    half = 0.5 * ref.transition_length
    for r in result.realized:
        x_end, y_target = r.xy
        if r.directive is Directive.KEEP:
            assert abs(lateral_at(ref, x_end) - y_target) <= TOLERANCE
            continue
        # The realizing move starts one lane over, a whole span earlier; by the end of the span plus half a
        # transition the reference must have arrived in the target lane.
        span = result.params.transition_rows * grid.cell_length
        assert reaches(ref, y_target, x_end - span, x_end + half), (
            f"{r.directive.value} realized at x={x_end:.1f} never reaches y={y_target:.1f}")
    assert np.max(np.abs(ref.curvature)) <= ref.max_curvature * (1 + 1e-6)
    # No step had to be lengthened: the lane changes are as long as the reference's own D₀ at the speed the
    # plan is drivable at (the planned one, or lower where only shorter changes fit).
    assert result.speed <= speed
    assert math.isclose(ref.transition_length, transition_length(grid.lane_width, result.speed))


def test_one_row_moves_are_what_the_reference_could_not_drive():
    """The legacy move set (transition_rows=1) realizes RIGHT at step 0 on paper-s1; its reference never
    gets to lane 0 there. The default move set's reference does."""
    scenario = load_scenario("paper-s1")
    legacy = plan_scenario(scenario, params=PlannerParams(transition_rows=1))
    right = legacy.result.realized[0]
    assert right.directive is Directive.RIGHT and right.index == 0
    assert not reaches(legacy.reference, 0.0, 0.0, right.xy[0] + 0.5 * legacy.reference.transition_length)
    drivable = plan_scenario(scenario)
    right = drivable.result.realized[0]
    assert reaches(drivable.reference, 0.0, 0.0, right.xy[0])
