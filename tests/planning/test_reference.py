"""Reference trajectories: curvature bound, sample spacing, lanes reached, continuity."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from afsp.planning import LaneGrid, ReferenceParams, lane_sequence_reference, reference_from_cells


def grid(rows: int = 30, lanes: int = 4, offset: float = 0.0) -> LaneGrid:
    return LaneGrid(rows=rows, lanes=lanes, cell_length=3.0, lane_width=3.0, origin_x=0.0, lateral_offset=offset,
                    start=(0, 1), goal=(rows - 1, 1), blocked=np.zeros((rows, lanes), dtype=bool), obstacles=(),
                    inflated=(), ego_half_width=1.0, cell_clearance=np.full((rows, lanes), 5.0))


def numeric_curvature(samples: np.ndarray) -> np.ndarray:
    x, y = samples[:, 0], samples[:, 1]
    dx, dy = np.gradient(x), np.gradient(y)
    ddx, ddy = np.gradient(dx), np.gradient(dy)
    return (dx * ddy - dy * ddx) / (dx**2 + dy**2) ** 1.5


def test_a_straight_path_is_the_lane_centre_at_the_target_speed():
    ref = lane_sequence_reference(grid(offset=0.5), [1] * 30, speed=4.2)
    assert np.allclose(ref.y, 3.5) and np.allclose(ref.heading, 0.0) and np.allclose(ref.curvature, 0.0)
    assert np.allclose(ref.speed, 4.2)
    assert ref.x[0] == pytest.approx(-5.0) and ref.x[-1] == pytest.approx(87.0 + 30.0)


def test_a_lane_change_reaches_the_new_lane_within_the_curvature_bound():
    lanes = [1] * 10 + [2] * 20
    ref = lane_sequence_reference(grid(), lanes, speed=4.2)
    bound = min(2.0 / 4.2**2, 0.2)
    assert ref.max_curvature == pytest.approx(bound)
    assert np.max(np.abs(ref.curvature)) <= bound * (1 + 1e-6)
    interior = slice(2, -2)
    assert np.max(np.abs(numeric_curvature(ref.as_array())[interior])) <= bound * 1.05
    # The change is centred on the grid move between x = 27 and x = 30.
    centre = 28.5
    assert ref.y[ref.x < centre - ref.transition_length / 2].max() == pytest.approx(3.0)
    assert ref.y[ref.x > centre + ref.transition_length / 2].min() == pytest.approx(6.0)
    assert np.interp(centre, ref.x, ref.y) == pytest.approx(4.5, abs=1e-3)


def test_a_short_visit_to_a_lane_still_reaches_its_centre():
    lanes = [1] * 8 + [2] * 2 + [1] * 20
    ref = lane_sequence_reference(grid(), lanes, speed=4.2)
    assert ref.y.max() == pytest.approx(6.0, abs=1e-3)
    assert np.max(np.abs(ref.curvature)) <= ref.max_curvature * (1 + 1e-6)


@pytest.mark.parametrize(("lanes", "speed"), [
    ([1] * 10 + [2] * 20, 4.2),              # one change
    ([1] * 8 + [2] * 2 + [1] * 20, 4.2),      # a short visit, spread apart
    ([0] * 5 + [1, 2, 3] + [3] * 20, 6.0),    # three changes in a row, overlapping
    ([1] * 10 + [2] * 20, 10.0),             # fast: a long, gentle step
])
def test_the_stored_curvature_and_heading_are_those_of_the_sampled_path(lanes, speed):
    # The κ column feeds the MPC feed-forward and the speed cap, ψ the heading reference: both must describe the
    # x, y the MPC is asked to follow. Finite differences of densely sampled x, y are the independent measure.
    ref = lane_sequence_reference(grid(), lanes, speed=speed, params=ReferenceParams(spacing=0.1))
    interior = slice(2, -2)
    measured = numeric_curvature(ref.as_array())[interior]
    assert np.max(np.abs(measured)) > 0.5 * ref.max_curvature  # the path really bends: the check has teeth
    assert np.max(np.abs(ref.curvature[interior] - measured)) <= 0.06 * ref.max_curvature
    # Where it bends most the finite differences are accurate to about 0.3 %: a κ off by 1 % shows there.
    bent = np.abs(measured) > 0.5 * ref.max_curvature
    assert np.max(np.abs(ref.curvature[interior][bent] / measured[bent] - 1.0)) < 0.006
    heading = np.arctan2(np.gradient(ref.y), np.gradient(ref.x))[interior]
    assert np.max(np.abs(ref.heading[interior] - heading)) < 0.01


def test_a_two_lane_move_in_one_row_gets_a_longer_transition_within_the_curvature_bound():
    # D0 = sqrt((10/sqrt(3)) W / kappa_max) keeps one lane width of offset within the bound; a move of two lanes in
    # one row (which a hand-written lane sequence may contain, the planner never does) doubles the peak y'' at
    # D0, so the transition must be lengthened before the path is within the bound.
    speed = 4.2
    bound = 2.0 / speed**2
    d0 = np.sqrt(10.0 / np.sqrt(3.0) * 3.0 / bound)
    ref = lane_sequence_reference(grid(), [1] * 10 + [3] * 20, speed=speed, params=ReferenceParams(spacing=0.1))
    assert ref.transition_length > 1.1 * d0
    assert ref.y[-1] == pytest.approx(9.0) and ref.y[0] == pytest.approx(3.0)
    assert np.max(np.abs(numeric_curvature(ref.as_array())[2:-2])) <= bound * 1.02
    # "D grows by 10 % until ... within the bound": D is D0 * 1.1^k, and one step shorter, D / 1.1, is not within
    # it (checked on the docstring's profile 3 + 6 S((x - 28.5)/D + 1/2), by finite differences).
    k = np.log(ref.transition_length / d0) / np.log(1.1)
    assert k == pytest.approx(round(k), abs=1e-6)
    x = np.linspace(0.0, 60.0, 60001)
    shorter = 3.0 + 6.0 * smoothstep((x - 28.5) / (ref.transition_length / 1.1) + 0.5)
    dy, ddy = np.gradient(shorter, x), np.gradient(np.gradient(shorter, x), x)
    assert np.max(np.abs(ddy / (1.0 + dy**2) ** 1.5)) > bound


@given(st.lists(st.sampled_from([-1, 0, 0, 0, 1]), min_size=5, max_size=40), st.floats(2.0, 12.0))
def test_any_lane_sequence_gives_a_bounded_smooth_densely_sampled_path(steps, speed):
    lanes = [1]
    for step in steps:
        lanes.append(min(3, max(0, lanes[-1] + step)))
    params = ReferenceParams()
    ref = lane_sequence_reference(grid(rows=len(lanes)), lanes, speed=speed, params=params)
    spacing = np.hypot(np.diff(ref.x), np.diff(ref.y))
    assert spacing.max() <= params.spacing + 1e-9
    assert np.all(np.diff(ref.x) > 0)
    assert np.max(np.abs(ref.curvature)) <= ref.max_curvature * (1 + 1e-6)
    assert np.all(np.abs(np.diff(ref.heading)) < 0.1)
    assert np.all(ref.speed <= speed + 1e-9)
    assert ref.y[0] == pytest.approx(3.0) and ref.y[-1] == pytest.approx(3.0 * lanes[-1])
    # With one lane per row, the placement rules keep every overlap within the single-step bound (two steps in the
    # same direction D/2 apart peak at a quarter of it), so the transition is never lengthened beyond D0.
    assert ref.transition_length == pytest.approx(transition_d0(3.0, ref.max_curvature))


def transition_d0(lane_width: float, kappa_max: float) -> float:
    """The module docstring's D0 = sqrt((10/sqrt(3)) W / kappa_max): one step peaks at the bound."""
    return np.sqrt(10.0 / np.sqrt(3.0) * lane_width / kappa_max)


def smoothstep(xi: np.ndarray) -> np.ndarray:
    t = np.clip(xi, 0.0, 1.0)
    return 10.0 * t**3 - 15.0 * t**4 + 6.0 * t**5


D = transition_d0(3.0, 2.0 / 4.2**2)  # about 12.36 m at 4.2 m/s


@pytest.mark.parametrize(("lanes", "steps"), [
    # A change in the first rows (grid move at x = 1.5) is pushed forward to be centred at D/2.
    ([1] + [2] * 29, [(D / 2, 3.0)]),
    # Two changes in the same direction one row apart (x = 28.5, 31.5) are kept D/2 apart.
    ([1] * 10 + [2] + [3] * 19, [(28.5, 3.0), (28.5 + D / 2, 3.0)]),
    # A short visit (up at 22.5, back at 28.5) is spread to D about its midpoint 25.5.
    ([1] * 8 + [2] * 2 + [1] * 20, [(25.5 - D / 2, 3.0), (25.5 + D / 2, -3.0)]),
    # Up twice, then back at once: the second step waits D/2 after the first (34.68), and the return, which
    # cannot be spread back before it, follows D later.
    ([1] * 10 + [2] + [3] + [2] * 18, [(28.5, 3.0), (28.5 + D / 2, 3.0), (28.5 + 1.5 * D, -3.0)]),
    # A visit early on (up at 7.5, back at 10.5) that cannot be spread about its midpoint starts at D/2.
    ([1] * 3 + [2] + [1] * 26, [(D / 2, 3.0), (1.5 * D, -3.0)]),
    # A visit in the very first rows leaves no room at all: it is dropped.
    ([1, 2] + [1] * 28, []),
])
def test_lane_change_steps_are_placed_by_the_documented_rules(lanes, steps):
    # The expected path is rebuilt from the module docstring alone: y0 + sum of W S((x - x_c)/D + 1/2) over the
    # steps, with the centres x_c worked out by hand from the placement rules.
    ref = lane_sequence_reference(grid(), lanes, speed=4.2)
    assert ref.transition_length == pytest.approx(D)
    expected = np.full_like(ref.x, 3.0)
    for centre, offset in steps:
        expected += offset * smoothstep((ref.x - centre) / D + 0.5)
    assert np.max(np.abs(ref.y - expected)) < 1e-9


def test_the_shortest_path_and_a_slow_speed_are_accepted():
    # Two rows is the least a path can have; below sqrt(2 / 0.2) m/s the vehicle's curvature limit 0.2 binds.
    ref = lane_sequence_reference(grid(rows=2), [1, 1], speed=0.5)
    assert ref.max_curvature == pytest.approx(0.2) and np.allclose(ref.speed, 0.5)
    assert ref.x[-1] == pytest.approx(3.0 + 30.0)


def test_bad_inputs_are_rejected():
    with pytest.raises(ValueError, match="speed"):
        lane_sequence_reference(grid(), [1, 1, 1], speed=0.0)
    with pytest.raises(ValueError, match="two rows"):
        lane_sequence_reference(grid(), [1], speed=4.0)


def test_a_reference_from_planner_cells_and_its_json_rows():
    # Cells as the planner returns them, one per row: lane 1 for 10 rows, then lane 2.
    cells = [(i, 1 if i < 10 else 2) for i in range(30)]
    ref = reference_from_cells(grid(), cells, speed=4.2)
    assert ref.y[0] == pytest.approx(3.0) and ref.y[-1] == pytest.approx(6.0)
    straight = lane_sequence_reference(grid(offset=0.5), [1] * 30, speed=4.2).to_json()
    # x from 5 m behind the start, y on lane 1's centre 3.5, no heading or curvature, the target speed.
    assert straight[0] == [-5.0, 3.5, 0.0, 0.0, 4.2] and straight[-1] == [117.0, 3.5, 0.0, 0.0, 4.2]
    # Rounded to 4 decimals by default (a tenth of a millimetre).
    assert lane_sequence_reference(grid(), [1] * 30, speed=4.23456).to_json()[0][4] == 4.2346
