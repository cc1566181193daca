"""highway-env's own environments (``highway-v0``, ``highway-fast-v0``) behind the :class:`Simulator` protocol.

highway-env makes the world: ``gymnasium.make(env_id, config=...)`` builds its straight road and its traffic
(``IDMVehicle``s with randomised behaviour, placed by ``Vehicle.create_random`` ahead of the ego), seeded by
``env.reset(seed=...)``. Only the keys of :class:`EnvConfig` may be set; the rest is highway-env's default.
Two keys are always ours: ``simulation_frequency`` = 20 Hz and ``policy_frequency`` = 10 Hz (one
``CONTROL_PERIOD`` per step, two integration sub-steps, as in :mod:`afsp.sim.highway`).

Stepping. One ``step`` runs highway-env's own loop (``AbstractEnv._simulate``) without its observation and
reward: per sub-step ``Road.act()`` (every IDM/MOBIL vehicle decides, reacting to the ego) then
``Road.step(dt)``. The ego is either

- ``external`` (our stacks): a plain kinematic ``Vehicle`` driven by the command, saturated like
  ``ContinuousAction`` (+-5 m/s^2, +-pi/4 rad) and limited so that braking stops rather than reverses; or
- ``idm-mobil`` (the baseline): highway-env's own ``IDMVehicle`` (IDM longitudinal, MOBIL lane changes, its
  own steering controller) with the target speed given; the command is then ignored.

Frames. highway-env's y points to the right of the driving direction and its lane 0 is the leftmost; ours
(DESIGN §2) has y to the left and lane 0 rightmost at y = 0. So y_ours = (lanes - 1) W - y_env, headings and
steering change sign, and highway-env's lane i is our lane ``lanes - 1 - i``; x is highway-env's.

:meth:`HighwayEnvWorld.build` resets the environment for a seed and returns the :class:`Scenario` that
describes that world for the closed loop (road, the ego's start, a goal beyond reach so that an episode ends
at ``duration``, planner cells that scale with speed (``CELL_TIME``), no scenario obstacles: the traffic is
reported by :meth:`objects`). :meth:`reset` ignores
the scenario's ego (highway-env places it) and rebuilds the same world from the seed. Every step's ego and
objects are kept in :attr:`history` for the traffic metrics.
"""

from __future__ import annotations

import os

os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

import json  # noqa: E402
import logging  # noqa: E402
import math  # noqa: E402
from collections.abc import Sequence  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402
from pydantic import BaseModel, ConfigDict, Field, ValidationError  # noqa: E402

from afsp.scenario.model import CONSTANT_VELOCITY, PREDICTIONS, Scenario  # noqa: E402
from afsp.scenario.state import Control, ObjectState, VehicleState  # noqa: E402
from afsp.sim.bicycle import check_control, no_reverse_accel, saturate  # noqa: E402
from afsp.sim.protocol import CONTROL_PERIOD, Overlay, SimState  # noqa: E402
from afsp.sim.view import EGO_RGB, VEHICLE_RGB  # noqa: E402

logger = logging.getLogger(__name__)

ENV_IDS = ("highway-v0", "highway-fast-v0")
"""The highway-env environments this adapter drives (straight multi-lane roads)."""
EGO_DRIVERS = ("external", "idm-mobil")
SIMULATION_FREQUENCY = 20
"""Integration rate [Hz]: two sub-steps per control period."""
GOAL_SPEED_BOUND = 45.0
"""The goal lies ``GOAL_SPEED_BOUND * duration`` m ahead of the ego's start: beyond reach, so an episode ends at
``duration`` [m/s]."""

CELL_TIME = 0.5
"""[s] The planner's cells here are ``max(3 m, v * CELL_TIME)`` long at the planned speed v (``grid.cell_time``):
12.5 m at 25 m/s, so a lane change (its length grows with v, see :mod:`afsp.planning.reference`) spans about
7 rows at any highway speed instead of 29 three-metre rows, and the 1.8 km grid has 144 rows instead of 600."""


class EnvConfig(BaseModel):
    """The highway-env config keys ``afsp traffic --config`` accepts; None leaves highway-env's default."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    lanes_count: int | None = Field(None, ge=1, le=8, description="lanes of the road")
    vehicles_count: int | None = Field(None, ge=0, le=150, description="other vehicles")
    vehicles_density: float | None = Field(None, gt=0.0, le=5.0, allow_inf_nan=False,
                                           description="traffic density (the inverse of the spacing factor)")
    duration: float | None = Field(None, gt=0.0, le=120.0, allow_inf_nan=False, description="episode length [s]")

    def env_config(self) -> dict[str, Any]:
        """The dict handed to ``gymnasium.make`` (ours plus the keys set here)."""
        out: dict[str, Any] = {"action": {"type": "ContinuousAction"}, "simulation_frequency": SIMULATION_FREQUENCY,
                               "policy_frequency": int(round(1.0 / CONTROL_PERIOD)), "offroad_terminal": False}
        out.update(self.model_dump(exclude_none=True))
        return out


def parse_env_config(text: str | dict | None) -> EnvConfig:
    """``--config``: a JSON object of :class:`EnvConfig` keys (ValueError naming the key and its range)."""
    if text is None or text == "":
        return EnvConfig()
    data = text
    if isinstance(text, str):
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ValueError(f"--config: expected a JSON object, e.g. '{{\"vehicles_density\": 2}}' ({exc.msg})") \
                from None
    if not isinstance(data, dict):
        raise ValueError("--config: expected a JSON object of highway-env keys "
                         f"({', '.join(EnvConfig.model_fields)})")
    try:
        return EnvConfig.model_validate(data)
    except ValidationError as exc:
        err = exc.errors()[0]
        key = ".".join(str(p) for p in err["loc"]) or "config"
        if err["type"] == "extra_forbidden":
            raise ValueError(f"--config.{key}: unknown key; expected one of "
                             f"{', '.join(EnvConfig.model_fields)}") from None
        raise ValueError(f"--config.{key}: {err['msg']} (got {err.get('input')!r})") from None


@dataclass(frozen=True, slots=True)
class Snapshot:
    """One step of :attr:`HighwayEnvWorld.history`: time [s], the ego and the other vehicles (our frame)."""

    time: float
    ego: VehicleState
    objects: tuple[ObjectState, ...]


class HighwayEnvWorld:
    """A highway-env environment as a :class:`~afsp.sim.protocol.Simulator` (module docstring)."""

    def __init__(self, env_id: str = "highway-v0", config: EnvConfig | None = None, *, ego_driver: str = "external",
                 target_speed: float = 25.0, render: bool = False, prediction: str = CONSTANT_VELOCITY) -> None:
        if env_id not in ENV_IDS:
            raise ValueError(f"--env: expected one of {', '.join(ENV_IDS)}, got {env_id!r}")
        if ego_driver not in EGO_DRIVERS:
            raise ValueError(f"ego_driver: expected one of {', '.join(EGO_DRIVERS)}, got {ego_driver!r}")
        if not (math.isfinite(target_speed) and 0.0 < target_speed <= 40.0):
            raise ValueError(f"--target-speed: expected a speed in (0, 40] m/s, got {target_speed!r}")
        self.env_id, self.config = env_id, config or EnvConfig()
        if prediction not in PREDICTIONS:
            raise ValueError(f"--prediction: expected one of {', '.join(PREDICTIONS)}, got {prediction!r}")
        self.ego_driver, self.target_speed = ego_driver, float(target_speed)
        self.prediction = prediction
        """The planner's prediction of moving vehicles in the scenarios this world builds (``grid.prediction``)."""
        self._render = render
        self._env: Any = None
        self._dt = 1.0 / SIMULATION_FREQUENCY
        self._substeps = int(round(CONTROL_PERIOD * SIMULATION_FREQUENCY))
        self._ego: Any = None
        self._others: list[Any] = []
        self._lanes = 0
        self._width = 4.0
        self._collided = False
        self._step = 0
        self.history: list[Snapshot] = []

    # --- the world ---

    def _make(self) -> Any:
        if self._env is None:
            import gymnasium as gym
            import highway_env  # noqa: F401  (registers the environments)

            kwargs = {"render_mode": "rgb_array"} if self._render else {}
            self._env = gym.make(self.env_id, config=self.config.env_config(), **kwargs)
        return self._env

    @property
    def duration(self) -> float:
        """The episode length [s] (highway-env's ``duration``)."""
        return float(self._make().unwrapped.config["duration"])

    def build(self, seed: int) -> Scenario:
        """Reset highway-env for ``seed`` and describe its world as a :class:`Scenario` (module docstring)."""
        self._reset_env(seed)
        ego = self._state().ego
        road_length = 10_000.0  # highway-env's straight_road_network
        goal = min(ego.x + GOAL_SPEED_BOUND * self.duration, road_length - 1.0)
        return Scenario.model_validate({
            "name": f"{self.env_id}-seed{seed}",
            "description": f"highway-env {self.env_id} ({json.dumps(self.config.model_dump(exclude_none=True))}), "
                           f"seed {seed}",
            "road": {"length": road_length, "lanes": self._lanes, "lane_width": self._width},
            "ego": {"lane": self._lane_of(ego.y), "x": ego.x, "y": ego.y, "heading": ego.psi, "speed": ego.v},
            "goal": {"lane": self._lane_of(ego.y), "x": goal},
            "target_speed": self.target_speed,
            "grid": {"cell_length": 3.0, "cell_time": CELL_TIME, "prediction": self.prediction},
        })

    def _lane_of(self, y: float) -> int:
        return int(min(max(round(y / self._width), 0), self._lanes - 1))

    def _reset_env(self, seed: int) -> None:
        env = self._make()
        env.reset(seed=int(seed))
        base = env.unwrapped
        lane = base.road.network.graph["0"]["1"][0]
        self._lanes = len(base.road.network.graph["0"]["1"])
        self._width = float(lane.width)
        ego = base.vehicle
        if self.ego_driver == "idm-mobil":
            from highway_env.vehicle.behavior import IDMVehicle

            idm = IDMVehicle(base.road, ego.position, ego.heading, ego.speed, target_speed=self.target_speed)
            base.road.vehicles[base.road.vehicles.index(ego)] = idm
            base.controlled_vehicles = [idm]
            ego = idm
        else:
            ego.action = {"acceleration": 0.0, "steering": 0.0}
        self._ego = ego
        self._others = [v for v in base.road.vehicles if v is not ego]
        self._collided = False
        self._step = 0
        self.history = []

    def reset(self, scenario: Scenario, seed: int) -> SimState:
        """Rebuild the world of ``seed`` (the scenario's ego is highway-env's, see the module docstring)."""
        self._reset_env(seed)
        self._record()
        return self._state()

    # --- running ---

    def step(self, control: Control) -> SimState:
        if self._ego is None:
            raise RuntimeError("call reset(scenario, seed) before step()")
        check_control(control)
        accel, steer = saturate(control)
        base = self._env.unwrapped
        for _ in range(self._substeps):
            if self.ego_driver == "external":
                # highway-env overrides this itself once the ego has crashed (Vehicle.clip_actions).
                self._ego.action = {"acceleration": no_reverse_accel(accel, self._ego.speed, self._dt),
                                    "steering": -steer}
            speed_before = self._ego.speed
            base.road.act()
            base.road.step(self._dt)
            base.time += self._dt
            if speed_before >= 0.0 > self._ego.speed:
                self._ego.speed = 0.0
            if self._ego.crashed and not self._collided:
                self._collided = True
                logger.info("ego collided at t=%.2f s", (self._step + 1) * CONTROL_PERIOD)
        base.steps += 1
        self._step += 1
        self._record()
        return self._state()

    def _to_ours(self, position: np.ndarray) -> tuple[float, float]:
        return float(position[0]), float((self._lanes - 1) * self._width - position[1])

    def objects(self) -> list[ObjectState]:
        out = []
        for index, v in enumerate(self._others):
            x, y = self._to_ours(v.position)
            out.append(ObjectState(object_id=index, category="vehicle", x=x, y=y, heading=-float(v.heading),
                                   speed=float(v.speed), length=float(v.LENGTH), width=float(v.WIDTH)))
        return out

    def _record(self) -> None:
        self.history.append(Snapshot(self._step * CONTROL_PERIOD, self._state().ego, tuple(self.objects())))

    @property
    def collided(self) -> bool:
        return self._collided

    @property
    def ego_vehicle(self) -> Any:
        """The highway-env ego (its frame), for inspection and tests."""
        if self._ego is None:
            raise RuntimeError("call reset(scenario, seed) first")
        return self._ego

    def _state(self) -> SimState:
        x, y = self._to_ours(self._ego.position)
        state = VehicleState(x, y, -float(self._ego.heading), float(self._ego.speed))
        return SimState(time=self._step * CONTROL_PERIOD, ego=state, collided=self._collided, step=self._step)

    def render(self, overlays: Sequence[Overlay] = ()) -> np.ndarray:
        """highway-env's own top-down frame around the ego (its viewer), with ``overlays`` drawn on top
        (H x W x 3 uint8)."""
        if self._env is None or not self._render:
            raise RuntimeError("render: build the world with render=True and reset it first")
        import pygame

        # The GIF's legend names the ego's and the other vehicles' colours (afsp.experiments.video); highway-env
        # would draw the traffic in its own blue.
        for vehicle in self._env.unwrapped.road.vehicles:
            vehicle.color = EGO_RGB if vehicle is self._ego else VEHICLE_RGB
        self._env.render()
        surface = self._env.unwrapped.viewer.sim_surface
        for overlay in overlays:
            env_points = np.column_stack([overlay.points[:, 0], (self._lanes - 1) * self._width - overlay.points[:, 1]])
            pixels = [surface.vec2pix(p) for p in env_points]
            if len(pixels) == 1:
                pygame.draw.circle(surface, overlay.color, pixels[0], max(1, overlay.width // 2))
            elif pixels:
                pygame.draw.lines(surface, overlay.color, False, pixels, overlay.width)
        # surfarray gives W x H x 3; the protocol promises H x W x 3.
        return np.ascontiguousarray(np.moveaxis(pygame.surfarray.array3d(surface), 0, 1), dtype=np.uint8)

    def close(self) -> None:
        if self._env is not None:
            self._env.close()
            self._env = None
