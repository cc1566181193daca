"""Seeded traffic: the vehicles a scenario's ``traffic`` block adds, the same ones for the same seed.

Placement is by slots, so it never fails and never loops: each spawn lane's region ``[x0, x1]`` is cut into
slots of pitch ``length + min_gap``; a slot is free when a vehicle at its centre keeps ``min_gap`` bumper to
bumper from the ego and from every scenario obstacle that overlaps the lane laterally. The run draws
``count`` free slots without replacement and moves each vehicle up to ``min_gap / 4`` along the road inside
its slot, so any two vehicles end at least ``min_gap / 2`` apart. Speeds are uniform in ``speed``. How many
vehicles fit is known before anything runs: a block that asks for more than there are free slots is refused
when the scenario is loaded, naming ``traffic.count`` (or ``traffic.density``) and the number that fits.

The random stream is ``numpy.random.default_rng([seed, TRAFFIC_STREAM])``: it depends on the run seed only
and is separate from the closed loop's noise stream, so adding traffic does not change a run's noise.
"""

from __future__ import annotations

import numpy as np

from afsp.scenario import limits as L
from afsp.scenario.model import Obstacle, Scenario, Traffic

TRAFFIC_STREAM = 0x7AFF1C
"""Second entropy word of the traffic generator (keeps it apart from every other stream of a seed)."""


def _region(scenario: Scenario, traffic: Traffic) -> tuple[float, float]:
    return traffic.x if traffic.x is not None else (0.0, scenario.road.length)


def _lanes(scenario: Scenario, traffic: Traffic) -> tuple[int, ...]:
    return traffic.lanes if traffic.lanes is not None else tuple(range(scenario.road.lanes))


def requested_count(scenario: Scenario, traffic: Traffic) -> int:
    """Vehicles the block asks for: ``count``, or ``density`` x region length x spawn lanes, rounded."""
    if traffic.count is not None:
        return traffic.count
    x0, x1 = _region(scenario, traffic)
    return int(round(traffic.density * (x1 - x0) / 1000.0 * len(_lanes(scenario, traffic))))


def free_slots(scenario: Scenario, traffic: Traffic) -> list[tuple[int, float]]:
    """Every free slot as ``(lane, slot centre x)`` (module docstring), lane by lane, front to back."""
    road, pitch = scenario.road, traffic.length + traffic.min_gap
    x0, x1 = _region(scenario, traffic)
    # Taken spans: (x, half length, y, half width) of the ego and every obstacle.
    taken = [(scenario.ego.x, 0.5 * scenario.ego.length, scenario.ego_y, 0.5 * scenario.ego.width)]
    for obstacle in scenario.obstacles:
        half_length, half_width = obstacle.half_extents()
        taken.append((obstacle.x, half_length, obstacle.y_world(road.lane_width), half_width))
    tx, half_l, ty, half_w = (np.array(column) for column in zip(*taken, strict=True))
    xs = x0 + (np.arange(int((x1 - x0) // pitch)) + 0.5) * pitch
    slots = []
    for lane in _lanes(scenario, traffic):
        if lane >= road.lanes:
            continue
        beside = np.abs(road.lane_center(lane) - ty) >= half_w + 0.5 * traffic.width
        apart = np.abs(xs[:, None] - tx[None, :]) >= half_l + 0.5 * traffic.length + traffic.min_gap
        slots += [(lane, float(x)) for x in xs[np.all(beside[None, :] | apart, axis=1)]]
    return slots


def slot_count(scenario: Scenario, traffic: Traffic) -> int:
    """Slots of the spawn region before any is taken: spawn lanes x region // (length + min_gap)."""
    x0, x1 = _region(scenario, traffic)
    return len(_lanes(scenario, traffic)) * int((x1 - x0) // (traffic.length + traffic.min_gap))


def traffic_problems(scenario: Scenario) -> list[str]:
    """The ``traffic`` block's checks against the rest of the scenario, each ``key: expected …, got …``."""
    traffic, road = scenario.traffic, scenario.road
    if traffic is None:
        return []
    problems = []
    for lane in _lanes(scenario, traffic):
        if lane >= road.lanes:
            problems.append(f"traffic.lanes: expected lane indices 0..{road.lanes - 1}, got {lane}")
    if traffic.x is not None and not (0.0 <= traffic.x[0] and traffic.x[1] <= road.length):
        problems.append(f"traffic.x: expected a spawn region on the road (0..{road.length:g} m), "
                        f"got [{traffic.x[0]:g}, {traffic.x[1]:g}]")
    if problems:
        return problems
    slots = slot_count(scenario, traffic)
    if slots > L.MAX_TRAFFIC_SLOTS:
        return [f"traffic.min_gap: expected at most {L.MAX_TRAFFIC_SLOTS} spawn slots (lanes x region / (length + "
                f"min_gap)), got {slots}: a larger min_gap or a shorter region"]
    wanted, key = requested_count(scenario, traffic), "count" if traffic.count is not None else "density"
    room = len(free_slots(scenario, traffic))
    if wanted > room:
        problems.append(f"traffic.{key}: expected at most {room} vehicles (free slots of {traffic.length:g} m + "
                        f"min_gap {traffic.min_gap:g} m in the spawn region), got {wanted}")
    if len(scenario.obstacles) + wanted > L.MAX_OBSTACLES:
        problems.append(f"traffic.{key}: expected at most {L.MAX_OBSTACLES - len(scenario.obstacles)} vehicles "
                        f"({L.MAX_OBSTACLES} obstacles in all), got {wanted}")
    return problems


def spawned_obstacles(scenario: Scenario, seed: int) -> list[Obstacle]:
    """The vehicles the traffic block spawns for ``seed`` (empty without a block), front slots first."""
    traffic = scenario.traffic
    if traffic is None:
        return []
    rng = np.random.default_rng([int(seed) & 0xFFFFFFFF, TRAFFIC_STREAM])
    slots = free_slots(scenario, traffic)
    wanted = requested_count(scenario, traffic)
    chosen = sorted(rng.choice(len(slots), size=wanted, replace=False).tolist()) if wanted else []
    shift = rng.uniform(-0.25 * traffic.min_gap, 0.25 * traffic.min_gap, size=len(chosen))
    speeds = rng.uniform(traffic.speed[0], traffic.speed[1], size=len(chosen))
    x0, x1 = _region(scenario, traffic)
    out = []
    for index, dx, speed in zip(chosen, shift, speeds, strict=True):
        lane, x = slots[index]
        # The shift stays inside the slot; the clip only matters for a slot at a region end with min_gap 0.
        x = min(max(x + float(dx), x0 + 0.5 * traffic.length), x1 - 0.5 * traffic.length)
        out.append(Obstacle(category=traffic.category, x=x, lane=lane, length=traffic.length, width=traffic.width,
                            speed=float(speed), behavior=traffic.behavior))
    return out


def spawn_traffic(scenario: Scenario, seed: int) -> Scenario:
    """The scenario with its traffic spawned for ``seed`` as ordinary obstacles (appended after its own, in
    slot order) and no ``traffic`` block left; a scenario without one is returned as it is."""
    if scenario.traffic is None:
        return scenario
    obstacles = [o.model_dump() for o in scenario.obstacles] + [o.model_dump() for o in
                                                                spawned_obstacles(scenario, seed)]
    return scenario.with_changes(obstacles=tuple(obstacles), traffic=None)
