"""What the vehicle observed at one fast step, and how the slow layer reads it.

An :class:`Observation` is the input of a slow job, stamped with its simulated time; every plan and reference
carries the time of the observation it came from. :func:`changed_objects` says which objects are new or have
moved since an earlier observation (the topology-change trigger and the "blocked" check both use it), and
:func:`planner_view` turns an observation into the scenario the cloud planner plans on: the planner's own map
(with its perturbation) with the ego moved to where it was seen and the new or moved objects put where they
were seen.

Objects off the road are observed, never an error (a car behind the start, one that drove past the road end, a
plug-in simulator's traffic anywhere): :func:`on_road` keeps an object whose footprint reaches the road
rectangle ``[0, road.length] x [y_min, y_max]`` with its centre clamped into it (so the scene stays a valid
scenario; the clamp moves it by less than its half size, towards the road), and drops one wholly off it: the
planner's grid lies on the road, so such an object occupies none of its cells. Dropping shifts the indices of
the planner's obstacles after it; ``object_id`` is what names an object across observations.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from afsp.perception.detector import objects_from_scenario
from afsp.planning.scenario_plan import Tracking
from afsp.scenario import ObjectState, Reference, Scenario, VehicleState
from afsp.scenario.model import Obstacle


@dataclass(frozen=True)
class Observation:
    """The ego and the objects as perceived locally at simulated time ``time`` [s] (control step ``step``), and
    where the reference in use is (``tracking``; None when the ego follows none)."""

    time: float
    step: int
    ego: VehicleState
    objects: tuple[ObjectState, ...]
    tracking: Tracking | None = None


def tracking_of(reference: Reference, ego: VehicleState) -> Tracking | None:
    """Where ``reference`` is at the ego's x (linear between its samples); None when the ego is not alongside it
    or its x does not rise monotonically (nothing to read a lateral position from)."""
    x = reference.x
    if x.size < 2 or not (x[0] <= ego.x <= x[-1]) or np.any(np.diff(x) <= 0.0):
        return None
    heading = np.unwrap(reference.heading)
    return Tracking(float(np.interp(ego.x, x, reference.y)) - ego.y, float(np.interp(ego.x, x, heading)))


def predicted(obj: ObjectState, elapsed: float) -> tuple[float, float]:
    """Where ``obj`` is [m] after ``elapsed`` seconds at constant speed and heading."""
    return (obj.x + obj.speed * math.cos(obj.heading) * elapsed,
            obj.y + obj.speed * math.sin(obj.heading) * elapsed)


def changed_objects(current: Sequence[ObjectState], earlier: Sequence[ObjectState], elapsed: float,
                    threshold: float) -> list[ObjectState]:
    """Objects of ``current`` that ``earlier`` did not have, or that are more than ``threshold`` metres from
    where ``earlier`` (``elapsed`` seconds ago, at constant velocity) predicted them."""
    before = {o.object_id: o for o in earlier}
    changed = []
    for obj in current:
        old = before.get(obj.object_id)
        if old is None:
            changed.append(obj)
            continue
        px, py = predicted(old, elapsed)
        if math.hypot(obj.x - px, obj.y - py) > threshold:
            changed.append(obj)
    return changed


def current_lane(scenario: Scenario, y: float) -> int:
    """The lane whose centre is nearest to the lateral position ``y`` [m]."""
    return int(min(max(round(y / scenario.road.lane_width), 0), scenario.road.lanes - 1))


def obstacle_from(obj: ObjectState) -> Obstacle:
    """A scenario obstacle at the object's observed pose and with its footprint."""
    if obj.radius is not None:
        return Obstacle(category=obj.category, x=obj.x, y=obj.y, radius=obj.radius, heading=obj.heading,
                        speed=obj.speed)
    return Obstacle(category=obj.category, x=obj.x, y=obj.y, length=obj.length, width=obj.width,
                    heading=obj.heading, speed=obj.speed)


def on_road(obj: ObjectState, scenario: Scenario) -> ObjectState | None:
    """``obj`` with its centre clamped onto the road, or None when its footprint is wholly off it (module
    docstring). The footprint's reach is its axis-aligned bounding box (a circle's radius)."""
    road = scenario.road
    c, s = abs(math.cos(obj.heading)), abs(math.sin(obj.heading))
    if obj.radius is not None:
        reach_x = reach_y = obj.radius
    else:
        reach_x = 0.5 * (obj.length * c + obj.width * s)
        reach_y = 0.5 * (obj.length * s + obj.width * c)
    if (obj.x + reach_x < 0.0 or obj.x - reach_x > road.length
            or obj.y + reach_y < road.y_min or obj.y - reach_y > road.y_max):
        return None
    x, y = min(max(obj.x, 0.0), road.length), min(max(obj.y, road.y_min), road.y_max)
    return obj if (x, y) == (obj.x, obj.y) else replace(obj, x=x, y=y)


def planner_view(world: Scenario, observation: Observation, threshold: float) -> Scenario:
    """The scenario the planner plans on for ``observation`` (module docstring).

    At the first step with an unchanged scene it is ``world`` itself, so a run whose only plan comes from the
    start plans exactly what planning the scenario does. Objects keep their scenario index as ``object_id``;
    those beyond the scenario's obstacles are appended; objects off the road are clamped or dropped
    (:func:`on_road`). Raises ValueError when the ego is at or past the goal.
    """
    changed = {o.object_id: o for o in changed_objects(observation.objects, objects_from_scenario(world),
                                                       observation.time, threshold)}
    if observation.step == 0 and not changed:
        return world
    # A moving object is planned from where it is now (the grid predicts it onwards from there), not from where
    # the scenario started it.
    changed.update({o.object_id: o for o in observation.objects if o.speed != 0.0 and o.object_id not in changed})
    obstacles: list[Obstacle | None] = list(world.obstacles)
    for object_id, obj in sorted(changed.items()):
        seen = on_road(obj, world)
        placed = obstacle_from(seen) if seen is not None else None
        if 0 <= object_id < len(obstacles):
            obstacles[object_id] = placed
        elif placed is not None:
            obstacles.append(placed)
    ego = observation.ego
    # A simulator's heading may be unwrapped (highway-env's is: an ego that turned twice reads 12.5 rad), a
    # scenario's lies within +-2 pi: every re-plan of such a run was refused.
    heading = math.remainder(ego.psi, 2 * math.pi)
    moved = world.ego.model_copy(update={"x": ego.x, "y": ego.y, "heading": heading, "speed": max(ego.v, 0.0),
                                         "lane": current_lane(world, ego.y)})
    return world.with_changes(ego=moved, obstacles=tuple(o.model_dump() for o in obstacles if o is not None))
