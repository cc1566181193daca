"""The simulator seam: what the closed loop needs from any backend (highway-env, the kinematic double, CARLA).

Everything crossing this interface is in the world frame of DESIGN §2 (x forward, y left, heading CCW from +x,
SI units); backends translate their own frame at their boundary.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from afsp.scenario.model import Scenario
from afsp.scenario.state import Control, ObjectState, VehicleState

CONTROL_PERIOD = 0.1
"""Duration of one ``step`` [s]: controls are applied at 10 Hz."""


@dataclass(frozen=True, slots=True)
class SimState:
    """What a simulator reports after ``reset`` or ``step``.

    ``time`` [s] is ``step * CONTROL_PERIOD``; ``collided`` stays True once the ego has hit anything.
    """

    time: float
    ego: VehicleState
    collided: bool
    step: int


@dataclass(frozen=True, eq=False)
class Overlay:
    """A polyline drawn on a rendered frame, e.g. the reference path or the MPC prediction.

    ``points`` is an (N, 2) array of world-frame positions [m]; ``color`` an RGB triple (0..255);
    ``width`` the line width [px]. A single point is drawn as a dot.
    """

    points: np.ndarray
    color: tuple[int, int, int] = (255, 0, 0)
    width: int = 2

    def __post_init__(self) -> None:
        points = np.asarray(self.points, dtype=np.float64)
        if points.ndim != 2 or points.shape[1] != 2 or not np.all(np.isfinite(points)):
            raise ValueError(f"Overlay.points: expected a finite (N, 2) array of world positions, "
                             f"got shape {points.shape}")
        color = tuple(int(c) for c in self.color)
        if len(color) != 3 or not all(0 <= c <= 255 for c in color):
            raise ValueError(f"Overlay.color: expected an RGB triple of 0..255, got {self.color!r}")
        if int(self.width) < 1:
            raise ValueError(f"Overlay.width: expected a line width >= 1 px, got {self.width!r}")
        object.__setattr__(self, "points", points)
        object.__setattr__(self, "color", color)
        object.__setattr__(self, "width", int(self.width))


@runtime_checkable
class Simulator(Protocol):
    """A closed-loop driving simulator with one controlled ego vehicle.

    ``reset`` builds the scenario's world and returns the state at t = 0; ``step`` applies one control for
    ``CONTROL_PERIOD`` seconds. The same scenario, seed and control sequence give the same states bit for bit.
    """

    def reset(self, scenario: Scenario, seed: int) -> SimState:
        """Build the scenario's world with all randomness drawn from ``seed``; return the state at t = 0."""
        ...

    def step(self, control: Control) -> SimState:
        """Apply ``control`` (acceleration [m/s^2], steering [rad], positive left) for one control period."""
        ...

    def objects(self) -> list[ObjectState]:
        """Ground truth of every scenario obstacle (world frame), in scenario order; excludes the ego."""
        ...

    @property
    def collided(self) -> bool:
        """Whether the ego has collided since the last reset."""
        ...

    def render(self, overlays: Sequence[Overlay] = ()) -> np.ndarray:
        """A top-down RGB frame (H x W x 3, uint8) around the ego, with ``overlays`` drawn on it."""
        ...

    def close(self) -> None:
        """Release rendering resources; the simulator may be reset again afterwards."""
        ...
