"""``afsp decide`` and ``afsp exp1`` end to end (offline: rules and a replay cassette)."""

from __future__ import annotations

import json

from typer.testing import CliRunner

from afsp.cli.main import app
from afsp.decision import DEFAULT_MODEL, ChatReply, LLMDecisionMaker, ReplayChat, make_decision_maker
from afsp.experiments.exp1 import Exp1Config, collect_scenes, run_exp1

runner = CliRunner()


def invoke(*args: str):
    return runner.invoke(app, list(args))


def test_decide_prints_the_topology_and_the_plan():
    result = invoke("decide", "--scenario", "paper-s1", "--no-noise")
    assert result.exit_code == 0, result.output
    assert "<ref>vehicle</ref><box>[[" in result.output
    assert "Drive Plan: [RIGHT, KEEP, LEFT]" in result.output


def test_decide_json_and_out_dir(tmp_path):
    result = invoke("decide", "-s", "paper-s2", "--json", "--out", str(tmp_path))
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    assert data["directives"] == ["right", "keep", "left"] and data["source"] == "rules"
    assert data["text_bytes"] == len(data["topology_text"].encode())
    for name in ("topology.txt", "topology.json", "decision.json", "prompt.json", "frame.jpg"):
        assert (tmp_path / name).is_file(), name
    assert (tmp_path / "frame.jpg").read_bytes()[:2] == b"\xff\xd8"


def test_user_errors_are_one_line_with_exit_code_2(tmp_path):
    for args in (["decide", "-s", "no-such-scenario"], ["decide", "-s", "paper-s1", "--backend", "gpt"],
                 ["decide", "-s", "paper-s1", "--backend", "replay"],
                 ["decide", "-s", "paper-s1", "--backend", "replay", "--cassette", str(tmp_path / "x.jsonl")],
                 ["exp1", "--samples", "3"], ["exp1", "--b", "llm"]):
        result = invoke(*args)
        assert result.exit_code == 2, (args, result.output)
        assert result.output.strip().startswith("error:") and len(result.output.strip().splitlines()) == 1


def test_commands_have_help():
    for command in ("decide", "exp1"):
        result = invoke(command, "--help")
        assert result.exit_code == 0 and "--json" in result.output and "--out" in result.output


def test_exp1_rules_against_rules_is_fully_consistent(tmp_path):
    result = invoke("exp1", "--a", "rules", "--b", "rules", "--samples", "2,3", "--scenes", "3", "--json",
                    "--out", str(tmp_path))
    assert result.exit_code == 0, result.output
    summary = json.loads(result.output)
    assert summary["scenes"] >= 4 and summary["score"]["mean"] == 1.0
    assert summary["jpeg_bytes_mean"] > summary["text_bytes_mean"] > 0
    record = json.loads((tmp_path / "exp1.json").read_text())
    assert all(len(s["plans_a"]) == 2 and len(s["plans_b"]) == 3 for s in record["scenes"])
    for name in ("exp1_scenes.csv", "exp1_score_hist.png", "exp1_latency_hist.png", "exp1_frame_example.jpg"):
        assert (tmp_path / name).stat().st_size > 0, name


def test_exp1_says_how_its_scenes_are_made_up(tmp_path):
    result = invoke("exp1", "--samples", "1,1", "--scenes", "2")
    assert result.exit_code == 0, result.output
    # paper-s1/s2/s3 share one world: exp2, paper-s1 and refine-case are the three built-in worlds
    assert "scenes: 5 (3 built-in worlds + 2 random)" in result.output


class AlwaysKeep:
    name = "scripted"
    model = DEFAULT_MODEL

    def complete(self, messages, *, json_mode=False, sample=0):
        return ChatReply(text="Reasoning: stay\nDrive Plan: [KEEP]\nDrive Style: Normal", latency_s=1.0)


def test_exp1_against_a_replayed_cassette(tmp_path):
    # Record a model that always answers [KEEP], then replay it through the CLI. Every decision-worthy scene has
    # its ego lane blocked, so verification rejects each [KEEP] and the rules decide instead: B's plans must then
    # be exactly A's (the rules'), every scene scores 1, every B sample is one fallback, and B's latency is at
    # least the recorded model latency of 1 s (the replay charges it although no time passes).
    cassette = tmp_path / "exp1.jsonl"
    config = Exp1Config(b="replay", samples=(1, 2), scenes=2)
    recorder = LLMDecisionMaker(ReplayChat(cassette, mode="record", inner=AlwaysKeep()), name="replay")
    run_exp1(config, make_decision_maker("rules"), recorder, collect_scenes(config))
    answers = [json.loads(line)["answer"] for line in cassette.read_text().splitlines()]
    assert answers and all("Drive Plan: [KEEP]" in a for a in answers)
    out = tmp_path / "out"
    result = invoke("exp1", "--b", "replay", "--cassette", str(cassette), "--samples", "1,2", "--scenes", "2",
                    "--json", "--out", str(out))
    assert result.exit_code == 0, result.output
    summary = json.loads(result.output)
    scenes = json.loads((out / "exp1.json").read_text())["scenes"]
    assert summary["scenes"] == len(scenes) > 0
    for scene in scenes:
        assert len(scene["plans_a"]) == 1 and scene["plans_b"] == scene["plans_a"] * 2, scene["name"]
        assert ["KEEP"] not in scene["plans_b"] and scene["score"] == 1.0
        assert min(scene["latency_b_s"]) >= 1.0
    assert summary["score"]["mean"] == 1.0 and summary["fallbacks_b"] == 2 * len(scenes)
    assert summary["latency_b_s"]["n"] == 2 * len(scenes)


def test_decide_with_an_unreachable_llm_falls_back_and_keeps_the_key_out(monkeypatch):
    import socket

    with socket.socket() as probe:  # a loopback port with nobody listening
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    monkeypatch.setenv("OPENAI_API_KEY", "sk-cli-secret-123")
    result = invoke("decide", "-s", "paper-s1", "--backend", "openai", "--base-url", f"http://127.0.0.1:{port}/v1",
                    "--retries", "0", "--timeout", "1", "--json")
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    assert data["fallback_used"] and data["source"] == "rules-fallback"
    assert data["decision"]["backend_errors"] == 1
    assert "sk-cli-secret-123" not in result.output
