"""Ego vehicle model for the fast layer: highway-env's kinematic bicycle and the actuator envelope.

highway-env (``highway_env/vehicle/kinematics.py``) integrates a bicycle with the centre of gravity in the
middle of a 5 m wheelbase, with one explicit Euler step per call::

    beta  = arctan(0.5 * tan(delta))
    x'    = v cos(psi + beta)
    y'    = v sin(psi + beta)
    psi'  = v sin(beta) / (L / 2)
    v'    = a

:func:`bicycle_step` is that step in our frame (y to the left, steering positive to the left), on states; it is
the plant in the tests and the prediction model of :class:`afsp.control.mpc.LTVMPC`. The integration itself
lives once, in :func:`afsp.sim.bicycle.bicycle_step`, which the kinematic simulator runs too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from afsp.scenario.state import Control, VehicleState
from afsp.sim.bicycle import bicycle_step as euler_step


@dataclass(frozen=True, slots=True)
class VehicleParams:
    """Geometry and actuator envelope of the ego vehicle (highway-env's default car).

    The envelope is chosen for a 4.2 m/s urban cruise: braking to -5 m/s^2 is a firm but not an emergency
    stop, +3 m/s^2 is a brisk start; +-0.6 rad of front-wheel angle gives a minimum turning radius of ~5.3 m,
    far tighter than any lane change needs; 0.8 rad/s of steering rate and 6 m/s^3 of jerk keep a lane change
    smooth (a comfortable-ride jerk bound is ~2-6 m/s^3) while leaving the MPC room to swerve around a
    blocked lane. The fallback stop uses ``comfort_decel`` = 3 m/s^2.
    """

    length: float = 5.0
    """Body length [m]; highway-env uses it also as the wheelbase of the bicycle."""
    width: float = 2.0
    """Body width [m]."""
    accel_min: float = -5.0
    """Lowest longitudinal acceleration the controller may command [m/s^2]."""
    accel_max: float = 3.0
    """Highest longitudinal acceleration the controller may command [m/s^2]."""
    steer_max: float = 0.6
    """Front-wheel steering bound, symmetric [rad]."""
    steer_rate_max: float = 0.8
    """Steering rate bound [rad/s]."""
    jerk_max: float = 6.0
    """Longitudinal jerk bound [m/s^3]."""
    comfort_decel: float = 3.0
    """Deceleration of the fallback stop, positive [m/s^2]."""

    def __post_init__(self) -> None:
        if self.length <= 0 or self.width <= 0:
            raise ValueError("VehicleParams.length/width: expected positive metres")
        if not self.accel_min < 0 < self.accel_max:
            raise ValueError("VehicleParams.accel_min/accel_max: expected accel_min < 0 < accel_max (m/s^2)")
        if self.steer_max <= 0 or self.steer_max >= math.pi / 2:
            raise ValueError("VehicleParams.steer_max: expected a value in (0, pi/2) rad")
        if self.steer_rate_max <= 0 or self.jerk_max <= 0:
            raise ValueError("VehicleParams.steer_rate_max/jerk_max: expected positive rates")
        if not 0 < self.comfort_decel <= -self.accel_min:
            raise ValueError("VehicleParams.comfort_decel: expected a value in (0, -accel_min] (m/s^2)")

    @property
    def lr(self) -> float:
        """Distance from the centre of gravity to the rear axle, L/2 [m]."""
        return self.length / 2.0

    def footprint_circles(self, count: int = 3) -> tuple[np.ndarray, float]:
        """Cover the body with ``count`` equal discs centred on its axis.

        Returns the discs' longitudinal offsets from the centre [m] (shape (count,)) and their common
        radius [m].
        """
        if count < 1:
            raise ValueError("footprint_circles.count: expected an integer >= 1")
        seg = self.length / count
        offsets = -self.length / 2.0 + seg * (np.arange(count) + 0.5)
        radius = math.hypot(seg / 2.0, self.width / 2.0)
        return offsets, radius


def slip_angle(steer: float) -> float:
    """Slip angle at the centre of gravity for a front-wheel angle ``steer`` [rad]."""
    return math.atan(0.5 * math.tan(steer))


def steer_for_curvature(kappa: float, params: VehicleParams) -> float:
    """Front-wheel angle [rad] whose steady-state path curvature is ``kappa`` [1/m] (clipped to the
    bounds)."""
    s = max(-1.0, min(1.0, kappa * params.lr))
    delta = math.atan(2.0 * math.tan(math.asin(s)))
    return max(-params.steer_max, min(params.steer_max, delta))


def bicycle_step(
    state: VehicleState, control: Control, dt: float, params: VehicleParams | None = None
) -> VehicleState:
    """Advance the kinematic bicycle by one explicit Euler step of ``dt`` [s], as highway-env does.

    The control is applied as given (no clipping) so that tests can see what a controller really commanded.
    Speed is not clipped at zero either, as in highway-env.
    """
    length = (params or VehicleParams()).length
    return VehicleState(*euler_step(state.x, state.y, state.psi, state.v, control.accel, control.steer, dt, length))
