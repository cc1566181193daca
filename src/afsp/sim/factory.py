"""Choosing a simulator backend by name (the CLI's ``--sim`` values)."""

from __future__ import annotations

from afsp.sim.protocol import Simulator

SIMULATORS: tuple[str, ...] = ("highway", "kinematic")
"""Names accepted by ``make_simulator``."""


def make_simulator(name: str) -> Simulator:
    """A fresh simulator of the named backend with its default settings: ``highway`` or ``kinematic``."""
    key = name.strip().lower()
    if key == "highway":
        from afsp.sim.highway import HighwaySimulator

        return HighwaySimulator()
    if key == "kinematic":
        from afsp.sim.kinematic import KinematicSimulator

        return KinematicSimulator()
    raise ValueError(f"simulator: expected one of {', '.join(SIMULATORS)}, got {name!r}")
