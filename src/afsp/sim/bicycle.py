"""The ego's vehicle model shared by the backends: highway-env's kinematic bicycle and its input limits.

highway-env's ``Vehicle.step`` integrates, with explicit Euler and in this order,

    beta  = arctan(0.5 tan delta)                     slip angle at the centre
    p    += v [cos(psi + beta), sin(psi + beta)] dt   position with the old heading
    psi  += v sin(beta) / (L / 2) dt                  L = vehicle length (5 m by default): the wheelbase
    v    += a dt

The kinematic double integrates exactly this; the highway backend lets highway-env do it and only applies the
rules below to the command first, so that both backends see the same effective inputs.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

from afsp.scenario.state import Control

ACCEL_LIMIT = 5.0
"""Acceleration saturation [m/s^2], symmetric; highway-env's ``ContinuousAction`` range."""

STEER_LIMIT = math.pi / 4
"""Front-wheel steering saturation [rad], symmetric; highway-env's ``ContinuousAction`` range."""

MAX_SPEED = 40.0
"""Speed above which highway-env's vehicle refuses to accelerate further [m/s]."""


def check_control(control: Control) -> None:
    """Reject a command that would corrupt the state (NaN or infinite components)."""
    if not (math.isfinite(control.accel) and math.isfinite(control.steer)):
        raise ValueError(f"control: expected finite accel [m/s^2] and steer [rad], got {control!r}")


def saturate(control: Control) -> tuple[float, float]:
    """The command after the actuator limits: (acceleration [m/s^2], steering [rad], positive left)."""
    accel = min(max(float(control.accel), -ACCEL_LIMIT), ACCEL_LIMIT)
    steer = min(max(float(control.steer), -STEER_LIMIT), STEER_LIMIT)
    return accel, steer


def no_reverse_accel(accel: float, speed: float, dt: float) -> float:
    """Acceleration [m/s^2] limited so that one step of ``dt`` [s] brakes to a stop instead of reversing.

    highway-env lets a braking vehicle drive backwards (its minimum speed is -40 m/s); a driving stack that
    brakes to a stop expects it to stay stopped.
    """
    return max(accel, -speed / dt) if speed >= 0.0 else accel


def crashed_command(speed: float) -> tuple[float, float]:
    """highway-env's override once a vehicle has crashed: wheels straight, brake proportionally to speed.

    Returns (acceleration [m/s^2], steering [rad]).
    """
    return -1.0 * speed, 0.0


def bicycle_step(x: float, y: float, psi: float, v: float, accel: float, steer: float, dt: float,
                 length: float) -> tuple[float, float, float, float]:
    """One explicit-Euler step of highway-env's bicycle (module docstring), in any right-handed frame.

    Positions [m], heading [rad], speed [m/s], acceleration [m/s^2], steering [rad], ``dt`` [s],
    ``length`` [m] (the wheelbase; the slip point is at its middle).
    """
    return bicycle_rollout(x, y, psi, v, ((accel, steer),), dt, length)[1]


def bicycle_rollout(x: float, y: float, psi: float, v: float, inputs: Iterable[Sequence[float]], dt: float,
                    length: float) -> list[tuple[float, float, float, float]]:
    """The states (x, y, psi, v) from the given one on, one :func:`bicycle_step` of ``dt`` per (accel, steer) of
    ``inputs``: the start and one state per input. One loop over plain floats: the MPC rolls its 15-step horizon
    out several times a step, where a call per step was most of the time."""
    cos, sin, tan, atan = math.cos, math.sin, math.tan, math.atan
    out = [(x, y, psi, v)]
    for accel, steer in inputs:
        if v > MAX_SPEED:
            accel = min(accel, 1.0 * (MAX_SPEED - v))
        beta = atan(0.5 * tan(steer))
        x += v * cos(psi + beta) * dt
        y += v * sin(psi + beta) * dt
        psi += v * sin(beta) / (length / 2) * dt
        v += accel * dt
        out.append((x, y, psi, v))
    return out
