"""The (acceleration, steering angle) -> VehicleControl mapping (pure; no carla package needed)."""

from __future__ import annotations

import math

import pytest

from afsp.control.vehicle import VehicleParams, bicycle_step
from afsp.scenario.state import Control, VehicleState
from afsp.sim.control_mapping import (
    ControlMapper,
    LongitudinalPID,
    PedalGains,
    SteerMapping,
    curvature_matched_angle,
    steer_to_carla,
)


def test_a_left_steer_is_a_negative_carla_steer_scaled_by_the_wheel_limit() -> None:
    mapping = SteerMapping.from_degrees(70.0)
    assert steer_to_carla(0.2, mapping) == pytest.approx(-0.2 / math.radians(70.0))
    assert steer_to_carla(-0.2, mapping) == pytest.approx(0.2 / math.radians(70.0))
    assert steer_to_carla(3.0, mapping) == -1.0


def test_curvature_matching_gives_the_carla_car_the_model_bicycles_turn() -> None:
    params = VehicleParams(length=5.0)
    steer, v, dt = 0.15, 4.0, 0.01
    state = bicycle_step(VehicleState(0.0, 0.0, 0.0, v), Control(0.0, steer), dt, params)
    model_curvature = state.psi / (v * dt)  # yaw rate over speed
    wheel = curvature_matched_angle(steer, 5.0, 2.8)
    assert math.tan(wheel) / 2.8 == pytest.approx(model_curvature, rel=1e-6)
    mapping = SteerMapping(math.radians(70.0), model_length=5.0, wheelbase=2.8)
    assert steer_to_carla(steer, mapping) == pytest.approx(-wheel / math.radians(70.0))


def test_cruise_needs_only_the_rolling_throttle() -> None:
    pid = LongitudinalPID(PedalGains(rolling_throttle=0.07))
    pid.reset(4.2)
    assert pid(0.0, 4.2) == pytest.approx((0.07, 0.0))


def test_accelerating_opens_the_throttle_and_braking_the_brake_never_both() -> None:
    pid = LongitudinalPID()
    pid.reset(4.0)
    throttle, brake = pid(2.0, 4.0)
    assert throttle > 0.3 and brake == 0.0
    pid.reset(4.0)
    throttle, brake = pid(-4.0, 4.0)
    assert throttle == 0.0 and brake > 0.3


def _plant(gain: float, drag: float):
    """A car whose full throttle gives ``gain`` m/s^2, full brake 8 m/s^2, minus a constant drag."""
    def step(v: float, throttle: float, brake: float, dt: float) -> float:
        return max(0.0, v + (gain * throttle - 8.0 * brake - (drag if v > 0 or throttle > 0 else 0.0)) * dt)
    return step


@pytest.mark.parametrize("gain", [4.0, 3.0, 5.0])
def test_the_pid_follows_the_commanded_acceleration_despite_a_wrong_pedal_model(gain: float) -> None:
    plant, pid, v, dt = _plant(gain, 0.3), LongitudinalPID(dt=0.1), 0.0, 0.1
    pid.reset(0.0)
    for _ in range(30):  # 3 s at +1.4 m/s^2 -> 4.2 m/s
        throttle, brake = pid(1.4, v)
        v = plant(v, throttle, brake, dt)
    assert v == pytest.approx(4.2, abs=0.5)
    for _ in range(200):  # then hold the speed for 20 s
        throttle, brake = pid(0.0, v)
        v = plant(v, throttle, brake, dt)
    assert v == pytest.approx(4.2, abs=0.1)


def test_a_stopped_car_with_a_braking_command_is_held() -> None:
    pid = LongitudinalPID(PedalGains(hold_brake=0.6))
    pid.reset(0.0)
    assert pid(-1.0, 0.0) == (0.0, 0.6)


def test_a_reference_far_from_the_measured_speed_is_reanchored() -> None:
    pid = LongitudinalPID(PedalGains(rolling_throttle=0.05))
    pid.reset(4.2)
    # A collision stopped the car: the reference must not ask for full throttle to catch up 4 m/s.
    throttle, brake = pid(0.0, 0.0)
    assert (throttle, brake) == (0.0, pytest.approx(PedalGains().hold_brake))
    assert pid.speed_ref == 0.0


def test_the_mapper_combines_both_channels() -> None:
    mapper = ControlMapper(SteerMapping.from_degrees(60.0))
    mapper.reset(3.0)
    command = mapper(1.0, 0.1, 3.0)
    assert command.throttle > 0 and command.brake == 0 and command.steer < 0


@pytest.mark.parametrize(("kwargs", "field"), [({"kp": -1.0}, "kp"), ({"accel_full_throttle": 0.0},
                                                                        "accel_full_throttle")])
def test_bad_gains_name_the_field(kwargs, field) -> None:
    with pytest.raises(ValueError, match=field):
        PedalGains(**kwargs)


def test_non_finite_inputs_are_rejected() -> None:
    with pytest.raises(ValueError, match="finite"):
        LongitudinalPID()(math.nan, 1.0)
    with pytest.raises(ValueError, match="max_steer_angle"):
        SteerMapping(0.0)
