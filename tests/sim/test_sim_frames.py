"""Backends build scenarios where the files say, in our frame (DESIGN §2: highway-env is mirrored in y)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from afsp.scenario import Control, builtin_names, builtin_yaml, load_scenario
from afsp.sim import HighwaySimulator, KinematicSimulator


def _expected_from_file(name: str) -> list[dict]:
    """Obstacles straight from the YAML text, independent of the scenario model's helpers."""
    raw = yaml.safe_load(builtin_yaml(name))
    width = raw["road"].get("lane_width", 3.0)
    out = []
    for ob in raw["obstacles"]:
        y = ob["y"] if "y" in ob else ob["lane"] * width
        if "radius" in ob:
            size = (2 * ob["radius"], 2 * ob["radius"], ob["radius"])
        else:
            size = (ob["length"], ob["width"], None)
        out.append({"category": ob["category"], "x": ob["x"], "y": y, "heading": ob.get("heading", 0.0),
                    "speed": ob.get("speed", 0.0), "size": size})
    return out


@pytest.mark.parametrize("name", builtin_names())
@pytest.mark.parametrize("cls", [HighwaySimulator, KinematicSimulator])
def test_every_builtin_obstacle_is_placed_where_the_file_says(name: str, cls: type) -> None:
    sim = cls()
    sim.reset(load_scenario(name), seed=0)
    expected = _expected_from_file(name)
    got = sim.objects()
    # A traffic block's vehicles come after the file's obstacles (their placement: tests/scenario/test_traffic*).
    spawned = (yaml.safe_load(builtin_yaml(name)).get("traffic") or {}).get("count", 0)
    assert len(got) == len(expected) + spawned and len(expected) > 0
    got = got[:len(expected)]
    for index, (obj, exp) in enumerate(zip(got, expected, strict=True)):
        assert obj.object_id == index
        assert obj.category == exp["category"]
        assert obj.x == pytest.approx(exp["x"], abs=1e-6)
        assert obj.y == pytest.approx(exp["y"], abs=1e-6)
        assert obj.heading == pytest.approx(exp["heading"], abs=1e-9)
        assert obj.speed == pytest.approx(exp["speed"], abs=1e-9)
        length, width, radius = exp["size"]
        assert (obj.length, obj.width) == pytest.approx((length, width), abs=1e-9)
        assert obj.radius == (None if radius is None else pytest.approx(radius, abs=1e-9))
        assert obj.is_box == (radius is None)


@pytest.mark.parametrize("name", builtin_names())
def test_highway_bodies_are_mirrored_and_collide(name: str) -> None:
    sim = HighwaySimulator()
    sim.reset(load_scenario(name), seed=0)
    road = sim._road  # the highway-env world itself
    bodies = [b for b in road.vehicles if b is not sim.ego_vehicle] + list(road.objects)
    expected = _expected_from_file(name)
    spawned = (yaml.safe_load(builtin_yaml(name)).get("traffic") or {}).get("count", 0)
    assert len(bodies) == len(expected) + spawned
    bodies = [placed.body for placed in sim._placed[:len(expected)]]
    positions = sorted((float(b.position[0]), float(b.position[1])) for b in bodies)
    np.testing.assert_allclose(positions, sorted((e["x"], -e["y"]) for e in expected), atol=1e-9)
    assert all(b.collidable and b.solid for b in bodies)


def test_heading_is_mirrored_for_ego_and_obstacles(make_scenario) -> None:
    scenario = make_scenario([{"category": "car", "x": 30.0, "lane": 0, "length": 4.0, "width": 1.8,
                               "heading": 0.3, "speed": 0.0}], heading=0.1)
    sim = HighwaySimulator()
    state = sim.reset(scenario, seed=0)
    assert state.ego.psi == pytest.approx(0.1)
    assert sim.ego_vehicle.heading == pytest.approx(-0.1)
    (obj,) = sim.objects()
    assert obj.heading == pytest.approx(0.3)
    body = next(v for v in sim._road.vehicles if v is not sim.ego_vehicle)
    assert body.heading == pytest.approx(-0.3)


def test_lanes_map_to_mirrored_highway_lanes(make_scenario) -> None:
    scenario = make_scenario(lanes=4, lane_width=3.5)
    sim = HighwaySimulator()
    sim.reset(scenario, seed=0)
    lanes = sim._road.network.graph["a"]["b"]
    assert len(lanes) == 4
    for j, lane in enumerate(lanes):
        assert lane.width == 3.5
        assert lane.position(0.0, 0.0)[1] == pytest.approx(-j * 3.5)
        assert lane.start[0] <= -sim.config.road_margin + 1e-9
        assert lane.end[0] >= 200.0 + sim.config.road_margin - 1e-9


def test_steering_left_moves_towards_plus_y_and_a_higher_lane(make_scenario) -> None:
    sim = HighwaySimulator()
    start = sim.reset(make_scenario(), seed=0)
    assert sim.ego_vehicle.lane_index[2] == 1
    hw_y0 = float(sim.ego_vehicle.position[1])
    state = start
    # an S-curve: turn left, then back to straight
    for _ in range(18):
        state = sim.step(Control(0.0, 0.2))
        assert state.ego.psi >= 0.0
    for _ in range(18):
        state = sim.step(Control(0.0, -0.2))
    assert state.ego.y > start.ego.y + 2.0
    assert float(sim.ego_vehicle.position[1]) < hw_y0 - 2.0
    assert sim.ego_vehicle.lane_index[2] == 2
    assert round(state.ego.y / 3.0) == 2


def test_steering_right_moves_towards_minus_y_and_a_lower_lane(make_scenario) -> None:
    sim = HighwaySimulator()
    start = sim.reset(make_scenario(), seed=0)
    state = start
    for _ in range(18):
        state = sim.step(Control(0.0, -0.2))
        assert state.ego.psi <= 0.0
    for _ in range(18):
        state = sim.step(Control(0.0, 0.2))
    assert state.ego.y < start.ego.y - 2.0
    assert sim.ego_vehicle.lane_index[2] == 0


def test_positive_steer_turns_counter_clockwise_in_both_backends(backend, make_scenario) -> None:
    backend.reset(make_scenario(), seed=0)
    state = backend.step(Control(0.0, 0.2))
    beta = math.atan(0.5 * math.tan(0.2))
    # one control period of yaw at the (almost constant) speed of 4.2 m/s: v sin(beta) / (L/2) * 0.1 s
    assert state.ego.psi == pytest.approx(4.2 * math.sin(beta) / 2.5 * 0.1, rel=1e-2)
    assert state.ego.y > 3.0


def test_highway_frame_is_ours_mirrored_point_for_point(make_scenario) -> None:
    sim = HighwaySimulator()
    sim.reset(make_scenario(), seed=0)
    for k in range(30):
        state = sim.step(Control(0.3, 0.1 * math.sin(0.3 * k)))
        hw = sim.ego_vehicle
        assert np.array_equal(np.array([state.ego.x, -state.ego.y]), hw.position)
        assert state.ego.psi == -hw.heading
