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


# ---- follow_profile on a straight reference (cases the 1/5 mutation sample of the final code left open) -------

def _straight(length: float = 80.0, speed: float = 10.0, **stamp):
    from afsp.planning.reference import ReferenceTrajectory

    x = np.arange(0.0, length + 1e-9, 0.5)
    samples = np.column_stack([x, np.zeros_like(x), np.zeros_like(x), np.zeros_like(x), np.full_like(x, speed)])
    return ReferenceTrajectory(samples, 0.2, 20.0, **stamp)


def _profile(lead_x: float, lead_y: float, lead_speed: float, style: float = 10.0, **stamp):
    from afsp.planning.reference import Lead, follow_profile

    lead = Lead(x=lead_x, y=lead_y, speed=lead_speed, half_length=2.25, half_width=0.9)
    return follow_profile(_straight(speed=style, **stamp), lead, ego_x=0.0, ego_half_length=2.5,
                          style_speed=style, lane_width=3.0)


def test_a_lead_off_the_centre_line_but_in_the_lane_is_followed():
    """The band is half a lane (1.5 m here): a slow car 1 m beside the path is followed, one 2 m beside is not."""
    beside = _profile(lead_x=20.0, lead_y=1.0, lead_speed=2.0)
    assert beside.speed[0] < 10.0 - 1.0  # gap 15.25 m - 2 m standstill < 1.5 s x 10 m/s: it must slow at once
    away = _profile(lead_x=20.0, lead_y=2.0, lead_speed=2.0)
    assert np.all(away.speed == 10.0)


def test_a_lead_that_keeps_its_distance_does_not_slow_the_profile():
    """A car 40 m ahead at the style speed is never within 2 m + 1.5 s x 10 m/s = 17 m: the profile is the style
    speed everywhere, the samples beyond where the car is at each arrival time included."""
    assert np.all(_profile(lead_x=42.5, lead_y=0.0, lead_speed=10.0).speed == 10.0)


def test_the_profile_keeps_the_references_stamp():
    profile = _profile(lead_x=20.0, lead_y=0.0, lead_speed=2.0, source="astar", observed_at=3.5)
    assert profile.source == "astar" and profile.observed_at == 3.5


def test_a_car_behind_the_ego_in_its_lane_does_not_slow_the_profile():
    """Only samples behind the lead are bound by it: a car 10 m behind the ego leaves the style speed alone."""
    assert np.all(_profile(lead_x=-10.0, lead_y=0.0, lead_speed=2.0).speed == 10.0)


def test_a_stopped_car_ahead_brings_the_profile_to_a_stop_short_of_it():
    """A stopped car 30 m ahead: the profile comes to a stop with the ego's front the standstill gap (2 m) behind
    the car's rear, to within one sample (0.5 m: the first sample where the gap is short gets speed 0, so the stop
    lies between it and the sample before); what lies beyond the stop is never reached, whatever its speed."""
    profile = _profile(lead_x=30.0, lead_y=0.0, lead_speed=0.0)
    stopped = np.flatnonzero(profile.speed <= 1e-9)
    assert stopped.size >= 2  # two stopped samples in a row: the arrival time beyond them is infinite
    first_stop_x = profile.x[stopped[0]]
    assert first_stop_x - 0.5 + 2.5 <= 30.0 - 2.25 - 2.0 + 1e-6 < first_stop_x + 2.5
    assert profile.speed[0] > 0.0
