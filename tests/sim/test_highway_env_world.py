"""highway-env's own environments behind the Simulator protocol: config keys, frames, reacting traffic."""

from __future__ import annotations

import math

import numpy as np
import pytest

from afsp.scenario.state import Control
from afsp.sim import Simulator
from afsp.sim.highway_env_world import EnvConfig, HighwayEnvWorld, parse_env_config

TINY = EnvConfig(lanes_count=3, vehicles_count=4, duration=2.0)


@pytest.fixture
def world():
    w = HighwayEnvWorld(config=TINY)
    yield w
    w.close()


@pytest.mark.parametrize(("text", "field"), [
    ('{"lanes_cout": 3}', "--config.lanes_cout: unknown key"),
    ('{"lanes_count": 0}', "--config.lanes_count"),
    ('{"lanes_count": 9}', "--config.lanes_count"),
    ('{"vehicles_count": 1000}', "--config.vehicles_count"),
    ('{"vehicles_density": 0}', "--config.vehicles_density"),
    ('{"duration": NaN}', "--config"),
    ('{"duration": 1e9}', "--config.duration"),
    ("[1, 2]", "--config: expected a JSON object"),
    ("{not json", "--config: expected a JSON object"),
])
def test_bad_config_names_the_key(text, field):
    with pytest.raises(ValueError, match=field.replace(".", r"\.")):
        parse_env_config(text)


def test_config_keeps_our_frequencies_and_the_keys_given():
    cfg = parse_env_config('{"vehicles_density": 2, "lanes_count": 3}')
    assert cfg.env_config()["vehicles_density"] == 2 and cfg.env_config()["lanes_count"] == 3
    assert cfg.env_config()["simulation_frequency"] == 20 and cfg.env_config()["policy_frequency"] == 10
    assert "duration" not in cfg.env_config()  # highway-env's default stays


def test_is_a_simulator_and_describes_its_world(world):
    assert isinstance(world, Simulator)
    scenario = world.build(1)
    state = world.reset(scenario, 1)
    ego = world.ego_vehicle
    # highway-env's lane i (y_env = 4 i, lane 0 leftmost) is our lane lanes-1-i at y = (lanes-1-i) * 4
    lane_env = ego.lane_index[2]
    assert state.ego.y == pytest.approx((3 - 1 - lane_env) * 4.0)
    assert scenario.road.lanes == 3 and scenario.road.lane_width == 4.0 and scenario.target_speed == 25.0
    assert scenario.ego.x == pytest.approx(state.ego.x) and scenario.goal.x >= state.ego.x + 45.0 * 2.0 - 1e-9
    assert len(world.objects()) == 4 and all(o.category == "vehicle" for o in world.objects())
    # The planner's cells scale with speed here: half a second of driving, 12.5 m at 25 m/s, 3 m when slow.
    from afsp.planning import build_grid

    assert build_grid(scenario).cell_length == pytest.approx(12.5)
    assert build_grid(scenario, speed=4.0).cell_length == pytest.approx(3.0)
    assert scenario.grid.prediction == "constant-velocity"
    lane_following = HighwayEnvWorld(config=TINY, prediction="lane-following")
    try:
        assert lane_following.build(1).grid.prediction == "lane-following"
    finally:
        lane_following.close()


def test_left_steering_moves_the_ego_left_in_our_frame(world):
    scenario = world.build(0)
    start = world.reset(scenario, 0).ego
    for _ in range(5):
        state = world.step(Control(0.0, 0.05))
    assert state.ego.y > start.y and state.ego.psi > 0.0  # y and heading point left in our frame
    assert world.ego_vehicle.heading < 0.0  # ... and right-handed the other way round in highway-env's


def test_same_seed_same_world_and_the_traffic_acts(world):
    scenario = world.build(5)
    first = [(o.x, o.y, o.speed) for o in world.objects()]
    world.reset(scenario, 5)
    assert [(o.x, o.y, o.speed) for o in world.objects()] == first
    for _ in range(15):
        world.step(Control(0.0, 0.0))
    # IDM vehicles act (Road.act): at least one changed its speed; constant-velocity cars would not
    speeds = [o.speed for o in world.objects()]
    assert any(abs(a - b[2]) > 0.05 for a, b in zip(speeds, first, strict=True))
    assert len(world.history) == 16 and world.history[-1].time == pytest.approx(1.5)


def test_braking_stops_and_never_reverses(world):
    world.reset(world.build(2), 2)
    for _ in range(80):
        state = world.step(Control(-5.0, 0.0))
    assert state.ego.v == 0.0


def test_idm_mobil_ego_ignores_the_command():
    xs = []
    for accel in (-5.0, 3.0):
        w = HighwayEnvWorld(config=TINY, ego_driver="idm-mobil")
        w.reset(w.build(3), 3)
        assert type(w.ego_vehicle).__name__ == "IDMVehicle"
        for _ in range(10):
            state = w.step(Control(accel, 0.3))
        xs.append(state.ego.x)
        w.close()
    assert xs[0] == xs[1]


def test_render_draws_overlays():
    from afsp.sim.protocol import Overlay

    w = HighwayEnvWorld(config=TINY, render=True)
    state = w.reset(w.build(0), 0).ego
    plain = w.render()
    line = Overlay(np.array([[state.x, state.y + 1.0], [state.x + 20.0, state.y + 1.0]]), (255, 0, 0), 3)
    drawn = w.render([line])
    w.close()
    assert plain.ndim == 3 and plain.shape[-1] == 3 and plain.dtype == np.uint8
    red = (drawn[..., 0] > 200) & (drawn[..., 1] < 60) & (drawn[..., 2] < 60)
    assert red.sum() > 20 and not math.isclose(float(np.abs(drawn.astype(int) - plain).sum()), 0.0)


def test_render_draws_the_traffic_in_the_legends_colours():
    from afsp.sim.view import EGO_RGB, VEHICLE_RGB

    w = HighwayEnvWorld(config=EnvConfig(lanes_count=3, vehicles_count=8, duration=2.0), render=True)
    w.reset(w.build(0), 0)
    frame = w.render()
    w.close()
    pixels = frame.reshape(-1, 3)
    def count(rgb):
        return int(np.all(pixels == np.array(rgb, dtype=np.uint8), axis=1).sum())
    assert count(VEHICLE_RGB) > 50 and count(EGO_RGB) > 20
    assert count((100, 200, 255)) == 0  # highway-env's own vehicle blue


@pytest.mark.parametrize("kwargs", [{"env_id": "merge-v0"}, {"ego_driver": "human"}, {"target_speed": -1.0},
                                    {"prediction": "kalman"}])
def test_bad_world_options(kwargs):
    with pytest.raises(ValueError):
        HighwayEnvWorld(**kwargs)
