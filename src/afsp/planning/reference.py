"""Reference trajectories from lane-grid paths (DESIGN §5: the x, y, ψ, κ, v samples the MPC tracks).

Method. A grid path is a lane index per row. Every lane change between rows i and i+1 becomes a quintic
smoothstep of the lateral position, ``W·S((x - x_c)/D + 1/2)`` with ``S(ξ) = 10ξ³ - 15ξ⁴ + 6ξ⁵`` on [0, 1],
centred on the move's midpoint ``x_c`` and ``D`` metres long; the lateral profile y(x) is the sum of these
steps over the start lane. S has zero slope and curvature at both ends, so the path is C² and the steps join
smoothly. One step peaks at ``|y''| = (10/√3)·W/D²``, so ``D₀ = sqrt((10/√3)·W/κ_max)`` meets the curvature
bound for an isolated change; where steps overlap (consecutive lane changes) D grows by 10 % until the sampled
curvature ``κ = y''/(1 + y'²)^{3/2}`` is within the bound everywhere. The bound is
``κ_max = min(a_lat,max / v², κ_vehicle)``: at the target speed the lateral acceleration stays under
``a_lat,max`` (default 2 m/s²) and the curve stays within the vehicle's turning ability. Heading is
ψ = atan(y'); the speed is the target speed, capped by ``sqrt(a_lat,max/|κ|)``; a plan that follows a
slower car reshapes that speed column into a profile that keeps a time headway to it (:func:`follow_profile`).
Samples are equally spaced in arc length, at most ``spacing`` (default 0.5 m) apart, from ``lead_in`` behind the
start to ``tail`` beyond the goal so that the MPC horizon never runs off the end.

A step never begins before the start: a change the grid makes in its first rows is pushed forward until it
fits, since no vehicle can change lanes within one 3 m cell. Two changes in the same direction are kept at
least D/2 apart, which keeps their sum within the single-step curvature bound. When a lane change is followed
by the opposite one less than D later (a short visit to a lane, typically to pass an obstacle), the two would
overlap and cancel, and the path would never reach the visited lane; they are moved apart to D about their
midpoint so the excursion is complete. A visit the grid makes in its very first rows, where the start leaves
no room to spread it, cannot be driven at all and is dropped. Because a step spans more than one cell,
the smooth path still cuts the corners of the grid path: it leaves a lane up to D/2 before the grid move.
Keeping clear of obstacles at that scale is the MPC's job.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from afsp.planning.grid import LaneGrid, lateral_position
from afsp.scenario.limits import COMFORT_DECEL_MPS2, LANE_CHANGE_MIN_FRACTION
from afsp.scenario.reference import Reference

SMOOTHSTEP_PEAK_CURVATURE = 10.0 / math.sqrt(3.0)
"""max |S''(ξ)| of the quintic smoothstep."""


@dataclass(frozen=True)
class ReferenceParams:
    max_lateral_accel: float = 2.0
    """Lateral acceleration bound at the target speed [m/s²]."""
    vehicle_max_curvature: float = 0.2
    """Tightest curvature the vehicle should be asked to drive [1/m]."""
    spacing: float = 0.5
    """Largest arc-length distance between samples [m]."""
    lead_in: float = 5.0
    """Length of reference behind the start [m]."""
    tail: float = 30.0
    """Length of reference beyond the goal [m]."""
    time_headway: float = 1.5
    """Following: the time gap [s] kept to the lead car at every sample (issue 15: at least 1.5 s)."""
    standstill_gap: float = 2.0
    """Following: the bumper gap [m] kept on top of the time gap (the MPC's ``standstill_gap``)."""
    follow_decel: float = COMFORT_DECEL_MPS2
    """Following: the largest deceleration along the profile [m/s²] (comfortable braking)."""
    follow_accel: float = 1.0
    """Following: the largest acceleration along the profile [m/s²]."""


def curvature_bound(speed: float, params: ReferenceParams = ReferenceParams()) -> float:
    """κ_max = min(a_lat,max / v², κ_vehicle) [1/m] at ``speed`` [m/s]."""
    if not speed > 0:
        raise ValueError(f"speed: expected a positive target speed [m/s], got {speed}")
    return min(params.max_lateral_accel / speed**2, params.vehicle_max_curvature)


def transition_length(lane_width: float, speed: float, params: ReferenceParams = ReferenceParams()) -> float:
    """D₀ = sqrt((10/√3)·W/κ_max) [m]: the shortest isolated lane-change step within the curvature bound."""
    return math.sqrt(SMOOTHSTEP_PEAK_CURVATURE * lane_width / curvature_bound(speed, params))


def transition_rows(cell_length: float, lane_width: float, speed: float,
                    params: ReferenceParams = ReferenceParams()) -> int:
    """How many grid rows a lane change spans at ``speed``: the smallest n with n·Δx >= D₀."""
    if not cell_length > 0:
        raise ValueError(f"cell_length: expected a positive length [m], got {cell_length}")
    # The tolerance keeps a D₀ that is a whole number of rows (up to rounding) from costing one more row.
    return max(1, math.ceil(transition_length(lane_width, speed, params) / cell_length - 1e-9))


def drivable_speed(rows: int, cell_length: float, lane_width: float,
                   params: ReferenceParams = ReferenceParams()) -> float | None:
    """The highest speed [m/s] at which a lane change over ``rows`` rows meets the curvature bound (its step
    D = rows·Δx long peaks at (10/√3)·W/D² <= a_lat,max/v²), or None when even the vehicle's tightest curvature
    is not enough."""
    needed = SMOOTHSTEP_PEAK_CURVATURE * lane_width / (rows * cell_length) ** 2
    if needed > params.vehicle_max_curvature * (1 + 1e-9):
        return None
    return math.sqrt(params.max_lateral_accel / needed)


class ReferenceTrajectory(Reference):
    """A planner's reference (x, y, heading, curvature and speed by name; see :class:`afsp.scenario.Reference`)
    with the bounds it was built to."""

    __slots__ = ("max_curvature", "transition_length")

    def __init__(self, samples: np.ndarray, max_curvature: float, transition_length: float,
                 source: str = "planner", observed_at: float | None = None) -> None:
        super().__init__(samples, source, observed_at)
        self.max_curvature = max_curvature
        """The curvature bound the path was built to [1/m]."""
        self.transition_length = transition_length
        """Length D of each lane-change step [m]."""


def _smoothstep(xi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """S, S', S'' of the quintic smoothstep, clamped outside [0, 1]."""
    t = np.clip(xi, 0.0, 1.0)
    inside = (xi > 0.0) & (xi < 1.0)
    s = t**3 * (10.0 - 15.0 * t + 6.0 * t**2)
    ds = np.where(inside, 30.0 * t**2 * (1.0 - t) ** 2, 0.0)
    dds = np.where(inside, 60.0 * t * (1.0 - t) * (1.0 - 2.0 * t), 0.0)
    return s, ds, dds


def _lateral_profile(x: np.ndarray, y0: float, changes: Sequence[tuple[float, float]], length: float
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    y, dy, ddy = np.full_like(x, y0), np.zeros_like(x), np.zeros_like(x)
    for center, offset in changes:
        s, ds, dds = _smoothstep((x - center) / length + 0.5)
        y += offset * s
        dy += offset * ds / length
        ddy += offset * dds / length**2
    return y, dy, ddy


def _place_changes(changes: Sequence[tuple[float, float]], length: float, start: float, under_way: float = 0.0
                   ) -> list[tuple[float, float]]:
    """Where the lane-change steps go, left to right.

    - None is centred before ``start + length/2``: the ego cannot change lanes behind itself.
    - ``under_way`` > 0: the first step is one the ego is already that fraction of the way through (ξ of
      :func:`lane_change_under_way`); it is centred at ``start + (1/2 - under_way)·length``, where the ego is
      on it, whatever the grid says (the grid's rows are coarser than where the car is).
    - Two steps in the same direction are at least ``length/2`` apart: the second one's rising curvature then
      cancels the first one's falling curvature, and the pair stays within the single-step bound.
    - A step followed by the opposite one less than ``length`` later is spread to ``length`` about their
      midpoint, so the visited lane is reached. When the start leaves no room for that (a visit the grid makes in
      its first rows, which no vehicle can drive), the pair is dropped.
    """
    placed: list[tuple[float, float]] = []
    first = start + (0.5 - under_way) * length
    for x, offset in changes:
        if not placed:
            placed.append((first if under_way > 0.0 else max(x, first), offset))
            continue
        before_x, before_offset = placed[-1]
        if before_offset * offset > 0:
            placed.append((max(x, before_x + 0.5 * length), offset))
            continue
        x = max(x, before_x)
        if x - before_x >= length:
            placed.append((x, offset))
            continue
        earliest = first
        if len(placed) > 1:
            x2, o2 = placed[-2]
            earliest = max(earliest, x2 + (0.5 * length if o2 * before_offset > 0 else length))
        spread = 0.5 * (before_x + x) - 0.5 * length
        if spread < earliest and len(placed) == 1 and before_x <= first + 1e-9:
            placed.pop()
            continue
        placed[-1] = (max(spread, earliest), before_offset)
        placed.append((placed[-1][0] + length, offset))
    return placed


def lane_sequence_reference(
    grid: LaneGrid,
    lanes: Sequence[int],
    speed: float,
    params: ReferenceParams = ReferenceParams(),
    under_way: float = 0.0,
) -> ReferenceTrajectory:
    """The smooth reference of a path given as one lane index per grid row (row 0 = the start row).
    ``under_way``: the path's first lane change continues one the ego is that fraction ξ of the way through
    (the planner's ``PlanResult.under_way``); its step then passes through where the ego is on it."""
    if len(lanes) < 2:
        raise ValueError("a reference needs a path of at least two rows")
    kappa_max = curvature_bound(speed, params)
    changes = [(grid.origin_x + (i + 0.5) * grid.cell_length, (lanes[i + 1] - lanes[i]) * grid.lane_width)
               for i in range(len(lanes) - 1) if lanes[i + 1] != lanes[i]]
    x_start = grid.origin_x - params.lead_in
    x_end = grid.origin_x + (len(lanes) - 1) * grid.cell_length + params.tail
    y0 = grid.lane_y(lanes[0])
    length = transition_length(grid.lane_width, speed, params)
    for _ in range(60):
        placed = _place_changes(changes, length, grid.origin_x, under_way if changes else 0.0)
        # Placement can push the last step forward; the tail runs beyond wherever it ends.
        end = max(x_end, placed[-1][0] + 0.5 * length + params.tail) if placed else x_end
        dense = np.arange(x_start, end + 1e-9, 0.05)
        y, dy, ddy = _lateral_profile(dense, y0, placed, length)
        kappa = ddy / (1.0 + dy**2) ** 1.5
        if not changes or np.max(np.abs(kappa)) <= kappa_max * (1.0 + 1e-9):
            break
        length *= 1.1
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(dense), np.diff(y)))])
    count = int(math.ceil(arc[-1] / params.spacing)) + 1
    s = np.linspace(0.0, arc[-1], count)
    x = np.interp(s, arc, dense)
    y, dy, ddy = _lateral_profile(x, y0, placed, length)
    kappa = ddy / (1.0 + dy**2) ** 1.5
    psi = np.arctan(dy)
    v = curvature_speed(kappa, speed, params)
    return ReferenceTrajectory(np.column_stack([x, y, psi, kappa, v]), kappa_max, length)


def curvature_speed(kappa: np.ndarray, speed: float, params: ReferenceParams = ReferenceParams()) -> np.ndarray:
    """The speed [m/s] a reference may have where its curvature is ``kappa``: ``speed`` capped by
    ``sqrt(a_lat,max / |κ|)`` (the one place this cap lives)."""
    with np.errstate(divide="ignore"):
        return np.minimum(speed, np.sqrt(params.max_lateral_accel / np.maximum(np.abs(kappa), 1e-12)))


@dataclass(frozen=True)
class Lead:
    """The car a plan follows, predicted from the plan's time (t = 0) at constant velocity, sideways only up to
    ``target_y`` when that is given."""

    x: float
    """Centre x [m] at t = 0."""
    y: float
    """Centre y [m] at t = 0."""
    speed: float
    """[m/s] along ``heading``."""
    heading: float = 0.0
    half_length: float = 2.5
    half_width: float = 1.0
    target_y: float | None = None
    """Lane-following prediction: the lane centre [m] its sideways motion ends at (None: constant velocity)."""

    def rear_x(self, t: float) -> float:
        """x [m] of its rear bumper at time ``t``."""
        return self.x - self.half_length + self.speed * math.cos(self.heading) * t

    def center_y(self, t: float) -> float:
        return lateral_position(self.y, self.speed * math.sin(self.heading), t, self.target_y)


def follow_profile(reference: ReferenceTrajectory, lead: Lead, ego_x: float, ego_half_length: float,
                   style_speed: float, lane_width: float,
                   params: ReferenceParams = ReferenceParams()) -> ReferenceTrajectory:
    """The reference's speed column reshaped to follow ``lead`` (geometry unchanged).

    Each sample's speed is the largest one such that (1) it is at most ``style_speed`` and the curvature cap
    (:func:`curvature_speed`); (2) wherever the sample lies behind the lead and within half a lane of its centre
    line, the bumper gap to the lead predicted at the time the ego gets there (driving this profile from ``ego_x``
    at t = 0 with constant acceleration between samples, Δt = 2Δs / (v_a + v_b); samples behind ``ego_x`` at
    t = 0) is at least ``standstill_gap + time_headway * v``; (3) speed changes from sample to sample stay
    within ``follow_accel`` and ``follow_decel`` (along the path, v² changes by at most 2·a·Δs).

    Method: a forward pass takes at each sample the largest speed meeting (1), the acceleration bound and (2)
    (for the arrival time that speed itself implies: the largest root of a quadratic), then a backward pass lowers
    speeds where the next sample needs more than ``follow_decel`` to reach. Lowering a speed only delays every
    later arrival, and a lead that moves forward is then further ahead, so (2) still holds after it."""
    x, y = reference.x, reference.y
    cap = curvature_speed(reference.curvature, style_speed, params)
    along = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(x), np.diff(y)))])
    now = float(np.interp(ego_x, x, along))
    ahead = np.diff(np.maximum(along - now, 0.0))
    step = np.diff(along)
    h, d0 = params.time_headway, params.standstill_gap
    v_lead = lead.speed * math.cos(lead.heading)
    n = len(x)
    v = np.empty(n)
    t = 0.0

    def headway_speed(k: int, t_before: float, v_before: float, ds: float) -> float:
        """The largest v at sample k whose gap at its arrival time (from the sample before) is >= d0 + h·v."""
        if not math.isfinite(t_before) or x[k] >= lead.x + v_lead * t_before:
            return math.inf  # a lead out of reach, or the sample is not behind it
        if abs(y[k] - lead.center_y(t_before)) >= 0.5 * lane_width:
            return math.inf
        # Samples behind the ego (the lead-in) get the speed of where it is now.
        b = lead.rear_x(t_before) - (max(x[k], ego_x) + ego_half_length) - d0
        if ds <= 0.0:
            return max(b / h, 0.0)
        # (b - h v)(v_before + v) + 2 v_lead ds >= 0, the arrival at Δt = 2 ds / (v_before + v).
        p, q = b - h * v_before, b * v_before + 2.0 * v_lead * ds
        disc = p * p + 4.0 * h * q
        if disc < 0.0:
            return 0.0
        return max((p + math.sqrt(disc)) / (2.0 * h), 0.0)

    v[0] = min(cap[0], headway_speed(0, 0.0, 0.0, 0.0))
    for k in range(1, n):
        accel = math.sqrt(v[k - 1] ** 2 + 2.0 * params.follow_accel * step[k - 1])
        v[k] = min(cap[k], accel, headway_speed(k, t, v[k - 1], ahead[k - 1]))
        if ahead[k - 1] > 0.0:
            t = t + 2.0 * ahead[k - 1] / (v[k - 1] + v[k]) if v[k - 1] + v[k] > 0.0 else math.inf
    for k in range(n - 2, -1, -1):
        v[k] = min(v[k], math.sqrt(v[k + 1] ** 2 + 2.0 * params.follow_decel * step[k]))
    samples = reference.as_array().copy()
    samples[:, 4] = v
    return ReferenceTrajectory(samples, reference.max_curvature, reference.transition_length, reference.source,
                               reference.observed_at)


def reference_from_cells(grid: LaneGrid, cells: Sequence[tuple[int, int]], speed: float,
                         params: ReferenceParams = ReferenceParams(), under_way: float = 0.0) -> ReferenceTrajectory:
    """The smooth reference of a grid path given as cells (one per row, as the planner returns them)."""
    return lane_sequence_reference(grid, [j for _, j in cells], speed, params, under_way)


def lane_change_under_way(offset: float, heading: float, lane_width: float, speed: float,
                          params: ReferenceParams = ReferenceParams(), *,
                          min_fraction: float = LANE_CHANGE_MIN_FRACTION, steepness: bool = True) -> float | None:
    """How far (ξ ∈ (0, ½), a fraction of the step's length) the ego is through a lane change away from its
    lane's centre, judged from its lateral ``offset`` [m] from that centre and its ``heading`` [rad]; None when
    it is not changing lanes.

    A car on the step W·S(ξ) is ``offset`` = W·S(ξ) across, so ξ = S⁻¹(|offset|/W), and its heading is
    atan(W·S'(ξ)/D) towards the new lane (D the step's length at ``speed``). It is taken to be changing lanes
    when it is at least ``min_fraction`` of a lane across (5 %, ``LANE_CHANGE_MIN_FRACTION``: smaller offsets
    are the controller's tracking error) and heads away from its lane's centre at least half as steeply as the
    step does there (a car that only drifts off centre heads flatter). A steeper swerve (the controller dodging
    a car) passes too: the search may then continue it as a lane change or take the car back. Past half a lane
    the car is in the new lane, and a plan from there starts at that lane's centre. The defaults are for a car's
    pose; a reference's own pose, which has no tracking error and was drawn at its own speed, passes a smaller
    ``min_fraction`` and ``steepness=False`` (no heading test)."""
    fraction = abs(offset) / lane_width
    if not min_fraction <= fraction < 0.5 or heading * offset <= 0.0 or not speed > 0:
        return None
    xi = _smoothstep_inverse(fraction)
    if not steepness:
        return xi
    slope = lane_width * float(_smoothstep(np.array([xi]))[1][0]) / transition_length(lane_width, speed, params)
    if abs(math.tan(heading)) < 0.5 * slope:
        return None
    return xi


def _smoothstep_inverse(value: float) -> float:
    """ξ ∈ [0, 1] with S(ξ) = ``value`` (S rises monotonically on [0, 1]), by bisection to 1e-12."""
    lo, hi = 0.0, 1.0
    while hi - lo > 1e-12:
        mid = 0.5 * (lo + hi)
        if _smoothstep(np.array(mid))[0] < value:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)
