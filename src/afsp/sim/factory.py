"""Choosing a simulator backend by name (the CLI's ``--sim`` values)."""

from __future__ import annotations

from typing import Any

from afsp.sim.protocol import Simulator

SIMULATORS: tuple[str, ...] = ("highway", "kinematic", "carla")
"""Names accepted by ``make_simulator``."""


def make_simulator(name: str, **options: Any) -> Simulator:
    """A fresh simulator of the named backend: ``highway``, ``kinematic`` or ``carla``.

    ``options`` go to the CARLA backend only (``afsp.sim.carla.CarlaConfig`` fields such as ``host``, ``port``,
    ``town``; ``CARLA_HOST``/``CARLA_PORT`` fill what is not given). ``carla`` needs the extra
    ``pip install 'afsp[carla]'`` and is imported only when asked for.
    """
    key = name.strip().lower()
    if options and key != "carla":
        raise ValueError(f"simulator {key}: takes no options, got {', '.join(sorted(options))}")
    if key == "highway":
        from afsp.sim.highway import HighwaySimulator

        return HighwaySimulator()
    if key == "kinematic":
        from afsp.sim.kinematic import KinematicSimulator

        return KinematicSimulator()
    if key == "carla":
        from afsp.sim.carla import make_carla_simulator

        return make_carla_simulator(**options)
    raise ValueError(f"simulator: expected one of {', '.join(SIMULATORS)}, got {name!r}")
