"""Scenario files written to crash or blow up the loader, and careless ones: each is one line, exit 2 on the CLI."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

from afsp.cli.main import app as cli
from afsp.scenario import ScenarioError, builtin_yaml, load_scenario
from afsp.scenario import limits as L
from afsp.scenario.loader import read_yaml

BASE = yaml.safe_load(builtin_yaml("paper-s1"))


def _file(tmp_path: Path, text: str, name: str = "s.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def _changed(*changes: tuple[tuple, object]) -> str:
    data = yaml.safe_load(yaml.safe_dump(BASE))
    for where, value in changes:
        node = data
        for key in where[:-1]:
            node = node[key]
        node[where[-1]] = value
    return yaml.safe_dump(data)


def _refused(path: Path) -> str:
    with pytest.raises(ScenarioError) as caught:
        load_scenario(path)
    message = str(caught.value)
    assert "\n" not in message and message.startswith(str(path))
    return message


def _alias_bomb(levels: int = 9, width: int = 9) -> str:
    lines = ["a0: &a0 [" + ", ".join(["lol"] * width) + "]"]
    lines += [f"a{n}: &a{n} [" + ", ".join([f"*a{n - 1}"] * width) + "]" for n in range(1, levels)]
    return "\n".join(lines) + "\n"


def test_an_alias_bomb_is_refused_before_it_expands(tmp_path):
    text = _alias_bomb()
    assert len(text) < 1500 and 9**9 > 100 * L.MAX_YAML_NODES  # a small file, a huge document
    assert "aliases" in _refused(_file(tmp_path, text))


def test_many_aliases_are_refused(tmp_path):
    text = "o: &o 1\nall: [" + ", ".join(["*o"] * (L.MAX_YAML_ALIASES + 1)) + "]\n"
    assert f"at most {L.MAX_YAML_ALIASES} aliases" in _refused(_file(tmp_path, text))


def test_an_alias_that_contains_itself_is_refused(tmp_path):
    assert "contains it" in _refused(_file(tmp_path, "a: &a [1, *a]\n"))


@pytest.mark.parametrize("text", ["a: " + "[" * 5000 + "]" * 5000 + "\n",
                                  "".join(f"{'  ' * n}k{n}:\n" for n in range(200)) + "  " * 200 + "v: 1\n"])
def test_deep_nesting_is_refused_without_recursion(tmp_path, text):
    assert "nesting" in _refused(_file(tmp_path, text))


def test_a_file_over_the_size_limit_is_refused(tmp_path):
    text = _changed() + "#" * L.MAX_FILE_BYTES
    assert f"at most {L.MAX_FILE_BYTES} bytes" in _refused(_file(tmp_path, text))


def test_a_file_that_is_not_utf8_is_refused(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_bytes(b"name: \xff\xfe\n")
    assert "UTF-8" in _refused(path)


def test_a_number_of_thousands_of_digits_is_refused(tmp_path):
    _refused(_file(tmp_path, builtin_yaml("paper-s1").replace("x: 85.0", "x: " + "9" * 5000)))


@pytest.mark.parametrize("where", [
    ("ego", "x"), ("ego", "y"), ("ego", "heading"), ("ego", "speed"), ("goal", "x"), ("road", "length"),
    ("road", "lane_width"), ("target_speed",), ("grid", "cell_length"), ("obstacles", 0, "x"),
    ("obstacles", 0, "heading"), ("obstacles", 0, "speed"), ("obstacles", 3, "radius"),
    ("perturbation", "radius_scale"), ("perturbation", "static_inflation"),
])
@pytest.mark.parametrize("value", [float("nan"), float("inf"), float("-inf")], ids=["nan", "inf", "-inf"])
def test_every_number_must_be_finite(tmp_path, where, value):
    message = _refused(_file(tmp_path, _changed((where, value))))
    key = ".".join(str(p) for p in where).replace(".0.", "[0].").replace(".3.", "[3].")
    assert f"{key}: " in message and "finite" in message


def test_the_map_shift_must_be_finite(tmp_path):
    message = _refused(_file(tmp_path, _changed((("perturbation", "map_shift"), [float("nan"), 0.0]))))
    assert "perturbation.map_shift[0]" in message and "finite" in message


@pytest.mark.parametrize("where, value, words", [
    (("road", "length"), 1e9, ["road.length", "10000"]),
    (("goal", "x"), 1e9, ["goal.x", "10000"]),
    (("grid", "cell_length"), 0.001, ["grid.cell_length", "0.5"]),
    (("road", "lanes"), 10**6, ["road.lanes", "12"]),
    (("ego", "speed"), 1e6, ["ego.speed", "60"]),
    (("obstacles", 0, "length"), 1e7, ["obstacles[0].length", "50"]),
    (("obstacles",), [dict(BASE["obstacles"][0]) for _ in range(1000)], ["obstacles", "at most 200"]),
])
def test_sizes_that_would_run_for_minutes_are_refused(tmp_path, where, value, words):
    message = _refused(_file(tmp_path, _changed((where, value))))
    for word in words:
        assert word in message, message


def test_the_planner_row_limit_is_a_scenario_rule(tmp_path):
    text = _changed((("road", "length"), 9000.0), (("goal", "x"), 8000.0), (("grid", "cell_length"), 3.0))
    assert f"at most {L.MAX_ROWS} planner rows" in _refused(_file(tmp_path, text))


@pytest.mark.parametrize("word", ["off", "no", "on", "yes", "y", "n"])
def test_yaml_11_booleans_are_strings(tmp_path, word):
    scenario = load_scenario(_file(tmp_path, builtin_yaml("paper-s1").replace("name: paper-s1", f"name: {word}")))
    assert scenario.name == word


def test_true_and_false_are_still_booleans():
    assert read_yaml("a: true\nb: off\nc: False\n", "t.yaml") == {"a": True, "b": "off", "c": False}


def test_an_unknown_category_says_what_it_got_once(tmp_path):
    message = _refused(_file(tmp_path, _changed((("obstacles", 3, "category"), "unicorn"))))
    assert message.count("unicorn") == 1 and "obstacles[3].category" in message


def test_every_error_of_a_file_is_reported(tmp_path):
    text = _changed((("colour",), "red"), (("ego", "lane"), 7), (("obstacles", 2, "lane"), 9),
                    (("obstacles", 3, "radius"), -1.0), (("road", "lane_widht"), 3.0))
    message = _refused(_file(tmp_path, text))
    for part in ("colour: unknown key", "road.lane_widht: unknown key", "ego.lane: expected a lane index 0..2",
                 "obstacles[2].lane: expected a lane index 0..2", "obstacles[3].radius"):
        assert part in message, message


def test_one_bad_key_is_one_error(tmp_path):
    message = _refused(_file(tmp_path, _changed((("ego", "lane"), 7))))
    assert message.count(";") == 0


BAD_FILES = {
    "nan": _changed((("ego", "heading"), float("nan"))),
    "huge-road": _changed((("road", "length"), 1e9)),
    "bomb": _alias_bomb(),
    "two-errors": _changed((("colour",), "red"), (("ego", "lane"), 7)),
}


@pytest.mark.parametrize("name", sorted(BAD_FILES))
def test_plan_and_run_refuse_the_same_files_with_the_same_line(tmp_path, name):
    path = _file(tmp_path, BAD_FILES[name])
    outputs = []
    for command in (["plan", "-s", str(path)], ["run", "-s", str(path), "--json"]):
        result = CliRunner().invoke(cli, command)
        assert result.exit_code == 2, result.output
        lines = [line for line in result.output.splitlines() if line.strip()]
        assert len(lines) == 1 and lines[0].startswith("error: ") and "Traceback" not in result.output
        outputs.append(lines[0])
    assert outputs[0] == outputs[1]
