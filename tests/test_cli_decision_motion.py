"""``afsp decide`` on a scenario with a moving car, as a user runs it (offline rules)."""

from __future__ import annotations

import json

from typer.testing import CliRunner

from afsp.cli.main import app

runner = CliRunner()

MOVING = """name: moving-lead
road: {length: 110.0, lanes: 2, lane_width: 3.0}
ego: {lane: 1, x: 0.0, speed: 4.2}
goal: {lane: 1, x: 85.0}
target_speed: 4.2
obstacles:
  - {category: vehicle, x: 20.0, lane: 1, length: 4.5, width: 1.8, speed: %s}
"""


def scenario(tmp_path, speed: float):
    path = tmp_path / f"moving-{speed}.yaml"
    path.write_text(MOVING % speed)
    return str(path)


def test_decide_overtakes_a_slow_car_and_follows_one_at_the_target_speed(tmp_path):
    slow = runner.invoke(app, ["decide", "-s", scenario(tmp_path, 2.5), "--no-noise", "--json",
                               "--out", str(tmp_path / "slow")])
    assert slow.exit_code == 0, slow.output
    data = json.loads(slow.output)
    # 2.5 - 4.2 = -1.7 m/s relative to the ego.
    assert data["topology_text"].endswith("distance: 20.0 m, orientation: 0.0 deg, speed: -1.7 m/s")
    assert data["directives"] == ["right", "keep", "left"] and data["verification"] == "verified"
    assert data["topology"]["nodes"][0]["speed"] == -1.7
    prompt = json.loads((tmp_path / "slow" / "prompt.json").read_text())
    assert prompt["version"] == "v3" and "speed: -1.7 m/s" in prompt["messages"][-1]["content"]

    same = runner.invoke(app, ["decide", "-s", scenario(tmp_path, 4.2), "--no-noise"])
    assert same.exit_code == 0, same.output
    assert "speed: 0.0 m/s" in same.output and "Drive Plan: [KEEP]" in same.output


def test_the_papers_prompt_stays_selectable_and_a_bad_version_is_one_line(tmp_path):
    out = tmp_path / "v1"
    result = runner.invoke(app, ["decide", "-s", scenario(tmp_path, 2.5), "--prompt-version", "v1",
                                 "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert json.loads((out / "prompt.json").read_text())["version"] == "v1"
    bad = runner.invoke(app, ["decide", "-s", "paper-s1", "--prompt-version", "v7"])
    assert bad.exit_code == 2 and bad.output.strip().splitlines() == [
        "error: --prompt-version: expected one of auto, v1, v2, v3, got 'v7'"]
    assert "--prompt-version" in runner.invoke(app, ["decide", "--help"]).output
