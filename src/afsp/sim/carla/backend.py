"""The CARLA backend of the ``Simulator`` protocol: the paper's simulator behind the same seam.

Connection. ``CarlaConfig`` (or ``CARLA_HOST``/``CARLA_PORT``/``CARLA_TIMEOUT``/``CARLA_TOWN``/``CARLA_START``)
names the server; the first ``reset`` connects, checks that the server's version is the client package's,
loads the town (unless it is already loaded) and puts the world in synchronous mode with a fixed step of
``CONTROL_PERIOD`` (10 Hz): one ``step`` is one ``world.tick()``.

World. The scenario's straight road is laid onto a straight stretch of the town (``afsp.sim.carla.frame``):
the start waypoint (by option, or the first spawn point whose lane has the scenario's lanes to its left and
runs straight for the whole road plus ``road_margin``) is our lane 0 at x = 0. The ego (``ego_blueprint``),
the scenario's obstacles (``afsp.sim.carla.blueprints``), an RGB camera with the intrinsics and mount of
``afsp.perception.Camera``, a collision sensor and a top-down camera for ``render`` are spawned; nothing else
of the town's traffic is touched. Moving vehicles keep their speed (``enable_constant_velocity``), parked
ones hold their hand brake, walkers walk along their heading at their speed; props stand where they are put.
One warm-up tick lets the bodies settle on the road before t = 0.

Control. The MPC's (acceleration, steering angle) becomes ``VehicleControl`` through
``afsp.sim.control_mapping`` (PID on speed, steering normalised by the front wheels' ``max_steer_angle`` and
matched in curvature to the vehicle's wheelbase), after the same saturation as the other backends.

Ground truth. ``objects()`` reads every obstacle actor's pose, speed and bounding box from the server, in
scenario order; a circle's radius is never reported smaller than the prop's footprint. ``camera_image()`` is
the front camera's frame of the last tick (for the VLM detector); ``render`` is the top-down camera's frame
with the overlays projected onto it.

Hygiene. Every actor this backend spawns is destroyed, and the world's original settings are restored, by
``close()``, when a ``reset`` fails half-way, when the simulator is used as a context manager and left by an
exception (Ctrl-C included), and at interpreter exit for any simulator still open (so a closed loop that
dies or is interrupted does not leave a server stuck in synchronous mode).
"""

from __future__ import annotations

import atexit
import importlib
import importlib.util
import logging
import math
import os
import queue
import re
import threading
import weakref
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import ModuleType
from typing import Any

import numpy as np

from afsp.perception.camera import Camera
from afsp.scenario.model import Obstacle, Scenario
from afsp.scenario.state import Control, ObjectState, VehicleState
from afsp.sim.bicycle import check_control, saturate
from afsp.sim.carla.blueprints import (
    EGO_BLUEPRINT,
    BlueprintChoice,
    LibraryEntry,
    library_entries,
    resolve_blueprint,
)
from afsp.sim.carla.frame import RoadFrame, StretchCheck, StretchError, check_stretch, find_stretch, frame_at
from afsp.sim.control_mapping import ControlMapper, PedalGains, SteerMapping
from afsp.sim.protocol import CONTROL_PERIOD, Overlay, SimState
from afsp.sim.view import ViewConfig

log = logging.getLogger(__name__)

MISSING_EXTRA = ("simulator carla: the CARLA client package is not installed; "
                 "install it with pip install 'afsp[carla]' (carla==0.9.16, matching your server)")

SPAWN_LIFT = 0.3
"""Height above the road surface at which vehicles and walkers are dropped in [m]."""

PROP_LIFT = 0.05
"""Height above the road surface at which props are placed [m]."""

TOP_DOWN_FOV = 90.0
"""Horizontal field of view of the top-down render camera [deg]; its height follows from the view scale."""


class CarlaSetupError(ValueError):
    """The CARLA server, its version, town or start cannot host the run; the message says what to change.

    A ``ValueError`` so that the command line reports it in one line like any other bad option.
    """


# --- configuration -------------------------------------------------------------------------------------

Start = tuple[float, float, float] | int | None
"""Where our lane 0 at x = 0 is: None (search the spawn points), a spawn-point index, or a CARLA location."""


def parse_start(text: str) -> Start:
    """``auto``, ``spawn:N`` or ``x,y,z`` (CARLA metres) as a :data:`Start`."""
    value = text.strip().lower()
    if value in ("", "auto"):
        return None
    if value.startswith("spawn:"):
        try:
            index = int(value[len("spawn:"):])
        except ValueError:
            raise ValueError(f"CARLA start: expected auto, spawn:N or x,y,z, got {text!r}") from None
        if index < 0:
            raise ValueError(f"CARLA start: expected a spawn-point index >= 0, got {index}")
        return index
    parts = value.split(",")
    try:
        if len(parts) == 3:
            x, y, z = (float(p) for p in parts)
            return (x, y, z)
    except ValueError:
        pass
    raise ValueError(f"CARLA start: expected auto, spawn:N or x,y,z, got {text!r}")


@dataclass(frozen=True)
class CarlaConfig:
    """Settings of the CARLA backend (module docstring)."""

    host: str = "127.0.0.1"
    """Server host name or address."""
    port: int = 2000
    """Server RPC port."""
    timeout: float = 10.0
    """RPC timeout [s]; also how long a missing server is waited for."""
    town: str | None = "Town06"
    """Map to load (``Town06``: long, straight multi-lane highways); None keeps the loaded one."""
    start: Start = None
    """Our lane 0 at x = 0 (see :data:`Start`)."""
    road_margin: float = 20.0
    """Straight road required before x = 0 and after the scenario's length [m]."""
    ego_blueprint: BlueprintChoice = EGO_BLUEPRINT
    camera: Camera = field(default_factory=Camera)
    """Front RGB camera: intrinsics and mount, shared with the oracle detector."""
    view: ViewConfig = field(default_factory=ViewConfig)
    """Top-down render frame."""
    gains: PedalGains = field(default_factory=PedalGains)
    match_curvature: bool = True
    """Convert the MPC's wheel angle to the CARLA vehicle's wheelbase (``afsp.sim.control_mapping``)."""
    stretch: StretchCheck = field(default_factory=StretchCheck)
    sensor_timeout: float = 5.0
    """How long a tick's camera frame is waited for [s]."""
    allow_version_mismatch: bool = False
    """Run against a server whose version differs from the client package's (not recommended)."""

    def __post_init__(self) -> None:
        if not self.host:
            raise ValueError("CARLA host: expected a host name or address, got an empty string")
        if not 0 < int(self.port) < 65536:
            raise ValueError(f"CARLA port: expected a TCP port 1..65535, got {self.port}")
        if not self.timeout > 0 or not self.sensor_timeout > 0:
            raise ValueError("CARLA timeout/sensor_timeout: expected positive seconds")
        if self.road_margin < 0:
            raise ValueError(f"CARLA road_margin: expected a non-negative length [m], got {self.road_margin}")

    @classmethod
    def from_env(cls, env: Mapping[str, str] | None = None, **overrides: Any) -> CarlaConfig:
        """Defaults, then ``CARLA_HOST``/``CARLA_PORT``/``CARLA_TIMEOUT``/``CARLA_TOWN``/``CARLA_START``, then
        ``overrides`` (keyword arguments of this class; None values are ignored)."""
        env = os.environ if env is None else env
        values: dict[str, Any] = {}
        if env.get("CARLA_HOST"):
            values["host"] = env["CARLA_HOST"].strip()
        if env.get("CARLA_PORT"):
            try:
                values["port"] = int(env["CARLA_PORT"])
            except ValueError:
                raise ValueError(f"CARLA_PORT: expected a TCP port number, got {env['CARLA_PORT']!r}") from None
        if env.get("CARLA_TIMEOUT"):
            try:
                values["timeout"] = float(env["CARLA_TIMEOUT"])
            except ValueError:
                raise ValueError(f"CARLA_TIMEOUT: expected seconds, got {env['CARLA_TIMEOUT']!r}") from None
        if env.get("CARLA_TOWN"):
            town = env["CARLA_TOWN"].strip()
            values["town"] = None if town.lower() in ("current", "none") else town
        if env.get("CARLA_START"):
            values["start"] = parse_start(env["CARLA_START"])
        unknown = set(overrides) - set(cls.__dataclass_fields__)
        if unknown:
            raise ValueError(f"CARLA options: unknown {', '.join(sorted(unknown))}; expected some of "
                             f"{', '.join(cls.__dataclass_fields__)}")
        if isinstance(overrides.get("start"), str):
            overrides["start"] = parse_start(overrides["start"])
        values.update({k: v for k, v in overrides.items() if v is not None})
        return cls(**values)


def check_versions(client_version: str, server_version: str, allow_mismatch: bool = False) -> None:
    """Raise :class:`CarlaSetupError` when the server's X.Y.Z differs from the client package's."""
    def release(text: str) -> str | None:
        match = re.search(r"\d+\.\d+\.\d+", text)
        return match.group(0) if match else None

    client, server = release(client_version), release(server_version)
    if client is None or server is None:
        log.warning("cannot compare CARLA versions: client %r, server %r", client_version, server_version)
        return
    if client != server:
        if allow_mismatch:
            log.warning("CARLA server %s differs from the client package %s", server, client)
            return
        raise CarlaSetupError(f"CARLA versions differ: server {server}, client package {client}; install the "
                              f"matching client (pip install carla=={server}) or run a {client} server")


def import_carla() -> ModuleType:
    """The ``carla`` client package, or :class:`CarlaSetupError` naming the extra to install."""
    try:
        return importlib.import_module("carla")
    except ImportError:
        raise CarlaSetupError(MISSING_EXTRA) from None


def carla_available() -> bool:
    """Whether the ``carla`` package can be imported (without importing it)."""
    try:
        return importlib.util.find_spec("carla") is not None
    except ValueError:  # a module object without a spec, e.g. a test double in sys.modules
        return True


# --- interpreter exit: close whatever is still open --------------------------------------------------

_OPEN: weakref.WeakSet[CarlaSimulator] = weakref.WeakSet()


def close_all() -> None:
    """Close every CARLA simulator still open (registered with ``atexit``)."""
    for sim in list(_OPEN):
        sim.close()


atexit.register(close_all)


# --- the backend -----------------------------------------------------------------------------------------

@dataclass(slots=True)
class _Placed:
    """A scenario obstacle and the CARLA actor that stands for it."""

    index: int
    spec: Obstacle
    actor: Any
    blueprint: str
    walk: tuple[float, float] | None = None  # CARLA direction of a walking walker


class CarlaSimulator:
    """CARLA backend of the ``Simulator`` protocol (module docstring for frames, hygiene and semantics)."""

    def __init__(self, config: CarlaConfig | None = None) -> None:
        self.config = config or CarlaConfig.from_env()
        self._carla: ModuleType | None = None
        self._client: Any = None
        self._world: Any = None
        self._original_settings: Any = None
        self._actors: list[Any] = []  # everything spawned, in spawn order (sensors included)
        self._sensors: list[Any] = []
        self._overhead: Any = None
        self._ego: Any = None
        self._placed: list[_Placed] = []
        self._scenario: Scenario | None = None
        self._frame: RoadFrame | None = None
        self._mapper: ControlMapper | None = None
        self._lock = threading.Lock()
        self._collided = False
        self._collision_with: str | None = None
        self._step = 0
        self._camera_frames: queue.Queue[Any] = queue.Queue()
        self._top_frames: queue.Queue[Any] = queue.Queue()
        self._camera_image: np.ndarray | None = None
        self._top_image: np.ndarray | None = None
        self._top_centre: tuple[float, float] = (0.0, 0.0)  # road-metric centre of the latest top-down image
        self._top_pending: tuple[float, float] = (0.0, 0.0)

    # --- context manager ---

    def __enter__(self) -> CarlaSimulator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- connection ---

    def connect(self) -> None:
        """Connect, check versions, load the town and switch to synchronous 10 Hz (done by the first reset)."""
        if self._world is not None:
            return
        carla = import_carla()
        cfg = self.config
        client = carla.Client(cfg.host, int(cfg.port))
        client.set_timeout(float(cfg.timeout))
        try:
            server_version = client.get_server_version()
        except RuntimeError as exc:
            detail = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise CarlaSetupError(f"CARLA server at {cfg.host}:{cfg.port} did not answer within {cfg.timeout:g} s "
                                  f"({detail}); start the server or set CARLA_HOST/CARLA_PORT") from None
        check_versions(client.get_client_version(), server_version, cfg.allow_version_mismatch)
        world = client.get_world()
        original = world.get_settings()
        if cfg.town is not None and not _same_town(world.get_map().name, cfg.town):
            available = sorted(str(m).rsplit("/", 1)[-1] for m in client.get_available_maps())
            if cfg.town not in available and not any(_same_town(m, cfg.town) for m in available):
                raise CarlaSetupError(f"CARLA town: expected one of {', '.join(available)}, got {cfg.town!r}")
            log.info("loading CARLA town %s", cfg.town)
            world = client.load_world(cfg.town)
        settings = world.get_settings()
        settings.synchronous_mode = True
        settings.fixed_delta_seconds = CONTROL_PERIOD
        world.apply_settings(settings)
        self._carla, self._client, self._world, self._original_settings = carla, client, world, original
        _OPEN.add(self)
        log.info("connected to CARLA %s at %s:%d, town %s, synchronous at %.0f Hz", server_version, cfg.host,
                 cfg.port, world.get_map().name, 1.0 / CONTROL_PERIOD)

    # --- building ---

    def reset(self, scenario: Scenario, seed: int) -> SimState:
        """Lay the scenario onto the town and spawn its actors; ``seed`` is logged (CARLA in synchronous mode
        with constant-velocity traffic has no randomness of ours to seed)."""
        self.connect()
        self._destroy_actors()
        try:
            self._build(scenario)
        except BaseException:
            # A half-built world is of no use to anyone: give the server back as it was.
            self.close()
            raise
        log.debug("built %s in CARLA (seed %d): %d obstacles", scenario.name, seed, len(self._placed))
        return self._state()

    def _build(self, scenario: Scenario) -> None:
        carla, world, cfg = self._carla, self._world, self.config
        assert carla is not None
        self._scenario = scenario
        carla_map = world.get_map()
        frame, start = self._lay_road(carla_map, scenario)
        self._frame = frame
        entries = library_entries(world.get_blueprint_library())
        library = world.get_blueprint_library()
        with self._lock:
            self._collided, self._collision_with = False, None
        self._step = 0

        ego = scenario.ego
        ego_id = resolve_ego(cfg.ego_blueprint, entries)
        self._ego = self._spawn(library, ego_id, "hero", ego.x, scenario.ego_y, ego.heading, SPAWN_LIFT, "ego")
        self._placed = []
        for index, spec in enumerate(scenario.obstacles):
            blueprint = resolve_blueprint(spec.category, entries)
            lift = PROP_LIFT if blueprint.startswith("static.") else SPAWN_LIFT
            actor = self._spawn(library, blueprint, f"afsp-obstacle-{index}", spec.x,
                                spec.y_world(scenario.road.lane_width), spec.heading, lift, f"obstacles[{index}]")
            self._placed.append(_Placed(index, spec, actor, blueprint))

        self._spawn_sensors(library)
        self._mapper = ControlMapper(self._steer_mapping(scenario), cfg.gains, CONTROL_PERIOD)
        # Warm-up tick with everything at rest: bodies settle on the road, sensors deliver a first frame.
        self._ego.apply_control(carla.VehicleControl(throttle=0.0, brake=1.0))
        self._tick()
        for placed in self._placed:
            self._start_motion(placed)
        vx, vy = frame.velocity_to_carla(ego.speed, ego.heading)
        self._ego.apply_control(carla.VehicleControl(throttle=0.0, brake=0.0))
        self._ego.set_target_velocity(carla.Vector3D(vx, vy, 0.0))
        self._mapper.reset(ego.speed)
        self._step = 0
        with self._lock:
            self._collided, self._collision_with = False, None  # the drop onto the road is not a collision
        log.info("scenario %s on %s from road %s lane %s (lateral scale %.3f)", scenario.name, carla_map.name,
                 getattr(start, "road_id", "?"), getattr(start, "lane_id", "?"), frame.lateral_scale)

    def _lay_road(self, carla_map: Any, scenario: Scenario) -> tuple[RoadFrame, Any]:
        carla, cfg = self._carla, self.config
        assert carla is not None
        road = scenario.road
        driving = carla.LaneType.Driving

        def is_driving(wp: Any) -> bool:
            return wp.lane_type == driving

        x_from, x_to = -cfg.road_margin, road.length + cfg.road_margin
        if cfg.start is None:
            candidates = [carla_map.get_waypoint(sp.location, project_to_road=True, lane_type=driving)
                          for sp in carla_map.get_spawn_points()]
            candidates = sorted((c for c in candidates if c is not None),
                                key=lambda w: (w.road_id, w.section_id, w.lane_id, round(w.s, 2)))
            try:
                start, frame = find_stretch(candidates, road.lanes, road.lane_width, x_from, x_to, is_driving,
                                            cfg.stretch)
            except StretchError as exc:
                raise CarlaSetupError(f"CARLA {exc}") from None
            return frame, start
        if isinstance(cfg.start, int):
            points = carla_map.get_spawn_points()
            if cfg.start >= len(points):
                raise CarlaSetupError(f"CARLA start: expected a spawn-point index 0..{len(points) - 1}, "
                                      f"got {cfg.start}")
            location = points[cfg.start].location
        else:
            location = carla.Location(*cfg.start)
        start = carla_map.get_waypoint(location, project_to_road=True, lane_type=driving)
        if start is None:
            raise CarlaSetupError(f"CARLA start: no driving lane near {cfg.start!r}")
        frame = frame_at(start, road.lane_width)
        try:
            check_stretch(start, frame, road.lanes, x_from, x_to, road.lane_width, is_driving, cfg.stretch)
        except StretchError as exc:
            raise CarlaSetupError(f"CARLA start {cfg.start!r}: {exc}") from None
        return frame, start

    def _ground_z(self, cx: float, cy: float) -> float:
        carla = self._carla
        assert carla is not None and self._frame is not None
        wp = self._world.get_map().get_waypoint(carla.Location(cx, cy, self._frame.origin_z), project_to_road=True)
        return float(wp.transform.location.z) if wp is not None else self._frame.origin_z

    def _transform(self, x: float, y: float, heading: float, lift: float) -> Any:
        carla, frame = self._carla, self._frame
        assert carla is not None and frame is not None
        cx, cy = frame.to_carla(x, y)
        return carla.Transform(carla.Location(cx, cy, self._ground_z(cx, cy) + lift),
                               carla.Rotation(pitch=0.0, yaw=frame.heading_to_carla(heading), roll=0.0))

    def _spawn(self, library: Any, blueprint_id: str, role: str, x: float, y: float, heading: float,
               lift: float, what: str) -> Any:
        blueprint = library.find(blueprint_id)
        if blueprint.has_attribute("role_name"):
            blueprint.set_attribute("role_name", role)
        if blueprint.has_attribute("is_invincible"):
            blueprint.set_attribute("is_invincible", "false")
        actor = self._world.try_spawn_actor(blueprint, self._transform(x, y, heading, lift))
        if actor is None:
            raise CarlaSetupError(f"{what}: CARLA could not spawn {blueprint_id} at x = {x:g} m, y = {y:g} m "
                                  f"(the place is occupied or off the road); move it or choose another start")
        self._actors.append(actor)
        return actor

    def _start_motion(self, placed: _Placed) -> None:
        carla, frame, spec, actor = self._carla, self._frame, placed.spec, placed.actor
        assert carla is not None and frame is not None
        if placed.blueprint.startswith("vehicle."):
            if spec.speed != 0.0:
                actor.enable_constant_velocity(carla.Vector3D(float(spec.speed), 0.0, 0.0))  # actor-local x
            else:
                actor.apply_control(carla.VehicleControl(throttle=0.0, brake=1.0, hand_brake=True))
        elif placed.blueprint.startswith("walker.") and spec.speed != 0.0:
            # Walkers are steered each tick (WalkerControl), in CARLA's world frame.
            direction = frame.velocity_to_carla(1.0, spec.heading)
            placed.walk = (direction[0], direction[1]) if spec.speed > 0 else (-direction[0], -direction[1])
            self._walk(placed)

    def _walk(self, placed: _Placed) -> None:
        carla = self._carla
        assert carla is not None and placed.walk is not None
        dx, dy = placed.walk
        control = carla.WalkerControl()  # 0.9.16's constructor takes no arguments
        control.direction = carla.Vector3D(dx, dy, 0.0)  # world frame, unit length
        control.speed = abs(float(placed.spec.speed))
        placed.actor.apply_control(control)

    def _spawn_sensors(self, library: Any) -> None:
        carla, cam, view = self._carla, self.config.camera, self.config.view
        assert carla is not None
        weak = weakref.ref(self)

        collision = self._world.spawn_actor(library.find("sensor.other.collision"), carla.Transform(),
                                            attach_to=self._ego)
        self._actors.append(collision)
        self._sensors.append(collision)
        collision.listen(lambda event: _on_collision(weak, event))

        rgb = library.find("sensor.camera.rgb")
        rgb.set_attribute("image_size_x", str(cam.width))
        rgb.set_attribute("image_size_y", str(cam.height))
        rgb.set_attribute("fov", str(cam.fov_deg))
        # Camera mount is relative to the ego centre on the ground; CARLA's y is to the right.
        mount = carla.Transform(carla.Location(x=cam.mount_x, y=-cam.mount_y, z=cam.mount_z))
        front = self._world.spawn_actor(rgb, mount, attach_to=self._ego)
        self._actors.append(front)
        self._sensors.append(front)
        front.listen(self._camera_frames.put)

        top = library.find("sensor.camera.rgb")
        top.set_attribute("image_size_x", str(view.width))
        top.set_attribute("image_size_y", str(view.height))
        top.set_attribute("fov", str(TOP_DOWN_FOV))
        self._top_pending = self._view_centre()
        overhead = self._world.spawn_actor(top, self._top_transform(self._top_pending))
        self._actors.append(overhead)
        self._sensors.append(overhead)
        overhead.listen(self._top_frames.put)
        self._overhead = overhead

    def _steer_mapping(self, scenario: Scenario) -> SteerMapping:
        physics = self._ego.get_physics_control()
        wheels = list(physics.wheels)
        if len(wheels) < 2:
            raise CarlaSetupError("ego: the CARLA vehicle reports fewer than two wheels in its physics control")
        max_deg = max(float(w.max_steer_angle) for w in wheels[:2])  # wheels 0 and 1 are the front axle
        wheelbase = None
        if self.config.match_curvature and len(wheels) >= 4:
            # Wheel positions are world coordinates in centimetres; wheels 2 and 3 are the rear axle.
            p = [w.position for w in wheels[:4]]
            front = (0.005 * (p[0].x + p[1].x), 0.005 * (p[0].y + p[1].y))
            rear = (0.005 * (p[2].x + p[3].x), 0.005 * (p[2].y + p[3].y))
            length = math.hypot(front[0] - rear[0], front[1] - rear[1])
            if 1.0 <= length <= 10.0:
                wheelbase = length
            else:
                log.warning("ignoring an implausible CARLA wheelbase of %.2f m; steering is not curvature-matched",
                            length)
        return SteerMapping.from_degrees(max_deg, model_length=scenario.ego.length, wheelbase=wheelbase)

    # --- running ---

    def step(self, control: Control) -> SimState:
        if self._ego is None or self._mapper is None:
            raise RuntimeError("call reset(scenario, seed) before step()")
        carla = self._carla
        assert carla is not None
        check_control(control)
        accel, steer = saturate(control)
        command = self._mapper(accel, steer, self._state().ego.v)
        self._ego.apply_control(carla.VehicleControl(throttle=command.throttle, steer=command.steer,
                                                     brake=command.brake))
        for placed in self._placed:
            if placed.walk is not None:
                self._walk(placed)
        self._top_pending = self._view_centre()
        self._overhead.set_transform(self._top_transform(self._top_pending))
        self._tick()
        self._step += 1
        return self._state()

    def _tick(self) -> None:
        frame_id = self._world.tick()
        self._top_centre = self._top_pending
        image = _frame_from(self._camera_frames, frame_id, self.config.sensor_timeout, "front camera")
        if image is not None:
            self._camera_image = _rgb(image)
        image = _frame_from(self._top_frames, frame_id, self.config.sensor_timeout, "top-down camera")
        if image is not None:
            self._top_image = _rgb(image)

    def _centre_of(self, actor: Any) -> tuple[float, float, float]:
        """CARLA (x, y, yaw) of an actor's bounding-box centre (actor origins are not always the centre)."""
        tf = actor.get_transform()
        yaw = float(tf.rotation.yaw)
        box = getattr(actor, "bounding_box", None)
        bx, by = (float(box.location.x), float(box.location.y)) if box is not None else (0.0, 0.0)
        c, s = math.cos(math.radians(yaw)), math.sin(math.radians(yaw))
        return float(tf.location.x) + c * bx - s * by, float(tf.location.y) + s * bx + c * by, yaw

    def _state(self) -> SimState:
        frame = self._frame
        assert frame is not None
        cx, cy, yaw = self._centre_of(self._ego)
        x, y = frame.from_carla(cx, cy)
        velocity = self._ego.get_velocity()
        speed = frame.forward_speed(float(velocity.x), float(velocity.y), yaw)
        ego = VehicleState(x, y, frame.heading_from_carla(yaw), speed)
        return SimState(time=self._step * CONTROL_PERIOD, ego=ego, collided=self.collided, step=self._step)

    def objects(self) -> list[ObjectState]:
        frame = self._frame
        if frame is None:
            raise RuntimeError("call reset(scenario, seed) before objects()")
        out = []
        for placed in self._placed:
            spec, actor = placed.spec, placed.actor
            cx, cy, yaw = self._centre_of(actor)
            x, y = frame.from_carla(cx, cy)
            velocity = actor.get_velocity()
            speed = frame.forward_speed(float(velocity.x), float(velocity.y), yaw)
            ex, ey = _extent(actor)
            if spec.is_box:
                length = 2 * ex if ex > 0.05 else float(spec.length)  # type: ignore[arg-type]
                width = 2 * ey if ey > 0.05 else float(spec.width)  # type: ignore[arg-type]
                radius = None
            else:
                radius = max(float(spec.radius), math.hypot(ex, ey))  # type: ignore[arg-type]
                length = width = 2 * radius
            out.append(ObjectState(object_id=placed.index, category=spec.category, x=x, y=y,
                                   heading=frame.heading_from_carla(yaw), speed=speed, length=length,
                                   width=width, radius=radius))
        return out

    @property
    def collided(self) -> bool:
        with self._lock:
            return self._collided

    @property
    def collision_with(self) -> str | None:
        """Type id of the first actor the ego hit since the last reset (e.g. ``static.prop.trafficcone01``)."""
        with self._lock:
            return self._collision_with

    def _on_collision(self, other_type: str) -> None:
        with self._lock:
            if not self._collided:
                self._collided, self._collision_with = True, other_type
                log.info("ego collided with %s at t=%.2f s", other_type, (self._step + 1) * CONTROL_PERIOD)

    @property
    def road_frame(self) -> RoadFrame:
        """The ours <-> CARLA map of the current scenario."""
        if self._frame is None:
            raise RuntimeError("call reset(scenario, seed) first")
        return self._frame

    @property
    def camera(self) -> Camera:
        """The front camera's model (the oracle detector's, so that boxes line up with the frames)."""
        return self.config.camera

    def camera_image(self) -> np.ndarray:
        """The front RGB camera's frame of the last tick (H x W x 3 uint8), for the VLM detector."""
        if self._camera_image is None:
            raise RuntimeError("no camera frame yet: call reset(scenario, seed) first")
        return self._camera_image.copy()

    # --- rendering ---

    def _view_centre(self) -> tuple[float, float]:
        """Road-metric point under the top-down camera for the ego's current position."""
        assert self._scenario is not None and self._frame is not None
        if self._ego is None:
            x, y = self._scenario.ego.x, self._scenario.ego_y
        else:
            x, y = self._frame.from_carla(*self._centre_of(self._ego)[:2])
        return self._frame.to_road_metric(*self.config.view.centre(self._scenario, x, y))

    def _top_height(self) -> float:
        """Camera height [m] whose ground scale is the view's px/m: f / h = scaling."""
        view = self.config.view
        focal = 0.5 * view.width / math.tan(math.radians(0.5 * TOP_DOWN_FOV))
        return focal / view.scaling

    def _top_transform(self, centre: tuple[float, float]) -> Any:
        carla, frame = self._carla, self._frame
        assert carla is not None and frame is not None
        along, left = centre
        cx, cy = frame.to_carla(along, left / frame.lateral_scale)
        # Looking down with yaw = road - 90 deg puts the road's +x to the image's right and our +y up.
        return carla.Transform(carla.Location(cx, cy, frame.origin_z + self._top_height()),
                               carla.Rotation(pitch=-90.0, yaw=frame.yaw_deg - 90.0, roll=0.0))

    def world_to_pixels(self, points: np.ndarray) -> np.ndarray:
        """World positions (N, 2) [m] as pixels (N, 2) of the latest top-down frame (ground plane)."""
        frame, view = self.road_frame, self.config.view
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        along = pts[:, 0] - self._top_centre[0]
        left = frame.lateral_scale * pts[:, 1] - self._top_centre[1]
        return np.stack([0.5 * view.width + view.scaling * along, 0.5 * view.height - view.scaling * left], axis=1)

    def render(self, overlays: Sequence[Overlay] = ()) -> np.ndarray:
        """The top-down camera's latest frame (H x W x 3 uint8) with ``overlays`` drawn on the road plane."""
        if self._top_image is None:
            raise RuntimeError("call reset(scenario, seed) before render()")
        from PIL import Image, ImageDraw

        image = Image.fromarray(self._top_image)
        draw = ImageDraw.Draw(image)
        for overlay in overlays:
            pixels = [tuple(p) for p in self.world_to_pixels(overlay.points).tolist()]
            if len(pixels) == 1:
                (u, v), r = pixels[0], max(1, overlay.width // 2)
                draw.ellipse((u - r, v - r, u + r, v + r), fill=overlay.color)
            elif pixels:
                draw.line(pixels, fill=overlay.color, width=overlay.width)
        return np.asarray(image, dtype=np.uint8).copy()

    # --- teardown ---

    def _destroy_actors(self) -> None:
        for sensor in self._sensors:
            try:
                sensor.stop()
            except Exception as exc:  # noqa: BLE001 - teardown goes on whatever one actor says
                log.warning("could not stop CARLA sensor %s: %s", getattr(sensor, "id", "?"), exc)
        for actor in reversed(self._actors):
            try:
                actor.destroy()
            except Exception as exc:  # noqa: BLE001
                log.warning("could not destroy CARLA actor %s: %s", getattr(actor, "id", "?"), exc)
        if self._actors:
            log.debug("destroyed %d CARLA actors", len(self._actors))
        self._actors, self._sensors, self._placed = [], [], []
        self._ego, self._mapper, self._overhead = None, None, None
        self._camera_image = self._top_image = None
        self._camera_frames, self._top_frames = queue.Queue(), queue.Queue()

    def close(self) -> None:
        """Destroy every spawned actor and restore the world's original settings; ``reset`` reconnects."""
        if self._world is None:
            return
        self._destroy_actors()
        try:
            self._world.apply_settings(self._original_settings)
        except Exception as exc:  # noqa: BLE001
            log.warning("could not restore the CARLA world settings: %s", exc)
        self._world = self._client = self._original_settings = None
        self._frame = None
        _OPEN.discard(self)


# --- helpers ---------------------------------------------------------------------------------------------

def resolve_ego(choice: BlueprintChoice, entries: Sequence[LibraryEntry]) -> str:
    """The ego's blueprint id, or :class:`CarlaSetupError` when the library has none that matches."""
    for entry in entries:
        if choice.matches(entry.id, entry.attributes):
            return entry.id
    raise CarlaSetupError(f"ego_blueprint: the CARLA server has no blueprint matching {choice.pattern!r}")


def _same_town(map_name: str, town: str) -> bool:
    # Map names come as "Carla/Maps/Town06" or "Town06_Opt".
    return str(map_name).rsplit("/", 1)[-1].removesuffix("_Opt") == town.removesuffix("_Opt")


def _extent(actor: Any) -> tuple[float, float]:
    box = getattr(actor, "bounding_box", None)
    if box is None:
        return 0.0, 0.0
    return abs(float(box.extent.x)), abs(float(box.extent.y))


def _on_collision(weak: weakref.ReferenceType[CarlaSimulator], event: Any) -> None:
    sim = weak()
    if sim is not None:
        sim._on_collision(str(getattr(event.other_actor, "type_id", "unknown")))


def _frame_from(frames: queue.Queue[Any], frame_id: int, timeout: float, what: str) -> Any:
    """The sensor data of tick ``frame_id`` (older data is dropped); None with a warning on a timeout."""
    while True:
        try:
            data = frames.get(timeout=timeout)
        except queue.Empty:
            log.warning("no %s frame for tick %s within %.1f s", what, frame_id, timeout)
            return None
        if data.frame >= frame_id:
            return data


def _rgb(image: Any) -> np.ndarray:
    """A ``carla.Image`` (BGRA bytes) as an H x W x 3 uint8 RGB array."""
    bgra = np.frombuffer(bytes(image.raw_data), dtype=np.uint8).reshape(image.height, image.width, 4)
    return np.ascontiguousarray(bgra[:, :, 2::-1])


def make_carla_simulator(**options: Any) -> CarlaSimulator:
    """The factory's entry: a CARLA simulator configured from the environment and ``options``.

    Fails fast with the extra to install when the ``carla`` package is missing.
    """
    if not carla_available():
        raise CarlaSetupError(MISSING_EXTRA)
    return CarlaSimulator(CarlaConfig.from_env(**options))


__all__ = [
    "CarlaConfig", "CarlaSetupError", "CarlaSimulator", "check_versions", "close_all", "import_carla",
    "make_carla_simulator", "parse_start",
]
