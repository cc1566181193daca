"""Scenario files: the built-ins load, and every kind of bad file is rejected with one line naming the key."""

from pathlib import Path

import pytest
import yaml

from afsp.scenario import Directive, ScenarioError, builtin_names, builtin_yaml, load_scenario
from afsp.scenario.generate import random_scenario

GOOD = {
    "name": "t",
    "road": {"length": 100.0, "lanes": 3, "lane_width": 3.0},
    "ego": {"lane": 1, "x": 0.0, "speed": 4.2},
    "goal": {"lane": 1, "x": 85.0},
    "target_speed": 4.2,
    "obstacles": [{"category": "vehicle", "x": 20.0, "lane": 1, "length": 4.5, "width": 1.8},
                  {"category": "traffic_cone", "x": 30.0, "y": 6.4, "radius": 0.3}],
}


def write(tmp_path: Path, data: dict) -> Path:
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(data), encoding="utf-8")
    return path


def with_change(path: tuple, value: object) -> dict:
    data = yaml.safe_load(yaml.safe_dump(GOOD))
    node = data
    for key in path[:-1]:
        node = node[key]
    if value is KeyError:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return data


def test_every_builtin_loads_and_is_listed():
    names = builtin_names()
    assert {"paper-s1", "paper-s2", "paper-s3", "exp2"} <= set(names)
    for name in names:
        scenario = load_scenario(name)
        assert scenario.name == name
        assert yaml.safe_load(builtin_yaml(name))["name"] == name


def test_paper_scenarios_match_the_paper_setup():
    for name in ("paper-s1", "paper-s2", "paper-s3"):
        s = load_scenario(name)
        kinds = [o.kind.value for o in s.obstacles]
        assert kinds.count("vehicle") == 3 and kinds.count("static") == 4
        assert s.road.lane_width == 3.0 and s.grid.cell_length == 3.0 and s.target_speed == 4.2
        assert 80.0 <= s.goal.x - s.ego.x <= 90.0
    assert load_scenario("paper-s1").perturbation.map_shift == (0.0, 0.0)
    assert load_scenario("paper-s2").perturbation.map_shift == (0.0, 2.0)
    assert load_scenario("paper-s3").perturbation.map_shift == (1.0, 1.5)
    nominal, enlarged = load_scenario("paper-s1").perturbation, load_scenario("paper-s2").perturbation
    assert enlarged.radius_scale > nominal.radius_scale


def test_good_file_loads_with_defaults(tmp_path):
    scenario = load_scenario(write(tmp_path, GOOD))
    assert scenario.ego_y == 3.0 and scenario.grid.cell_length == 3.0
    assert scenario.obstacles[0].y_world(3.0) == 3.0 and scenario.obstacles[1].y_world(3.0) == 6.4
    assert scenario.guide is None


def test_guide_accepts_names_in_any_case(tmp_path):
    scenario = load_scenario(write(tmp_path, GOOD | {"guide": ["Right", "KEEP", "left"]}))
    assert scenario.guide == (Directive.RIGHT, Directive.KEEP, Directive.LEFT)


@pytest.mark.parametrize(
    ("change", "value", "expected"),
    [
        (("colour",), "red", "colour: unknown key"),
        (("road", "lanes"), "three", "road.lanes"),
        (("road", "length"), -5, "road.length"),
        (("ego", "lane"), 7, "ego.lane"),
        (("goal", "x"), -10.0, "goal.x"),
        (("goal", "lane"), KeyError, "goal.lane: missing required key"),
        (("target_speed",), "fast", "target_speed"),
        (("guide",), ["left", "jump"], "guide"),
        (("obstacles", 0, "lane"), 5, "obstacles[0].lane"),
        (("obstacles", 1, "y"), 30.0, "obstacles[1].y"),
        (("obstacles", 1, "x"), 500.0, "obstacles[1].x"),
        (("obstacles", 1, "category"), "spaceship", "obstacles[1].category"),
        (("obstacles", 1, "radius"), KeyError, "obstacles[1]"),
        (("obstacles", 0, "y"), 3.0, "obstacles[0]"),
    ],
)
def test_bad_file_names_the_key_in_one_line(tmp_path, change, value, expected):
    data = with_change(change, value)
    if change[0] == "colour":
        data["colour"] = value
    with pytest.raises(ScenarioError) as excinfo:
        load_scenario(write(tmp_path, data))
    message = str(excinfo.value)
    assert expected in message
    assert "\n" not in message
    assert str(tmp_path) in message


def test_invalid_yaml_and_missing_file_and_unknown_builtin(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("road: {length: 1\n  lanes: [", encoding="utf-8")
    with pytest.raises(ScenarioError, match="not valid YAML"):
        load_scenario(bad)
    with pytest.raises(ScenarioError, match="no such scenario file"):
        load_scenario(tmp_path / "missing.yaml")
    with pytest.raises(ScenarioError, match="unknown built-in scenario 'nope'"):
        load_scenario("nope")
    top = tmp_path / "list.yaml"
    top.write_text("- 1\n- 2\n", encoding="utf-8")
    with pytest.raises(ScenarioError, match="expected a mapping"):
        load_scenario(top)


def test_random_scenarios_are_reproducible_and_valid():
    a, b = random_scenario(3, length=300.0, lanes=4, n_obstacles=12), random_scenario(3, length=300.0, lanes=4,
                                                                                     n_obstacles=12)
    assert a == b
    assert a != random_scenario(4, length=300.0, lanes=4, n_obstacles=12)
    assert len(a.obstacles) == 12
    with pytest.raises(ValueError, match="lanes"):
        random_scenario(0, lanes=1)


def test_a_directory_named_like_a_builtin_does_not_shadow_it(tmp_path, monkeypatch):
    (tmp_path / "exp2").mkdir()
    monkeypatch.chdir(tmp_path)
    assert load_scenario("exp2").name == "exp2"
