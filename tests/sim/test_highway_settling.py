"""The highway backend skips highway-env work whose outcome is known (parked bodies, pairs far apart), and the
world it simulates stays bitwise the one highway-env's own ``Road.step`` simulates."""

from __future__ import annotations

import math
import struct
from collections import Counter

import numpy as np
import pytest
from highway_env import utils
from highway_env.road.road import Road, RoadNetwork
from highway_env.vehicle.kinematics import Vehicle
from highway_env.vehicle.objects import RoadObject
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

import afsp.sim.highway as highway
from afsp.scenario import Control
from afsp.sim import HighwaySimulator

PARKED = [
    {"category": "vehicle", "x": 30.0, "lane": 0, "length": 4.5, "width": 1.8},
    {"category": "vehicle", "x": 45.0, "lane": 2, "length": 4.5, "width": 1.8},
    {"category": "vehicle", "x": 60.0, "lane": 0, "length": 4.5, "width": 1.8},
    {"category": "traffic_cone", "x": 38.0, "y": 6.0, "radius": 0.3},
    {"category": "traffic_cone", "x": 70.0, "y": 0.0, "radius": 0.3},
]


def test_parked_cars_are_stepped_once_and_pairs_of_parked_bodies_checked_once(monkeypatch, make_scenario) -> None:
    steps: Counter[int] = Counter()
    checks: Counter[tuple[int, int]] = Counter()
    vehicle_step = Vehicle.step

    def counted_step(self, dt):
        steps[id(self)] += 1
        return vehicle_step(self, dt)

    def counted(check):
        def wrapper(body, other, dt):
            checks[id(body), id(other)] += 1
            return check(body, other, dt)
        return wrapper

    monkeypatch.setattr(Vehicle, "step", counted_step)
    # Every pair a sub-step looks at goes through the backend's pre-check first, or (highway-env's own road)
    # through _is_colliding.
    if hasattr(highway, "_far_apart"):
        monkeypatch.setattr(highway, "_far_apart", counted(highway._far_apart))
    else:
        monkeypatch.setattr(RoadObject, "_is_colliding", counted(RoadObject._is_colliding))
    sim = HighwaySimulator()
    sim.reset(make_scenario(PARKED), seed=0)
    for _ in range(20):  # 40 sub-steps at 20 Hz
        state = sim.step(Control(0.0, 0.0))
    assert state.ego.x > 8.0 and not state.collided
    ego = id(sim.ego_vehicle)
    parked = [id(placed.body) for placed in sim._placed]
    assert steps[ego] == 40  # the moving ego is stepped every sub-step
    # A parked car is stepped until a step leaves it bitwise as it was: once or twice (the first step may turn a
    # heading of -0.0 into 0.0); the cones are never stepped, by highway-env either.
    assert [steps[body] in (1, 2) for body in parked] == [True] * 3 + [False] * 2
    assert all(checks[ego, body] == 40 for body in parked)
    others = {pair: n for pair, n in checks.items() if ego not in pair}
    assert len(others) == 9  # 3 car-car and 6 car-cone pairs, each checked until both bodies stay put
    assert max(others.values()) <= 3


def _bits(value: float) -> bytes:
    return struct.pack("<d", value)


def _world(sim: HighwaySimulator, state) -> tuple:
    """Everything the run sees of one step, bitwise."""
    ego = state.ego
    objects = tuple((o.object_id, *map(_bits, (o.x, o.y, o.heading, o.speed, o.length, o.width)))
                    for o in sim.objects())
    return (tuple(map(_bits, (ego.x, ego.y, ego.psi, ego.v))), state.collided, objects)


obstacle = st.fixed_dictionaries({
    "x": st.floats(8.0, 40.0), "y": st.floats(-0.5, 6.5),
    "kind": st.sampled_from(["parked", "moving", "idm", "cone"]),
    "speed": st.floats(0.5, 6.0),
})


def _spec(o: dict) -> dict:
    if o["kind"] == "cone":
        return {"category": "traffic_cone", "x": o["x"], "y": o["y"], "radius": 0.3}
    spec = {"category": "vehicle", "x": o["x"], "y": o["y"], "length": 4.5, "width": 1.8}
    if o["kind"] == "moving":
        spec["speed"] = o["speed"]
    if o["kind"] == "idm":
        spec.update(speed=o["speed"], behavior="idm")
    return spec


# Each command held for 1-12 steps: long enough for the ego to stop (4.2 m/s at -5 m/s^2: 9 steps) and wait.
segment = st.tuples(st.sampled_from([-5.0, -1.0, 0.0, 0.0, 2.0]), st.sampled_from([0.0, 0.0, 0.2, -0.3]),
                    st.integers(1, 12))
STOP_AND_GO = [(-5.0, 0.0, 10), (0.0, 0.0, 5), (0.0, 0.2, 3), (2.0, 0.0, 20)]


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(obstacles=st.lists(obstacle, min_size=1, max_size=6), segments=st.lists(segment, min_size=1, max_size=8))
@example(obstacles=[{"x": 20.0, "y": 3.0, "kind": "parked", "speed": 1.0}], segments=STOP_AND_GO)
@example(obstacles=[{"x": 12.0, "y": 3.0, "kind": "parked", "speed": 1.0},
                    {"x": 14.0, "y": 4.0, "kind": "parked", "speed": 1.0}], segments=[(2.0, 0.0, 40)])
def test_the_world_is_bitwise_highway_envs_own(make_scenario, obstacles, segments) -> None:
    # Overlapping bodies, crashes and their pushes, an ego that stops, waits and drives on, moving and IDM
    # vehicles: highway-env's own Road.step (every body stepped, every pair checked) against the backend's.
    scenario = make_scenario([_spec(o) for o in obstacles])
    controls = [(a, s) for a, s, n in segments for _ in range(n)]
    fast, plain = HighwaySimulator(), HighwaySimulator()
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(highway, "_SettlingRoad", Road)
        reference = [_world(plain, plain.reset(scenario, seed=3))]
        reference += [_world(plain, plain.step(Control(a, s))) for a, s in controls]
    ours = [_world(fast, fast.reset(scenario, seed=3))]
    ours += [_world(fast, fast.step(Control(a, s))) for a, s in controls]
    assert ours == reference


@settings(max_examples=200, deadline=None)
@given(xy=st.lists(st.floats(-50.0, 50.0), min_size=4, max_size=4), size=st.lists(st.floats(0.2, 6.0), min_size=4,
       max_size=4), heading=st.floats(-3.2, 3.2), speed=st.floats(0.0, 40.0))
def test_the_pre_check_answers_as_highway_envs(xy, size, heading, speed) -> None:
    body = highway._sized(Vehicle(None, xy[:2], heading, speed), size[0], size[1])
    other = highway._sized(Vehicle(None, xy[2:], 0.0, 0.0), size[2], size[3])
    dt = 0.05
    expected = bool(np.linalg.norm(other.position - body.position) > (body.diagonal + other.diagonal) / 2 + speed * dt)
    assert highway._far_apart(body, other, dt) == expected
    if expected:  # then highway-env finds the pair apart too
        intersecting, will_intersect, _ = body._is_colliding(other, dt)
        assert not intersecting and not will_intersect


def _sat(body: RoadObject, other: RoadObject, dt: float) -> tuple[bool, bool]:
    """highway-env's separating-axis answer on the polygons, without its spherical pre-check."""
    intersecting, will_intersect, _ = utils.are_polygons_intersecting(body.polygon(), other.polygon(),
                                                                      body.velocity * dt, other.velocity * dt)
    return intersecting, will_intersect


@settings(max_examples=300, deadline=None)
@given(xy=st.lists(st.floats(-8.0, 8.0), min_size=2, max_size=2), size=st.lists(st.floats(0.2, 6.0), min_size=4,
       max_size=4), headings=st.lists(st.floats(-3.2, 3.2), min_size=2, max_size=2),
       speeds=st.lists(st.floats(0.0, 40.0), min_size=2, max_size=2), offset=st.floats(80.0, 300.0))
def test_the_box_check_only_answers_apart_where_highway_env_does(xy, size, headings, speeds, offset) -> None:
    # Boxes within a few metres of each other (most within the spherical pre-check), far from the origin as on a road
    body = highway._sized(Vehicle(None, [offset, 0.0], headings[0], speeds[0]), size[0], size[1])
    other = highway._sized(Vehicle(None, [offset + xy[0], xy[1]], headings[1], speeds[1]), size[2], size[3])
    if highway._boxes_apart(body, other, 0.05):
        assert _sat(body, other, 0.05) == (False, False)


def test_the_box_check_answers_apart_for_a_clear_gap_and_not_for_a_touch() -> None:
    # Two 4 x 2 m cars side by side, centres 3 m apart across: a 1 m gap, inside the spherical pre-check's reach
    ego = highway._sized(Vehicle(None, [100.0, 0.0], 0.0, 10.0), 4.0, 2.0)
    beside = highway._sized(Vehicle(None, [100.0, 3.0], 0.0, 0.0), 4.0, 2.0)
    assert not highway._far_apart(ego, beside, 0.05)
    assert highway._boxes_apart(ego, beside, 0.05)
    # 2 m across: the long sides touch
    touching = highway._sized(Vehicle(None, [100.0, 2.0], 0.0, 0.0), 4.0, 2.0)
    assert not highway._boxes_apart(ego, touching, 0.05)
    ahead = highway._sized(Vehicle(None, [104.3, 0.0], 0.0, 0.0), 4.0, 2.0)  # 0.3 m ahead; 10 m/s x 0.05 s = 0.5 m
    assert _sat(ego, ahead, 0.05) == (False, True)
    assert not highway._boxes_apart(ego, ahead, 0.05)
    rotated = highway._sized(Vehicle(None, [100.0, 3.5], math.pi / 2, 0.0), 4.0, 2.0)  # across, 0.5 m clear
    assert highway._boxes_apart(ego, rotated, 0.05) and _sat(ego, rotated, 0.05) == (False, False)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(x=st.floats(-20.0, 150.0), y=st.floats(-12.0, 3.0), heading=st.one_of(st.none(), st.floats(-7.0, 7.0)))
def test_the_closest_lane_is_highway_envs(make_scenario, x, y, heading) -> None:
    # The backend's three-lane network against highway-env's own search on the same lanes (positions in its frame)
    sim = HighwaySimulator()
    sim.reset(make_scenario([]), seed=0)
    network = sim.ego_vehicle.road.network
    assert type(network) is not RoadNetwork
    position = np.array([x, y])
    assert network.get_closest_lane_index(position, heading) == RoadNetwork.get_closest_lane_index(
        network, position, heading)
