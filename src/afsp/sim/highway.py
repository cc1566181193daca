"""The default backend: highway-env's road, vehicles, collision handling and top-down renderer.

Frames. highway-env draws y downwards, so its frame is ours mirrored in y: a point (x, y) is (x, -y) there and
angles (heading, steering) change sign. Our lane j (centre y = j W, lane 0 rightmost) is highway-env's lane
``("a", "b", j)`` with centre y = -j W. The translation lives in ``_mirror_points`` and ``_mirror_angle`` (the
mirror is its own inverse) and nowhere else.

World. A straight road of the scenario's lanes and lane width from x = -margin to length + margin. Obstacles of the
vehicle kind, and any obstacle with a non-zero speed, become highway-env ``Vehicle``s of their length and width. A
``constant`` one keeps its speed and heading; an ``idm`` one is highway-env's ``IDMVehicle`` with lane changes off,
an ``idm-mobil`` one with MOBIL lane changes on, both with highway-env's default parameters (``docs/traffic.md``)
and the obstacle's desired speed; they react to the ego and to every other object ahead in their lane. A vehicle
that hits something brakes, as highway-env's crashed vehicles do. Lanes carry no speed limit that binds (highway-env
clips an IDM vehicle's desired speed to it). The other obstacles become colliding ``Obstacle``s; a circle of radius
r becomes a square of side 2r (highway-env collides boxes only), while ``objects()`` still reports the radius. The
ego is a plain ``Vehicle`` of the scenario's size; its wheelbase is its length, as in highway-env.

Control. The command is saturated like highway-env's ``ContinuousAction`` (+-5 m/s^2, +-pi/4 rad), limited so
that braking stops rather than reverses (``afsp.sim.bicycle``), and written into the ego's ``action`` dict
(steering mirrored) before every sub-step; gym action spaces and observations are bypassed.

Stepping. One ``step`` is ``CONTROL_PERIOD`` (0.1 s) of ``simulation_frequency`` Hz sub-steps of ``Road.act`` (the
behaviour vehicles decide; plain vehicles and the ego keep their action) then ``Road.step``, as highway-env's own
environments do; the road (``_SettlingRoad``) leaves out the work whose outcome is known, a parked car's step and
the collision check of two bodies that stay apart, and the world it simulates is bitwise highway-env's own
(``tests/sim/test_highway_settling.py``). The road's random generator is seeded with the run seed; highway-env's
IDM and MOBIL draw nothing from it, so runs stay reproducible. A collision is whatever makes highway-env set
``crashed`` on the ego in ``RoadObject.handle_collisions``: an overlap of the footprints, or an overlap predicted
within one sub-step at constant velocity (then highway-env pushes the bodies apart and marks both crashed at the next
sub-step). At 4.2 m/s and 20 Hz that look-ahead is 0.21 m. A crashed ego follows highway-env's override (wheels
straight, braking) and ``collided`` stays True until the next reset.
"""

from __future__ import annotations

import os

# pygame reads the driver when it first initialises; "dummy" would make highway-env's viewer draw nothing.
os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")

import logging  # noqa: E402
import math  # noqa: E402
import struct  # noqa: E402
from collections.abc import Sequence  # noqa: E402
from dataclasses import dataclass, field  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402
from highway_env.road.lane import LineType, StraightLane  # noqa: E402
from highway_env.road.road import Road, RoadNetwork  # noqa: E402
from highway_env.utils import wrap_to_pi  # noqa: E402
from highway_env.vehicle.behavior import IDMVehicle  # noqa: E402
from highway_env.vehicle.kinematics import Vehicle  # noqa: E402
from highway_env.vehicle.objects import Obstacle as HighwayObstacle  # noqa: E402
from highway_env.vehicle.objects import RoadObject  # noqa: E402

from afsp.scenario import limits as L  # noqa: E402
from afsp.scenario.categories import ObjectKind  # noqa: E402
from afsp.scenario.model import Behavior, Obstacle, Scenario  # noqa: E402
from afsp.scenario.state import Control, ObjectState, VehicleState  # noqa: E402
from afsp.scenario.traffic import spawn_traffic  # noqa: E402
from afsp.sim.bicycle import check_control, no_reverse_accel, saturate  # noqa: E402
from afsp.sim.protocol import CONTROL_PERIOD, Overlay, SimState  # noqa: E402
from afsp.sim.view import EGO_RGB, VEHICLE_RGB, ViewConfig, marker_polygon, prop_style  # noqa: E402

logger = logging.getLogger(__name__)

_EGO_COLOR = EGO_RGB
_CRASHED_COLOR = (255, 100, 100)


# --- frame translation (ours <-> highway-env): the only place where y, heading or steering change sign ---

def _mirror_points(points: np.ndarray) -> np.ndarray:
    """World positions (N, 2) [m] in the other frame: y changes sign. Works in both directions."""
    return np.asarray(points, dtype=np.float64) * np.array([1.0, -1.0])


def _mirror_angle(angle: float) -> float:
    """A heading or steering angle [rad] in the other frame. Works in both directions."""
    return -float(angle)


# ----------------------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class HighwayConfig:
    """Settings of the highway backend.

    ``simulation_frequency`` [Hz]: integration and collision-check rate, a multiple of 10 of at least 20.
    ``road_margin`` [m]: road added before x = 0 and after the scenario's length.
    ``view``: the rendered frame.
    """

    simulation_frequency: int = 20
    road_margin: float = 20.0
    view: ViewConfig = field(default_factory=ViewConfig)

    def __post_init__(self) -> None:
        if self.simulation_frequency < 20 or self.simulation_frequency % 10:
            raise ValueError(f"simulation_frequency: expected a multiple of 10 Hz of at least 20, "
                             f"got {self.simulation_frequency}")
        if self.road_margin < 0:
            raise ValueError(f"road_margin: expected a non-negative length [m], got {self.road_margin}")


@dataclass(slots=True)
class _Placed:
    """A scenario obstacle and the highway-env object that stands for it."""

    index: int
    spec: Obstacle
    body: RoadObject
    seen: tuple[bytes, ObjectState] | None = None
    """The body's state when ``objects()`` last reported it, and that report."""


_FLOATS = struct.Struct("<6d?").pack


def _motion_key(vehicle: Vehicle) -> bytes:
    """Everything highway-env's ``Vehicle.step`` reads, bitwise (a float's sign of zero included)."""
    action = vehicle.action
    return vehicle.position.tobytes() + _FLOATS(vehicle.heading, vehicle.speed, action["steering"],
                                                action["acceleration"], vehicle.LENGTH, 0.0, vehicle.crashed)


def _shape_key(body: RoadObject) -> bytes:
    """Everything highway-env's ``RoadObject._is_colliding`` reads of one body, bitwise."""
    return body.position.tobytes() + _FLOATS(body.heading, body.speed, body.LENGTH, body.WIDTH, body.diagonal,
                                             0.0, False)


def _far_apart(body: RoadObject, other: RoadObject, dt: float) -> bool:
    """``RoadObject._is_colliding``'s spherical pre-check with the same arithmetic (``np.linalg.norm`` of a vector
    is the square root of its dot product with itself), without the cost of the call: True when it answers
    "neither intersecting nor about to"."""
    offset = other.position - body.position
    return math.sqrt(offset.dot(offset)) > (body.diagonal + other.diagonal) / 2 + body.speed * dt


class _StraightNetwork(RoadNetwork):
    """highway-env's ``RoadNetwork`` whose closest-lane search (every vehicle's ``on_state_update``, each sub-step)
    does ``StraightLane.distance_with_heading``'s arithmetic inline, the same numpy calls in the same order, without
    its four method calls per lane; any other lane, or no heading, goes to highway-env's own search."""

    def get_closest_lane_index(self, position: np.ndarray, heading: float | None = None) -> Any:
        indexes, distances = [], []
        for _from, to_dict in self.graph.items():
            for _to, lanes in to_dict.items():
                for _id, lane in enumerate(lanes):
                    if heading is None or type(lane) is not StraightLane:
                        return super().get_closest_lane_index(position, heading)
                    delta = position - lane.start
                    s, r = float(np.dot(delta, lane.direction)), float(np.dot(delta, lane.direction_lateral))
                    angle = np.abs(wrap_to_pi(heading - lane.heading))
                    distances.append(abs(r) + max(s - lane.length, 0) + max(0 - s, 0) + 1.0 * angle)
                    indexes.append((_from, _to, _id))
        return indexes[int(np.argmin(distances))]


_SAT_MARGIN = 1e-6
"""[m] How far apart :func:`_boxes_apart` needs the boxes on one axis: far above the rounding of either computation
(positions of a few hundred metres), far below any gap that matters."""


def _boxes_apart(body: RoadObject, other: RoadObject, dt: float) -> bool:
    """True when one of the four edge normals of the two boxes separates them by more than ``_SAT_MARGIN`` even with
    ``body``'s interval stretched by the relative displacement over ``dt``: then highway-env's separating-axis test
    (``utils.are_polygons_intersecting``, which ``RoadObject._is_colliding`` runs on the polygons) finds that axis too
    and answers neither intersecting nor about to. The same projections in closed form on floats (a box's interval
    on an axis is its centre's projection +- its half extents' projections), where highway-env builds and projects
    polygons with numpy for every pair within the spherical pre-check: cars passing a few metres apart."""
    ax, ay = body.position.tolist()
    bx, by = other.position.tolist()
    ca, sa = math.cos(body.heading), math.sin(body.heading)
    cb, sb = math.cos(other.heading), math.sin(other.heading)
    dvx = (body.speed * ca - other.speed * cb) * dt  # displacement of body relative to other
    dvy = (body.speed * sa - other.speed * sb) * dt
    hla, hwa, hlb, hwb = body.LENGTH / 2, body.WIDTH / 2, other.LENGTH / 2, other.WIDTH / 2
    for nx, ny in ((ca, sa), (-sa, ca), (cb, sb), (-sb, cb)):
        ra = hla * abs(ca * nx + sa * ny) + hwa * abs(ca * ny - sa * nx)
        rb = hlb * abs(cb * nx + sb * ny) + hwb * abs(cb * ny - sb * nx)
        pa, pb = ax * nx + ay * ny, bx * nx + by * ny
        min_a, max_a, min_b, max_b = pa - ra, pa + ra, pb - rb, pb + rb
        shift = nx * dvx + ny * dvy
        if shift < 0:
            min_a += shift
        else:
            max_a += shift
        if (min_b - max_a if min_a < min_b else min_a - max_b) > _SAT_MARGIN:
            return True
    return False


class _SettlingRoad(Road):
    """highway-env's ``Road.step`` without the work whose outcome is already known; the outcome is the same.

    - A plain ``Vehicle`` whose last step left it bitwise as it was (standing still with no acceleration: every
      parked car of a static scene, and the ego while it waits with the same command) is not stepped again while
      nothing it reads has changed: ``Vehicle.step`` is a function of those fields, so it would map them to
      themselves again. (Other vehicle classes keep state of their own, e.g. ``IDMVehicle``'s timer, and are
      always stepped.)
    - A pair that ``_is_colliding`` found neither intersecting nor about to is not checked again until one of
      the two bodies moves (a parked car and a cone beside it, every step of a run); ``handle_collisions`` does
      nothing for such a pair. A pair within the spherical pre-check that one box's edge normal separates by a
      clear margin (:func:`_boxes_apart`) is such a pair too, found without building the polygons.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._settled: dict[int, bytes] = {}
        self._apart: dict[tuple[int, int], tuple[bytes, bytes]] = {}

    def step(self, dt: float) -> None:
        if self.record_history:  # a recorded step appends to the history: not a function of the state alone
            super().step(dt)
            return
        for vehicle in self.vehicles:
            if type(vehicle) is not Vehicle or vehicle.impact is not None:
                vehicle.step(dt)
                continue
            before = _motion_key(vehicle)
            if self._settled.get(id(vehicle)) == before:
                continue
            vehicle.step(dt)
            if _motion_key(vehicle) == before:
                self._settled[id(vehicle)] = before
        shapes = {id(body): _shape_key(body) for body in (*self.vehicles, *self.objects)}
        for i, vehicle in enumerate(self.vehicles):
            for other in (*self.vehicles[i + 1:], *self.objects):
                pair = (id(vehicle), id(other))
                state = (shapes[pair[0]], shapes[pair[1]])
                if self._apart.get(pair) == state:
                    continue
                if _far_apart(vehicle, other, dt) or _boxes_apart(vehicle, other, dt):
                    self._apart[pair] = state
                    continue
                intersecting, will_intersect, _ = vehicle._is_colliding(other, dt)
                if intersecting or will_intersect:
                    self._apart.pop(pair, None)
                    vehicle.handle_collisions(other, dt)
                else:
                    self._apart[pair] = state


def _sized(body: RoadObject, length: float, width: float) -> RoadObject:
    # highway-env reads the footprint from LENGTH/WIDTH (class constants by default) and caches the diagonal.
    body.LENGTH = float(length)
    body.WIDTH = float(width)
    body.diagonal = float(np.hypot(length, width))
    return body


class HighwaySimulator:
    """highway-env backend of the ``Simulator`` protocol (module docstring for frames and semantics)."""

    def __init__(self, config: HighwayConfig | None = None) -> None:
        self.config = config or HighwayConfig()
        self._substeps = self.config.simulation_frequency // 10
        self._dt = 1.0 / self.config.simulation_frequency
        self._scenario: Scenario | None = None
        self._road: Road | None = None
        self._ego: Vehicle | None = None
        self._placed: list[_Placed] = []
        self._collided = False
        self._step = 0
        self._surface: Any = None  # highway-env's WorldSurface, created on the first render

    # --- building ---

    def reset(self, scenario: Scenario, seed: int) -> SimState:
        """Build the scenario's road, obstacles (the ``traffic`` block's for ``seed`` too) and ego; ``seed``
        seeds the road's random generator."""
        scenario = spawn_traffic(scenario, seed)  # a no-op when the closed loop has spawned it already
        self._scenario = scenario
        self._road = _SettlingRoad(network=self._network(scenario), np_random=np.random.RandomState(seed),
                                   record_history=False)
        width = scenario.road.lane_width
        self._placed = []
        for index, spec in enumerate(scenario.obstacles):
            body = self._body(spec, width)
            if isinstance(body, Vehicle):
                self._road.vehicles.append(body)
            else:
                self._road.objects.append(body)
            self._placed.append(_Placed(index, spec, body))
        ego = scenario.ego
        (position,) = _mirror_points(np.array([[ego.x, scenario.ego_y]]))
        self._ego = _sized(Vehicle(self._road, position, _mirror_angle(ego.heading), float(ego.speed)),
                           ego.length, ego.width)
        # The ego first: stepped and checked first, as highway-env does with its controlled vehicle.
        self._road.vehicles.insert(0, self._ego)
        self._collided = False
        self._step = 0
        logger.debug("built %s: %d lanes, %d obstacles", scenario.name, scenario.road.lanes,
                     len(self._placed))
        return self._state()

    def _network(self, scenario: Scenario) -> RoadNetwork:
        road, margin = scenario.road, self.config.road_margin
        network = _StraightNetwork()
        for j in range(road.lanes):
            # Our lane j's left edge (towards +y) is highway-env's side 0 (smaller y there); each inner
            # boundary is drawn once, as the striped right edge of the lane above it.
            left = LineType.CONTINUOUS_LINE if j == road.lanes - 1 else LineType.NONE
            right = LineType.CONTINUOUS_LINE if j == 0 else LineType.STRIPED
            start, end = _mirror_points(np.array([[-margin, road.lane_center(j)],
                                                  [road.length + margin, road.lane_center(j)]]))
            # The limit only caps IDM vehicles' desired speeds (the ego is a plain Vehicle), so none binds.
            lane = StraightLane(start, end, width=road.lane_width, line_types=(left, right),
                                speed_limit=L.MAX_SPEED_MPS)
            network.add_lane("a", "b", lane)
        return network

    def _body(self, spec: Obstacle, lane_width: float) -> RoadObject:
        (position,) = _mirror_points(np.array([[spec.x, spec.y_world(lane_width)]]))
        heading = _mirror_angle(spec.heading)
        length, width = (spec.length, spec.width) if spec.is_box else (2 * spec.radius, 2 * spec.radius)
        if spec.behavior is not Behavior.CONSTANT:
            body: RoadObject = IDMVehicle(self._road, position, heading, float(spec.speed),
                                          target_speed=float(spec.desired_speed),
                                          enable_lane_change=spec.behavior is Behavior.IDM_MOBIL)
            body.target_speed = float(spec.desired_speed)  # its constructor reads a desired 0 as "initial speed"
            body.color = VEHICLE_RGB
        elif spec.kind is ObjectKind.VEHICLE or spec.speed != 0.0:
            body = Vehicle(self._road, position, heading, float(spec.speed))
            # highway-env paints every other vehicle and every obstacle the same yellow.
            body.color = VEHICLE_RGB if spec.kind is ObjectKind.VEHICLE else prop_style(spec.category).rgb
        else:
            body = HighwayObstacle(self._road, position, heading)
        return _sized(body, length, width)  # type: ignore[arg-type]

    # --- running ---

    def step(self, control: Control) -> SimState:
        if self._road is None or self._ego is None:
            raise RuntimeError("call reset(scenario, seed) before step()")
        check_control(control)
        accel, steer = saturate(control)
        ego = self._ego
        for _ in range(self._substeps):
            speed_before = ego.speed
            # highway-env overrides this itself once the ego has crashed (Vehicle.clip_actions).
            ego.action = {"acceleration": no_reverse_accel(accel, speed_before, self._dt),
                          "steering": _mirror_angle(steer)}
            self._road.act()
            self._road.step(self._dt)
            if speed_before >= 0.0 > ego.speed:
                ego.speed = 0.0
            if ego.crashed and not self._collided:
                self._collided = True
                logger.info("ego collided at t=%.2f s", (self._step + 1) * CONTROL_PERIOD)
        self._step += 1
        return self._state()

    def objects(self) -> list[ObjectState]:
        out = []
        for placed in self._placed:
            body, spec = placed.body, placed.spec
            key = _shape_key(body)
            if placed.seen is None or placed.seen[0] != key:  # a body that has not moved is reported as it was
                (xy,) = _mirror_points(body.position[None, :])
                placed.seen = (key, ObjectState(object_id=placed.index, category=spec.category,
                                                x=float(xy[0]), y=float(xy[1]), heading=_mirror_angle(body.heading),
                                                speed=float(body.speed), length=float(body.LENGTH),
                                                width=float(body.WIDTH), radius=spec.radius))
            out.append(placed.seen[1])
        return out

    @property
    def collided(self) -> bool:
        return self._collided

    @property
    def ego_vehicle(self) -> Vehicle:
        """The underlying highway-env ego (highway-env's mirrored frame), for inspection and tests."""
        if self._ego is None:
            raise RuntimeError("call reset(scenario, seed) first")
        return self._ego

    def _state(self) -> SimState:
        ego = self._ego
        (xy,) = _mirror_points(ego.position[None, :])
        state = VehicleState(float(xy[0]), float(xy[1]), _mirror_angle(ego.heading), float(ego.speed))
        return SimState(time=self._step * CONTROL_PERIOD, ego=state, collided=self._collided, step=self._step)

    # --- rendering ---

    def render(self, overlays: Sequence[Overlay] = ()) -> np.ndarray:
        """highway-env's top-down view around the ego, with ``overlays`` drawn on top (H x W x 3 uint8)."""
        if self._road is None or self._ego is None:
            raise RuntimeError("call reset(scenario, seed) before render()")
        import pygame
        from highway_env.road.graphics import RoadGraphics, WorldSurface

        view = self.config.view
        if self._surface is None:
            size = (view.width, view.height)
            self._surface = WorldSurface(size, 0, pygame.Surface(size))
            self._surface.scaling = view.scaling
            self._surface.centering_position = [0.5, 0.5]
        surface = self._surface
        state = self._state().ego
        centre = _mirror_points(np.array([view.centre(self._scenario, state.x, state.y)]))[0]
        surface.move_display_window_to(centre)
        self._ego.color = _CRASHED_COLOR if self._ego.crashed else _EGO_COLOR
        RoadGraphics.display(self._road, surface)
        RoadGraphics.display_road_objects(self._road, surface, offscreen=True)
        RoadGraphics.display_traffic(self._road, surface,
                                     simulation_frequency=self.config.simulation_frequency, offscreen=True)
        for placed in self._placed:
            if placed.spec.kind is not ObjectKind.VEHICLE:  # a prop: its family's marker over its footprint
                style = prop_style(placed.spec.category)
                u, v = surface.vec2pix(placed.body.position)
                corners = marker_polygon(style.shape, u, v, max(6.0, 1.5 * placed.spec.radius * view.scaling)
                                         if placed.spec.radius else 6.0)
                pygame.draw.polygon(surface, style.rgb, corners)
                pygame.draw.polygon(surface, (0, 0, 0), corners, 1)
        for overlay in overlays:
            pixels = [surface.vec2pix(p) for p in _mirror_points(overlay.points)]
            if len(pixels) == 1:
                pygame.draw.circle(surface, overlay.color, pixels[0], max(1, overlay.width // 2))
            elif pixels:
                pygame.draw.lines(surface, overlay.color, False, pixels, overlay.width)
        # surfarray gives W x H x 3; the protocol promises H x W x 3.
        return np.ascontiguousarray(np.moveaxis(pygame.surfarray.array3d(surface), 0, 1), dtype=np.uint8)

    def close(self) -> None:
        """Drop the render surface; the simulator can be reset and rendered again."""
        self._surface = None
