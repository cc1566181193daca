"""Random scenarios for experiments, benchmarks and datasets, reproducible from a seed."""

from __future__ import annotations

import numpy as np

from afsp.scenario.categories import STATIC_CATEGORIES
from afsp.scenario.model import Scenario

# Props that read naturally in a driving scene; the full vocabulary has indoor-looking classes too.
_PROPS = tuple(c for c in ("traffic_cone", "barrier", "traffic_warning", "box", "barrel", "water_barrier")
               if c in STATIC_CATEGORIES)

VEHICLE_LENGTH = 4.5
"""Length of generated vehicles [m]."""
VEHICLE_WIDTH = 1.8
"""Width of generated vehicles [m]."""
FREE_WINDOW = 8.0
"""Half length of the x window [m] in which at least one lane is always left free of obstacles."""


def random_scenario(
    seed: int,
    *,
    length: float = 100.0,
    lanes: int = 3,
    n_obstacles: int = 7,
    lane_width: float = 3.0,
    vehicle_share: float = 0.45,
    target_speed: float = 4.2,
    name: str | None = None,
) -> Scenario:
    """A straight road with stopped vehicles on lane centres and props scattered across lanes.

    The ego starts in the middle lane at x = 0 and the goal is the same lane 15 m before the road's end.
    Obstacles keep 12 m clear of the start and the goal, and within any ±``FREE_WINDOW`` m stretch at least one
    lane stays free, so a lane-level path to the goal always exists. Fewer than ``n_obstacles`` are placed when
    the road is too short to keep that promise.
    """
    if lanes < 2:
        raise ValueError(f"lanes: expected at least 2 lanes for a random scenario, got {lanes}")
    rng = np.random.default_rng(seed)
    ego_lane = lanes // 2
    goal_x = length - 15.0
    obstacles: list[dict] = []
    occupied: list[tuple[float, int]] = []
    attempts = 0
    while len(obstacles) < n_obstacles and attempts < 50 * max(n_obstacles, 1):
        attempts += 1
        x = float(rng.uniform(12.0, goal_x - 12.0))
        lane = int(rng.integers(0, lanes))
        near = {j for (ox, j) in occupied if abs(ox - x) < 2 * FREE_WINDOW}
        if len(near | {lane}) >= lanes or any(abs(ox - x) < 6.0 and j == lane for (ox, j) in occupied):
            continue
        occupied.append((x, lane))
        if rng.random() < vehicle_share:
            obstacles.append({"category": "vehicle", "x": round(x, 2), "lane": lane,
                              "length": VEHICLE_LENGTH, "width": VEHICLE_WIDTH})
        else:
            offset = float(rng.uniform(-0.6, 0.6)) * lane_width / 3.0
            obstacles.append({"category": str(rng.choice(_PROPS)), "x": round(x, 2),
                              "y": round(lane * lane_width + offset, 2),
                              "radius": round(float(rng.uniform(0.25, 0.5)), 2)})
    obstacles.sort(key=lambda o: o["x"])
    return Scenario.model_validate({
        "name": name or f"random-{seed}",
        "description": f"random scenario (seed {seed}, {lanes} lanes, {len(obstacles)} obstacles)",
        "road": {"length": length, "lanes": lanes, "lane_width": lane_width},
        "ego": {"lane": ego_lane, "x": 0.0, "speed": target_speed},
        "goal": {"lane": ego_lane, "x": goal_x},
        "target_speed": target_speed,
        "obstacles": obstacles,
    })
