"""A small pure-Python simulator: the test double of the ``Simulator`` protocol.

It integrates the ego with exactly highway-env's bicycle (``afsp.sim.bicycle``) at the same sub-step rate as
the highway backend, moves the scenario's ``constant`` obstacles at constant speed and heading and its ``idm`` and
``idm-mobil`` vehicles with highway-env's IDM (:mod:`afsp.sim.idm`, no lane changes here: MOBIL is the highway
backend's), and checks the ego
footprint (a rotated box) against each obstacle's true shape: a circle for ``radius`` obstacles, a rotated box
otherwise. Differences from the highway backend, all deliberate: circles stay circles (highway-env has
boxes only), a collision is flagged on actual overlap (highway-env also flags a predicted overlap within one
sub-step and pushes the bodies apart), obstacles do not collide with each other, and the rendered frame is a
plain drawing. After a collision the ego follows highway-env's crash override (wheels straight, braking).

An IDM vehicle's leader is what highway-env's ``Road.neighbour_vehicles`` would pick: the nearest object (the
ego or any obstacle, moving or not) at or ahead of its x whose centre is within half a lane width + 1 m of the
centre of its lane (the lane nearest its y). Every sub-step first computes every IDM acceleration from the
same state, then moves everything (highway-env's ``Road.act`` then ``Road.step``). Unlike highway-env, an IDM
vehicle never reverses: its speed stops at 0.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from PIL import Image, ImageDraw

from afsp.scenario.categories import ObjectKind, category_kind, is_category
from afsp.scenario.model import Behavior, Scenario
from afsp.scenario.state import Control, ObjectState, VehicleState
from afsp.scenario.traffic import spawn_traffic
from afsp.sim.bicycle import bicycle_step, check_control, crashed_command, no_reverse_accel, saturate
from afsp.sim.idm import IDM_DEFAULTS, IDMParams, idm_acceleration
from afsp.sim.protocol import CONTROL_PERIOD, Overlay, SimState
from afsp.sim.view import EGO_RGB, VEHICLE_RGB, ViewConfig, marker_polygon, prop_style

logger = logging.getLogger(__name__)

_ROAD = (100, 100, 100)
_OFFROAD = (60, 110, 60)
_LINE = (255, 255, 255)
_EGO = EGO_RGB
_CRASHED = (255, 100, 100)


@dataclass(slots=True)
class _Body:
    """A scenario obstacle's mutable ground truth: centre [m], heading [rad], speed [m/s], footprint [m]."""

    object_id: int
    category: str
    x: float
    y: float
    heading: float
    speed: float
    length: float
    width: float
    radius: float | None
    behavior: Behavior = Behavior.CONSTANT
    desired_speed: float = 0.0


def box_corners(x: float, y: float, heading: float, length: float, width: float) -> np.ndarray:
    """The four corners (4, 2) [m] of a rotated box centred at (x, y), counter-clockwise."""
    c, s = math.cos(heading), math.sin(heading)
    local = np.array([[0.5 * length, 0.5 * width], [-0.5 * length, 0.5 * width],
                      [-0.5 * length, -0.5 * width], [0.5 * length, -0.5 * width]])
    return local @ np.array([[c, s], [-s, c]]) + np.array([x, y])


def box_circle_overlap(box: tuple[float, float, float, float, float], cx: float, cy: float,
                       radius: float) -> bool:
    """Whether a rotated box ``(x, y, heading, length, width)`` and a circle overlap (touching is not)."""
    x, y, heading, length, width = box
    c, s = math.cos(heading), math.sin(heading)
    dx, dy = cx - x, cy - y
    lon, lat = c * dx + s * dy, -s * dx + c * dy
    near_lon = min(max(lon, -0.5 * length), 0.5 * length)
    near_lat = min(max(lat, -0.5 * width), 0.5 * width)
    return (lon - near_lon) ** 2 + (lat - near_lat) ** 2 < radius**2


def boxes_overlap(a: np.ndarray, b: np.ndarray) -> bool:
    """Separating-axis test of two convex quadrilaterals given as (4, 2) corner arrays."""
    for poly in (a, b):
        edges = np.roll(poly, -1, axis=0) - poly
        for normal in np.stack([-edges[:2, 1], edges[:2, 0]], axis=1):
            pa, pb = a @ normal, b @ normal
            if pa.max() <= pb.min() or pb.max() <= pa.min():
                return False
    return True


class KinematicSimulator:
    """Pure-Python backend with highway-env's ego model; fast and dependency-free, for tests of other layers.

    ``simulation_frequency`` [Hz] is the integration rate (a multiple of 10, at least 20); keep it equal to
    the highway backend's to get the same ego trajectory for the same controls.
    """

    def __init__(self, simulation_frequency: int = 20, view: ViewConfig | None = None,
                 idm: IDMParams = IDM_DEFAULTS) -> None:
        if simulation_frequency < 20 or simulation_frequency % 10:
            raise ValueError(f"simulation_frequency: expected a multiple of 10 Hz of at least 20, "
                             f"got {simulation_frequency}")
        self.simulation_frequency = simulation_frequency
        self.view = view or ViewConfig()
        self.idm = idm
        self._substeps = simulation_frequency // 10
        self._dt = 1.0 / simulation_frequency
        self._scenario: Scenario | None = None
        self._ego = VehicleState(0.0, 0.0, 0.0, 0.0)
        self._bodies: list[_Body] = []
        self._collided = False
        self._step = 0

    def reset(self, scenario: Scenario, seed: int) -> SimState:
        """Place the ego, the obstacles and the ``traffic`` block's vehicles for ``seed`` (nothing else here is
        random)."""
        scenario = spawn_traffic(scenario, seed)  # a no-op when the closed loop has spawned it already
        self._scenario = scenario
        width = scenario.road.lane_width
        self._ego = VehicleState(scenario.ego.x, scenario.ego_y, scenario.ego.heading, scenario.ego.speed)
        self._bodies = []
        for index, ob in enumerate(scenario.obstacles):
            length, width_ = (ob.length, ob.width) if ob.is_box else (2 * ob.radius, 2 * ob.radius)
            self._bodies.append(_Body(index, ob.category, ob.x, ob.y_world(width), ob.heading, ob.speed,
                                      float(length), float(width_), ob.radius, ob.behavior, ob.desired_speed))
        self._collided = False
        self._step = 0
        self._collided = self._check_collision()
        return self._state()

    def step(self, control: Control) -> SimState:
        if self._scenario is None:
            raise RuntimeError("call reset(scenario, seed) before step()")
        check_control(control)
        accel_cmd, steer_cmd = saturate(control)
        length = self._scenario.ego.length
        x, y, psi, v = self._ego.x, self._ego.y, self._ego.psi, self._ego.v
        for _ in range(self._substeps):
            if self._collided:
                accel, steer = crashed_command(v)
            else:
                accel, steer = no_reverse_accel(accel_cmd, v, self._dt), steer_cmd
            v_before = v
            x, y, psi, v = bicycle_step(x, y, psi, v, accel, steer, self._dt, length)
            if v_before >= 0.0 > v:
                v = 0.0
            accels = [self._idm_accel(body) if body.behavior.reactive else 0.0 for body in self._bodies]
            for body, accel_body in zip(self._bodies, accels, strict=True):
                if body.speed:
                    body.x += body.speed * math.cos(body.heading) * self._dt
                    body.y += body.speed * math.sin(body.heading) * self._dt
                if accel_body:
                    body.speed = max(body.speed + accel_body * self._dt, 0.0)
            self._ego = VehicleState(x, y, psi, v)
            if not self._collided and self._check_collision():
                self._collided = True
                logger.info("ego collided at t=%.2f s", (self._step + 1) * CONTROL_PERIOD)
        self._step += 1
        return self._state()

    def _idm_accel(self, body: _Body) -> float:
        """IDM acceleration of ``body`` behind its leader (module docstring), from the state before this
        sub-step's moves (the ego's included, as highway-env's ``Road.act`` runs before ``Road.step``)."""
        road = self._scenario.road  # type: ignore[union-attr]
        lane = min(max(round(body.y / road.lane_width), 0), road.lanes - 1)
        centre, reach = road.lane_center(lane), 0.5 * road.lane_width + 1.0
        ego = self._ego
        others = [(b.x, b.speed * math.cos(b.heading - body.heading), b.y) for b in self._bodies if b is not body]
        others.append((ego.x, ego.v * math.cos(ego.psi - body.heading), ego.y))
        ahead = [(x, v) for x, v, y in others if x >= body.x and abs(y - centre) <= reach]
        if not ahead:
            return idm_acceleration(body.speed, body.desired_speed, params=self.idm)
        x_front, v_front = min(ahead)
        return idm_acceleration(body.speed, body.desired_speed, x_front - body.x, body.speed - v_front, self.idm)

    def objects(self) -> list[ObjectState]:
        return [ObjectState(b.object_id, b.category, b.x, b.y, b.heading, b.speed, b.length, b.width,
                            b.radius) for b in self._bodies]

    @property
    def collided(self) -> bool:
        return self._collided

    def render(self, overlays: Sequence[Overlay] = ()) -> np.ndarray:
        """A plain top-down drawing: road, lane lines, obstacle footprints, the ego and the overlays."""
        if self._scenario is None:
            raise RuntimeError("call reset(scenario, seed) before render()")
        view, road = self.view, self._scenario.road
        cx, cy = view.centre(self._scenario, self._ego.x, self._ego.y)

        def pix(points: np.ndarray) -> list[tuple[float, float]]:
            cols = (points[:, 0] - cx) * view.scaling + 0.5 * view.width
            rows = 0.5 * view.height - (points[:, 1] - cy) * view.scaling
            return list(zip(cols.tolist(), rows.tolist(), strict=True))

        image = Image.new("RGB", (view.width, view.height), _OFFROAD)
        draw = ImageDraw.Draw(image)
        x_lo, x_hi = cx - view.width / view.scaling, cx + view.width / view.scaling
        draw.rectangle(_bounds(pix(np.array([[x_lo, road.y_max], [x_hi, road.y_min]]))), fill=_ROAD)
        for j in range(road.lanes + 1):
            y_line = road.y_min + j * road.lane_width
            draw.line(pix(np.array([[x_lo, y_line], [x_hi, y_line]])), fill=_LINE, width=1)
        for b in self._bodies:
            if b.radius is None:
                fill = VEHICLE_RGB if is_category(b.category) and category_kind(b.category) is ObjectKind.VEHICLE \
                    else prop_style(b.category).rgb
                draw.polygon(pix(box_corners(b.x, b.y, b.heading, b.length, b.width)), fill=fill)
            else:  # a prop: its family's marker, at least 6 px, so that it reads at this scale
                style = prop_style(b.category)
                (u, v), = pix(np.array([[b.x, b.y]]))
                draw.polygon(marker_polygon(style.shape, u, v, max(6.0, 1.5 * b.radius * view.scaling)),
                             fill=style.rgb, outline=(0, 0, 0))
        ego = self._scenario.ego
        draw.polygon(pix(box_corners(self._ego.x, self._ego.y, self._ego.psi, ego.length, ego.width)),
                     fill=_CRASHED if self._collided else _EGO)
        for overlay in overlays:
            points = pix(overlay.points)
            if len(points) == 1:
                (u, w), r = points[0], 0.5 * overlay.width
                draw.ellipse((u - r, w - r, u + r, w + r), fill=overlay.color)
            elif points:
                draw.line(points, fill=overlay.color, width=overlay.width)
        return np.asarray(image, dtype=np.uint8).copy()

    def close(self) -> None:
        """Nothing to release."""

    def _state(self) -> SimState:
        return SimState(time=self._step * CONTROL_PERIOD, ego=self._ego, collided=self._collided,
                        step=self._step)

    def _check_collision(self) -> bool:
        ego, spec = self._ego, self._scenario.ego  # type: ignore[union-attr]
        ego_box = (ego.x, ego.y, ego.psi, spec.length, spec.width)
        ego_corners: np.ndarray | None = None
        reach = 0.5 * math.hypot(spec.length, spec.width)
        for b in self._bodies:
            if math.hypot(b.x - ego.x, b.y - ego.y) > reach + 0.5 * math.hypot(b.length, b.width):
                continue
            if b.radius is not None:
                if box_circle_overlap(ego_box, b.x, b.y, b.radius):
                    return True
                continue
            if ego_corners is None:
                ego_corners = box_corners(*ego_box)
            if boxes_overlap(ego_corners, box_corners(b.x, b.y, b.heading, b.length, b.width)):
                return True
        return False


def _bounds(points: list[tuple[float, float]]) -> tuple[float, float, float, float]:
    """PIL's (left, top, right, bottom) of two opposite corners given in any order."""
    (u0, v0), (u1, v1) = points
    return min(u0, u1), min(v0, v1), max(u0, u1), max(v0, v1)
