"""Lane-level reading of a topology graph, shared by the rule-based decision maker and plan verification.

A topology node gives an object's bearing and distance in the ego frame; with the ego's lane, its lateral
offset in the lane and its heading relative to the road, that becomes a road position (s ahead of the ego,
lateral y in the world frame). The decision layer does not know object sizes, so each category gets a typical
footprint (:data:`TYPICAL_SIZE`).

An object *occupies* lane j when an ego driving on the lane centre would pass it closer than the lateral
margin: |y − j·W| < half_width + ego half-width + lateral margin. Along the lane it occupies
[s − L/2 − ego L/2 − gap, s + L/2 + ego L/2 + gap]. The complement within the goal distance are the lane's
*free intervals*; a lane change needs a stretch of ``change_length`` metres free in both lanes.

**Moving objects** (nodes with a relative speed, this project's extension): the lane model is laid out in the
ego's own position x along the road, with the ego driving at its planned speed v_e (``RoadContext.plan_speed``)
and every object predicted at constant velocity (ground speed v_o = ego speed + relative speed). At time
t = x / v_e the ego conflicts with the object when the ego's offset from it, p = x − (s + v_o·t), lies in
(−h_behind, h_ahead) with

    h_behind = L/2 + ego reach + gap + front_time_gap · v_e   (the ego following it keeps a time headway)
    h_ahead  = L/2 + ego reach + gap + rear_time_gap · v_o    (it following the ego keeps one after a cut-in),

so the object occupies the ego positions x ∈ k·(s − h_behind, s + h_ahead) with k = v_e / (v_e − v_o): a slower
car ahead is met farther on and over a longer stretch, a faster car from behind in the next lane is met where it
catches up, a car ahead at least as fast as the ego is never met, and one at the ego's speed only if it is
already too close. For an object at rest (no speed) k = 1 and the time gaps drop out: the static model above,
unchanged. A lane change thus checks the front and the rear time gaps in the target lane at the predicted
time.

**Behind the ego's own lead** the front time gap is a headway the ego keeps by slowing down (the planner's speed
profile, the MPC's headway law), not a place it cannot be: counted as occupancy, a lead closer than 1.5 s left the
ego no start state, so neither an overtake nor a follow plan existed with the full margins and every decision
fell back to the reduced ones and the conservative style (traced on highway-v0, docs/decision.md). So in the ego's
own lane a lead that is *followed* (at the ego's speed, within ``follow_margin`` of it, or in the follow model)
occupies only where the ego would reach it without the headway, and a slower lead to be overtaken occupies its
full span except that the first ``change_length`` metres stay free when the ego is already inside the headway
(it may still leave the lane now), unless the ego would reach the lead sooner. In the other lanes, where the ego
would cut in behind a car, the headway counts in full. With ``follow=True`` the ego is assumed to follow every
moving object ahead (adopting its speed when it is slower, the planner keeping the headway), so those objects
are met only if already too close; not one slower than 0.5 m/s (``MIN_FOLLOW_SPEED_MPS``, the planner's
slowest follow speed too): a car stopped in the lane occupies it as a parked car would, or the follow model
would keep the ego behind a crash for ever (highway-v0 dense seed 8, docs/traffic-benchmark.md). With
``Geometry.prediction_horizon`` (8 s, the planner grid's) a moving object met only later occupies nothing.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

from afsp.perception.topology import TopologyGraph
from afsp.scenario.categories import ObjectKind, category_kind
from afsp.scenario.limits import MIN_FOLLOW_SPEED_MPS, PREDICTION_HORIZON_S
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
    ego_speed: float = 0.0
    """Ego speed now [m/s]: turns an object's relative speed into its ground speed."""
    plan_speed: float | None = None
    """Speed [m/s] the ego is assumed to drive at when moving objects are predicted; None: ``ego_speed``."""

    @property
    def drive_speed(self) -> float:
        return self.ego_speed if self.plan_speed is None else self.plan_speed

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
    front_time_gap: float = 1.5
    """Time headway [s] the ego keeps behind a moving object (the issue's following headway of 1.5 s)."""
    rear_time_gap: float = 1.0
    """Time headway [s] a moving object behind must keep to the ego after the ego cuts in (about the 1 s lag gap
    drivers accept in gap-acceptance studies)."""
    follow_margin: float = 0.5
    """A moving object ahead slower than the ego by less than this [m/s] is followed, not overtaken."""
    prediction_horizon: float = PREDICTION_HORIZON_S
    """[s] A moving object whose conflict with the ego begins later than this (the ego driving at its planned
    speed) occupies nothing and is not passed: the planner grid's horizon (8 s), so that both layers predict the
    same traffic. ``math.inf`` looks to the goal (before 2026-12-21: the default; on highway-v0 every slower car
    within reach of a goal 1.8 km ahead then closed its lane, docs/decision.md)."""


RELAXED_GEOMETRY = Geometry(gap=0.25, lateral_margin=0.0, change_length=3.0, ego_reach=1.0,
                            front_time_gap=1.0, rear_time_gap=0.5)
"""Reduced margins, close to the planner's grid (the ego as its centre point widened by its half-width, a lane
change within one 3 m cell) and shorter time gaps: a plan that needs them is driven conservatively."""

_SAME_SPEED = 1e-6
"""|v_e − v_o| below this [m/s]: the object keeps its offset from the ego."""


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
    speed: float | None = None
    """Ground speed along the road [m/s] (ego speed + relative speed); None: at rest."""

    @property
    def kind(self) -> ObjectKind:
        return category_kind(self.category)

    @property
    def moving(self) -> bool:
        return self.speed is not None

    @property
    def ground_speed(self) -> float:
        return 0.0 if self.speed is None else self.speed

    def describe(self) -> str:
        return f"{self.category} at {self.distance:.1f} m, {self.orientation:+.1f} deg"

    def describe_motion(self) -> str:
        """Its speed in words ('' for an object at rest, so static reasoning reads as before)."""
        return "" if self.speed is None else f", moving at {self.speed:.1f} m/s"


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
        # Relative speed is along the ego's heading; its small heading to the road is neglected here.
        speed = None if node.speed is None else road.ego_speed + node.speed
        placed.append(PerceivedObject(index, node.category, along, y, length, width, node.distance,
                                      node.orientation, lanes, round(y / road.lane_width), speed))
    return placed


Interval = tuple[float, float]


def encounter(obj: PerceivedObject, road: RoadContext, behind: float, ahead: float,
              follow_margin: float = 0.0) -> Interval | None:
    """Ego positions x [m] at which the ego's offset from the object lies in (−behind, ahead), the object
    predicted at constant velocity and the ego driving at ``road.drive_speed`` (module docstring); None when
    never. An object at rest gives (s − behind, s + ahead). A moving object ahead slower than the ego by less
    than ``follow_margin`` is followed: the ego takes its speed; one slower than ``MIN_FOLLOW_SPEED_MPS`` (stopped
    in the lane) never is, so even the follow model must pass it or stop behind it."""
    if obj.speed is None:
        return obj.s - behind, obj.s + ahead
    v_ego = road.drive_speed
    v_obj = obj.speed
    if obj.s > 0.0 and v_obj >= v_ego - follow_margin and v_obj >= MIN_FOLLOW_SPEED_MPS:
        v_obj = max(v_obj, v_ego)
    if abs(v_ego - v_obj) < _SAME_SPEED or v_ego <= 0.0:
        # The offset stays −s (the ego standing still counts the same: it is wherever the object lets it be).
        return (-math.inf, math.inf) if -behind < -obj.s < ahead else None
    k = v_ego / (v_ego - v_obj)
    a, b = k * (obj.s - behind), k * (obj.s + ahead)
    return (min(a, b), max(a, b))


def occupied_span(obj: PerceivedObject, road: RoadContext, geometry: Geometry, follow: bool = False,
                  lane: int | None = None) -> Interval | None:
    """Ego positions [m] at which the object blocks ``lane`` (None: any lane it occupies), with the gaps (module
    docstring); None: never."""
    reach = 0.5 * road.ego_length if geometry.ego_reach is None else geometry.ego_reach
    half = 0.5 * obj.length + reach + geometry.gap
    if obj.speed is None:
        return obj.s - half, obj.s + half
    behind = half + geometry.front_time_gap * max(road.drive_speed, 0.0)
    ahead = half + geometry.rear_time_gap * max(obj.speed, 0.0)
    margin = math.inf if follow else geometry.follow_margin
    span = encounter(obj, road, behind, ahead, margin)
    if _own_lead(obj, lane, road):
        span = _own_lead_span(obj, road, geometry, span, encounter(obj, road, half, ahead, margin), follow)
    return _within_horizon(span, road, geometry)


def _horizon_distance(road: RoadContext, geometry: Geometry) -> float:
    """How far [m] the ego drives within the prediction horizon at its planned speed."""
    return geometry.prediction_horizon * max(road.drive_speed, 0.0)


def _within_horizon(span: Interval | None, road: RoadContext, geometry: Geometry) -> Interval | None:
    """``span`` of a moving object, or None when the ego meets it only beyond the prediction horizon."""
    if span is not None and span[0] > _horizon_distance(road, geometry):
        return None
    return span


def _own_lead(obj: PerceivedObject, lane: int | None, road: RoadContext) -> bool:
    """A moving object ahead in the ego's own lane."""
    return obj.moving and obj.s > 0.0 and lane == road.ego_lane


def _own_lead_span(obj: PerceivedObject, road: RoadContext, geometry: Geometry, span: Interval | None,
                   reached: Interval | None, follow: bool) -> Interval | None:
    """The span of a moving lead in the ego's own lane (module docstring, "Behind the ego's own lead"): ``span``
    counts the headway, ``reached`` only the gaps."""
    if follow or obj.ground_speed >= road.drive_speed - geometry.follow_margin:
        return reached  # followed: the ego restores the headway by slowing down
    if span is None or reached is None:
        return span
    # A slower lead to be overtaken: the ego may still leave its lane now, within one change length, unless it
    # would reach the lead before that.
    return max(span[0], min(reached[0], geometry.change_length)), span[1]


def _follower(obj: PerceivedObject, lane: int, road: RoadContext) -> bool:
    """A moving object behind the ego in the ego's own lane: it follows the ego and adapts its speed (as traffic
    rules have it), so it does not block that lane; in a lane the ego moves into, its rear time gap counts."""
    return obj.moving and obj.s < 0.0 and lane == road.ego_lane


def free_intervals(objects: list[PerceivedObject], road: RoadContext, geometry: Geometry,
                   follow: bool = False) -> dict[int, list[Interval]]:
    """Free stretches of each lane from the ego (s = 0) onwards; the last one is open (ends at +inf)."""
    result: dict[int, list[Interval]] = {}
    for lane in range(road.lanes):
        spans = sorted(span for o in objects if lane in o.lanes and not _follower(o, lane, road)
                       and (span := occupied_span(o, road, geometry, follow, lane)) is not None)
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
        result[lane] = [(a, b) for a, b in free if b > 0.0 and a < b]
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

    def __init__(self, topology: TopologyGraph, road: RoadContext, geometry: Geometry | None = None,
                 follow: bool = False) -> None:
        self.road = road
        self.geometry = geometry or Geometry()
        self.follow = follow
        self.objects = perceive(topology, road, self.geometry)
        self.free = free_intervals(self.objects, road, self.geometry, follow)

    @property
    def moving(self) -> bool:
        """Whether any perceived object moves."""
        return any(o.moving for o in self.objects)

    def span(self, obj: PerceivedObject, lane: int | None = None) -> Interval | None:
        return occupied_span(obj, self.road, self.geometry, self.follow, lane)

    def lead(self) -> PerceivedObject | None:
        """The nearest object ahead in the ego lane (up to the goal), at rest or moving."""
        ahead = [o for o in self.objects if self.road.ego_lane in o.lanes
                 and 0.0 < o.s <= self.road.goal_distance]
        return min(ahead, key=lambda o: o.s, default=None)

    def lane_speed(self, lane: int) -> float:
        """The speed [m/s] the ego could drive at in ``lane``: that of the nearest object ahead in it within the
        prediction horizon's distance (0 for one at rest), at most the drive speed, which a lane with nothing
        ahead gives (MOBIL's view: only the immediate leader counts)."""
        reach = _horizon_distance(self.road, self.geometry)
        ahead = [o for o in self.objects if lane in o.lanes and 0.0 < o.s <= reach]
        lead = min(ahead, key=lambda o: o.s, default=None)
        speed = self.road.drive_speed
        return speed if lead is None else min(lead.ground_speed, speed)

    def time_gaps(self, lane: int) -> tuple[float, float]:
        """Front and rear time gaps [s] in ``lane`` now: the bumper-to-bumper distance to the nearest object
        ahead over the ego's drive speed, and to the nearest one behind over that object's speed (inf when
        there is none, or when it does not move towards the ego)."""
        half_ego = 0.5 * self.road.ego_length
        front = rear = math.inf
        for o in self.objects:
            if lane not in o.lanes:
                continue
            gap = abs(o.s) - 0.5 * o.length - half_ego
            if o.s >= 0.0 and self.road.drive_speed > 0.0:
                front = min(front, max(gap, 0.0) / self.road.drive_speed)
            elif o.s < 0.0 and o.ground_speed > 0.0:
                rear = min(rear, max(gap, 0.0) / o.ground_speed)
        return front, rear

    def start(self) -> LaneState | None:
        """The ego's state, or None when its own lane is occupied where it stands."""
        for index, (a, b) in enumerate(self.free[self.road.ego_lane]):
            if a <= 0.0 < b:
                return LaneState(self.road.ego_lane, index, 0.0)
        return None

    def interval(self, state: LaneState) -> Interval:
        return self.free[state.lane][state.interval]

    @functools.cached_property
    def goal_beyond_horizon(self) -> bool:
        """Moving traffic and a goal farther than the ego drives within the prediction horizon: nothing is
        predicted there, so a lane-level path may end in any lane, and a later plan returns to the goal lane.
        Requiring the return now made every decision on highway-v0 (a goal 1.8 km ahead) that could not cross
        back through the traffic at once fall to the reduced margins and the conservative style."""
        # Cached: the path search asks at every state it reaches, and neither the objects nor the road change.
        return self.moving and self.road.goal_distance > _horizon_distance(self.road, self.geometry)

    def at_goal(self, state: LaneState) -> bool:
        a, b = self.interval(state)
        goal = self.road.goal_distance
        in_lane = state.lane == self.road.goal_lane or self.goal_beyond_horizon
        return in_lane and state.position <= goal and a <= goal <= b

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
                if (alongside := self._alongside(o)) is not None and alongside[1] >= s0 and alongside[0] <= s1]
        return min(gaps, default=math.inf)

    def _alongside(self, obj: PerceivedObject) -> Interval | None:
        """Ego positions at which the object is level with the ego's centre (its own length only)."""
        half = 0.5 * obj.length
        if obj.speed is None:
            return obj.s - half, obj.s + half
        # An object met only beyond the prediction horizon occupies nothing, so it is not passed either: counted
        # here, a slower car in the ego's own lane 9 s ahead gave a KEEP plan a clearance of -1.9 m and the
        # conservative style (highway-v0 default, seed 1).
        return _within_horizon(encounter(obj, self.road, half, half,
                                         math.inf if self.follow else self.geometry.follow_margin),
                               self.road, self.geometry)

    def blocking_object(self, lane: int, s: float) -> PerceivedObject | None:
        """The nearest object occupying ``lane`` whose occupied span ends after ``s``."""
        candidates = [o for o in self.objects if lane in o.lanes
                      and (span := self.span(o, lane)) is not None and span[1] > s]
        return min(candidates, key=lambda o: o.s, default=None)
