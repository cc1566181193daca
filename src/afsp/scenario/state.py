"""Runtime state values shared by the simulator, perception and control layers (world frame, SI units)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from afsp.scenario.categories import ObjectKind, category_kind


@dataclass(frozen=True, slots=True)
class VehicleState:
    """Ego state for the kinematic bicycle: position of the centre [m], heading [rad], speed [m/s]."""

    x: float
    y: float
    psi: float
    v: float


@dataclass(frozen=True, slots=True)
class Control:
    """A control command: longitudinal acceleration [m/s^2] and front-wheel steering angle [rad], positive left."""

    accel: float
    steer: float


@dataclass(frozen=True, slots=True)
class ObjectState:
    """A ground-truth (or perceived) object: centre [m], heading [rad], speed [m/s] and footprint.

    Boxes have ``length``/``width`` and ``radius`` None; circles have ``radius`` and length = width = 2 * radius.
    """

    object_id: int
    category: str
    x: float
    y: float
    heading: float
    speed: float
    length: float
    width: float
    radius: float | None = None

    @property
    def kind(self) -> ObjectKind:
        return category_kind(self.category)

    @property
    def is_box(self) -> bool:
        return self.radius is None

    @property
    def velocity(self) -> tuple[float, float]:
        """World-frame velocity (vx, vy) [m/s]: ``speed`` along ``heading``."""
        return self.speed * math.cos(self.heading), self.speed * math.sin(self.heading)
