"""Simulators: the ``Simulator`` protocol, the highway-env backend (default) and a pure-Python double."""

from afsp.sim.bicycle import ACCEL_LIMIT, STEER_LIMIT
from afsp.sim.factory import SIMULATORS, make_simulator
from afsp.sim.highway import HighwayConfig, HighwaySimulator
from afsp.sim.kinematic import KinematicSimulator
from afsp.sim.protocol import CONTROL_PERIOD, Overlay, SimState, Simulator
from afsp.sim.view import ViewConfig

__all__ = [
    "ACCEL_LIMIT", "CONTROL_PERIOD", "HighwayConfig", "HighwaySimulator", "KinematicSimulator", "Overlay",
    "SIMULATORS", "STEER_LIMIT", "SimState", "Simulator", "ViewConfig", "make_simulator",
]
