"""Our world frame <-> CARLA's, and a scenario's straight road on a stretch of a CARLA town.

CARLA (Unreal) is left-handed: x forward, y to the right, z up, yaw in degrees clockwise seen from above.
Ours (DESIGN §2) is x along the road, y to the left, heading counter-clockwise in radians. A
:class:`RoadFrame` is anchored at the *start waypoint*: our (0, 0) is the start lane's centre there, our +x
the lane's direction (CARLA yaw ``yaw_deg``), our +y its left side. Our lane j (centre y = j W) is the CARLA
lane j to the left of the start lane, and our x the distance along it, which on a straight stretch is
exactly the affine map below.

Lanes in a CARLA town are rarely as wide as a scenario's (3.5 m against 3.0 m, say). So that lane j's
centre and the road edges land on CARLA's, positions across the road are scaled by
``lateral_scale = W_carla / W``; lengths along the road are true. Directions follow the same affine map
(``heading_to_carla``/``heading_from_carla``), so a heading along the road stays along it. Object sizes and
speeds are not scaled.

Every sign change between the frames lives in this module: the rest of the backend speaks our frame.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol


@dataclass(frozen=True, slots=True)
class RoadFrame:
    """The affine map between our world frame and CARLA's on one straight stretch (module docstring)."""

    origin_x: float
    """CARLA x of our (0, 0) [m]."""
    origin_y: float
    """CARLA y of our (0, 0) [m]."""
    origin_z: float
    """CARLA z of the road surface at our (0, 0) [m]."""
    yaw_deg: float
    """CARLA yaw of our +x, the start lane's direction [deg, clockwise]."""
    lateral_scale: float = 1.0
    """CARLA metres per metre of our y: the CARLA lane width over the scenario's."""

    def __post_init__(self) -> None:
        if not self.lateral_scale > 0:
            raise ValueError(f"RoadFrame.lateral_scale: expected a positive ratio, got {self.lateral_scale}")

    @property
    def _forward(self) -> tuple[float, float]:
        yaw = math.radians(self.yaw_deg)
        return math.cos(yaw), math.sin(yaw)

    @property
    def _right(self) -> tuple[float, float]:
        # Clockwise yaw: the right-hand side of a heading is yaw + 90 deg.
        yaw = math.radians(self.yaw_deg)
        return -math.sin(yaw), math.cos(yaw)

    def to_carla(self, x: float, y: float) -> tuple[float, float]:
        """Our position (x, y) [m] as CARLA (x, y) [m]."""
        (fx, fy), (rx, ry) = self._forward, self._right
        lateral = -self.lateral_scale * y  # our left is CARLA's negative right
        return self.origin_x + x * fx + lateral * rx, self.origin_y + x * fy + lateral * ry

    def from_carla(self, cx: float, cy: float) -> tuple[float, float]:
        """A CARLA position (x, y) [m] in our frame."""
        (fx, fy), (rx, ry) = self._forward, self._right
        dx, dy = cx - self.origin_x, cy - self.origin_y
        return dx * fx + dy * fy, -(dx * rx + dy * ry) / self.lateral_scale

    def heading_to_carla(self, psi: float) -> float:
        """Our heading [rad, CCW] as a CARLA yaw [deg, CW]."""
        relative = math.atan2(self.lateral_scale * math.sin(psi), math.cos(psi))
        return self.yaw_deg - math.degrees(relative)

    def heading_from_carla(self, yaw_deg: float) -> float:
        """A CARLA yaw [deg, CW] as our heading [rad, CCW] in (-pi, pi]."""
        relative = math.radians(self.yaw_deg - yaw_deg)
        return math.atan2(math.sin(relative) / self.lateral_scale, math.cos(relative))

    def velocity_to_carla(self, speed: float, psi: float) -> tuple[float, float]:
        """CARLA world velocity (vx, vy) [m/s] of a body moving at ``speed`` [m/s] along our heading ``psi``."""
        yaw = math.radians(self.heading_to_carla(psi))
        return speed * math.cos(yaw), speed * math.sin(yaw)

    def forward_speed(self, vx: float, vy: float, yaw_deg: float) -> float:
        """Signed speed [m/s] of a CARLA velocity (vx, vy) along a body's CARLA yaw (negative: reversing)."""
        yaw = math.radians(yaw_deg)
        return vx * math.cos(yaw) + vy * math.sin(yaw)

    def to_road_metric(self, x: float, y: float) -> tuple[float, float]:
        """Our position as true metres (along, left) from the origin in CARLA: for drawing on camera images."""
        return x, self.lateral_scale * y


def steer_sign_to_carla(angle: float) -> float:
    """A left-positive angle [rad] as CARLA's right-positive one (steering, yaw rates)."""
    return -angle


# --- locating the scenario's road in a town (duck-typed on carla.Waypoint, so fakes work in tests) ---

class WaypointLike(Protocol):
    """The part of ``carla.Waypoint`` the road search uses."""

    transform: Any
    lane_width: float
    lane_id: int
    lane_type: Any

    def next(self, distance: float) -> list[Any]: ...
    def previous(self, distance: float) -> list[Any]: ...
    def get_left_lane(self) -> Any: ...


@dataclass(frozen=True, slots=True)
class StretchCheck:
    """Tolerances of a straight stretch: how far the lanes may depart from the frame's straight lines."""

    lateral_tolerance: float = 0.3
    """Largest distance of a lane centre from where the straight frame puts it [m]."""
    yaw_tolerance_deg: float = 2.0
    """Largest difference between a lane's direction and the frame's +x [deg]."""
    sample_spacing: float = 5.0
    """Distance between checked points along the road [m]."""


class StretchError(ValueError):
    """The chosen start does not give a straight stretch with the scenario's lanes; the message says why."""


def _yaw_gap(a: float, b: float) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


def along(start: WaypointLike, distance: float, yaw_deg: float) -> WaypointLike | None:
    """The waypoint ``distance`` [m] ahead of ``start`` on its lane (behind it when negative), choosing the
    branch that keeps closest to ``yaw_deg`` where the lane splits."""
    if abs(distance) < 1e-9:
        return start
    options = start.next(distance) if distance > 0 else start.previous(-distance)
    if not options:
        return None
    return min(options, key=lambda w: _yaw_gap(w.transform.rotation.yaw, yaw_deg))


def left_lane(waypoint: WaypointLike, steps: int, same_direction: Callable[[WaypointLike], bool],
              is_driving: Callable[[WaypointLike], bool]) -> WaypointLike | None:
    """The waypoint ``steps`` lanes to the left of ``waypoint`` (our lane j = steps), or None where there is
    no such driving lane in the same direction."""
    current = waypoint
    for _ in range(steps):
        current = current.get_left_lane()
        if current is None or not is_driving(current) or not same_direction(current):
            return None
    return current


def frame_at(start: WaypointLike, scenario_lane_width: float) -> RoadFrame:
    """The road frame anchored at ``start`` for a scenario of ``scenario_lane_width`` [m]."""
    if not scenario_lane_width > 0:
        raise ValueError(f"scenario lane width: expected a positive length [m], got {scenario_lane_width}")
    loc, rot = start.transform.location, start.transform.rotation
    return RoadFrame(float(loc.x), float(loc.y), float(loc.z), float(rot.yaw),
                     float(start.lane_width) / scenario_lane_width)


def check_stretch(start: WaypointLike, frame: RoadFrame, lanes: int, x_from: float, x_to: float,
                  lane_width: float, is_driving: Callable[[WaypointLike], bool],
                  tolerances: StretchCheck = StretchCheck()) -> None:
    """Raise :class:`StretchError` unless every lane 0..lanes-1 runs straight along the frame from
    ``x_from`` to ``x_to`` [m], with lane j's centre where the frame puts our y = j * ``lane_width``."""
    def same_direction(wp: WaypointLike) -> bool:
        # OpenDRIVE lane ids: the sign tells the driving direction of a lane relative to its road.
        return (wp.lane_id > 0) == (start.lane_id > 0)

    count = max(2, int(math.ceil((x_to - x_from) / tolerances.sample_spacing)) + 1)
    for i in range(count):
        x = x_from + (x_to - x_from) * i / (count - 1)
        base = along(start, x, frame.yaw_deg)
        if base is None:
            raise StretchError(f"the start lane ends before x = {x:.1f} m of the scenario's road")
        for j in range(lanes):
            wp = left_lane(base, j, same_direction, is_driving)
            if wp is None:
                raise StretchError(f"no driving lane {j} (the {j}. to the left of the start lane, same direction) "
                                   f"at x = {x:.1f} m")
            loc = wp.transform.location
            ex, ey = frame.to_carla(x, j * lane_width)
            gap = math.hypot(float(loc.x) - ex, float(loc.y) - ey)
            if gap > tolerances.lateral_tolerance:
                raise StretchError(f"lane {j} at x = {x:.1f} m is {gap:.2f} m off a straight road "
                                   f"(tolerance {tolerances.lateral_tolerance} m)")
            turn = _yaw_gap(float(wp.transform.rotation.yaw), frame.yaw_deg)
            if turn > tolerances.yaw_tolerance_deg:
                raise StretchError(f"lane {j} at x = {x:.1f} m turns by {turn:.1f} deg "
                                   f"(tolerance {tolerances.yaw_tolerance_deg} deg)")


def find_stretch(candidates: Sequence[WaypointLike], lanes: int, lane_width: float, x_from: float,
                 x_to: float, is_driving: Callable[[WaypointLike], bool],
                 tolerances: StretchCheck = StretchCheck()) -> tuple[WaypointLike, RoadFrame]:
    """The first candidate start waypoint that carries the scenario's road, and its frame.

    Raises :class:`StretchError` naming the number of candidates when none does.
    """
    reasons: dict[str, int] = {}
    for wp in candidates:
        if not is_driving(wp):
            continue
        frame = frame_at(wp, lane_width)
        try:
            check_stretch(wp, frame, lanes, x_from, x_to, lane_width, is_driving, tolerances)
        except StretchError as exc:
            key = str(exc).split(" at x")[0]
            reasons[key] = reasons.get(key, 0) + 1
            continue
        return wp, frame
    common = max(reasons, key=reasons.get) if reasons else "no driving lanes"
    raise StretchError(f"start: none of {len(candidates)} candidate waypoints carries a straight stretch of "
                       f"{lanes} lanes from x = {x_from:g} to {x_to:g} m (most common reason: {common}); "
                       f"choose another town or give a start location")
