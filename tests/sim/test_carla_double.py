"""A small stand-in for the ``carla`` client package: a server with one straight road, for the backend tests.

The road runs from CARLA (ox, oy) along CARLA yaw ``yaw`` (degrees, clockwise); lane k = 0 is the rightmost
driving lane (OpenDRIVE id -(k+1)), a sidewalk lies to its right and one opposite-direction lane to the left
of the leftmost. ``bend_after`` makes the lanes drift left beyond that distance. Bodies move with a crude
kinematic model; the collision sensor fires on footprint overlap; cameras deliver a constant BGRA image.
The tests at the end check that the double only uses names the real package has (when it is installed).
"""

from __future__ import annotations

import copy
import fnmatch
import itertools
import math
import sys
import types
from dataclasses import dataclass, field
from typing import Any

import pytest


@dataclass
class Location:
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0


@dataclass
class Vector3D:
    x: float = 0.0
    y: float = 0.0
    z: float = 0.0


@dataclass
class Rotation:
    pitch: float = 0.0
    yaw: float = 0.0
    roll: float = 0.0


@dataclass
class Transform:
    location: Location = field(default_factory=Location)
    rotation: Rotation = field(default_factory=Rotation)


@dataclass
class BoundingBox:
    location: Location
    extent: Vector3D


class LaneType:
    Driving = "Driving"
    Sidewalk = "Sidewalk"


@dataclass
class VehicleControl:
    throttle: float = 0.0
    steer: float = 0.0
    brake: float = 0.0
    hand_brake: bool = False
    reverse: bool = False


class WalkerControl:
    def __init__(self) -> None:
        self.direction = Vector3D(1.0, 0.0, 0.0)
        self.speed = 0.0
        self.jump = False


@dataclass
class WorldSettings:
    synchronous_mode: bool = False
    fixed_delta_seconds: float | None = None
    no_rendering_mode: bool = False


# --- map ---

@dataclass
class Road:
    ox: float = 120.0
    oy: float = -40.0
    oz: float = 0.5
    yaw: float = 30.0
    lanes: int = 4
    lane_width: float = 3.5
    length: float = 400.0
    bend_after: float | None = None

    def forward(self) -> tuple[float, float]:
        return math.cos(math.radians(self.yaw)), math.sin(math.radians(self.yaw))

    def left(self) -> tuple[float, float]:
        # Clockwise yaw, y to the right: the left of heading yaw is yaw - 90 deg.
        return math.cos(math.radians(self.yaw - 90)), math.sin(math.radians(self.yaw - 90))

    def drift(self, s: float) -> float:
        return 0.0 if self.bend_after is None or s <= self.bend_after else 0.1 * (s - self.bend_after)

    def point(self, k: int, s: float) -> Location:
        (fx, fy), (lx, ly) = self.forward(), self.left()
        lateral = k * self.lane_width + self.drift(s)
        return Location(self.ox + s * fx + lateral * lx, self.oy + s * fy + lateral * ly, self.oz)


class Waypoint:
    def __init__(self, road: Road, k: int, s: float) -> None:
        self._road, self.k, self.s = road, k, s
        self.road_id, self.section_id = 7, 0
        self.lane_width = road.lane_width
        if k < 0:
            self.lane_id, self.lane_type = 0, LaneType.Sidewalk
        elif k < road.lanes:
            self.lane_id, self.lane_type = -(k + 1), LaneType.Driving
        else:
            self.lane_id, self.lane_type = 1, LaneType.Driving

    @property
    def transform(self) -> Transform:
        yaw = self._road.yaw
        if self._road.bend_after is not None and self.s > self._road.bend_after:
            yaw -= math.degrees(math.atan(0.1))
        if self.k >= self._road.lanes:
            yaw += 180.0
        return Transform(self._road.point(self.k, self.s), Rotation(yaw=yaw))

    def next(self, distance: float) -> list[Waypoint]:
        s = self.s + distance
        return [Waypoint(self._road, self.k, s)] if s <= self._road.length else []

    def previous(self, distance: float) -> list[Waypoint]:
        s = self.s - distance
        return [Waypoint(self._road, self.k, s)] if s >= 0.0 else []

    def get_left_lane(self) -> Waypoint | None:
        return Waypoint(self._road, self.k + 1, self.s) if self.k < self._road.lanes else None


class Map:
    def __init__(self, name: str, road: Road, spawn_s: tuple[float, ...] = (30.0, 60.0)) -> None:
        self.name, self.road, self._spawn_s = name, road, spawn_s

    def get_spawn_points(self) -> list[Transform]:
        return [Waypoint(self.road, k, s).transform for s in self._spawn_s for k in range(self.road.lanes)]

    def get_waypoint(self, location: Location, project_to_road: bool = True,
                     lane_type: str = LaneType.Driving) -> Waypoint | None:
        road = self.road
        (fx, fy), (lx, ly) = road.forward(), road.left()
        dx, dy = location.x - road.ox, location.y - road.oy
        s = min(max(dx * fx + dy * fy, 0.0), road.length)
        lateral = dx * lx + dy * ly - road.drift(s)
        k = min(max(round(lateral / road.lane_width), 0), road.lanes - 1)
        return Waypoint(road, k, s)


# --- blueprints ---

class Attribute:
    def __init__(self, id: str, value: str) -> None:  # noqa: A002 - carla's name
        self.id, self._value = id, value

    def as_str(self) -> str:
        return self._value


class Blueprint:
    def __init__(self, id: str, **attributes: str) -> None:  # noqa: A002
        self.id = id
        self._attributes = {"role_name": "", **attributes}

    def has_attribute(self, name: str) -> bool:
        return name in self._attributes

    def set_attribute(self, name: str, value: str) -> None:
        if name not in self._attributes:
            raise IndexError(f"blueprint {self.id} has no attribute {name}")
        self._attributes[name] = value

    def get(self, name: str) -> str:
        return self._attributes[name]

    def __iter__(self):
        return iter([Attribute(k, v) for k, v in self._attributes.items()])


DEFAULT_LIBRARY = (
    Blueprint("vehicle.tesla.model3", number_of_wheels="4"),
    Blueprint("vehicle.lincoln.mkz_2020", number_of_wheels="4"),
    Blueprint("vehicle.carlamotors.carlacola", number_of_wheels="4"),
    Blueprint("static.prop.trafficcone01"),
    Blueprint("static.prop.streetbarrier"),
    Blueprint("static.prop.box01"),
    Blueprint("walker.pedestrian.0001", age="adult"),
    Blueprint("walker.pedestrian.0011", age="child"),
    Blueprint("sensor.other.collision"),
    Blueprint("sensor.camera.rgb", image_size_x="800", image_size_y="600", fov="90"),
)

EXTENTS = {"vehicle": (2.4, 1.05, 0.75), "static": (0.2, 0.2, 0.35), "walker": (0.25, 0.25, 0.9)}


class Library:
    def __init__(self, blueprints: tuple[Blueprint, ...]) -> None:
        self._blueprints = blueprints

    def find(self, id: str) -> Blueprint:  # noqa: A002
        for blueprint in self._blueprints:
            if blueprint.id == id:
                return copy.deepcopy(blueprint)
        raise IndexError(f"no blueprint {id}")

    def filter(self, pattern: str) -> list[Blueprint]:
        return [copy.deepcopy(b) for b in self._blueprints if fnmatch.fnmatchcase(b.id, pattern)]

    def __iter__(self):
        return iter(self._blueprints)


# --- actors ---

@dataclass
class Wheel:
    max_steer_angle: float
    position: Vector3D


@dataclass
class PhysicsControl:
    wheels: list[Wheel]


class Image:
    def __init__(self, frame: int, width: int, height: int) -> None:
        self.frame, self.width, self.height = frame, width, height
        self.raw_data = bytes([10, 20, 30, 255]) * (width * height)  # B, G, R, A


class CollisionEvent:
    def __init__(self, frame: int, other: Actor) -> None:
        self.frame, self.other_actor = frame, other


class Actor:
    def __init__(self, world: World, blueprint: Blueprint, transform: Transform, parent: Actor | None) -> None:
        self.id = next(world.ids)
        self.type_id = blueprint.id
        self.attributes = dict(blueprint._attributes)
        self._world, self.parent = world, parent
        self._transform = copy.deepcopy(transform)
        self.velocity = Vector3D()
        self.control: Any = None
        self.constant_velocity: Vector3D | None = None
        self.listener: Any = None
        self.alive = True
        extent = EXTENTS.get(blueprint.id.split(".")[0], (0.0, 0.0, 0.0))
        self.bounding_box = BoundingBox(Location(0.0, 0.0, extent[2]), Vector3D(*extent))

    def get_transform(self) -> Transform:
        return copy.deepcopy(self._transform)

    def set_transform(self, transform: Transform) -> None:
        self._transform = copy.deepcopy(transform)

    def get_velocity(self) -> Vector3D:
        return copy.deepcopy(self.velocity)

    def set_target_velocity(self, velocity: Vector3D) -> None:
        self.velocity = copy.deepcopy(velocity)

    def enable_constant_velocity(self, velocity: Vector3D) -> None:
        self.constant_velocity = copy.deepcopy(velocity)

    def apply_control(self, control: Any) -> None:
        self.control = control
        self._world.controls.append((self.id, copy.copy(control)))

    def get_physics_control(self) -> PhysicsControl:
        # Wheel positions in world centimetres: front axle 1.4 m ahead of the centre, rear 1.4 m behind.
        tf = self._transform
        c, s = math.cos(math.radians(tf.rotation.yaw)), math.sin(math.radians(tf.rotation.yaw))
        wheels = []
        for ax, ay, steer in ((1.4, -0.8, 70.0), (1.4, 0.8, 70.0), (-1.4, -0.8, 0.0), (-1.4, 0.8, 0.0)):
            wheels.append(Wheel(steer, Vector3D(100 * (tf.location.x + c * ax - s * ay),
                                                100 * (tf.location.y + s * ax + c * ay), 100 * tf.location.z)))
        return PhysicsControl(wheels)

    def listen(self, callback: Any) -> None:
        self.listener = callback

    def stop(self) -> None:
        self.listener = None

    def destroy(self) -> bool:
        if self.alive:
            self.alive = False
            self._world.actors.pop(self.id, None)
            self._world.destroyed.append(self.id)
        return True


WHEELBASE = 2.8


class World:
    def __init__(self, server: Server) -> None:
        self.server = server
        self.ids = itertools.count(100)
        self.actors: dict[int, Actor] = {}
        self.destroyed: list[int] = []
        self.controls: list[tuple[int, Any]] = []
        self.frame = 0
        self.ticks = 0

    def get_map(self) -> Map:
        return self.server.map

    def get_blueprint_library(self) -> Library:
        return Library(self.server.library)

    def get_settings(self) -> WorldSettings:
        return copy.deepcopy(self.server.settings)

    def apply_settings(self, settings: WorldSettings) -> int:
        self.server.settings = copy.deepcopy(settings)
        self.server.settings_history.append(copy.deepcopy(settings))
        return self.frame

    def try_spawn_actor(self, blueprint: Blueprint, transform: Transform, attach_to: Actor | None = None) -> Any:
        if blueprint.id in self.server.unspawnable:
            return None
        actor = Actor(self, blueprint, transform, attach_to)
        self.actors[actor.id] = actor
        return actor

    def spawn_actor(self, blueprint: Blueprint, transform: Transform, attach_to: Actor | None = None) -> Actor:
        actor = self.try_spawn_actor(blueprint, transform, attach_to)
        if actor is None:
            raise RuntimeError("Spawn failed because of collision at spawn position")
        return actor

    def tick(self, seconds: float = 0.0) -> int:
        if not self.server.settings.synchronous_mode:
            raise AssertionError("tick() outside synchronous mode")
        self.ticks += 1
        if self.server.interrupt_at == self.ticks:
            raise KeyboardInterrupt
        dt = self.server.settings.fixed_delta_seconds
        self.frame += 1
        for actor in list(self.actors.values()):
            if actor.parent is None and not actor.type_id.startswith("sensor."):
                self._move(actor, dt)
        self._collisions()
        for actor in list(self.actors.values()):
            if actor.type_id == "sensor.camera.rgb" and actor.listener is not None:
                actor.listener(Image(self.frame, int(actor.attributes["image_size_x"]),
                                     int(actor.attributes["image_size_y"])))
        return self.frame

    def _move(self, actor: Actor, dt: float) -> None:
        tf = actor._transform
        yaw = math.radians(tf.rotation.yaw)
        if actor.constant_velocity is not None:
            v = actor.constant_velocity.x
            actor.velocity = Vector3D(v * math.cos(yaw), v * math.sin(yaw), 0.0)
        elif isinstance(actor.control, VehicleControl):
            control = actor.control
            speed = actor.velocity.x * math.cos(yaw) + actor.velocity.y * math.sin(yaw)
            if control.hand_brake:
                speed = 0.0
            else:
                speed = max(0.0, speed + (4.0 * control.throttle - 8.0 * control.brake) * dt)
                # Positive CARLA steer turns right, i.e. the yaw grows (clockwise).
                yaw += speed * math.tan(control.steer * math.radians(70.0)) / WHEELBASE * dt
                tf.rotation.yaw = math.degrees(yaw)
            actor.velocity = Vector3D(speed * math.cos(yaw), speed * math.sin(yaw), 0.0)
        elif isinstance(actor.control, WalkerControl):
            d = actor.control.direction
            actor.velocity = Vector3D(d.x * actor.control.speed, d.y * actor.control.speed, 0.0)
        tf.location.x += actor.velocity.x * dt
        tf.location.y += actor.velocity.y * dt

    def _collisions(self) -> None:
        sensors = [a for a in self.actors.values() if a.type_id == "sensor.other.collision" and a.listener]
        for sensor in sensors:
            ego = sensor.parent
            for other in self.actors.values():
                if other is ego or other.type_id.startswith("sensor."):
                    continue
                dx = other._transform.location.x - ego._transform.location.x
                dy = other._transform.location.y - ego._transform.location.y
                yaw = math.radians(ego._transform.rotation.yaw)
                fwd, side = dx * math.cos(yaw) + dy * math.sin(yaw), -dx * math.sin(yaw) + dy * math.cos(yaw)
                reach = max(other.bounding_box.extent.x, other.bounding_box.extent.y)
                if (abs(fwd) < ego.bounding_box.extent.x + reach
                        and abs(side) < ego.bounding_box.extent.y + reach):
                    sensor.listener(CollisionEvent(self.frame, other))


@dataclass
class Server:
    """What the fake server holds; tests reach into it to check the backend's effects."""

    version: str = "0.9.16"
    reachable: bool = True
    map: Map = field(default_factory=lambda: Map("Carla/Maps/Town06", Road()))
    maps: tuple[str, ...] = ("/Game/Carla/Maps/Town03", "/Game/Carla/Maps/Town06")
    library: tuple[Blueprint, ...] = DEFAULT_LIBRARY
    settings: WorldSettings = field(default_factory=WorldSettings)
    settings_history: list[WorldSettings] = field(default_factory=list)
    unspawnable: set[str] = field(default_factory=set)
    interrupt_at: int | None = None
    loads: list[str] = field(default_factory=list)
    world: World | None = None
    clients: list[tuple[str, int, float]] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.world = World(self)

    def live_actors(self) -> list[Actor]:
        return list(self.world.actors.values())


def make_fake_carla(server: Server, client_version: str = "0.9.16") -> types.ModuleType:
    """A module object that stands for ``carla`` and talks to ``server``."""

    class Client:
        def __init__(self, host: str = "127.0.0.1", port: int = 2000, worker_threads: int = 0) -> None:
            self.host, self.port, self.timeout = host, port, 5.0

        def set_timeout(self, seconds: float) -> None:
            self.timeout = seconds

        def get_server_version(self) -> str:
            server.clients.append((self.host, self.port, self.timeout))
            if not server.reachable:
                raise RuntimeError(f"time-out of {int(self.timeout * 1000)}ms while waiting for the simulator, "
                                   f"make sure the simulator is ready and connected to {self.host}:{self.port}")
            return server.version

        def get_client_version(self) -> str:
            return client_version

        def get_world(self) -> World:
            return server.world

        def get_available_maps(self) -> list[str]:
            return list(server.maps)

        def load_world(self, name: str, reset_settings: bool = True) -> World:
            server.loads.append(name)
            server.map = Map(f"Carla/Maps/{name}", server.map.road)
            for actor in list(server.world.actors.values()):
                actor.destroy()
            if reset_settings:
                server.settings = WorldSettings()
            return server.world

    module = types.ModuleType("carla")
    for obj in (Location, Vector3D, Rotation, Transform, LaneType, VehicleControl, WalkerControl, WorldSettings):
        setattr(module, obj.__name__, obj)
    module.Client = Client
    module.__spec__ = None
    return module


def install_fake_carla(monkeypatch: pytest.MonkeyPatch, server: Server | None = None) -> Server:
    """Answer ``import carla`` with a client of ``server`` (a fresh one by default) for one test."""
    server = server or Server()
    monkeypatch.setitem(sys.modules, "carla", make_fake_carla(server))
    return server


# --- the double must not drift from the real API ---

USED = {
    "Client": ["set_timeout", "get_server_version", "get_client_version", "get_world", "get_available_maps",
               "load_world"],
    "World": ["get_map", "get_blueprint_library", "get_settings", "apply_settings", "try_spawn_actor",
              "spawn_actor", "tick"],
    "Map": ["get_spawn_points", "get_waypoint"],
    "Waypoint": ["transform", "lane_width", "lane_id", "lane_type", "road_id", "section_id", "s", "next",
                 "previous", "get_left_lane"],
    "Actor": ["id", "type_id", "get_transform", "set_transform", "get_velocity", "set_target_velocity",
              "enable_constant_velocity", "bounding_box", "destroy"],
    "Vehicle": ["apply_control", "get_physics_control"],
    "Sensor": ["listen", "stop"],
    "WheelPhysicsControl": ["max_steer_angle", "position"],
    "VehiclePhysicsControl": ["wheels"],
    "WorldSettings": ["synchronous_mode", "fixed_delta_seconds"],
    "VehicleControl": ["throttle", "steer", "brake", "hand_brake"],
    "WalkerControl": ["direction", "speed"],
    "Image": ["raw_data", "width", "height", "frame"],
    "ActorBlueprint": ["id", "has_attribute", "set_attribute"],
    "ActorAttribute": ["id", "as_str"],
    "BlueprintLibrary": ["find"],
    "CollisionEvent": ["other_actor"],
}


@pytest.mark.parametrize("cls", sorted(USED))
def test_backend_uses_only_names_of_the_real_carla_api(cls: str) -> None:
    carla = pytest.importorskip("carla")
    real = getattr(carla, cls)
    missing = [name for name in USED[cls] if not hasattr(real, name)]
    assert not missing, f"carla.{cls} lacks {missing}"


def test_the_double_road_puts_lane_one_to_the_left_of_lane_zero() -> None:
    road = Road(ox=0.0, oy=0.0, yaw=0.0, lane_width=3.5)
    # CARLA y points right, so the lane to the left lies at negative y.
    assert road.point(1, 0.0).y == pytest.approx(-3.5)
    assert road.point(0, 10.0).x == pytest.approx(10.0)
