"""Moving and reactive traffic in both backends (issue 15): IDM against highway-env's, reactions to the ego,
MOBIL lane changes, constant vehicles unchanged, objects past the road end still observed."""

from __future__ import annotations

import numpy as np
import pytest
from highway_env.road.lane import StraightLane
from highway_env.road.road import Road, RoadNetwork
from highway_env.vehicle.behavior import IDMVehicle
from highway_env.vehicle.kinematics import Vehicle
from hypothesis import given, settings
from hypothesis import strategies as st

from afsp.scenario import Control
from afsp.sim import HighwaySimulator, KinematicSimulator
from afsp.sim.idm import idm_acceleration

HOLD = Control(0.0, 0.0)
BRAKE = Control(-5.0, 0.0)


def _highway_env_idm(speed: float, desired: float, gap: float | None, front_speed: float) -> float:
    """highway-env's own IDM acceleration for the same inputs, clipped as ``IDMVehicle.act`` clips it."""
    network = RoadNetwork()
    network.add_lane("a", "b", StraightLane([0.0, 0.0], [10_000.0, 0.0], speed_limit=None))
    road = Road(network=network, np_random=np.random.RandomState(0))
    car = IDMVehicle(road, [100.0, 0.0], 0.0, speed, target_speed=desired)
    front = Vehicle(road, [100.0 + gap, 0.0], 0.0, front_speed) if gap is not None else None
    accel = car.acceleration(ego_vehicle=car, front_vehicle=front)
    return float(np.clip(accel, -IDMVehicle.ACC_MAX, IDMVehicle.ACC_MAX))


@pytest.mark.parametrize(("speed", "desired", "gap", "front_speed"), [
    (0.0, 5.0, None, 0.0), (5.0, 5.0, None, 0.0), (8.0, 5.0, None, 0.0), (4.0, 6.0, 30.0, 2.0),
    (4.0, 6.0, 12.0, 4.0), (6.0, 6.0, 11.0, 0.0), (2.5, 2.5, 50.0, 6.0),
])
def test_idm_matches_highway_env(speed, desired, gap, front_speed):
    closing = speed - front_speed
    assert idm_acceleration(speed, desired, gap, closing) == pytest.approx(
        _highway_env_idm(speed, desired, gap, front_speed), abs=1e-12)


def test_idm_by_hand():
    # v = 4, v0 = 6, d = 30, Δv = 2: d* = 10 + 4 * 1.5 + 4 * 2 / (2 sqrt(15)) = 16 + 4 / sqrt(15);
    # a = 3 (1 - (4/6)^4) - 3 (d* / 30)^2.
    d_star = 16.0 + 4.0 / np.sqrt(15.0)
    assert idm_acceleration(4.0, 6.0, 30.0, 2.0) == pytest.approx(3 * (1 - (4 / 6) ** 4) - 3 * (d_star / 30) ** 2)
    assert idm_acceleration(4.0, 6.0, 1.0, 4.0) == -6.0  # far too close: clipped at ACC_MAX


@settings(max_examples=60, deadline=None)
@given(speed=st.floats(0.0, 30.0), desired=st.floats(0.5, 30.0), gap=st.floats(1.0, 200.0),
       front=st.floats(0.0, 30.0))
def test_idm_matches_highway_env_everywhere(speed, desired, gap, front):
    assert idm_acceleration(speed, desired, gap, speed - front) == pytest.approx(
        _highway_env_idm(speed, desired, gap, front), rel=1e-9, abs=1e-9)


def _car(x, lane, speed, behavior="idm", **extra):
    return {"category": "car", "x": x, "lane": lane, "length": 5.0, "width": 2.0, "speed": speed,
            "behavior": behavior, **extra}


def test_an_idm_car_slows_behind_a_slow_one_in_both_backends(make_scenario):
    scenario = make_scenario([_car(20.0, 2, 8.0), _car(50.0, 2, 2.0, "constant")], speed=0.0)
    tracks = {}
    for sim in (HighwaySimulator(), KinematicSimulator()):
        sim.reset(scenario, 0)
        gaps, speeds = [], []
        for _ in range(200):
            sim.step(HOLD)
            fast, slow = sim.objects()
            gaps.append(slow.x - fast.x - 5.0)
            speeds.append(fast.speed)
        assert not sim.collided
        tracks[type(sim).__name__] = (np.array(gaps), np.array(speeds))
    for gaps, speeds in tracks.values():
        assert gaps.min() > 2.0  # it never touched the slow car
        assert speeds[-1] == pytest.approx(2.0, abs=0.2)  # and ends following it at its speed
    # The two backends run the same IDM: the same trace to a few centimetres (integration order only).
    (g1, s1), (g2, s2) = tracks.values()
    np.testing.assert_allclose(g1, g2, atol=0.05)
    np.testing.assert_allclose(s1, s2, atol=0.05)


def test_an_idm_car_reacts_to_the_ego(backend, make_scenario):
    # The ego stands in lane 1 at x = 60; an IDM car comes from behind at 6 m/s and must stop behind it.
    scenario = make_scenario([_car(10.0, 1, 6.0)], x=60.0, speed=0.0)
    backend.reset(scenario, 0)
    for _ in range(300):
        state = backend.step(BRAKE)
    (car,) = backend.objects()
    assert not state.collided
    assert state.ego.x - car.x - 5.0 > 1.0 and car.speed < 0.2


def test_a_constant_car_does_not_react(backend, make_scenario):
    scenario = make_scenario([_car(10.0, 1, 6.0, "constant")], x=60.0, speed=0.0)
    backend.reset(scenario, 0)
    for _ in range(30):  # 3 s: 18 m at 6 m/s, still 27 m short of the ego's rear
        backend.step(BRAKE)
    (car,) = backend.objects()
    assert car.speed == 6.0 and car.x == pytest.approx(28.0)
    for _ in range(100):
        if backend.step(BRAKE).collided:
            break
    assert backend.collided  # it drove straight into the standing ego


def test_idm_mobil_overtakes_a_slow_car_on_the_highway_backend(make_scenario):
    # A 6 m/s IDM+MOBIL car behind a 1.5 m/s car in lane 0, lane 1 free: MOBIL changes lane; plain IDM stays.
    lanes = {}
    for behavior in ("idm-mobil", "idm"):
        scenario = make_scenario([_car(20.0, 0, 6.0, behavior), _car(45.0, 0, 1.5, "constant")], lane=2, speed=0.0)
        sim = HighwaySimulator()
        sim.reset(scenario, 0)
        ys = []
        for _ in range(150):
            sim.step(BRAKE)
            ys.append(sim.objects()[0].y)
        lanes[behavior] = max(ys)
    assert lanes["idm-mobil"] > 2.5 and lanes["idm"] < 0.1


def test_a_desired_speed_of_zero_brings_an_idm_car_to_a_stop(backend, make_scenario):
    scenario = make_scenario([_car(30.0, 0, 5.0, target_speed=0.0)], speed=0.0)
    backend.reset(scenario, 0)
    for _ in range(50):
        backend.step(BRAKE)
    x_before = backend.objects()[0].x
    for _ in range(50):
        backend.step(BRAKE)
    # Stopped: it dithers about 0 m/s (IDM with a desired 0.01 m/s, highway-env's not_zero), not 5 m/s on.
    assert abs(backend.objects()[0].x - x_before) < 1.0  # highway-env creeps about 0.1 m/s; 25 m at 5 m/s


def test_objects_past_the_road_end_are_still_reported(backend, make_scenario):
    scenario = make_scenario([_car(190.0, 0, 10.0, "idm-mobil")], speed=0.0)
    backend.reset(scenario, 0)
    for _ in range(60):
        backend.step(BRAKE)
    (car,) = backend.objects()
    assert car.x > 240.0 and car.speed == pytest.approx(10.0, abs=0.5)


def test_objects_carry_their_velocity(backend, make_scenario):
    scenario = make_scenario([_car(30.0, 0, 3.0, "constant", heading=0.1)], speed=0.0)
    backend.reset(scenario, 0)
    before = backend.objects()[0]
    backend.step(BRAKE)
    after = backend.objects()[0]
    assert (after.x - before.x, after.y - before.y) == pytest.approx(
        (0.1 * 3.0 * np.cos(0.1), 0.1 * 3.0 * np.sin(0.1)), abs=1e-6)
    assert after.speed == pytest.approx(3.0) and after.heading == pytest.approx(0.1)
    assert after.velocity == pytest.approx((3.0 * np.cos(0.1), 3.0 * np.sin(0.1)))


def test_traffic_blocks_are_spawned_by_the_backends_too(backend, make_scenario):
    scenario = make_scenario().with_changes(traffic={"count": 6, "speed": [2.0, 4.0]})
    backend.reset(scenario, 7)
    first = [(o.x, o.y, o.speed) for o in backend.objects()]
    backend.reset(scenario, 7)
    assert [(o.x, o.y, o.speed) for o in backend.objects()] == first and len(first) == 6
