"""Grid pieces the sampled mutation run of issue #19 found unchecked (``MUTATION_SAMPLE=5 scripts/mutation.sh grid``).

Expected values from the module's documented rules (docs of ``afsp.planning.grid``): a prediction moves the
footprint at its speed along its heading and grows it along by half the way it covers in one row's time plus
``longitudinal_growth``·t (capped), across by ``lateral_growth``·t (capped), a disc by the larger of the two; a
followed lead car is predicted without growth; a moving object's clearance is to its true footprint where it is
when the ego reaches the row.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_space_time import EXACT, FULL, car, scene

from afsp.planning import build_grid
from afsp.planning.grid import Footprint, Prediction, predicted_footprint

GROWTH = Prediction(longitudinal_growth=0.25, max_longitudinal=5.0, lateral_growth=0.05, max_lateral=0.3)


@pytest.mark.parametrize("field", ["longitudinal_growth", "max_longitudinal", "lateral_growth", "max_lateral"])
@pytest.mark.parametrize("value", [-0.1, math.inf, math.nan])
def test_a_prediction_refuses_a_negative_or_non_finite_growth(field, value):
    with pytest.raises(ValueError, match=f"Prediction.{field}"):
        Prediction(**{field: value})
    assert getattr(Prediction(**{field: 0.0}), field) == 0.0


def test_a_box_is_moved_along_its_heading_and_grown_along_and_across():
    box = Footprint(3, "vehicle", 10.0, 2.0, heading=0.3, half_length=2.0, half_width=1.0)
    out = predicted_footprint(box, 2.0, 4.0, 0.5, GROWTH)
    # along: 2 m/s * 0.5 s / 2 + 0.25 * 4 = 1.5; across: 0.05 * 4 = 0.2
    assert (out.x, out.y) == pytest.approx((10.0 + 8.0 * math.cos(0.3), 2.0 + 8.0 * math.sin(0.3)))
    assert (out.half_length, out.half_width, out.radius) == pytest.approx((3.5, 1.2, None))
    assert (out.index, out.category, out.heading) == (3, "vehicle", 0.3)
    # without a row time only the look-ahead growth; far ahead both growths are capped
    assert predicted_footprint(box, 2.0, 4.0, prediction=GROWTH).half_length == pytest.approx(3.0)
    far = predicted_footprint(box, 2.0, 100.0, 0.5, GROWTH)
    assert (far.half_length, far.half_width) == pytest.approx((2.0 + 0.5 + 5.0, 1.0 + 0.3))


def test_a_disc_grows_by_the_larger_of_its_two_growths():
    disc = Footprint(5, "cone", 4.0, -1.0, heading=-0.5, radius=0.5)
    wide = Prediction(longitudinal_growth=0.05, max_longitudinal=5.0, lateral_growth=0.2, max_lateral=1.0)
    out = predicted_footprint(disc, 1.0, 4.0, 0.0, wide)  # along 0.2, across 0.8
    assert out.radius == pytest.approx(1.3) and (out.half_length, out.half_width) == (0.0, 0.0)
    assert (out.x, out.y) == pytest.approx((4.0 + 4.0 * math.cos(-0.5), -1.0 + 4.0 * math.sin(-0.5)))
    assert (out.index, out.category, out.heading) == (5, "cone", -0.5)
    long = predicted_footprint(disc, 1.0, 4.0, 2.0, wide)  # along 1.0 + 0.2 = 1.2 > across 0.8
    assert long.radius == pytest.approx(1.7)


def test_a_followed_lead_car_is_predicted_without_growth():
    world = scene(car(30.0, 1, 2.0))
    followed = build_grid(world, followed=0, prediction=FULL)
    assert np.array_equal(followed.blocked, build_grid(world, prediction=EXACT).blocked)
    assert not np.array_equal(build_grid(world, prediction=FULL).blocked, followed.blocked)  # growth blocks more


def _box_distance(px, py, cx, cy, heading, half_length, half_width):
    c, s = math.cos(heading), math.sin(heading)
    lx, ly = c * (px - cx) + s * (py - cy), -s * (px - cx) + c * (py - cy)
    return math.hypot(max(abs(lx) - half_length, 0.0), max(abs(ly) - half_width, 0.0))


@pytest.mark.parametrize("heading", [0.0, 0.15, -0.15])
def test_a_moving_cars_clearance_is_to_where_it_is_when_the_ego_gets_there(heading):
    # Ego 4 m/s, rows 3 m: row i at t = 0.75 i. The car (4.5 x 1.8, lane 1 at y = 3) at 2 m/s along its
    # heading is at (30 + 1.5 i cos h, 3 + 1.5 i sin h); the clearance is to its true (uninflated) box.
    grid = build_grid(scene({**car(30.0, 1, 2.0), "heading": heading}), prediction=FULL)
    for i in range(grid.rows):
        cx, cy = 30.0 + 1.5 * i * math.cos(heading), 3.0 + 1.5 * i * math.sin(heading)
        for j in range(grid.lanes):
            expected = _box_distance(3.0 * i, 3.0 * j, cx, cy, heading, 2.25, 0.9)
            assert grid.cell_clearance[i, j] == pytest.approx(expected, abs=1e-9), (i, j)
