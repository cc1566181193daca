"""The moving-traffic family: seeded IDM+MOBIL cars at a density, the same cars for every stack (paired)."""

from __future__ import annotations

import pytest

from afsp.runtime import RunConfig
from afsp.scenario.traffic import free_slots, spawn_traffic
from afsp.suite import RunKey, run_suite
from afsp.suite.families import TRAFFIC_SPEED_SHARE, SceneParams, base_scene, get_family, moving_traffic
from afsp.suite.store import read_rows


def test_level_zero_is_the_static_scene():
    scene = base_scene(3, SceneParams())
    world, count = moving_traffic(scene, 0.0)
    assert world is scene and count == 0 and not world.moving


@pytest.mark.parametrize(("density", "cars"), [(5.0, 1), (10.0, 3), (20.0, 5)])
def test_density_is_cars_per_km_per_lane_between_start_and_goal(density, cars):
    # The default scene: 3 lanes, start at x = 0, goal at 85 m: density x 0.085 km x 3 lanes, rounded.
    scene = base_scene(0, SceneParams())
    assert (scene.ego.x, scene.goal.x, scene.road.lanes) == (0.0, 85.0, 3)
    world, count = moving_traffic(scene, density)
    assert count == cars == world.traffic.count and world.moving
    spawned = spawn_traffic(world, 7).obstacles[len(scene.obstacles):]
    assert len(spawned) == cars
    low, high = (share * scene.target_speed for share in TRAFFIC_SPEED_SHARE)
    for car in spawned:
        assert low <= car.speed <= high < scene.target_speed
        assert 0.0 <= car.x <= scene.goal.x and car.behavior == "idm-mobil"


def test_a_density_that_does_not_fit_gets_the_cars_that_do():
    scene = base_scene(1, SceneParams())
    world, count = moving_traffic(scene, 200.0)  # asks for 51 cars on an 85 m, 3-lane stretch
    assert 0 < count == len(free_slots(scene, world.traffic)) < 51
    assert len(spawn_traffic(world, 0).obstacles) == len(scene.obstacles) + count


def test_every_stack_meets_the_same_cars():
    family = get_family("moving-traffic")
    scene = base_scene(5, SceneParams())
    worlds = [spawn_traffic(family.build(scene, 10.0, 5, RunConfig().with_stack(stack, seed=11)).scenario, 11)
              for stack in ("mpc", "astar", "afsp")]
    assert worlds[0].obstacles == worlds[1].obstacles == worlds[2].obstacles
    assert len(worlds[0].obstacles) == len(scene.obstacles) + 3
    other_seed = spawn_traffic(family.build(scene, 10.0, 5, RunConfig()).scenario, 12)
    assert other_seed.obstacles != worlds[0].obstacles  # another repeat meets other cars


def test_a_moving_traffic_suite_runs_paired_and_records_the_cars(tmp_path, tiny_spec):
    spec = tiny_spec(families=("moving-traffic",), levels=(("moving-traffic", (0.0, 40.0)),), scenes=1)
    result = run_suite(spec, tmp_path, workers=1)
    rows = {RunKey.of(r): r for r in read_rows(tmp_path)}
    assert result.new == len(rows) == 4 and not result.failures.get("error")
    by = {(r["level"], r["stack"]): r for r in rows.values()}
    # A 40 m tiny scene: start 0, goal 25 m, 3 lanes: 40 x 0.025 x 3 = 3 cars, if the two obstacles leave room.
    assert by[(0.0, "mpc")]["traffic_vehicles"] == by[(0.0, "afsp")]["traffic_vehicles"] == 0
    assert by[(40.0, "mpc")]["traffic_vehicles"] == by[(40.0, "afsp")]["traffic_vehicles"] > 0
    assert len({r["run_seed"] for r in rows.values()}) == 1


def test_on_a_fixed_scenario_the_level_replaces_its_own_traffic():
    from afsp.scenario import load_scenario

    scene = load_scenario("traffic-idm")  # nine seeded cars of its own
    world, count = moving_traffic(scene, 10.0)
    assert world.traffic.count == count == 7  # 10 x 0.22 km x 3 lanes = 6.6 → 7, its own block replaced
    assert world.traffic.behavior == "idm-mobil" and world.traffic.x == (scene.ego.x, scene.goal.x)
    assert moving_traffic(scene, 0.0)[0].traffic is None


def test_a_suite_can_set_the_planners_prediction_in_every_scene(tmp_path, tiny_spec, tiny_settings):
    from dataclasses import replace

    lane_following = replace(tiny_settings, prediction="lane-following")
    assert lane_following.start_scene(0).grid.prediction == "lane-following"
    assert tiny_settings.start_scene(0).grid.prediction == "constant-velocity"
    # Its own rows: a suite folder keeps both, and a resumed default suite does not count the other's as done.
    assert lane_following.config_hash() != tiny_settings.config_hash()
    spec = tiny_spec(families=("moving-traffic",), levels=(("moving-traffic", (40.0,)),), scenes=1,
                     stacks=("astar",), settings=lane_following)
    result = run_suite(spec, tmp_path, workers=1)
    rows = read_rows(tmp_path)
    assert result.new == 1 and rows[0]["config_hash"] == lane_following.config_hash()
    assert rows[0]["error"] is None and rows[0]["traffic_vehicles"] > 0
    with pytest.raises(ValueError, match="--prediction: expected one of constant-velocity, lane-following"):
        replace(tiny_settings, prediction="psychic")
