"""Bounded fuzzing of the scenario loader: whatever a file holds, the answer is a scenario within the documented
ranges or one ScenarioError line — never another exception, never a hang (each input is parsed in milliseconds;
hypothesis's profile bounds the count)."""

from __future__ import annotations

import math

import yaml
from hypothesis import given
from hypothesis import strategies as st

from afsp.planning import build_grid
from afsp.scenario import Scenario, ScenarioError, builtin_yaml, parse_scenario
from afsp.scenario import limits as L
from afsp.scenario.loader import read_yaml
from fuzzing import json_like, set_at

BASE = yaml.safe_load(builtin_yaml("paper-s1"))
LEAVES = [("name",), ("description",), ("road", "length"), ("road", "lanes"), ("road", "lane_width"),
          ("ego", "lane"), ("ego", "x"), ("ego", "y"), ("ego", "heading"), ("ego", "speed"), ("ego", "length"),
          ("goal", "lane"), ("goal", "x"), ("target_speed",), ("grid", "cell_length"), ("guide",),
          ("obstacles",), ("obstacles", 0, "x"), ("obstacles", 0, "lane"), ("obstacles", 3, "y"),
          ("obstacles", 3, "radius"), ("obstacles", 0, "category"), ("obstacles", 1, "speed"),
          ("perturbation", "map_shift"), ("perturbation", "radius_scale"), ("version",), ("extra_key",)]

# YAML spellings that a loader might take for numbers, booleans or null.
values = json_like(["off", "yes", "1e999", ".nan", "-.inf", "0x10", "1_000", "left,keep", "~", "unicorn"])


def _check_answer(text: str) -> Scenario | None:
    try:
        scenario = parse_scenario(read_yaml(text, "fuzz.yaml"), "fuzz.yaml")
    except ScenarioError as exc:
        assert "\n" not in str(exc) and str(exc).startswith("fuzz.yaml")
        return None
    numbers = [v for v in _leaves(scenario.model_dump()) if isinstance(v, float)]
    assert all(math.isfinite(v) for v in numbers)
    assert len(scenario.obstacles) <= L.MAX_OBSTACLES and scenario.road.lanes <= L.MAX_LANES
    assert (scenario.goal.x - scenario.ego.x) / scenario.grid.cell_length <= L.MAX_ROWS
    build_grid(scenario)  # what every command builds first
    return scenario


def _leaves(value: object):
    if isinstance(value, dict):
        for item in value.values():
            yield from _leaves(item)
    elif isinstance(value, list | tuple):
        for item in value:
            yield from _leaves(item)
    else:
        yield value


@given(st.lists(st.tuples(st.sampled_from(LEAVES), values), min_size=1, max_size=4))
def test_mutated_scenarios_load_or_fail_in_one_line(changes):
    data = yaml.safe_load(yaml.safe_dump(BASE))
    for where, value in changes:
        set_at(data, where, value)
    _check_answer(yaml.safe_dump(data, allow_unicode=True))


@given(st.text(max_size=400))
def test_any_text_loads_or_fails_in_one_line(text):
    _check_answer(text)


@given(st.lists(st.sampled_from(["a: &a [1, 2]", "b: *a", "c: [*a, *a, *a]", "- x", "{", "[", "]", "k: v",
                                 "  nested:", "!!python/object:os.system ls", "? complex", "--- ", "...",
                                 "name: &n off", "road: {length: 1e9, lanes: 3}", "%YAML 1.1", "&x [*x]"]),
                max_size=12))
def test_yaml_fragments_load_or_fail_in_one_line(lines):
    _check_answer("\n".join(lines) + "\n")
