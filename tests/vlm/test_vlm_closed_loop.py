"""`afsp run --detector vlm:PATH`: the VLM reads the rendered frame in the slow layer of a real closed loop."""

import json

import pytest
from typer.testing import CliRunner

pytest.importorskip("torch")
pytest.importorskip("transformers")


def test_a_run_with_a_tiny_vlm_detector_counts_its_parse_errors_and_stays_safe(tmp_path, monkeypatch):
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    from afsp.cli.main import app
    from afsp.perception.vlm.tiny import build_tiny_checkpoint

    checkpoint = build_tiny_checkpoint(tmp_path / "tiny")
    result = CliRunner().invoke(app, ["run", "--scenario", "paper-s1", "--method", "afsp", "--sim", "kinematic",
                                      "--max-time", "3", "--no-refine", "--json", "--detector", f"vlm:{checkpoint}"])
    assert result.exit_code == 0, result.output
    record = json.loads(result.stdout)
    assert record["detector"] == f"vlm:{checkpoint}"
    assert record["detector_frames"] >= 1
    # Random weights write no valid topology: every frame is a counted parse error (objects missed), no crash.
    assert record["detector_parse_errors"] >= 1
    assert record["collisions"] == 0


def test_a_bad_detector_spec_is_one_line_with_exit_code_2():
    from afsp.cli.main import app

    result = CliRunner().invoke(app, ["run", "--detector", "yolo"])
    assert result.exit_code == 2
    assert "--detector" in result.output
