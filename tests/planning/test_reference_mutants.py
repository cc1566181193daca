"""Reference pieces the sampled mutation run of issue #19 found unchecked (``MUTATION_SAMPLE=5 scripts/mutation.sh
reference``), from the documented rules: any positive cell length is a grid; a lane change whose step peaks at
exactly the vehicle's tightest curvature is still drivable (at the speed that keeps the lateral acceleration
bound there); a planner's reference says it comes from the planner unless told otherwise.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from afsp.planning import ReferenceParams, ReferenceTrajectory
from afsp.planning.reference import drivable_speed, transition_rows


def test_a_sub_metre_cell_length_is_a_grid_too():
    # D0 at 4 m/s in a 3 m lane: sqrt((10/sqrt 3) * 3 / (2 / 16)) = 11.77 m, i.e. 24 rows of 0.5 m
    d0 = math.sqrt(10.0 / math.sqrt(3.0) * 3.0 / (2.0 / 4.0**2))
    assert transition_rows(0.5, 3.0, 4.0) == math.ceil(d0 / 0.5)
    with pytest.raises(ValueError, match="cell_length"):
        transition_rows(0.0, 3.0, 4.0)


def test_a_lane_change_at_exactly_the_tightest_curvature_is_drivable():
    # The step D = rows * cell_length with (10/sqrt 3) W / D^2 = kappa_max = 0.2 1/m: 4 rows of D/4.
    params = ReferenceParams()
    d = math.sqrt(10.0 / math.sqrt(3.0) * 3.0 / params.vehicle_max_curvature)
    speed = drivable_speed(4, d / 4, 3.0, params)
    assert speed == pytest.approx(math.sqrt(params.max_lateral_accel / params.vehicle_max_curvature))
    assert drivable_speed(4, d / 4 * 0.99, 3.0, params) is None  # control: a little shorter is not


def test_a_planner_reference_comes_from_the_planner_by_default():
    samples = np.column_stack([np.arange(3.0), np.zeros(3), np.zeros(3), np.zeros(3), np.full(3, 4.0)])
    ref = ReferenceTrajectory(samples, 0.1, 12.0)
    assert (ref.source, ref.observed_at, ref.max_curvature, ref.transition_length) == ("planner", None, 0.1, 12.0)
