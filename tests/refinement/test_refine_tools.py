"""The three tools: their JSON schemas, their outputs, and their answers to bad calls."""

from __future__ import annotations

import json

import pytest

from afsp.planning.refinement import TOOL_SCHEMAS, Memory, ToolBox, scene_features
from afsp.scenario import load_scenario, parse_scenario
from afsp.scenario.model import Directive

GUIDE = (Directive.RIGHT, Directive.KEEP, Directive.LEFT)
THETA0 = [-5.0, 1.0, 5.0, 0.8]


def two_lane_scene() -> dict:
    # One 4 m long stopped car on the route lane (rear at x = 28, front at x = 32): pass left, come back.
    return {"name": "one-car", "road": {"length": 80.0, "lanes": 2, "lane_width": 3.0},
            "ego": {"lane": 0, "x": 0.0, "speed": 4.0}, "goal": {"lane": 0, "x": 60.0}, "target_speed": 4.0,
            "guide": ["left", "right"],
            "obstacles": [{"category": "vehicle", "x": 30.0, "lane": 0, "length": 4.0, "width": 1.8}]}


def test_schemas_describe_the_three_tools():
    assert list(TOOL_SCHEMAS) == ["SelectRefHyperparams", "AStarPathGenerate", "SaveScene"]
    for name, schema in TOOL_SCHEMAS.items():
        assert schema["type"] == "function"
        function = schema["function"]
        assert function["name"] == name and function["description"]
        parameters = function["parameters"]
        assert parameters["type"] == "object" and parameters["additionalProperties"] is False
        assert set(parameters.get("required", [])) <= set(parameters["properties"])
        json.dumps(schema)
    generate = TOOL_SCHEMAS["AStarPathGenerate"]["function"]["parameters"]
    assert generate["required"] == ["guidance", "theta", "trial"]
    assert generate["properties"]["theta"]["minItems"] == generate["properties"]["theta"]["maxItems"] == 4
    assert generate["properties"]["guidance"]["items"]["enum"] == ["left", "keep", "right"]


def test_path_generate_returns_feedback_not_the_path_and_stores_the_plan():
    box = ToolBox(parse_scenario(two_lane_scene()), (Directive.LEFT, Directive.RIGHT))
    out = box.call("AStarPathGenerate", json.dumps({"guidance": ["left", "right"], "theta": THETA0, "trial": 1}))
    assert "error" not in out
    for key in ("cells", "moves", "reference"):
        assert key not in out
    assert out["trial"] == 1 and out["theta"] == THETA0 and out["complete"] is True
    assert isinstance(out["acceptable"], bool) and isinstance(out["violations"], list)
    assert {"min_clearance", "overacts", "contradictions", "detours", "artifact"} <= set(out)
    left, right = out["directives"]
    assert left["kind"] == "pass" and right["kind"] == "return"
    for d in (left, right):
        assert d["obstacle"]["index"] == 0
        assert (d["obstacle"]["rear"], d["obstacle"]["front"]) == (28.0, 32.0)
        # The trigger is the centre of the cell the realizing move leads to (a lane change spans several rows).
        assert d["xy"][0] == pytest.approx(3.0 * d["cell"][0])
        assert d["reference_distance"] is not None
    assert left["distance"] == pytest.approx(28.0 - left["xy"][0])
    assert right["distance"] == pytest.approx(right["xy"][0] - 32.0)
    # The pass happens in lane 1 and the return lands back in lane 0.
    assert left["cell"][1] == 1 and right["cell"][1] == 0
    plan = box.artifacts.get(out["artifact"])
    assert plan["cells"][left["cell"][0]] == left["cell"]  # cells: one per row
    assert [r["cell"] for r in plan["realized"]] == [left["cell"], right["cell"]]


def test_artifacts_go_to_files_when_a_directory_is_given(tmp_path):
    from afsp.planning.refinement import ArtifactStore

    box = ToolBox(load_scenario("refine-case"), GUIDE, artifacts=ArtifactStore(tmp_path / "trials"))
    out = box.astar_path_generate(["right", "keep", "left"], THETA0, 1)
    path = tmp_path / "trials" / f"{out['artifact']}.json"
    assert json.loads(path.read_text())["params"]["theta"] == THETA0


def test_select_starts_from_theta0_then_from_the_saved_scene(tmp_path):
    memory = Memory.open(tmp_path / "m.sqlite")
    box = ToolBox(load_scenario("refine-case"), GUIDE, memory=memory)
    first = box.call("SelectRefHyperparams", {})
    assert first["theta"] == THETA0 and first["source"] == "default" and first["neighbour"] is None
    saved = box.call("SaveScene", {"guidance": ["right", "keep", "left"], "theta": [-5, 0.3, 5, 0.8]})
    assert saved["saved"] is True and saved["accepted"] is True
    assert len(box.trials) == 1  # SaveScene evaluated the theta it had not seen
    again = ToolBox(load_scenario("refine-case"), GUIDE, memory=memory).call("SelectRefHyperparams",
                                                                             {"scene": "refine-case"})
    assert again["theta"] == [-5.0, 0.3, 5.0, 0.8] and again["source"] == "memory"
    assert again["neighbour"]["distance"] == 0.0
    other_guidance = box.call("SelectRefHyperparams", {"guidance": ["left"]})
    assert other_guidance["source"] == "default"


def test_save_scene_records_a_rejected_theta_as_not_accepted(tmp_path):
    memory = Memory.open(tmp_path / "m.sqlite")
    box = ToolBox(load_scenario("refine-case"), GUIDE, memory=memory)
    box.astar_path_generate(["right", "keep", "left"], THETA0, 1)
    out = box.save_scene(["right", "keep", "left"], THETA0)
    assert out["accepted"] is False and box.saved == []
    assert memory.rows()[0].accepted is False
    assert memory.rows()[0].features == scene_features(load_scenario("refine-case")).to_json()


@pytest.mark.parametrize(("name", "arguments", "expected"), [
    ("AStarPathGenerate", '{"guidance": ["right"], "theta": [-5, 1, 5', "not valid JSON"),
    ("AStarPathGenerate", "[1, 2]", "expected a JSON object"),
    ("DeleteEverything", "{}", "tool: expected one of SelectRefHyperparams"),
    ("AStarPathGenerate", {"guidance": ["right"], "theta": THETA0}, "missing argument(s) trial"),
    ("AStarPathGenerate", {"guidance": ["right"], "theta": THETA0, "trial": 1, "path": 1}, "unknown argument"),
    ("AStarPathGenerate", {"guidance": ["right"], "theta": [-5, 1, 5], "trial": 1}, "theta: expected four"),
    ("AStarPathGenerate", {"guidance": ["right"], "theta": [5, 1, 5, 0.8], "trial": 1}, "C_CORR must be in"),
    ("AStarPathGenerate", {"guidance": ["right"], "theta": [-5, "x", 5, 0.8], "trial": 1}, "C_DELAY must be"),
    ("AStarPathGenerate", {"guidance": ["up"], "theta": THETA0, "trial": 1}, "guidance: expected one of"),
    ("AStarPathGenerate", {"guidance": ["right"], "theta": THETA0, "trial": 0}, "trial: expected an integer"),
    ("SelectRefHyperparams", {"scene": "paper-s2"}, "scene: expected 'refine-case'"),
    ("SaveScene", {"guidance": ["right"], "theta": THETA0}, "no memory"),
])
def test_bad_calls_are_answered_with_a_one_line_error(name, arguments, expected):
    box = ToolBox(load_scenario("refine-case"), GUIDE)
    out = box.call(name, arguments)
    assert set(out) == {"error"}
    assert expected in out["error"] and "\n" not in out["error"]
    assert box.trials == []
