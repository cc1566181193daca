"""Choosing a simulator backend by name (the CLI's ``--sim`` values), including one of the user's own."""

from __future__ import annotations

from typing import Any

from afsp.sim.protocol import Simulator

SIMULATORS: tuple[str, ...] = ("highway", "kinematic", "carla")
"""Names accepted by ``make_simulator``."""


def make_simulator(name: str, **options: Any) -> Simulator:
    """A fresh simulator of the named backend: ``highway``, ``kinematic``, ``carla``, or ``module:Name`` — a
    class (or zero-argument factory) of the user's that implements :class:`~afsp.sim.protocol.Simulator`,
    imported from ``module`` (which must be importable, e.g. on ``PYTHONPATH``).

    ``options`` go to the CARLA backend only (``afsp.sim.carla.CarlaConfig`` fields such as ``host``, ``port``,
    ``town``; ``CARLA_HOST``/``CARLA_PORT`` fill what is not given). ``carla`` needs the extra
    ``pip install 'afsp[carla]'`` and is imported only when asked for.
    """
    if ":" in name:
        if options:
            raise ValueError(f"simulator {name}: takes no options, got {', '.join(sorted(options))}")
        return _user_simulator(name.strip())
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
    raise _unknown(name)


def _unknown(name: str) -> ValueError:
    return ValueError(f"simulator: expected one of {', '.join(SIMULATORS)} or module:ClassName, got {name!r}")


def check_simulator(name: str) -> None:
    """Fail fast on a ``--sim`` value before worker processes start: built-in names are checked by name (their
    heavy imports stay in the workers); a user's ``module:Name`` is built once and closed."""
    if ":" in name:
        make_simulator(name).close()
    elif name.strip().lower() not in SIMULATORS:
        raise _unknown(name)


def _user_simulator(spec: str) -> Simulator:
    from afsp.plugins import load_plugin

    return load_plugin(spec, "simulator", "a Simulator", lambda made: isinstance(made, Simulator),
                       "reset, step, objects, collided, render and close (afsp.sim.Simulator)")
