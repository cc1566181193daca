"""Lane-level reading of a topology graph, shared by the rule-based decision maker and plan verification.

A topology node gives an object's bearing and distance in the ego frame; with the ego's lane, its lateral
offset in the lane and its heading relative to the road, that becomes a road position (s ahead of the ego,
lateral y in the world frame). The decision layer does not know object sizes, so each category gets a typical
footprint (:data:`TYPICAL_SIZE`).

An object *occupies* lane j when an ego driving on the lane centre would pass it closer than the lateral
margin: |y − j·W| < half_width + ego half-width + lateral margin. Along the lane it occupies
[s − L/2 − ego L/2 − gap, s + L/2 + ego L/2 + gap]. The complement within the goal distance are the lane's
*free intervals*; a lane change needs a stretch of ``change_length`` metres free in both lanes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from afsp.perception.topology import TopologyGraph
from afsp.scenario.categories import ObjectKind, category_kind
from afsp.scenario.model import Directive

TYPICAL_SIZE: dict[str, tuple[float, float]] = {
    "truck": (8.0, 2.5), "bus": (12.0, 2.5), "trailer": (10.0, 2.5), "firetruck": (8.0, 2.5),
    "tractor": (4.0, 2.2), "van": (5.0, 2.0), "motorcycle": (2.2, 0.8), "bicycle": (1.8, 0.6),
    "scooter": (1.5, 0.6), "barrier": (0.9, 0.9), "construction_barrier": (1.5, 1.0),
    "street_barrier": (1.5, 1.0), "water_barrier": (1.5, 1.0),
}
"""Typical footprint (length, width) [m] for categories whose kind default would be far off."""

KIND_SIZE: dict[ObjectKind, tuple[float, float]] = {
    ObjectKind.VEHICLE: (4.5, 1.8), ObjectKind.STATIC: (1.0, 1.0), ObjectKind.DYNAMIC: (0.8, 0.8),
}
"""Default footprint (length, width) [m] of each kind."""


def typical_size(category: str) -> tuple[float, float]:
    """Assumed footprint (length, width) [m] of a perceived object of this category."""
    return TYPICAL_SIZE.get(category, KIND_SIZE[category_kind(category)])


@dataclass(frozen=True)
class RoadContext:
    """What the decision layer knows about the road and the ego (lane indices as in DESIGN §2)."""

    ego_lane: int
    lanes: int
    lane_width: float
    """[m]"""
    goal_lane: int
    goal_distance: float
    """Distance of the goal ahead of the ego along the road [m]."""
    ego_offset: float = 0.0
    """Ego lateral offset from its lane centre [m], positive left."""
    ego_heading: float = 0.0
    """Ego heading relative to the road [rad]."""
    ego_length: float = 5.0
    """[m]"""
    ego_width: float = 2.0
    """[m]"""

    def lane_y(self, lane: int) -> float:
        return lane * self.lane_width


@dataclass(frozen=True)
class Geometry:
    """Margins of the lane-level model [m]."""

    gap: float = 1.0
    """Longitudinal safety gap added in front of and behind every object."""
    lateral_margin: float = 0.3
    """Lateral margin between the ego's side and an object in the lane-occupancy test."""
    change_length: float = 6.0
    """Road length a lane change needs, free in both lanes."""
    ego_reach: float | None = None
    """Longitudinal half-extent of the ego in the occupancy test; None: half the ego length."""


RELAXED_GEOMETRY = Geometry(gap=0.25, lateral_margin=0.0, change_length=3.0, ego_reach=1.0)
"""Reduced margins, close to the planner's grid (the ego as its centre point widened by its half-width, a lane
change within one 3 m cell): a plan that needs them is driven conservatively."""


@dataclass(frozen=True)
class PerceivedObject:
    """A topology node placed on the road."""

    index: int
    category: str
    s: float
    """Distance ahead of the ego along the road [m]."""
    y: float
    """Lateral position in the world frame [m] (lane j centred at j·W)."""
    length: float
    width: float
    distance: float
    orientation: float
    """[deg], as in the topology."""
    lanes: tuple[int, ...]
    """Lanes it occupies (see the module docstring)."""
    center_lane: int
    """The lane index nearest to its centre (may lie off the road for roadside objects)."""

    @property
    def kind(self) -> ObjectKind:
        return category_kind(self.category)

    def describe(self) -> str:
        return f"{self.category} at {self.distance:.1f} m, {self.orientation:+.1f} deg"


def perceive(topology: TopologyGraph, road: RoadContext, geometry: Geometry | None = None
             ) -> list[PerceivedObject]:
    """Place every node on the road (module docstring), in topology order."""
    geometry = geometry or Geometry()
    c, s = math.cos(road.ego_heading), math.sin(road.ego_heading)
    ego_y = road.lane_y(road.ego_lane) + road.ego_offset
    placed = []
    for index, node in enumerate(topology.nodes):
        forward, left = node.offset
        along, lateral = c * forward - s * left, s * forward + c * left
        length, width = typical_size(node.category)
        y = ego_y + lateral
        reach = 0.5 * width + 0.5 * road.ego_width + geometry.lateral_margin
        lanes = tuple(j for j in range(road.lanes) if abs(y - road.lane_y(j)) < reach)
        placed.append(PerceivedObject(index, node.category, along, y, length, width, node.distance,
                                      node.orientation, lanes, round(y / road.lane_width)))
    return placed


Interval = tuple[float, float]


def occupied_span(obj: PerceivedObject, road: RoadContext, geometry: Geometry) -> Interval:
    reach = 0.5 * road.ego_length if geometry.ego_reach is None else geometry.ego_reach
    half = 0.5 * obj.length + reach + geometry.gap
    return obj.s - half, obj.s + half


def free_intervals(objects: list[PerceivedObject], road: RoadContext, geometry: Geometry
                   ) -> dict[int, list[Interval]]:
    """Free stretches of each lane from the ego (s = 0) onwards; the last one is open (ends at +inf)."""
    result: dict[int, list[Interval]] = {}
    for lane in range(road.lanes):
        spans = sorted(occupied_span(o, road, geometry) for o in objects if lane in o.lanes)
        free: list[Interval] = []
        cursor = -math.inf
        for a, b in spans:
            if b <= 0.0:
                continue
            if a > cursor:
                free.append((cursor, a))
            cursor = max(cursor, b)
        free.append((cursor, math.inf))
        # The ego is at s = 0: a stretch that ends behind it cannot be used.
        result[lane] = [(a, b) for a, b in free if b > 0.0]
    return result


@dataclass(frozen=True)
class LaneState:
    """Where a lane-level path is: lane, index of its free interval, earliest position reached [m]."""

    lane: int
    interval: int
    position: float


@dataclass(frozen=True)
class Change:
    """A lane change in a lane-level path: from/to lane, start position [m], the latest start possible [m]."""

    directive: Directive
    from_lane: int
    to_lane: int
    start: float
    latest_start: float


class LaneModel:
    """Free intervals of every lane and the transitions between them (module docstring)."""

    def __init__(self, topology: TopologyGraph, road: RoadContext, geometry: Geometry | None = None) -> None:
        self.road = road
        self.geometry = geometry or Geometry()
        self.objects = perceive(topology, road, self.geometry)
        self.free = free_intervals(self.objects, road, self.geometry)

    def start(self) -> LaneState | None:
        """The ego's state, or None when its own lane is occupied where it stands."""
        for index, (a, b) in enumerate(self.free[self.road.ego_lane]):
            if a <= 0.0 < b:
                return LaneState(self.road.ego_lane, index, 0.0)
        return None

    def interval(self, state: LaneState) -> Interval:
        return self.free[state.lane][state.interval]

    def at_goal(self, state: LaneState) -> bool:
        a, b = self.interval(state)
        goal = self.road.goal_distance
        return state.lane == self.road.goal_lane and state.position <= goal and a <= goal <= b

    def changes(self, state: LaneState, directive: Directive) -> list[tuple[LaneState, Change]]:
        """Every free interval of the adjacent lane the directive can move into, earliest start first."""
        delta = {Directive.LEFT: 1, Directive.RIGHT: -1}[directive]
        target = state.lane + delta
        if not 0 <= target < self.road.lanes:
            return []
        a1, b1 = self.interval(state)
        length = self.geometry.change_length
        options = []
        for index, (a2, b2) in enumerate(self.free[target]):
            start = max(state.position, a2)
            latest = min(b1, b2) - length
            if start <= latest:
                options.append((LaneState(target, index, start + length),
                                Change(directive, state.lane, target, start, latest)))
        return options

    def lateral_clearance(self, lane: int, s0: float, s1: float) -> float:
        """Smallest lateral gap [m] between an ego on the centre of ``lane`` and objects in [s0, s1]."""
        y = self.road.lane_y(lane)
        gaps = [abs(o.y - y) - 0.5 * o.width - 0.5 * self.road.ego_width
                for o in self.objects
                if o.s + 0.5 * o.length >= s0 and o.s - 0.5 * o.length <= s1]
        return min(gaps, default=math.inf)

    def blocking_object(self, lane: int, s: float) -> PerceivedObject | None:
        """The nearest object occupying ``lane`` whose occupied span ends after ``s``."""
        candidates = [o for o in self.objects if lane in o.lanes
                      and occupied_span(o, self.road, self.geometry)[1] > s]
        return min(candidates, key=lambda o: o.s, default=None)
