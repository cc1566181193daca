"""The Intelligent Driver Model as highway-env writes it (``highway_env.vehicle.behavior.IDMVehicle``).

For the kinematic double, which has no highway-env; the highway backend drives its ``idm`` and ``idm-mobil``
vehicles with highway-env's own ``IDMVehicle``. With desired speed v0, gap d (centre to centre along the lane,
as highway-env's ``lane_distance_to``) to the vehicle ahead and closing speed Δv = v - v_front:

    a = a_c * (1 - (max(v, 0) / v0)^δ) - a_c * (d* / d)^2,   d* = d0 + v τ + v Δv / (2 sqrt(a_c b))

clipped to ±``acc_max``, where a_c is the comfortable acceleration, b = -``comfort_acc_min`` the comfortable
deceleration; without a vehicle ahead the second term is absent. v0 and d go through highway-env's
``not_zero`` (|x| <= 0.01 becomes ±0.01), so a desired speed of 0 is a tiny one, as there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class IDMParams:
    """IDM parameters; the defaults are highway-env 1.x's ``IDMVehicle`` class constants."""

    acc_max: float = 6.0
    """Largest |acceleration| [m/s²] (``ACC_MAX``)."""
    comfort_acc_max: float = 3.0
    """Comfortable acceleration a_c [m/s²] (``COMFORT_ACC_MAX``)."""
    comfort_acc_min: float = -5.0
    """Comfortable deceleration, negative [m/s²] (``COMFORT_ACC_MIN``)."""
    distance_wanted: float = 10.0
    """Jam distance d0 [m], centre to centre: 5 m plus highway-env's 5 m vehicle length (``DISTANCE_WANTED``)."""
    time_wanted: float = 1.5
    """Desired time gap τ [s] (``TIME_WANTED``)."""
    delta: float = 4.0
    """Velocity exponent δ (``DELTA``)."""


IDM_DEFAULTS = IDMParams()

MOBIL_DEFAULTS = {"politeness": 0.0, "lane_change_min_acc_gain": 0.2, "lane_change_max_braking_imposed": 2.0,
                  "lane_change_delay": 1.0}
"""highway-env's MOBIL constants (``POLITENESS``, ``LANE_CHANGE_MIN_ACC_GAIN`` [m/s²],
``LANE_CHANGE_MAX_BRAKING_IMPOSED`` [m/s²], ``LANE_CHANGE_DELAY`` [s]), used by the highway backend's
``idm-mobil`` vehicles as they are; listed for the documentation."""


def _not_zero(x: float, eps: float = 1e-2) -> float:
    if abs(x) > eps:
        return x
    return eps if x >= 0 else -eps


def idm_acceleration(speed: float, desired_speed: float, gap: float | None = None, closing_speed: float = 0.0,
                     params: IDMParams = IDM_DEFAULTS) -> float:
    """The IDM acceleration [m/s²] (module docstring): ``gap`` [m] centre to centre to the vehicle ahead
    (None: nothing ahead) and ``closing_speed`` [m/s] its speed subtracted from ours, along our heading."""
    a_c = params.comfort_acc_max
    accel = a_c * (1.0 - (max(speed, 0.0) / abs(_not_zero(desired_speed))) ** params.delta)
    if gap is not None:
        d_star = (params.distance_wanted + speed * params.time_wanted
                  + speed * closing_speed / (2.0 * math.sqrt(-a_c * params.comfort_acc_min)))
        accel -= a_c * (d_star / _not_zero(gap)) ** 2
    return min(max(accel, -params.acc_max), params.acc_max)
