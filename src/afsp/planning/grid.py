"""The lane grid the planner searches (DESIGN §4), built from a scenario as the planner believes it.

Row i runs along x (cell length Δx), column j is lane j (cell width = lane width). Δx is the scenario's
``grid.cell_length``; with ``grid.cell_time`` τ set it is ``max(cell_length, v·τ)`` at the planned speed v
(:meth:`afsp.scenario.model.GridSpec.length_at`), so that at highway speeds a row stays a fixed time of driving
and the grid a fixed number of rows per second of look-ahead (the paper's scenes leave τ unset). The planner's
map is the scenario's map shifted by ``perturbation.map_shift``: cell (i, j) has its centre at
``(ego.x + dx + i·Δx, dy + j·W)`` in the world, while the obstacles stay where they are in the world. That is
how a map misalignment reaches the planner.

Blocking. Obstacles are inflated as in the paper (vehicles ×1.1 in length and width, small static and dynamic
objects get their enlarged radius ``r·radius_scale + static_inflation``; ``radius_scale`` also scales vehicles)
and widened by the ego half-width, which turns the ego into its centre point (configuration space). A cell is
blocked when that inflated shape overlaps the cell's drivable line: the segment of the lane centre inside the
cell, where the ego centre drives. Testing the whole 3 m × 3 m cell rectangle instead would let a lane-centred
car block three lanes (0.99 m half-width + 1.0 m ego half-width > 1.5 m half-lane), leaving no lane to pass in.
Touching is not overlapping.

Moving obstacles (space–time blocking). The ego reaches row i at t_i = i·Δx / v, v the planned speed (the
scenario's target speed unless the caller names another), so a row is also a moment. An ego driving faster than
v brakes to it first, at the comfortable :data:`~afsp.scenario.limits.COMFORT_DECEL_MPS2` (:func:`arrival_time`):
a plan that follows a crawling lead is driven by an ego still at speed, which reaches its first rows seconds
before i·Δx / v, while a car from behind is still beside it. The followed lead itself keeps i·Δx / v: how close
the ego comes to it while braking is the follow profile's headway, not the grid's. An obstacle with a speed
blocks cell (i, j) when its footprint *predicted at t_i* (constant velocity along its heading) overlaps the
cell's drivable line. The prediction is grown, because neither the object's speed nor its lane is known
exactly, by ``Prediction``: along its heading by the distance it covers while the ego crosses one row plus
``longitudinal_growth``·t_i (capped at ``max_longitudinal``), across by ``lateral_growth``·t_i (capped at
``max_lateral``). Row 0 is where the ego is now: a moving object never blocks it (keeping the distance to a
lead car close ahead is the controller's headway, not a reason to have no plan), and a moving car behind the ego
in the ego's lane blocks none of that lane (:func:`is_follower`: it adapts its speed to the ego's). The prediction looks
``Prediction.horizon`` ahead (8 s, :data:`afsp.scenario.limits.PREDICTION_HORIZON_S`): a moving obstacle blocks
the rows the ego reaches within it, and past it only the rest of a conflict already under way at the horizon
(the rows it keeps blocking without a break), so a slower car a minute ahead neither blocks the goal nor closes
a lane the ego could use now; a later plan sees it when it comes within the horizon. Static obstacles block as
before, so a scene without speeds gives the same grid at every planned speed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from afsp.scenario.categories import ObjectKind
from afsp.scenario.limits import COMFORT_DECEL_MPS2, PREDICTION_HORIZON_S
from afsp.scenario.model import LANE_FOLLOWING, Obstacle, Scenario

VEHICLE_INFLATION = 1.1
"""Scale of a vehicle's length and width in the planner (the paper's ×1.1)."""


@dataclass(frozen=True, slots=True)
class Footprint:
    """An obstacle's shape in the world: a box (half_length, half_width, heading) or a circle (radius)."""

    index: int
    category: str
    x: float
    y: float
    heading: float = 0.0
    half_length: float = 0.0
    half_width: float = 0.0
    radius: float | None = None

    def distance(self, px: float, py: float) -> float:
        """Distance [m] from a point to the shape's boundary; 0 inside."""
        if self.radius is not None:
            return max(math.hypot(px - self.x, py - self.y) - self.radius, 0.0)
        c, s = math.cos(self.heading), math.sin(self.heading)
        dx, dy = px - self.x, py - self.y
        lx, ly = c * dx + s * dy, -s * dx + c * dy
        ex, ey = max(abs(lx) - self.half_length, 0.0), max(abs(ly) - self.half_width, 0.0)
        return math.hypot(ex, ey)

    def distance_field(self, px: np.ndarray, py: np.ndarray, x: float | np.ndarray | None = None,
                       y: float | np.ndarray | None = None, heading: float | np.ndarray | None = None) -> np.ndarray:
        """:meth:`distance` for arrays of points (same shapes in, same shape out). ``x``, ``y``, ``heading``
        (default: the shape's own) may be arrays that broadcast against the points: the shape at several poses
        at once (a moving obstacle, one pose per grid row)."""
        x = self.x if x is None else x
        y = self.y if y is None else y
        if self.radius is not None:
            return np.maximum(np.hypot(px - x, py - y) - self.radius, 0.0)
        if heading is None:
            c, s = math.cos(self.heading), math.sin(self.heading)
        else:  # math's cos and sin per pose, as for a single one
            c = np.vectorize(math.cos, otypes=[float])(heading)
            s = np.vectorize(math.sin, otypes=[float])(heading)
        dx, dy = px - x, py - y
        ex = np.maximum(np.abs(c * dx + s * dy) - self.half_length, 0.0)
        ey = np.maximum(np.abs(-s * dx + c * dy) - self.half_width, 0.0)
        return np.hypot(ex, ey)

    def x_extent(self, margin: float = 0.0) -> tuple[float, float]:
        """Smallest and largest x [m] of the shape grown by ``margin``."""
        if self.radius is not None:
            reach = self.radius + margin
        else:
            c, s = abs(math.cos(self.heading)), abs(math.sin(self.heading))
            reach = c * (self.half_length + margin) + s * (self.half_width + margin)
        return self.x - reach, self.x + reach

    def overlaps_segment(self, x0: float, x1: float, y: float, margin: float) -> bool:
        """Whether the shape grown by ``margin`` overlaps the horizontal segment [x0, x1] × {y} (touching is not).

        Boxes are grown as rectangles (corners not rounded): a slight over-approximation on the safe side.
        """
        if self.radius is not None:
            nearest_x = min(max(self.x, x0), x1)
            return math.hypot(nearest_x - self.x, y - self.y) < self.radius + margin
        c, s = math.cos(self.heading), math.sin(self.heading)
        hx, hy = self.half_length + margin, self.half_width + margin
        # Liang–Barsky clip of the segment in the box frame against the open rectangle |lx| < hx, |ly| < hy.
        ax, ay = c * (x0 - self.x) + s * (y - self.y), -s * (x0 - self.x) + c * (y - self.y)
        bx, by = c * (x1 - self.x) + s * (y - self.y), -s * (x1 - self.x) + c * (y - self.y)
        t0, t1 = 0.0, 1.0
        for p, q in ((-(bx - ax), ax + hx), (bx - ax, hx - ax), (-(by - ay), ay + hy), (by - ay, hy - ay)):
            if p == 0.0:
                if q <= 0.0:
                    return False
                continue
            t = q / p
            if p < 0.0:
                t0 = max(t0, t)
            else:
                t1 = min(t1, t)
        return t0 < t1


@dataclass(frozen=True)
class Prediction:
    """How moving obstacles are predicted onto the grid (module docstring)."""

    longitudinal_growth: float = 0.25
    """[m per s of look-ahead] along the object's heading: a speed uncertainty of 0.25 m/s."""
    max_longitudinal: float = 5.0
    """[m] cap of the longitudinal growth."""
    lateral_growth: float = 0.05
    """[m per s of look-ahead] across the object's heading (a slow drift within its lane)."""
    max_lateral: float = 0.3
    """[m] cap of the lateral growth: the 1.0 m left between a lane-centred car and the next lane's centre is
    not closed by uncertainty alone."""
    horizon: float = PREDICTION_HORIZON_S
    """[s] look-ahead of the prediction: a moving obstacle blocks the rows the ego reaches within it, and past
    it only the rest of a conflict that began within it (module docstring); ``math.inf``: to the goal."""
    min_lateral_speed: float = 0.3
    """[m/s] lane-following prediction (the scenario's ``grid.prediction``) only: a vehicle moving sideways
    slower than this keeps its lateral position."""

    def __post_init__(self) -> None:
        for name in ("longitudinal_growth", "max_longitudinal", "lateral_growth", "max_lateral",
                     "min_lateral_speed"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"Prediction.{name}: expected a finite number >= 0, got {value!r}")
        if not self.horizon > 0:  # also refuses NaN; math.inf predicts to the goal
            raise ValueError(f"Prediction.horizon: expected a look-ahead > 0 s (math.inf: none), got {self.horizon!r}")


DEFAULT_PREDICTION = Prediction()


@dataclass(frozen=True)
class LaneCentres:
    """The lane centres a lane-following prediction settles vehicles on: ``first + j * width``, j < ``count``."""

    first: float
    width: float
    count: int

    def target(self, y: float, lateral_speed: float, min_lateral_speed: float) -> float | None:
        """World y [m] of the centre a vehicle at ``y`` moving sideways at ``lateral_speed`` ends in: the first
        centre strictly ahead in its direction of motion (the next lane's when it moves away from its own
        centre, a change begun; its own when it moves towards it, a change ending); None when it does not move
        sideways (slower than ``min_lateral_speed``) or no centre is left ahead (it heads off the road)."""
        if abs(lateral_speed) < min_lateral_speed:
            return None
        s = (y - self.first) / self.width
        if lateral_speed > 0:
            lane = max(math.floor(s) + 1, 0)
            return self.first + lane * self.width if lane < self.count else None
        lane = min(math.ceil(s) - 1, self.count - 1)
        return self.first + lane * self.width if lane >= 0 else None


def lane_centres(scenario: Scenario, obstacle: Obstacle) -> LaneCentres | None:
    """The road's lane centres in the world when the scenario's ``grid.prediction`` is lane-following and
    ``obstacle`` is a vehicle; None: it is predicted at constant velocity. World, not the planner's shifted map:
    the prediction is of where the car drives, and obstacles stay where the world has them (module docstring)."""
    if scenario.grid.prediction != LANE_FOLLOWING or obstacle.kind is not ObjectKind.VEHICLE:
        return None
    return LaneCentres(0.0, scenario.road.lane_width, scenario.road.lanes)


def settled_y(scenario: Scenario, obstacle: Obstacle, prediction: Prediction = DEFAULT_PREDICTION) -> float:
    """World y [m] of the lane centre where ``obstacle``'s sideways motion ends under the scenario's
    lane-following prediction (a vehicle changing lanes); its own y otherwise."""
    y = obstacle.y_world(scenario.road.lane_width)
    lanes = lane_centres(scenario, obstacle)
    target = None if lanes is None else lanes.target(y, obstacle.speed * math.sin(obstacle.heading),
                                                     prediction.min_lateral_speed)
    return y if target is None else target


def predicted_pose(x: float, y: float, heading: float, speed: float, t: float, prediction: Prediction,
                   lanes: LaneCentres | None = None) -> tuple[float, float, float]:
    """Centre (x, y) [m] and heading [rad] of a body ``t`` seconds ahead. Constant velocity along its heading,
    unless ``lanes`` are given (lane-following prediction, vehicles only: :func:`lane_centres`): then it keeps its
    speed along the road, and sideways it moves at its lateral speed only until it reaches the lane centre it
    heads for (:meth:`LaneCentres.target`), straight along the lane from there; a vehicle not moving sideways,
    or heading off the road, keeps its lateral position (and its heading)."""
    vx, vy = speed * math.cos(heading), speed * math.sin(heading)
    if lanes is None:
        return x + vx * t, y + vy * t, heading
    target = lanes.target(y, vy, prediction.min_lateral_speed)
    if target is None:
        return x + vx * t, y, heading
    settled = lateral_position(y, vy, t, target)
    return x + vx * t, settled, 0.0 if settled == target else heading


def lateral_position(y: float, lateral_speed: float, t: float, target: float | None) -> float:
    """y [m] after ``t`` seconds of moving sideways at ``lateral_speed`` towards ``target``, where the motion
    ends (None: it never does, constant velocity)."""
    if target is not None and abs(lateral_speed) * t >= abs(target - y):
        return target
    return y + lateral_speed * t


def predicted_footprint(f: Footprint, speed: float, t: float, cell_time: float = 0.0,
                        prediction: Prediction = DEFAULT_PREDICTION, lanes: LaneCentres | None = None) -> Footprint:
    """``f`` moved at ``speed`` for ``t`` seconds (:func:`predicted_pose`; ``lanes`` for a vehicle) and grown as
    :class:`Prediction` says (plus half the way it covers in ``cell_time``, the time the ego takes to cross one
    row)."""
    along = abs(speed) * 0.5 * cell_time + min(prediction.longitudinal_growth * t, prediction.max_longitudinal)
    across = min(prediction.lateral_growth * t, prediction.max_lateral)
    x, y, heading = predicted_pose(f.x, f.y, f.heading, speed, t, prediction, lanes)
    if f.radius is not None:
        return Footprint(f.index, f.category, x, y, heading, radius=f.radius + max(along, across))
    return Footprint(f.index, f.category, x, y, heading, f.half_length + along, f.half_width + across)


def true_footprint(index: int, obstacle: Obstacle, lane_width: float) -> Footprint:
    """Where the obstacle is in the world, uninflated."""
    half_length, half_width = obstacle.half_extents()
    return Footprint(index, obstacle.category, obstacle.x, obstacle.y_world(lane_width), obstacle.heading,
                     half_length, half_width, obstacle.radius)


def true_footprints(scenario: Scenario) -> tuple[Footprint, ...]:
    """Every obstacle of a scenario where it is in the world (for clearances and collision checks)."""
    return tuple(true_footprint(k, o, scenario.road.lane_width) for k, o in enumerate(scenario.obstacles))


def planner_footprint(index: int, obstacle: Obstacle, scenario: Scenario) -> Footprint:
    """The obstacle as the planner inflates it (before the ego half-width margin)."""
    perturbation = scenario.perturbation
    base = true_footprint(index, obstacle, scenario.road.lane_width)
    if obstacle.radius is None:
        scale = (VEHICLE_INFLATION if obstacle.kind is ObjectKind.VEHICLE else 1.0) * perturbation.radius_scale
        return Footprint(index, base.category, base.x, base.y, base.heading,
                         base.half_length * scale, base.half_width * scale)
    radius = obstacle.radius * perturbation.radius_scale + perturbation.static_inflation
    return Footprint(index, base.category, base.x, base.y, base.heading, radius=radius)


@dataclass(frozen=True)
class LaneGrid:
    """The planner's lane grid: geometry in the world frame, blocked cells, start, goal and obstacle shapes."""

    rows: int
    lanes: int
    cell_length: float
    lane_width: float
    origin_x: float
    """World x [m] of the centre of row 0 (the believed start)."""
    lateral_offset: float
    """World y [m] of the centre of lane 0 as the planner believes it (the lateral map shift)."""
    start: tuple[int, int]
    goal: tuple[int, int]
    blocked: np.ndarray
    """(rows, lanes) bool."""
    obstacles: tuple[Footprint, ...]
    """True world footprints, for clearances."""
    inflated: tuple[Footprint, ...]
    """Planner footprints (inflated, before the ego margin)."""
    ego_half_width: float
    blocked_by: dict[tuple[int, int], tuple[int, ...]] = field(default_factory=dict)
    """Obstacle indices blocking each blocked cell."""
    cell_clearance: np.ndarray = field(default_factory=lambda: np.empty((0, 0)))
    """(rows, lanes) clearance [m] from each cell centre to the nearest true obstacle footprint."""
    target_speed: float | None = None
    """The scenario's target speed [m/s]: the speed a plan on this grid is made for unless the caller names
    another (it sets how many rows a drivable lane change spans)."""
    planned_speed: float | None = None
    """The speed [m/s] the rows' arrival times were computed at (space–time blocking of moving obstacles)."""
    moving: tuple[int, ...] = ()
    """Indices of the obstacles with a speed, blocked where they will be (module docstring)."""
    deviation_from_row: int = 0
    """The first row that pays the planner's goal-lane deviation (``PlannerParams.w_dev``) in a search with
    directives: 0, or with moving obstacles and the goal beyond the prediction horizon the first row past the
    horizon. Nothing is predicted beyond it, so within it a path need not head back to the goal lane: a later
    plan returns, as the decision layer has it (``LaneModel.goal_beyond_horizon``). Vanilla A* (no directives)
    pays it on every row, the baseline's definition. Charged from row 0, every plan that changed lanes to pass
    or follow returned to the goal lane at once, where the road was highway-env's start lane a kilometre and more
    ahead, and the reference dropped the change and its return as a pair no car can drive (highway-v0 dense,
    docs/traffic-benchmark.md)."""
    cache: dict = field(default_factory=dict, compare=False, repr=False)
    """Search tables derived from this (immutable) grid, keyed by the parameters they depend on."""

    def cell_center(self, i: int, j: int) -> tuple[float, float]:
        """World position [m] of a cell centre."""
        return self.origin_x + i * self.cell_length, self.lateral_offset + j * self.lane_width

    def lane_y(self, j: float) -> float:
        return self.lateral_offset + j * self.lane_width

    @property
    def route_lane(self) -> int:
        return self.goal[1]

    def clearance(self, x: float, y: float) -> float:
        """Distance [m] from a world point to the nearest true obstacle footprint (inf when there is none)."""
        return min((o.distance(x, y) for o in self.obstacles), default=math.inf)

    def blocked_cells(self) -> list[tuple[int, int]]:
        return [(int(i), int(j)) for i, j in zip(*np.nonzero(self.blocked), strict=True)]

    def to_json(self) -> dict:
        return {"rows": self.rows, "lanes": self.lanes, "cell_length": self.cell_length,
                "lane_width": self.lane_width, "origin": [self.origin_x, self.lateral_offset],
                "start": list(self.start), "goal": list(self.goal),
                "blocked": [list(c) for c in self.blocked_cells()]}


def is_follower(scenario: Scenario, obstacle: Obstacle) -> bool:
    """Whether a moving ``obstacle`` follows the ego: its centre is behind the ego's and in the ego's lane. It adapts
    its speed to the ego's (traffic rules; highway-env's IDM does), so it blocks none of the ego's lane, where a
    plan that follows a slower lead would otherwise meet it catching up and find no way but out of the lane (the
    decision layer's rule too, :func:`afsp.decision.scene.free_intervals`). In the lanes the ego moves into it
    blocks as predicted."""
    width = scenario.road.lane_width
    return (obstacle.speed != 0.0 and obstacle.x < scenario.ego.x
            and abs(obstacle.y_world(width) - scenario.ego.lane * width) < 0.5 * width)


def arrival_time(distance: float, start_speed: float, planned: float, decel: float = COMFORT_DECEL_MPS2) -> float:
    """[s] The ego takes to drive ``distance`` [m] at ``planned`` [m/s] from ``start_speed`` [m/s]: braking at
    ``decel`` [m/s²] down to ``planned`` first when it is faster, at ``planned`` throughout otherwise (a slower ego
    is given the planned speed from the start, as every plan assumed before it braked)."""
    if start_speed <= planned:
        return distance / planned
    braking = (start_speed**2 - planned**2) / (2.0 * decel)
    if distance >= braking:
        return (start_speed - planned) / decel + (distance - braking) / planned
    return (start_speed - math.sqrt(start_speed**2 - 2.0 * decel * distance)) / decel


def build_grid(scenario: Scenario, *, speed: float | None = None, prediction: Prediction = DEFAULT_PREDICTION,
               followed: int | None = None) -> LaneGrid:
    """The lane grid of a scenario with its planner-side perturbation applied, moving obstacles predicted at the
    time the ego reaches each row at ``speed`` (default: the target speed; module docstring). ``followed``: the
    index of a lead car the plan follows at its speed; it is predicted without growth, since the controller's
    headway, not the plan, absorbs its speed changes."""
    dx, dy = scenario.perturbation.map_shift
    planned = speed if speed is not None else scenario.target_speed
    if not (math.isfinite(planned) and planned > 0):
        raise ValueError(f"speed: expected a planned speed > 0 m/s, got {planned!r}")
    cell_length = scenario.grid.length_at(planned)
    lane_width = scenario.road.lane_width
    goal_row = max(1, round((scenario.goal.x - scenario.ego.x) / cell_length))
    rows, lanes = goal_row + 1, scenario.road.lanes
    origin_x = scenario.ego.x + dx
    margin = 0.5 * scenario.ego.width
    cell_time = cell_length / planned
    nominal = [i * cell_time for i in range(rows)]
    braking = [arrival_time(i * cell_length, scenario.ego.speed, planned) for i in range(rows)]
    true_shapes = true_footprints(scenario)
    inflated = tuple(planner_footprint(k, o, scenario) for k, o in enumerate(scenario.obstacles))
    blocked = np.zeros((rows, lanes), dtype=bool)
    hits: dict[tuple[int, int], list[int]] = {}
    row_x = origin_x + np.arange(rows) * cell_length

    def block(f: Footprint, rows_to_test: range, lanes_to_test: Sequence[int] = range(lanes)) -> bool:
        hit = False
        for i in rows_to_test:
            cx = float(row_x[i])
            for j in lanes_to_test:
                if f.overlaps_segment(cx - 0.5 * cell_length, cx + 0.5 * cell_length, dy + j * lane_width, margin):
                    blocked[i, j] = hit = True
                    hits.setdefault((i, j), []).append(f.index)
        return hit

    moving = [o.speed != 0.0 for o in scenario.obstacles]
    lanes_of = [lane_centres(scenario, o) for o in scenario.obstacles]
    ego_lane = scenario.ego.lane
    other_lanes = [j for j in range(lanes) if j != ego_lane]
    followers = {k for k, o in enumerate(scenario.obstacles) if is_follower(scenario, o)}
    # The last row at which each moving obstacle is predicted (its clearance counts up to there).
    predicted_until: dict[int, int] = {}
    for f, moves in zip(inflated, moving, strict=True):
        v = scenario.obstacles[f.index].speed
        if moves:
            exact = (replace(prediction, longitudinal_growth=0.0, max_longitudinal=0.0, lateral_growth=0.0,
                             max_lateral=0.0) if f.index == followed else prediction)
            sweep, times = cell_time, nominal if f.index == followed else braking
            if f.index == followed and v != 0.0:
                # The ego follows it at the planned speed: over a row it sweeps only what it gains or loses on
                # the ego (nothing at its own speed), or a lead a few metres ahead would block every row.
                heading = scenario.obstacles[f.index].heading
                sweep = cell_time * abs(v * math.cos(heading) - planned) / abs(v)
            last, hit = 0, False
            for i in range(1, rows):
                if times[i] > prediction.horizon and not hit:
                    break  # past the horizon only a conflict under way is kept, to its end
                hit = block(predicted_footprint(f, v, times[i], sweep, exact, lanes_of[f.index]),
                            range(i, i + 1), other_lanes if f.index in followers else range(lanes))
                if i == 1:
                    # Row i stands for the moments [t_i - τ/2, t_i + τ/2], so [0, τ/2] belongs to row 0, which is
                    # never blocked; in the other lanes the ego enters them then, so row 1 there also covers it
                    # (from t = 0 to half a row past t_1).
                    reach = times[1] / cell_time
                    early = predicted_footprint(f, v, 0.75 * times[1], 1.5 * sweep * reach, exact, lanes_of[f.index])
                    hit = block(early, range(1, 2), other_lanes) or hit
                if hit or times[i] <= prediction.horizon:
                    last = i
            predicted_until[f.index] = last
            continue
        # Only the rows whose cells reach the obstacle's x-extent can overlap it.
        lo, hi = f.x_extent(margin)
        first = max(0, math.ceil((lo - origin_x) / cell_length - 0.5))
        last = min(rows - 1, math.floor((hi - origin_x) / cell_length + 0.5))
        block(f, range(first, last + 1))
    blocked_by = {cell: tuple(sorted(set(indices))) for cell, indices in sorted(hits.items())}
    xs = row_x[:, None]
    ys = dy + np.arange(lanes)[None, :] * lane_width
    xs, ys = np.broadcast_arrays(xs, ys)
    clearance = np.full((rows, lanes), np.inf)
    for f, moves in zip(true_shapes, moving, strict=True):
        if moves:  # where the object is when the ego gets there (its true footprint, not grown)
            v = scenario.obstacles[f.index].speed
            n = predicted_until[f.index] + 1
            times = nominal if f.index == followed else braking
            poses = np.array([predicted_pose(f.x, f.y, f.heading, v, times[i], prediction, lanes_of[f.index])
                              for i in range(n)])
            distance = np.full((rows, lanes), np.inf)
            distance[:n] = f.distance_field(xs[:n], ys[:n], poses[:, :1], poses[:, 1:2], poses[:, 2:])
            if f.index in followers:
                distance[:, ego_lane] = np.inf
            clearance = np.minimum(clearance, distance)
        else:
            clearance = np.minimum(clearance, f.distance_field(xs, ys))
    horizon_rows = sum(t <= prediction.horizon for t in braking[1:]) if math.isfinite(prediction.horizon) else rows
    deviation_from_row = horizon_rows + 1 if any(moving) and goal_row > horizon_rows else 0
    return LaneGrid(rows=rows, lanes=lanes, cell_length=cell_length, lane_width=lane_width, origin_x=origin_x,
                    lateral_offset=dy, start=(0, scenario.ego.lane), goal=(goal_row, scenario.goal.lane),
                    blocked=blocked, obstacles=true_shapes, inflated=inflated, ego_half_width=margin,
                    blocked_by=blocked_by, cell_clearance=clearance, target_speed=scenario.target_speed,
                    planned_speed=planned, moving=tuple(k for k, m in enumerate(moving) if m),
                    deviation_from_row=deviation_from_row)
