"""`afsp refine` and `afsp memory` as a user runs them."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from refine_llm_server import Reply, ScriptedServer
from typer.testing import CliRunner

from afsp.cli.main import app

runner = CliRunner()
CASE = ("refine", "--scenario", "refine-case", "--planner-moves", "legacy")
"""The paper's case study (C_DELAY 1 -> 0.5 -> 0.3) is stated for its original search (one-row moves)."""


def afsp(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "afsp.cli.main", *args], capture_output=True, text=True,
                          timeout=120)


def invoke(*args: str):
    return runner.invoke(app, list(args))


@pytest.mark.parametrize("command", [["refine"], ["memory", "show"], ["memory", "export"], ["memory", "import"]])
def test_every_command_has_help(command):
    result = invoke(*command, "--help")
    assert result.exit_code == 0 and "Usage" in result.output


def test_refine_json_reproduces_the_case_study_then_warm_starts(tmp_path):
    db, plot = tmp_path / "m.sqlite", tmp_path / "trials.png"
    result = afsp(*CASE, "--refiner", "rules", "--memory", str(db), "--json",
                  "--plot", str(plot))
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    assert data["accepted"] is True and data["saved"] is True and data["theta"] == [-5.0, 0.3, 5.0, 0.8]
    assert [t["theta"][1] for t in data["trials"]] == [1.0, 0.5, 0.3]
    assert [t["acceptable"] for t in data["trials"]] == [False, False, True]
    for t in data["trials"]:
        assert {"trial", "theta", "acceptable", "feedback"} <= set(t)
        assert (tmp_path / "trials" / f"{t['feedback']['artifact']}.json").is_file()
    assert plot.stat().st_size > 10_000

    again = invoke(*CASE, "--memory", str(db))
    assert again.exit_code == 0, again.output
    assert "from memory" in again.output and "trial 1" in again.output and "trial 2" not in again.output
    assert "accepted: theta (-5, 0.3, 5, 0.8)" in again.output


def test_a_corrupt_memory_is_a_one_line_error_and_survives_until_reset(tmp_path):
    db = tmp_path / "m.sqlite"
    db.write_text("not a database")
    result = afsp(*CASE, "--memory", str(db))
    assert result.returncode == 2
    assert result.stderr.strip().count("\n") == 0 and "--reset-memory" in result.stderr
    assert "Traceback" not in result.stderr
    assert db.read_text() == "not a database"
    reset = invoke(*CASE, "--memory", str(db), "--reset-memory", "--json")
    assert reset.exit_code == 0 and json.loads(reset.output)["saved"] is True


def test_bad_options_are_one_line_errors(tmp_path):
    for args, expected in ((["--refiner", "magic"], "--refiner"), (["--max-retries", "-1"], "--max-retries"),
                           (["--guide", "up"], "guide")):
        result = invoke(*CASE, "--no-memory", *args)
        assert result.exit_code == 2 and expected in result.output


def test_memory_export_and_import_round_trip(tmp_path):
    db, copy, lines = tmp_path / "m.sqlite", tmp_path / "copy.sqlite", tmp_path / "rows.jsonl"
    assert invoke(*CASE, "--memory", str(db)).exit_code == 0
    exported = invoke("memory", "export", "--memory", str(db), "--out", str(lines), "--json")
    assert exported.exit_code == 0 and json.loads(exported.output)["rows"] == 1
    imported = invoke("memory", "import", "--memory", str(copy), "--file", str(lines), "--json")
    assert imported.exit_code == 0 and json.loads(imported.output)["rows"] == 1
    shown = json.loads(invoke("memory", "show", "--memory", str(copy), "--json").output)
    assert [r["theta"] for r in shown["rows"]] == [[-5.0, 0.3, 5.0, 0.8]]


def test_refine_with_the_llm_refiner_talks_to_the_given_base_url(tmp_path, monkeypatch):
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    guide = ["right", "keep", "left"]
    script = [Reply(calls=[("AStarPathGenerate", json.dumps({"guidance": guide, "theta": [-5, 0.3, 5, 0.8],
                                                             "trial": 1}))]),
              Reply(calls=[("SaveScene", json.dumps({"guidance": guide, "theta": [-5, 0.3, 5, 0.8]}))]),
              Reply(text="saved")]
    with ScriptedServer(script) as server:
        result = invoke(*CASE, "--refiner", "llm", "--base-url", server.url,
                        "--model", "scripted", "--memory", str(tmp_path / "m.sqlite"), "--json")
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    assert data["refiner"] == "llm" and data["accepted"] and data["saved"]


def test_refining_a_scene_the_memory_holds_adds_no_duplicate_row(tmp_path):
    db = tmp_path / "m.sqlite"
    first = json.loads(invoke(*CASE, "--memory", str(db), "--json").output)
    again = [json.loads(invoke(*CASE, "--memory", str(db), "--json").output)
             for _ in range(2)]
    assert first["saved"] and "saved as memory row" in first["stop_reason"]
    for outcome in again:
        assert outcome["warm_start"]["source"] == "memory" and len(outcome["trials"]) == 1
        assert outcome["saved_id"] == first["saved_id"] and "already in memory" in outcome["stop_reason"]
    shown = json.loads(invoke("memory", "show", "--memory", str(db), "--json").output)
    assert [r["id"] for r in shown["rows"]] == [first["saved_id"]]
