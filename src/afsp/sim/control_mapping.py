"""From the MPC's command (acceleration, front-wheel angle) to a CARLA-style pedal and steering command.

CARLA drives a vehicle by ``VehicleControl(throttle in [0, 1], brake in [0, 1], steer in [-1, 1])``; our
controllers command an acceleration [m/s^2] and a front-wheel steering angle [rad, positive left]. This
module is pure (no ``carla`` import) so that the mapping can be unit-tested without a server.

Longitudinal. The commanded acceleration is integrated into a speed reference,
``v_ref <- clip(v_ref + a dt, 0, v_max)``, which a PID tracks on the measured speed:

    e      = v_ref - v
    u      = a / a_throttle + c_roll + kp e + ki sum(e dt) + kd de/dt        (when u >= 0: throttle = u)
    u      = a / a_brake + kp e + ki sum(e dt) + kd de/dt                    (when u < 0: brake = -u)

The feed-forward term ``a / a_throttle`` (or ``a / a_brake``) is the pedal that would give ``a`` on a flat
road, ``c_roll`` the throttle that holds a steady speed against rolling resistance; the PID removes what
the feed-forward misses (engine map, slope, gears). When the reference drifts more than ``resync_error``
from the measured speed (a collision, a blocked vehicle), it is re-anchored to the measured speed so that
the integral does not wind up. At a standstill with a non-positive command the brake holds the vehicle.

Lateral. CARLA normalises the steering by the front wheels' maximum angle (``max_steer_angle`` of the front
``WheelPhysicsControl``, degrees) and counts it positive to the right. The MPC's angle is for its own
bicycle (wheelbase = the model length, slip point in the middle, DESIGN §5); when the CARLA vehicle's
wheelbase is known, the angle is first converted to the wheel angle that gives the same path curvature
there: kappa = 2 sin(atan(tan(delta) / 2)) / L_model, delta_carla = atan(kappa L_carla). The sign change
(our left-positive angle, CARLA's right-positive steer) happens in :func:`steer_to_carla`, and only there.

The gains and pedal authorities are rule-of-thumb values for a mid-size CARLA car at urban speeds, not an
identification against a particular blueprint; ``PedalGains`` exposes them for tuning.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True, slots=True)
class PedalGains:
    """Longitudinal PID and feed-forward settings (see the module docstring)."""

    kp: float = 0.25
    """Proportional gain [pedal per m/s of speed error]."""
    ki: float = 0.05
    """Integral gain [pedal per m of accumulated speed error]."""
    kd: float = 0.0
    """Derivative gain [pedal per m/s^2 of error rate]."""
    accel_full_throttle: float = 4.0
    """Acceleration that full throttle gives at low speed [m/s^2] (feed-forward)."""
    decel_full_brake: float = 8.0
    """Deceleration that full brake gives [m/s^2, positive] (feed-forward)."""
    rolling_throttle: float = 0.05
    """Throttle that holds a steady speed on a flat road [0..1]."""
    integral_limit: float = 2.0
    """Bound of the accumulated speed error [m] (anti-windup)."""
    resync_error: float = 2.0
    """Speed error beyond which the reference is re-anchored to the measured speed [m/s]."""
    stop_speed: float = 0.1
    """Below this speed with a non-positive command the vehicle is held [m/s]."""
    hold_brake: float = 0.5
    """Brake applied to hold the vehicle at a standstill [0..1]."""
    max_speed: float = 40.0
    """Upper bound of the speed reference [m/s]."""

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "kd", "rolling_throttle"):
            if getattr(self, name) < 0:
                raise ValueError(f"PedalGains.{name}: expected a non-negative value, got {getattr(self, name)}")
        for name in ("accel_full_throttle", "decel_full_brake", "integral_limit", "resync_error", "max_speed"):
            if not getattr(self, name) > 0:
                raise ValueError(f"PedalGains.{name}: expected a positive value, got {getattr(self, name)}")
        if not 0.0 <= self.hold_brake <= 1.0 or self.stop_speed < 0:
            raise ValueError("PedalGains.hold_brake/stop_speed: expected hold_brake in [0, 1] and stop_speed >= 0 m/s")


@dataclass(frozen=True, slots=True)
class PedalCommand:
    """A command in CARLA's convention: throttle and brake in [0, 1] (never both > 0), steer in [-1, 1],
    positive to the right."""

    throttle: float
    brake: float
    steer: float


@dataclass(frozen=True, slots=True)
class SteerMapping:
    """How a front-wheel angle of the MPC's model becomes CARLA's normalised steer.

    ``max_steer_angle`` [rad]: the front wheels' maximum angle (CARLA's physics control, converted from
    degrees). ``model_length`` [m]: the wheelbase of the MPC's bicycle. ``wheelbase`` [m]: the CARLA
    vehicle's axle distance, or None to pass the angle through unchanged.
    """

    max_steer_angle: float
    model_length: float = 5.0
    wheelbase: float | None = None

    def __post_init__(self) -> None:
        if not 0.0 < self.max_steer_angle < math.pi / 2:
            raise ValueError(f"SteerMapping.max_steer_angle: expected a wheel angle in (0, pi/2) rad, "
                             f"got {self.max_steer_angle}")
        if not self.model_length > 0 or (self.wheelbase is not None and not self.wheelbase > 0):
            raise ValueError("SteerMapping.model_length/wheelbase: expected positive lengths in metres")

    @classmethod
    def from_degrees(cls, max_steer_deg: float, model_length: float = 5.0,
                     wheelbase: float | None = None) -> SteerMapping:
        """From CARLA's ``WheelPhysicsControl.max_steer_angle`` [deg]."""
        return cls(math.radians(max_steer_deg), model_length, wheelbase)


def curvature_matched_angle(steer: float, model_length: float, wheelbase: float) -> float:
    """The wheel angle [rad] of a rear-axle bicycle of ``wheelbase`` [m] with the path curvature that the
    model bicycle (slip point at mid-length, ``model_length`` [m]) has at the angle ``steer`` [rad]."""
    kappa = 2.0 * math.sin(math.atan(0.5 * math.tan(steer))) / model_length
    return math.atan(kappa * wheelbase)


def steer_to_carla(steer: float, mapping: SteerMapping) -> float:
    """Our front-wheel angle [rad, positive left] as CARLA's normalised steer in [-1, 1], positive right."""
    angle = steer
    if mapping.wheelbase is not None:
        angle = curvature_matched_angle(steer, mapping.model_length, mapping.wheelbase)
    # CARLA's y axis points right, so a left turn is a negative steer there.
    return max(-1.0, min(1.0, -angle / mapping.max_steer_angle))


class LongitudinalPID:
    """Turns commanded accelerations into throttle/brake by tracking their integral on speed (module
    docstring). One instance per vehicle and run; call :meth:`reset` at the start of a run."""

    def __init__(self, gains: PedalGains | None = None, dt: float = 0.1) -> None:
        if not dt > 0:
            raise ValueError(f"LongitudinalPID.dt: expected a positive control period [s], got {dt}")
        self.gains = gains or PedalGains()
        self.dt = float(dt)
        self.reset(0.0)

    def reset(self, speed: float) -> None:
        """Start from the measured ``speed`` [m/s] with no accumulated error."""
        self.speed_ref = max(0.0, float(speed))
        self._integral = 0.0
        self._last_error: float | None = None

    def __call__(self, accel: float, speed: float) -> tuple[float, float]:
        """(throttle, brake) for the commanded ``accel`` [m/s^2] at the measured ``speed`` [m/s]."""
        g = self.gains
        if not (math.isfinite(accel) and math.isfinite(speed)):
            raise ValueError(f"LongitudinalPID: expected finite accel [m/s^2] and speed [m/s], "
                             f"got {accel!r}, {speed!r}")
        if abs(self.speed_ref - speed) > g.resync_error:
            self.speed_ref = max(0.0, speed)
            self._integral = 0.0
            self._last_error = None
        self.speed_ref = min(max(self.speed_ref + accel * self.dt, 0.0), g.max_speed)
        if self.speed_ref <= 0.0 and speed < g.stop_speed and accel <= 0.0:
            self._integral = 0.0
            self._last_error = None
            return 0.0, g.hold_brake
        error = self.speed_ref - speed
        self._integral = max(-g.integral_limit, min(g.integral_limit, self._integral + error * self.dt))
        derivative = 0.0 if self._last_error is None else (error - self._last_error) / self.dt
        self._last_error = error
        feedback = g.kp * error + g.ki * self._integral + g.kd * derivative
        if accel >= 0.0:
            u = accel / g.accel_full_throttle + g.rolling_throttle + feedback
        else:
            u = accel / g.decel_full_brake + feedback
        if u >= 0.0:
            return min(u, 1.0), 0.0
        return 0.0, min(-u, 1.0)


class ControlMapper:
    """The whole mapping for one vehicle: (accel [m/s^2], steer [rad]) + measured speed -> PedalCommand."""

    def __init__(self, steer: SteerMapping, gains: PedalGains | None = None, dt: float = 0.1) -> None:
        self.steer = steer
        self.longitudinal = LongitudinalPID(gains, dt)

    def reset(self, speed: float) -> None:
        self.longitudinal.reset(speed)

    def __call__(self, accel: float, steer: float, speed: float) -> PedalCommand:
        if not math.isfinite(steer):
            raise ValueError(f"ControlMapper: expected a finite steering angle [rad], got {steer!r}")
        throttle, brake = self.longitudinal(accel, speed)
        return PedalCommand(throttle=throttle, brake=brake, steer=steer_to_carla(steer, self.steer))
