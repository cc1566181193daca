"""The ``idm-mobil`` baseline of ``afsp traffic``: highway-env's own IDM + MOBIL drives the ego.

The stack has no slow work and no reference of its own: in a :class:`~afsp.sim.highway_env_world.HighwayEnvWorld`
built with ``ego_driver="idm-mobil"`` the ego is highway-env's ``IDMVehicle`` (the Intelligent Driver Model for
its acceleration, MOBIL for lane changes, highway-env's steering controller towards the target lane) with the
run's target speed, and the closed loop's MPC command is ignored. It is the reference behaviour the LLM-driving
peers compare against on highway-v0. Anywhere else it would silently be pure MPC, so it refuses to run.
"""

from __future__ import annotations

from afsp.stacks.base import BaseStack, RunSetup


class IDMMobilStack(BaseStack):
    """highway-env's IDM + MOBIL as the ego's driver (module docstring)."""

    name, label, slow = "idm-mobil", "IDM-MOBIL", False
    ego_driver = "idm-mobil"
    """The :class:`~afsp.sim.highway_env_world.HighwayEnvWorld` ego driver this stack needs."""

    def __init__(self) -> None:
        self.attached = False

    def attach(self) -> None:
        """Called by the traffic experiment once the world's ego is highway-env's IDMVehicle."""
        self.attached = True

    def setup(self, run: RunSetup) -> None:
        if not self.attached:
            raise ValueError("--method idm-mobil: highway-env drives this ego itself, so it runs only on highway-env's "
                             "own environments (afsp traffic --stacks idm-mobil)")
        super().setup(run)
