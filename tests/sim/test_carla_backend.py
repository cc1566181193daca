"""The CARLA backend against the fake server of ``test_carla_double`` (no carla package, no network)."""

from __future__ import annotations

import math
import sys

import numpy as np
import pytest
from test_carla_double import Map, Road, Server, install_fake_carla, make_fake_carla

from afsp.scenario import Control, Scenario
from afsp.sim import Overlay, make_simulator
from afsp.sim.carla import CarlaConfig, CarlaSetupError, CarlaSimulator, close_all, parse_start


@pytest.fixture(name="fake_server")
def fake_server_fixture(monkeypatch: pytest.MonkeyPatch) -> Server:
    return install_fake_carla(monkeypatch)


def scenario(obstacles=None, **ego) -> Scenario:
    return Scenario.model_validate({
        "name": "carla-test", "road": {"length": 100.0, "lanes": 3, "lane_width": 3.0},
        "ego": {"lane": 1, "x": 0.0, "speed": 4.2, **ego}, "goal": {"lane": 1, "x": 90.0},
        "target_speed": 4.2, "obstacles": obstacles or [],
    })


OBSTACLES = [
    {"category": "vehicle", "x": 30.0, "lane": 1, "length": 4.5, "width": 1.8},
    {"category": "car", "x": 10.0, "lane": 2, "length": 4.5, "width": 1.8, "speed": 2.0},
    {"category": "traffic_cone", "x": 40.0, "y": 0.6, "radius": 0.1},
    {"category": "pedestrian", "x": 60.0, "lane": 0, "radius": 0.3, "heading": math.pi / 2, "speed": 1.0},
]


def test_reset_places_ego_and_obstacles_where_the_scenario_says(fake_server: Server) -> None:
    with CarlaSimulator(CarlaConfig()) as sim:
        state = sim.reset(scenario(OBSTACLES), seed=0)
        assert (state.ego.x, state.ego.y, state.ego.psi) == pytest.approx((0.0, 3.0, 0.0), abs=1e-9)
        assert state.ego.v == pytest.approx(4.2)
        objects = sim.objects()
        assert [o.category for o in objects] == ["vehicle", "car", "traffic_cone", "pedestrian"]
        assert [c for o in objects for c in (o.x, o.y)] == pytest.approx([30, 3, 10, 6, 40, 0.6, 60, 0], abs=1e-9)
        # Boxes report the CARLA body; a circle is never smaller than its prop.
        assert (objects[0].length, objects[0].width) == pytest.approx((4.8, 2.1))
        assert objects[2].radius == pytest.approx(math.hypot(0.2, 0.2))
        assert objects[3].heading == pytest.approx(math.pi / 2)
        # The start was found on the fake road: our lane 0 at x = 0 is a CARLA lane centre, lanes 3.5 m apart.
        assert sim.road_frame.lateral_scale == pytest.approx(3.5 / 3.0)


def test_synchronous_mode_at_10_hz_and_the_original_settings_come_back(fake_server: Server) -> None:
    sim = CarlaSimulator(CarlaConfig())
    sim.reset(scenario(), seed=0)
    assert fake_server.settings.synchronous_mode and fake_server.settings.fixed_delta_seconds == pytest.approx(0.1)
    sim.close()
    assert not fake_server.settings.synchronous_mode and fake_server.settings.fixed_delta_seconds is None


def test_steering_left_drives_into_the_higher_lane(fake_server: Server) -> None:
    with CarlaSimulator(CarlaConfig()) as sim:
        state = sim.reset(scenario(), seed=0)
        for _ in range(40):
            state = sim.step(Control(0.0, 0.08))
        assert round(state.ego.y / 3.0) == 2 and state.ego.psi > 0
        ego_id = sim._ego.id
        steers = [c.steer for actor, c in fake_server.world.controls if actor == ego_id and hasattr(c, "steer")]
        assert steers[-1] < 0  # CARLA steers right for positive values


def test_moving_obstacles_keep_their_speed_and_parked_ones_stay(fake_server: Server) -> None:
    with CarlaSimulator(CarlaConfig()) as sim:
        sim.reset(scenario(OBSTACLES), seed=0)
        for _ in range(10):
            sim.step(Control(0.0, 0.0))
        parked, moving, cone, walker = sim.objects()
        assert (parked.x, moving.x, cone.x) == pytest.approx((30.0, 12.0, 40.0), abs=1e-6)
        assert moving.speed == pytest.approx(2.0)
        assert walker.y == pytest.approx(1.0 / (3.5 / 3.0), abs=1e-6)  # 1 m walked across a scaled road


def test_the_ego_keeps_its_speed_through_the_pid(fake_server: Server) -> None:
    with CarlaSimulator(CarlaConfig()) as sim:
        sim.reset(scenario(), seed=0)
        for _ in range(50):
            state = sim.step(Control(0.0, 0.0))
        assert state.ego.v == pytest.approx(4.2, abs=0.3)
        assert state.time == pytest.approx(5.0)


def test_a_collision_is_reported_and_stays(fake_server: Server) -> None:
    with CarlaSimulator(CarlaConfig()) as sim:
        state = sim.reset(scenario([{"category": "vehicle", "x": 9.0, "lane": 1, "length": 4.5, "width": 1.8}]),
                          seed=0)
        assert not state.collided
        for _ in range(30):
            state = sim.step(Control(2.0, 0.0))
        assert state.collided and sim.collided and sim.collision_with == "vehicle.tesla.model3"


def test_front_camera_has_the_perception_cameras_intrinsics_and_mount(fake_server: Server) -> None:
    with CarlaSimulator(CarlaConfig()) as sim:
        sim.reset(scenario(), seed=0)
        cameras = [a for a in fake_server.live_actors() if a.type_id == "sensor.camera.rgb" and a.parent]
        assert len(cameras) == 1
        attrs, mount = cameras[0].attributes, cameras[0].get_transform().location
        assert (attrs["image_size_x"], attrs["image_size_y"], float(attrs["fov"])) == ("800", "600", 90.0)
        assert (mount.x, mount.y, mount.z) == (0.0, 0.0, 1.5)
        image = sim.camera_image()
        assert image.shape == (600, 800, 3) and image.dtype == np.uint8
        assert tuple(image[0, 0]) == (30, 20, 10)  # BGRA bytes 10, 20, 30 are red 30, green 20, blue 10


def test_render_draws_overlays_where_the_world_points_are(fake_server: Server) -> None:
    with CarlaSimulator(CarlaConfig()) as sim:
        state = sim.reset(scenario(), seed=0)
        frame = sim.render([Overlay(np.array([[state.ego.x + 5.0, 3.0]]), (250, 0, 0), 4)])
        assert frame.shape == (300, 1200, 3)
        # The view centres on the ego along x and on the road across it (road width 9 m fits 15 m of view).
        u, v = sim.world_to_pixels(np.array([[state.ego.x + 5.0, 3.0]]))[0]
        assert (u, v) == pytest.approx((600 + 5 * 20, 150 - 20 * (3.0 - 3.0) * 3.5 / 3.0))
        assert tuple(frame[int(v), int(u)]) == (250, 0, 0)


def test_every_actor_is_destroyed_on_close_and_reset_starts_clean(fake_server: Server) -> None:
    sim = CarlaSimulator(CarlaConfig())
    sim.reset(scenario(OBSTACLES), seed=0)
    first = {a.id for a in fake_server.live_actors()}
    assert len(first) == 1 + len(OBSTACLES) + 3  # ego, obstacles, collision sensor, two cameras
    sim.reset(scenario(OBSTACLES), seed=1)
    assert not first & {a.id for a in fake_server.live_actors()}
    sim.close()
    assert fake_server.live_actors() == []


def test_a_failed_spawn_names_the_obstacle_and_leaves_the_server_as_it_was(fake_server: Server) -> None:
    fake_server.unspawnable.add("static.prop.trafficcone01")
    sim = CarlaSimulator(CarlaConfig())
    with pytest.raises(CarlaSetupError, match=r"obstacles\[2\]"):
        sim.reset(scenario(OBSTACLES), seed=0)
    assert fake_server.live_actors() == []
    assert not fake_server.settings.synchronous_mode


def test_ctrl_c_in_a_step_destroys_the_actors_and_restores_the_settings(fake_server: Server) -> None:
    fake_server.interrupt_at = 5
    with pytest.raises(KeyboardInterrupt), CarlaSimulator(CarlaConfig()) as sim:
        sim.reset(scenario(OBSTACLES), seed=0)
        for _ in range(10):
            sim.step(Control(0.0, 0.0))
    assert fake_server.live_actors() == []
    assert not fake_server.settings.synchronous_mode


def test_a_simulator_left_open_is_cleaned_up_at_exit(fake_server: Server) -> None:
    sim = CarlaSimulator(CarlaConfig())
    sim.reset(scenario(OBSTACLES), seed=0)
    close_all()  # what atexit runs
    assert fake_server.live_actors() == []
    assert not fake_server.settings.synchronous_mode


def test_an_unreachable_server_is_a_one_line_error(fake_server: Server) -> None:
    fake_server.reachable = False
    sim = CarlaSimulator(CarlaConfig(host="10.1.2.3", port=2111, timeout=2.0))
    with pytest.raises(CarlaSetupError) as info:
        sim.reset(scenario(), seed=0)
    message = str(info.value)
    assert "10.1.2.3:2111" in message and "did not answer within 2 s" in message and "\n" not in message


def test_a_version_mismatch_is_a_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    server = Server(version="0.9.15")
    monkeypatch.setitem(sys.modules, "carla", make_fake_carla(server, client_version="0.9.16"))
    with pytest.raises(CarlaSetupError, match=r"server 0\.9\.15, client package 0\.9\.16.*carla==0\.9\.15"):
        CarlaSimulator(CarlaConfig()).reset(scenario(), seed=0)
    assert server.settings_history == []  # nothing was changed on that server


def test_the_town_is_loaded_only_when_it_is_not_the_current_one(monkeypatch: pytest.MonkeyPatch) -> None:
    server = Server(map=Map("Carla/Maps/Town03", Road()))
    monkeypatch.setitem(sys.modules, "carla", make_fake_carla(server))
    sim = CarlaSimulator(CarlaConfig(town="Town06"))
    sim.reset(scenario(), seed=0)
    sim.reset(scenario(), seed=0)
    assert server.loads == ["Town06"]
    sim.close()
    with pytest.raises(CarlaSetupError, match="expected one of Town03, Town06, got 'Town99'"):
        CarlaSimulator(CarlaConfig(town="Town99")).reset(scenario(), seed=0)


def test_a_road_without_the_scenarios_lanes_is_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    server = Server(map=Map("Carla/Maps/Town06", Road(lanes=2)))
    monkeypatch.setitem(sys.modules, "carla", make_fake_carla(server))
    with pytest.raises(CarlaSetupError, match="straight stretch of 3 lanes"):
        CarlaSimulator(CarlaConfig()).reset(scenario(), seed=0)
    assert not server.settings.synchronous_mode


def test_an_explicit_start_is_used_and_checked(fake_server: Server) -> None:
    with CarlaSimulator(CarlaConfig(start=4)) as sim:  # spawn point 4: lane 0 at s = 60 m
        state = sim.reset(scenario(), seed=0)
        assert state.ego.y == pytest.approx(3.0)
        # Our lane 1 at x = 0 is the CARLA lane to the left of spawn point 4's lane, at its s.
        expected = fake_server.map.road.point(1, 60.0)
        location = sim._ego.get_transform().location
        assert (location.x, location.y) == pytest.approx((expected.x, expected.y))
    with pytest.raises(CarlaSetupError, match="spawn-point index 0..7"):
        CarlaSimulator(CarlaConfig(start=50)).reset(scenario(), seed=0)
    with pytest.raises(CarlaSetupError, match="no driving lane 2"):
        CarlaSimulator(CarlaConfig(start=2)).reset(scenario(), seed=0)  # lane 2 of 4 has one lane to its left


def test_config_reads_the_environment_and_names_bad_values() -> None:
    config = CarlaConfig.from_env({"CARLA_HOST": "sim.local", "CARLA_PORT": "3000", "CARLA_START": "spawn:7"})
    assert (config.host, config.port, config.start) == ("sim.local", 3000, 7)
    assert CarlaConfig.from_env({"CARLA_HOST": "a"}, host="b").host == "b"
    with pytest.raises(ValueError, match="CARLA_PORT"):
        CarlaConfig.from_env({"CARLA_PORT": "twenty"})
    with pytest.raises(ValueError, match="CARLA options: unknown colour"):
        CarlaConfig.from_env({}, colour="red")
    assert parse_start("1.5,-2,0.3") == (1.5, -2.0, 0.3)
    with pytest.raises(ValueError, match="auto, spawn:N or x,y,z"):
        parse_start("somewhere")


def test_the_factory_builds_it_lazily_and_names_the_extra_when_carla_is_missing(
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "carla", None)  # import carla now fails
    with pytest.raises(CarlaSetupError, match=r"pip install 'afsp\[carla\]'"):
        make_simulator("carla")


def test_the_closed_loop_runs_through_the_factory_and_leaves_nothing_behind(fake_server: Server) -> None:
    from afsp.runtime import RunConfig, run_closed_loop
    from afsp.stacks import StackConfig

    trace = run_closed_loop(scenario(), RunConfig(stack=StackConfig("mpc"), simulator="carla", max_time=3.0))
    assert len(trace.t) > 10 and trace.states[-1, 0] > 5.0 and not trace.collided
    assert fake_server.live_actors() == [] and not fake_server.settings.synchronous_mode
