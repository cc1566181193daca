"""The scenario schema's moving traffic (issue 15): per-vehicle ``behavior`` and the seeded ``traffic`` block."""

from __future__ import annotations

import itertools

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from afsp.scenario import ScenarioError, builtin_names, load_scenario, parse_scenario
from afsp.scenario.model import Behavior
from afsp.scenario.traffic import free_slots, spawn_traffic, spawned_obstacles

BASE = {"name": "t", "road": {"length": 200.0, "lanes": 3}, "ego": {"lane": 1, "x": 40.0, "speed": 4.0},
        "goal": {"lane": 1, "x": 180.0}, "target_speed": 4.2}
CAR = {"category": "car", "x": 80.0, "lane": 1, "length": 4.5, "width": 1.8}


def _refused(data: dict) -> str:
    with pytest.raises(ScenarioError) as info:
        parse_scenario(data, "f.yaml")
    message = str(info.value)
    assert "\n" not in message and "Traceback" not in message
    return message


def test_old_files_mean_what_they_meant():
    # Every built-in written before behaviours existed: its obstacles keep speed and heading, no traffic.
    for name in ("paper-s1", "paper-s2", "paper-s3", "exp2", "intent-5lane", "intent-right", "refine-case"):
        scenario = load_scenario(name)
        assert scenario.traffic is None and not scenario.moving
        assert all(o.behavior is Behavior.CONSTANT and o.target_speed is None for o in scenario.obstacles)
        assert spawn_traffic(scenario, 3) is scenario


def test_behavior_defaults_and_desired_speed():
    constant = parse_scenario({**BASE, "obstacles": [{**CAR, "speed": 2.0}]}).obstacles[0]
    assert constant.behavior is Behavior.CONSTANT
    idm = parse_scenario({**BASE, "obstacles": [{**CAR, "speed": 2.0, "behavior": "idm"}]}).obstacles[0]
    assert idm.behavior is Behavior.IDM and idm.desired_speed == 2.0
    mobil = parse_scenario({**BASE, "obstacles": [{**CAR, "behavior": "idm-mobil", "target_speed": 5.5}]})
    assert mobil.obstacles[0].desired_speed == 5.5 and mobil.moving


@pytest.mark.parametrize(("change", "words"), [
    ({"behavior": "walk"}, ["obstacles[0].behavior", "'constant', 'idm' or 'idm-mobil'", "walk"]),
    ({"behavior": "idm", "category": "traffic_cone", "length": None, "width": None, "radius": 0.3},
     ["obstacles[0]", "behavior idm", "vehicle category", "traffic_cone"]),
    ({"behavior": "idm", "speed": -2.0}, ["obstacles[0]", "speed >= 0", "-2"]),
    ({"target_speed": 3.0}, ["obstacles[0]", "target_speed", "behavior"]),
    ({"behavior": "idm", "target_speed": 1e9}, ["obstacles[0].target_speed", "60"]),
    ({"behavior": "idm", "target_speed": float("nan")}, ["obstacles[0].target_speed", "finite"]),
])
def test_a_bad_behaviour_is_one_line_naming_the_field(change, words):
    obstacle = {k: v for k, v in {**CAR, **change}.items() if v is not None}
    message = _refused({**BASE, "obstacles": [obstacle]})
    for word in words:
        assert word in message, message


@pytest.mark.parametrize(("traffic", "words"), [
    ({"speed": [2, 5]}, ["traffic", "exactly one of 'count' or 'density'"]),
    ({"count": 3, "density": 10, "speed": [2, 5]}, ["traffic", "exactly one of 'count' or 'density'"]),
    ({"count": 3}, ["traffic.speed: missing required key"]),
    ({"count": 3, "speed": [5, 2]}, ["traffic.speed", "min <= max", "[5, 2]"]),
    ({"count": 3, "speed": [2, 500]}, ["traffic.speed", "60"]),
    ({"count": 0, "speed": [2, 5]}, ["traffic.count", "greater than or equal to 1"]),
    ({"count": 3, "speed": [2, 5], "lanes": [7]}, ["traffic.lanes: expected lane indices 0..2, got 7"]),
    ({"count": 3, "speed": [2, 5], "x": [50, 20]}, ["traffic.x", "start < end"]),
    ({"count": 3, "speed": [2, 5], "lanes": [0, 1, 0]}, ["traffic.lanes", "distinct", "[0, 1, 0]"]),
    ({"count": 3, "speed": [2, 5], "x": [-30, 100]}, ["traffic.x", "on the road (0..200 m)", "[-30, 100]"]),
    ({"count": 3, "speed": [2, 5], "behavior": "fly"}, ["traffic.behavior"]),
    ({"count": 3, "speed": [2, 5], "category": "pedestrian"}, ["traffic.category", "vehicle category"]),
    ({"count": 3, "speed": [2, 5], "min_gap": -1}, ["traffic.min_gap"]),
    ({"count": 3, "speed": [2, 5], "density": None, "colour": "red"}, ["traffic.colour: unknown key"]),
    ({"density": 1e6, "speed": [2, 5]}, ["traffic.density", "200"]),
])
def test_a_bad_traffic_block_is_one_line_naming_the_field(traffic, words):
    message = _refused({**BASE, "traffic": {k: v for k, v in traffic.items() if v is not None}})
    for word in words:
        assert word in message, message


def test_more_vehicles_than_free_slots_is_refused_with_the_number_that_fits():
    # One lane, region 0..100 m, pitch 5 + 10 = 15 m: slots centred at 7.5, 22.5, ..., 82.5 (6 of them). The ego
    # (x = 40, 5 m long) takes every slot centre within 2.5 + 2.5 + 10 = 15 m of 40: 37.5 and 52.5 (|d| < 15),
    # leaving 4.
    data = {**BASE, "ego": {"lane": 0, "x": 40.0}, "goal": {"lane": 0, "x": 180.0},
            "traffic": {"count": 5, "speed": [2, 5], "lanes": [0], "x": [0, 100]}}
    message = _refused(data)
    assert "traffic.count: expected at most 4 vehicles" in message and "got 5" in message
    ok = parse_scenario({**data, "traffic": {**data["traffic"], "count": 4}})
    assert sorted(x for _, x in free_slots(ok, ok.traffic)) == [7.5, 22.5, 67.5, 82.5]


def test_density_is_per_km_and_lane_rounded():
    # 25 vehicles/km/lane over 120 m and 2 lanes: 25 * 0.12 * 2 = 6.
    scenario = parse_scenario({**BASE, "traffic": {"density": 25, "speed": [2, 5], "lanes": [0, 2], "x": [60, 180]}})
    spawned = spawned_obstacles(scenario, 0)
    assert len(spawned) == 6 and {o.lane for o in spawned} <= {0, 2}
    assert all(60.0 <= o.x <= 180.0 for o in spawned)


def test_traffic_is_reproducible_per_seed_and_spawns_behind_the_ego():
    scenario = parse_scenario({**BASE, "traffic": {"count": 12, "speed": [2, 6], "behavior": "idm-mobil"}})
    first, again, other = (spawn_traffic(scenario, s) for s in (5, 5, 6))
    assert first == again and first != other
    assert first.traffic is None and len(first.obstacles) == 12
    assert all(o.behavior is Behavior.IDM_MOBIL and 2.0 <= o.speed <= 6.0 for o in first.obstacles)
    behind = [seed for seed in range(10) if any(o.x < 40.0 for o in spawned_obstacles(scenario, seed))]
    assert behind, "no seed of ten put a car behind the ego at x = 40 m (a third of the region lies there)"


def test_scenario_obstacles_come_first_and_are_kept_clear_of():
    scenario = parse_scenario({**BASE, "obstacles": [CAR], "traffic": {"count": 20, "speed": [2, 6]}})
    world = spawn_traffic(scenario, 1)
    assert world.obstacles[0] == scenario.obstacles[0]
    for o in world.obstacles[1:]:
        if o.lane == 1:
            assert abs(o.x - CAR["x"]) - 0.5 * (o.length + CAR["length"]) >= 5.0 - 1e-9


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31), count=st.integers(1, 30), gap=st.floats(0.0, 20.0), lanes=st.integers(1, 4))
def test_spawned_vehicles_are_at_least_half_the_gap_apart(seed, count, gap, lanes):
    data = {**BASE, "road": {"length": 400.0, "lanes": lanes}, "ego": {"lane": 0, "x": 100.0},
            "goal": {"lane": 0, "x": 390.0}}
    probe = parse_scenario({**data, "traffic": {"count": 1, "speed": [1, 2], "min_gap": gap}})
    room = len(free_slots(probe, probe.traffic))
    scenario = parse_scenario({**data, "traffic": {"count": min(count, room), "speed": [1, 2], "min_gap": gap}})
    world = spawn_traffic(scenario, seed)
    bodies = [(o.x, o.lane, o.length) for o in world.obstacles] + [(100.0, 0, 5.0)]
    for (xa, la, lena), (xb, lb, lenb) in itertools.combinations(bodies, 2):
        if la == lb:
            assert abs(xa - xb) - 0.5 * (lena + lenb) >= 0.5 * gap - 1e-9
    assert all(0.0 <= o.x <= 400.0 for o in world.obstacles)


def test_the_moving_builtins_load():
    assert {"moving-lead", "traffic-idm"} <= set(builtin_names())
    lead = load_scenario("moving-lead")
    assert lead.moving and lead.obstacles[0].behavior is Behavior.IDM
    traffic = load_scenario("traffic-idm")
    assert traffic.traffic is not None and traffic.traffic.count == 9
    assert any(o.x < traffic.ego.x for o in spawned_obstacles(traffic, 0))


def test_the_cli_refuses_a_bad_traffic_block_in_one_line_and_plans_a_good_one(tmp_path):
    import subprocess
    import sys

    import yaml

    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({**BASE, "traffic": {"count": 50, "speed": [2, 5]}}), encoding="utf-8")
    result = subprocess.run([sys.executable, "-m", "afsp.cli.main", "run", "-s", str(bad)], capture_output=True,
                            text=True, timeout=120)
    assert result.returncode == 2 and "Traceback" not in result.stderr
    (line,) = [line for line in result.stderr.splitlines() if line.strip()]
    assert "traffic.count: expected at most" in line and "got 50" in line
    plans = [subprocess.run([sys.executable, "-m", "afsp.cli.main", "plan", "-s", "traffic-idm", "--seed", seed,
                             "--json"], capture_output=True, text=True, timeout=120) for seed in ("0", "1")]
    assert all(p.returncode == 0 for p in plans), plans[0].stderr
    assert plans[0].stdout != plans[1].stdout  # different seeds, different traffic, different plans


def test_a_block_of_millions_of_slots_is_refused_before_any_is_built():
    data = {**BASE, "road": {"length": 10000.0, "lanes": 12}, "goal": {"lane": 1, "x": 5000.0},
            "grid": {"cell_length": 3.0},
            "traffic": {"count": 3, "speed": [2, 5], "length": 0.001, "width": 0.5, "min_gap": 0.0}}
    message = _refused(data)
    assert "traffic.min_gap: expected at most 20000 spawn slots" in message
