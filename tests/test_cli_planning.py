"""The planning commands run as a user runs them: a real `afsp` process, its output and exit code."""

import json
import subprocess
import sys
from pathlib import Path

import pytest


def afsp(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "afsp.cli.main", *args], capture_output=True, text=True,
                          cwd=cwd, timeout=120)


def test_every_command_has_help():
    for command in (["plan"], ["exp2"], ["scenarios", "list"], ["scenarios", "show"], ["bench", "planner"]):
        result = afsp(*command, "--help")
        assert result.returncode == 0, result.stderr
        assert "Usage" in result.stdout


def test_plan_json_carries_the_contract(tmp_path):
    result = afsp("plan", "--scenario", "paper-s1", "--guide", "right,keep,left", "--theta", "-5,0.3,5,0.8",
                  "--json", "--plot", str(tmp_path / "plan.png"))
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    for key in ("found", "complete", "cost", "cells", "moves", "categories", "realized", "expansions", "time_ms",
                "reference", "grid", "params"):
        assert key in data
    assert data["complete"] and data["params"]["theta"] == [-5.0, 0.3, 5.0, 0.8]
    assert data["params"]["route_lane"] == 1 and data["params"]["eps"] == 1e-3
    assert [r["directive"] for r in data["realized"]] == ["right", "keep", "left"]
    # One category per move, one cell per row; a lane change spans transition_rows rows.
    assert len(data["moves"]) == len(data["categories"])
    rows = data["params"]["transition_rows"]
    assert rows == 5 and sum(1 if m == "F" else rows for m in data["moves"]) == len(data["cells"]) - 1
    assert set(data["grid"]) >= {"rows", "lanes", "cell_length", "lane_width", "start", "goal", "blocked"}
    blocked = {tuple(c) for c in data["grid"]["blocked"]}
    assert not blocked & {tuple(c) for c in data["cells"]}
    assert all(len(row) == 5 for row in data["reference"])
    assert (tmp_path / "plan.png").stat().st_size > 10_000


def test_plan_left_left_from_the_middle_of_three_lanes_is_partial():
    # paper-s1: three lanes, the ego in lane 1. The wiggle left-right-left no longer counts as two lefts.
    data = json.loads(afsp("plan", "-s", "paper-s1", "--guide", "left,left", "--json").stdout)
    assert data["found"] and not data["complete"]
    assert "only 1 of 2 directives can be realized" in data["reason"]
    assert [r["directive"] for r in data["realized"]] == ["left"]
    assert max(j for _, j in data["cells"]) == 2
    text = afsp("plan", "-s", "paper-s1", "--guide", "left,left")
    assert text.returncode == 0 and "complete False" in text.stdout and "reason: only 1 of 2" in text.stdout


def test_plan_vanilla_and_dijkstra(tmp_path):
    vanilla = json.loads(afsp("plan", "-s", "paper-s2", "--vanilla", "--json").stdout)
    assert vanilla["directives"] == [] and vanilla["params"]["theta"] is None
    assert set(vanilla["categories"]) == {"NEUTRAL"}
    exact = json.loads(afsp("plan", "-s", "paper-s2", "--heuristic", "none", "--json").stdout)
    greedy = json.loads(afsp("plan", "-s", "paper-s2", "--json").stdout)
    assert exact["cost"] <= greedy["cost"] + 1e-9


def test_plan_text_output_names_the_realizations():
    result = afsp("plan", "-s", "exp2")
    assert result.returncode == 0
    assert "complete True" in result.stdout and "right at step" in result.stdout


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["plan", "-s", "nope"], "unknown built-in scenario"),
        (["plan", "-s", "paper-s1", "--guide", "left,up"], "guide"),
        (["plan", "-s", "paper-s1", "--theta", "1,2"], "theta"),
        (["plan", "-s", "paper-s1", "--heuristic", "greedy"], "--heuristic"),
        (["scenarios", "show", "nope"], "unknown built-in scenario"),
    ],
)
def test_bad_input_gives_one_line_and_exit_code_2(args, message):
    result = afsp(*args)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and "Traceback" not in result.stderr


def test_a_bad_scenario_file_names_the_key(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: b\nroad: {length: 100, lanes: 3}\nego: {lane: 1}\ngoal: {lane: 1, x: 50}\n"
                   "target_speed: 4\nobstacles:\n  - {category: vehicle, x: 20, lane: 9, length: 4, width: 2}\n",
                   encoding="utf-8")
    result = afsp("plan", "-s", str(bad), "--json")
    assert result.returncode == 2
    assert result.stderr.strip() == f"error: {bad}: obstacles[0].lane: expected a lane index 0..2, got 9"


def test_scenarios_list_and_show():
    listed = json.loads(afsp("scenarios", "list", "--json").stdout)
    assert {"paper-s1", "paper-s2", "paper-s3", "exp2"} <= {row["name"] for row in listed}
    shown = afsp("scenarios", "show", "paper-s3")
    assert shown.returncode == 0 and "map_shift: [1.0, 1.5]" in shown.stdout


def test_exp2_writes_the_table_figure_and_json(tmp_path):
    result = afsp("exp2", "--json", "--out", str(tmp_path))
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    assert len(data["rows"]) == 12
    assert {r["planner"] for r in data["rows"]} == {"vanilla", "G1", "G2", "G3"}
    assert {r["shift"] for r in data["rows"]} == {"Shift 1", "Shift 2", "Shift 3"}
    assert all(r["found"] for r in data["rows"])
    assert (tmp_path / "exp2.png").stat().st_size > 20_000
    assert json.loads((tmp_path / "exp2.json").read_text())["rows"] == data["rows"]
    text = afsp("exp2", "--out", str(tmp_path))
    assert "intent-consistent" in text.stdout
