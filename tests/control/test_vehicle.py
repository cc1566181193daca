"""The bicycle step against hand-computed values, and the vehicle envelope."""

import math

import numpy as np
import pytest

from afsp.control.vehicle import VehicleParams, bicycle_step, steer_for_curvature
from afsp.scenario.state import Control, VehicleState


def test_straight_step_moves_along_heading():
    # heading 0.5 rad, 3 m/s for 0.2 s: 0.6 m along the heading, speed +1 m/s^2 * 0.2 s
    out = bicycle_step(VehicleState(1.0, 2.0, 0.5, 3.0), Control(1.0, 0.0), 0.2)
    assert out.x == pytest.approx(1.0 + 0.6 * 0.8775825619, abs=1e-9)
    assert out.y == pytest.approx(2.0 + 0.6 * 0.4794255386, abs=1e-9)
    assert out.psi == pytest.approx(0.5, abs=1e-12)
    assert out.v == pytest.approx(3.2, abs=1e-12)


def test_steered_step_matches_hand_computation():
    # tan(delta) = 2 gives beta = atan(1) = pi/4: velocity at 45 degrees, yaw rate v sin(pi/4) / 2.5
    out = bicycle_step(VehicleState(0.0, 0.0, 0.0, 2.0), Control(-1.0, math.atan(2.0)), 0.5)
    assert out.x == pytest.approx(0.70710678, abs=1e-7)
    assert out.y == pytest.approx(0.70710678, abs=1e-7)
    assert out.psi == pytest.approx(0.28284271, abs=1e-7)
    assert out.v == pytest.approx(1.5, abs=1e-12)


def test_positive_steer_turns_left_and_negative_right():
    left = bicycle_step(VehicleState(0, 0, 0, 5.0), Control(0, 0.3), 0.1)
    right = bicycle_step(VehicleState(0, 0, 0, 5.0), Control(0, -0.3), 0.1)
    assert left.y > 0 and left.psi > 0
    assert right.y == pytest.approx(-left.y) and right.psi == pytest.approx(-left.psi)


def test_zero_speed_does_not_move():
    out = bicycle_step(VehicleState(3.0, 1.0, 0.2, 0.0), Control(2.0, 0.5), 0.1)
    assert (out.x, out.y, out.psi) == (3.0, 1.0, 0.2)
    assert out.v == pytest.approx(0.2)


def test_steady_turn_radius_matches_curvature_feedforward():
    # drive a steady circle with the feed-forward steering for kappa = 0.1 1/m and check the radius
    params = VehicleParams()
    delta = steer_for_curvature(0.1, params)
    st = VehicleState(0.0, 0.0, 0.0, 2.0)
    pts = []
    for _ in range(4000):
        st = bicycle_step(st, Control(0.0, delta), 0.005, params)
        pts.append((st.x, st.y))
    pts = np.array(pts)
    # the centre of gravity moves at the slip angle beta to the heading, so the circle's centre lies 10 m
    # from the origin perpendicular to that direction
    beta = math.atan(0.5 * math.tan(delta))
    cx, cy = -10.0 * math.sin(beta), 10.0 * math.cos(beta)
    radii = np.hypot(pts[:, 0] - cx, pts[:, 1] - cy)
    assert np.all(np.abs(radii - 10.0) < 0.05)


def test_footprint_discs_cover_the_body():
    params = VehicleParams()
    offsets, radius = params.footprint_circles(3)
    rng = np.random.default_rng(1)
    px = rng.uniform(-2.5, 2.5, 2000)
    py = rng.uniform(-1.0, 1.0, 2000)
    d = np.min(np.hypot(px[:, None] - offsets[None, :], py[:, None]), axis=1)
    assert np.all(d <= radius + 1e-12)


@pytest.mark.parametrize("kwargs", [{"accel_min": 1.0}, {"steer_max": 2.0}, {"jerk_max": 0.0},
                                    {"comfort_decel": 9.0}, {"length": -1.0}])
def test_invalid_params_are_rejected_with_the_field_name(kwargs):
    with pytest.raises(ValueError, match="VehicleParams"):
        VehicleParams(**kwargs)
