"""Stepping shared by both backends: collisions, moving traffic, stopping, determinism, agreement."""

from __future__ import annotations

import math

import numpy as np
import pytest

from afsp.scenario import Control, load_scenario
from afsp.sim import (
    CONTROL_PERIOD,
    HighwayConfig,
    HighwaySimulator,
    KinematicSimulator,
    Simulator,
    make_simulator,
)
from afsp.sim.kinematic import box_circle_overlap, box_corners, boxes_overlap


def test_driving_straight_into_a_stopped_vehicle_collides_and_stays_collided(backend, make_scenario) -> None:
    # Stopped car centred 20 m ahead in the ego lane: bumpers meet after (20 - 2.5 - 2.25) / 4.2 = 3.63 s.
    scenario = make_scenario([{"category": "vehicle", "x": 20.0, "lane": 1, "length": 4.5, "width": 1.8}])
    state = backend.reset(scenario, seed=0)
    assert not state.collided
    for _ in range(34):
        state = backend.step(Control(0.0, 0.0))
    assert not state.collided and not backend.collided
    for _ in range(6):
        state = backend.step(Control(0.0, 0.0))
    assert state.collided and backend.collided
    for _ in range(20):
        state = backend.step(Control(1.0, 0.0))
    assert state.collided


def test_driving_past_a_vehicle_in_another_lane_does_not_collide(backend, make_scenario) -> None:
    scenario = make_scenario([{"category": "vehicle", "x": 20.0, "lane": 0, "length": 4.5, "width": 1.8}])
    backend.reset(scenario, seed=0)
    for _ in range(100):
        state = backend.step(Control(0.0, 0.0))
    assert state.ego.x > 40.0 and not state.collided


def test_hitting_a_small_static_object_collides(backend, make_scenario) -> None:
    scenario = make_scenario([{"category": "traffic_cone", "x": 15.0, "y": 3.5, "radius": 0.3}])
    backend.reset(scenario, seed=0)
    for _ in range(50):
        state = backend.step(Control(0.0, 0.0))
    assert state.collided


def test_paper_scenario_collides_on_its_first_stopped_vehicle(backend) -> None:
    backend.reset(load_scenario("paper-s1"), seed=0)
    for _ in range(60):
        state = backend.step(Control(0.0, 0.0))
    assert state.collided
    assert state.ego.x < 22.0  # stopped at (or pushed back from) the first vehicle, not driven through it


def test_a_moving_vehicle_advances_at_its_speed(backend, make_scenario) -> None:
    scenario = make_scenario([{"category": "car", "x": 40.0, "lane": 0, "length": 4.5, "width": 1.8,
                               "speed": 3.0},
                              {"category": "pedestrian", "x": 60.0, "y": 6.0, "radius": 0.4, "speed": 1.0,
                               "heading": -math.pi / 2}],
                             lane=2)
    backend.reset(scenario, seed=0)
    for _ in range(50):
        state = backend.step(Control(0.0, 0.0))
    car, walker = backend.objects()
    assert state.time == pytest.approx(5.0)
    assert (car.x, car.y, car.speed) == pytest.approx((40.0 + 3.0 * 5.0, 0.0, 3.0), abs=1e-9)
    assert (walker.x, walker.y) == pytest.approx((60.0, 6.0 - 1.0 * 5.0), abs=1e-9)


def test_braking_stops_the_ego_without_reversing(backend, make_scenario) -> None:
    backend.reset(make_scenario(), seed=0)
    for _ in range(20):
        state = backend.step(Control(-5.0, 0.0))
    assert state.ego.v == 0.0
    x_stop = state.ego.x
    assert x_stop == pytest.approx(4.2**2 / (2 * 5.0), abs=0.15)  # v^2 / 2a, up to the Euler step
    for _ in range(10):
        state = backend.step(Control(-5.0, 0.0))
    assert state.ego.v == 0.0 and state.ego.x == x_stop


def test_inputs_saturate_at_the_actuator_limits(backend, make_scenario) -> None:
    backend.reset(make_scenario(speed=0.0), seed=0)
    state = backend.step(Control(50.0, 0.0))
    assert state.ego.v == pytest.approx(5.0 * CONTROL_PERIOD)


def _drive(sim: Simulator, scenario, seed: int, controls: list[Control]) -> list[tuple]:
    trace = [sim.reset(scenario, seed)]
    for control in controls:
        trace.append(sim.step(control))
    return [(s.time, s.step, s.collided, s.ego) for s in trace] + [tuple(sim.objects())]


def _controls(n: int) -> list[Control]:
    return [Control(0.8 * math.sin(0.17 * k), 0.12 * math.sin(0.31 * k)) for k in range(n)]


def test_same_seed_gives_a_bit_identical_run(backend, make_scenario) -> None:
    scenario = make_scenario([{"category": "car", "x": 30.0, "lane": 0, "length": 4.5, "width": 1.8,
                               "speed": 2.0},
                              {"category": "vehicle", "x": 45.0, "lane": 1, "length": 4.5, "width": 1.8}])
    controls = _controls(120)
    first = _drive(backend, scenario, 7, controls)
    again = _drive(backend, scenario, 7, controls)  # same instance, reset again
    fresh = _drive(type(backend)(), scenario, 7, controls)
    assert first == again == fresh
    assert first[-2][2]  # the run ends in a collision, so the crash handling is also reproduced


@pytest.mark.parametrize("ego_length", [5.0, 4.0])
def test_kinematic_double_agrees_with_highway_on_the_ego_trajectory(make_scenario, ego_length: float) -> None:
    scenario = make_scenario(length=ego_length, width=1.9)
    controls = _controls(150) + [Control(-3.0, 0.05)] * 40
    highway, kinematic = HighwaySimulator(), KinematicSimulator()
    a = [highway.reset(scenario, 0).ego] + [highway.step(c).ego for c in controls]
    b = [kinematic.reset(scenario, 0).ego] + [kinematic.step(c).ego for c in controls]
    rows = [[(s.x, s.y, s.psi, s.v) for s in trace] for trace in (a, b)]
    diff = np.abs(np.array(rows[0]) - np.array(rows[1]))
    assert diff.max() < 1e-9
    assert abs(a[150].y - a[0].y) > 0.5 and a[-1].v == 0.0  # the sequence did turn and stop


def test_double_and_highway_differ_only_by_sub_step_rate_when_configured_apart(make_scenario) -> None:
    scenario = make_scenario()
    controls = [Control(0.0, 0.3)] * 30
    fine = HighwaySimulator(HighwayConfig(simulation_frequency=50))
    coarse = KinematicSimulator(simulation_frequency=20)
    a = [fine.reset(scenario, 0)] + [fine.step(c) for c in controls]
    b = [coarse.reset(scenario, 0)] + [coarse.step(c) for c in controls]
    gap = max(abs(p.ego.y - q.ego.y) for p, q in zip(a, b, strict=True))
    assert 1e-6 < gap < 0.5  # different integration rates: close, not equal


def test_factory_builds_both_backends_and_rejects_unknown_names() -> None:
    assert isinstance(make_simulator("highway"), HighwaySimulator)
    assert isinstance(make_simulator("kinematic"), KinematicSimulator)
    assert isinstance(make_simulator("highway"), Simulator)
    assert isinstance(make_simulator("kinematic"), Simulator)
    with pytest.raises(ValueError, match="highway, kinematic") as err:
        make_simulator("carla-ish")
    assert "\n" not in str(err.value)


def test_bad_inputs_are_rejected_with_one_line_messages(backend, make_scenario) -> None:
    with pytest.raises(RuntimeError, match="reset"):
        backend.step(Control(0.0, 0.0))
    backend.reset(make_scenario(), seed=0)
    with pytest.raises(ValueError, match="control"):
        backend.step(Control(float("nan"), 0.0))
    with pytest.raises(ValueError, match="simulation_frequency"):
        HighwayConfig(simulation_frequency=15)
    with pytest.raises(ValueError, match="simulation_frequency"):
        KinematicSimulator(simulation_frequency=25)


def test_box_and_circle_overlap_geometry() -> None:
    box = (0.0, 0.0, 0.0, 4.0, 2.0)  # x in [-2, 2], y in [-1, 1]
    assert box_circle_overlap(box, 2.2, 0.0, 0.3)
    assert not box_circle_overlap(box, 2.4, 0.0, 0.3)
    assert not box_circle_overlap(box, 2.25, 1.25, 0.3)  # corner gap sqrt(2) * 0.25 = 0.354 > 0.3
    assert box_circle_overlap((0.0, 0.0, math.pi / 2, 4.0, 2.0), 0.0, 2.2, 0.3)  # rotated: long along y
    corners = box_corners(0.0, 0.0, 0.0, 4.0, 2.0)
    assert sorted(map(tuple, corners.round(12).tolist())) == [(-2, -1), (-2, 1), (2, -1), (2, 1)]
    assert boxes_overlap(corners, box_corners(3.9, 0.0, 0.0, 4.0, 2.0))
    assert not boxes_overlap(corners, box_corners(4.1, 0.0, 0.0, 4.0, 2.0))
    # a 2 m square turned 45 deg, diagonally off the box's corner (2, 1) by (d, d): its facing edge is 1 m
    # from its centre, so the shapes overlap iff d * sqrt(2) < 1; the bounding boxes overlap up to d = 1.41
    assert not boxes_overlap(corners, box_corners(2.0 + 0.9, 1.0 + 0.9, math.pi / 4, 2.0, 2.0))
    assert boxes_overlap(corners, box_corners(2.0 + 0.6, 1.0 + 0.6, math.pi / 4, 2.0, 2.0))
