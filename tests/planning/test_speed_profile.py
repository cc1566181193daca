"""The reference's speed profile: a plan that follows a slower car keeps a time headway to it at every sample,
never runs above the style speed and brakes within a bound; plans that do not follow are unchanged. Cells that
scale with speed (``grid.cell_time``)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

from afsp.planning import build_grid, plan_scenario
from afsp.planning.grid import Prediction
from afsp.planning.reference import ReferenceParams
from afsp.scenario import Scenario

EGO_LENGTH, LEAD_LENGTH = 5.0, 4.5


def follow_scene(gap: float, lead_speed: float, style: float, goal_x: float, lanes: int = 1,
                 cell_time: float | None = None) -> Scenario:
    """One lane (nowhere to pass): the ego at x = 0, a car ``gap`` m ahead (bumper to bumper) in its lane."""
    grid: dict = {"cell_length": 3.0}
    if cell_time is not None:
        grid["cell_time"] = cell_time
    return Scenario.model_validate({
        "name": "follow", "road": {"length": goal_x + 100.0, "lanes": lanes, "lane_width": 4.0},
        "ego": {"lane": 0, "x": 0.0, "speed": style, "length": EGO_LENGTH}, "goal": {"lane": 0, "x": goal_x},
        "target_speed": style, "grid": grid,
        "obstacles": [{"category": "vehicle", "x": gap + 0.5 * (EGO_LENGTH + LEAD_LENGTH), "lane": 0,
                       "length": LEAD_LENGTH, "width": 1.8, "speed": lead_speed}]})


def driven_times(x: np.ndarray, v: np.ndarray, ego_x: float) -> np.ndarray:
    """Arrival time at each sample of a straight reference read as the MPC reads it: speed linear in x between
    samples, so dt = dx / v integrates to dx · ln(v_b / v_a) / (v_b - v_a) (a stop makes what follows unreachable)."""
    t = np.zeros(len(x))
    for k in range(1, len(x)):
        a_x, b_x = max(x[k - 1], ego_x), max(x[k], ego_x)
        dx, a, b = b_x - a_x, v[k - 1], v[k]
        if dx <= 0.0:
            seg = 0.0
        elif min(a, b) <= 0.0:
            seg = math.inf
        elif abs(b - a) < 1e-12:
            seg = dx / a
        else:
            seg = dx * math.log(b / a) / (b - a)
        t[k] = t[k - 1] + seg
    return t


@settings(max_examples=40, deadline=None)
@given(gap=st.floats(6.0, 120.0), lead_speed=st.floats(0.5, 26.0), faster=st.floats(2.0, 15.0),
       cell_time=st.sampled_from([None, 0.5]))
# A lead 6 m ahead at the follow speed: its sweep over a 7.5 m row once blocked every row (no plan at all).
@example(gap=6.0, lead_speed=15.0, faster=2.0, cell_time=0.5)
def test_following_keeps_at_least_1_5_s_headway_and_never_exceeds_the_style_speed(gap, lead_speed, faster,
                                                                                   cell_time):
    style = min(lead_speed + faster, 40.0)
    assume(style - lead_speed >= 2.0)
    catch_up = gap / (style - lead_speed)  # when the ego at the style speed would reach the car
    goal_x = min(style * catch_up + 200.0, 5000.0)
    # Without a prediction horizon: the ego meets the car up to a minute ahead here, and the profile is the subject.
    plan = plan_scenario(follow_scene(gap, lead_speed, style, goal_x, cell_time=cell_time),
                         prediction=Prediction(horizon=math.inf))
    assert plan.reference is not None and "following vehicle 0" in plan.result.reason
    ref = plan.reference
    x, v = ref.x, ref.speed
    assert np.all(v <= style + 1e-9)
    assert np.all(v >= 0.0)
    t = driven_times(x, v, ego_x=0.0)
    lead_rear = gap + 0.5 * EGO_LENGTH + lead_speed * t  # the car's rear bumper when the ego gets there
    lead_center = lead_rear + 0.5 * LEAD_LENGTH
    ego_front = x + 0.5 * EGO_LENGTH
    behind = x < lead_center
    assert np.all(lead_rear[behind] - ego_front[behind] >= 1.5 * v[behind] - 1e-6)
    # Bounded braking and acceleration along the path: v² changes by at most 2 a Δs between samples.
    dv2 = np.diff(v**2) / (2.0 * np.diff(x))
    params = ReferenceParams()
    assert dv2.min() >= -params.follow_decel - 1e-6
    assert dv2.max() <= params.follow_accel + 1e-6


def test_the_profile_settles_at_the_lead_speed_and_the_headway_gap():
    # 25 m/s behind an 18 m/s car 35 m ahead: it slows to 18 m/s and ends up at the gap 2 m + 1.5 s x 18 m/s.
    plan = plan_scenario(follow_scene(35.0, 18.0, 25.0, 800.0))
    ref = plan.reference
    far = ref.x > 500.0
    assert np.allclose(ref.speed[far][:-100], 18.0, atol=0.05)
    assert ref.speed[0] < 25.0  # 35 m < 2 m + 1.5 s x 25 m/s: it starts below the style speed
    t = driven_times(ref.x, ref.speed, 0.0)
    k = int(np.searchsorted(ref.x, 600.0))
    gap = 35.0 + 0.5 * EGO_LENGTH + 18.0 * t[k] - (ref.x[k] + 0.5 * EGO_LENGTH)
    assert gap == pytest.approx(2.0 + 1.5 * 18.0, abs=0.5)


def test_a_plan_that_passes_keeps_the_style_speed():
    # Three lanes, the car ahead in the ego's lane and the others free: the plan overtakes at the style speed.
    scene = follow_scene(30.0, 15.0, 25.0, 600.0, lanes=3)
    plan = plan_scenario(scene)
    assert plan.result.complete and "following" not in (plan.result.reason or "")
    ref = plan.reference
    kappa_cap = np.sqrt(ReferenceParams().max_lateral_accel / np.maximum(np.abs(ref.curvature), 1e-12))
    assert np.allclose(ref.speed, np.minimum(25.0, kappa_cap))


def test_cells_scale_with_speed_only_when_a_cell_time_is_set():
    still = follow_scene(60.0, 0.0, 25.0, 600.0)  # a stopped car: the same grid at every speed without cell_time
    timed = follow_scene(60.0, 0.0, 25.0, 600.0, cell_time=0.5)
    assert build_grid(still, speed=25.0).cell_length == 3.0
    fast = build_grid(timed, speed=25.0)
    assert fast.cell_length == pytest.approx(12.5) and fast.rows == 49  # 600 m / 12.5 m + the start row
    slow = build_grid(timed, speed=4.2)  # 4.2 m/s x 0.5 s = 2.1 m < 3 m: the scene's own cells
    plain = build_grid(still, speed=4.2)
    assert slow.cell_length == 3.0 and np.array_equal(slow.blocked, plain.blocked)


@pytest.mark.parametrize("value", [0.0, -1.0, 6.0])
def test_a_bad_cell_time_is_refused_naming_the_field(value):
    data = follow_scene(60.0, 0.0, 25.0, 600.0).model_dump(mode="json", exclude_none=True)
    data["grid"]["cell_time"] = value
    with pytest.raises(ValueError, match="cell_time"):
        Scenario.model_validate(data)
