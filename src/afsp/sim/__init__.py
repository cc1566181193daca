"""Simulators: the ``Simulator`` protocol, the highway-env backend (default) and a pure-Python double.

The highway-env backend is imported on first use (``afsp.sim.HighwaySimulator`` or ``make_simulator``):
highway-env pulls in gymnasium and pygame, which every ``afsp`` command would otherwise pay for at start-up.
"""

from typing import Any

from afsp.sim.bicycle import ACCEL_LIMIT, STEER_LIMIT
from afsp.sim.factory import SIMULATORS, check_simulator, make_simulator
from afsp.sim.kinematic import KinematicSimulator
from afsp.sim.protocol import CONTROL_PERIOD, Overlay, SimState, Simulator
from afsp.sim.view import ViewConfig

__all__ = [
    "ACCEL_LIMIT", "CONTROL_PERIOD", "HighwayConfig", "HighwaySimulator", "KinematicSimulator", "Overlay",
    "SIMULATORS", "STEER_LIMIT", "SimState", "Simulator", "ViewConfig", "check_simulator", "make_simulator",
]


def __getattr__(name: str) -> Any:
    if name in ("HighwayConfig", "HighwaySimulator"):
        from afsp.sim import highway

        return getattr(highway, name)
    raise AttributeError(f"module 'afsp.sim' has no attribute {name!r}")
