"""``afsp suite run|merge|report`` as a user runs them."""

import json
import subprocess
import sys

import pytest

TINY_ARGS = ("--sim", "kinematic", "--length", "40", "--obstacles", "2", "--max-time", "15")


def afsp(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "afsp.cli.main", *args], capture_output=True, text=True,
                          timeout=timeout)


def afsp_here(*args: str):
    """The command in this process (the checks of bad input need no subprocess of several seconds each)."""
    from typer.testing import CliRunner

    from afsp.cli.main import app

    return CliRunner().invoke(app, list(args))


@pytest.mark.slow
def test_run_resume_report_and_merge(tmp_path):
    out = tmp_path / "suite"
    args = ("suite", "run", "--families", "static", "--scenes", "1", "--stacks", "mpc,afsp", "--workers", "1",
            *TINY_ARGS, "--out", str(out), "--json")
    first = afsp(*args)
    assert first.returncode == 0, first.stderr
    data = json.loads(first.stdout)
    assert (data["total"], data["new"], data["skipped"], data["failures"]) == (2, 2, 0, {})
    again = afsp_here(*args)
    assert again.exit_code == 0, again.output
    assert json.loads(again.stdout)["new"] == 0  # the same arguments resume: nothing to do
    report = afsp_here("suite", "report", str(out), "--json")
    assert report.exit_code == 0, report.output
    stats = json.loads(report.stdout)
    assert {r["stack"] for r in stats["families"]} == {"mpc", "afsp"}
    assert {p["baseline"] for p in stats["paired"]} == {"mpc"}
    html = (out / "report.html").read_text()
    assert "Family × stack" in html and "afsp suite run --families static" in html
    merged = afsp_here("suite", "merge", str(out), str(out), "--out", str(tmp_path / "merged"), "--json")
    assert merged.exit_code == 0, merged.output
    assert json.loads(merged.stdout)["rows"] == 2


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--families", "static,nope"], "--families: unknown family 'nope'"),
        (["--stacks", "mpc,rocket"], "--stacks: unknown stack 'rocket'"),
        (["--scenes", "0"], "--scenes: expected at least 1"),
        (["--engine", "spark"], "--engine: expected one of local, ray"),
        (["--levels", "latency=1"], "--levels"),
        (["--families", "latency", "--levels", "latency=1,inf"], "--levels: expected finite levels"),
        (["--length", "10"], "--length: expected a road length of 40..1000 m"),
        (["--address", "auto"], "--address: only with --engine ray"),
        (["--stacks", "no_such_module:Stack"], "cannot import no_such_module"),
        (["--scenarios", "nope-s9"], "nope-s9"),
        (["--scenarios", "paper-s1", "--scenes", "2"], "--scenes: not with --scenarios"),
        (["--scenarios", "paper-s1", "--seed", "3"], "--seed: fixed scenarios"),
        (["--prediction", "psychic"], "--prediction: expected one of constant-velocity, lane-following"),
    ],
)
def test_bad_input_is_one_line(tmp_path, args, message):
    result = afsp_here("suite", "run", *args, "--out", str(tmp_path / "s"))
    assert result.exit_code == 2
    assert message in result.output and len(result.output.strip().splitlines()) == 1, result.output
    assert not (tmp_path / "s").exists()  # refused before anything was written


def test_report_and_merge_refuse_a_folder_without_runs(tmp_path):
    report = afsp_here("suite", "report", str(tmp_path))
    assert report.exit_code == 2 and "has no runs.jsonl" in report.output
    merged = afsp_here("suite", "merge", str(tmp_path), "--out", str(tmp_path / "m"))
    assert merged.exit_code == 2 and "has no runs.jsonl" in merged.output


def test_engine_ray_without_ray_names_the_extra(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # as if the [ray] extra were not installed
    result = afsp_here("suite", "run", "--engine", "ray", "--out", str(tmp_path / "s"))
    assert result.exit_code == 2
    assert "pip install 'afsp[ray]'" in result.output
    assert not (tmp_path / "s").exists()  # refused before anything was written


def test_help_of_every_suite_command():
    for command in ("run", "merge", "report"):
        result = afsp_here("suite", command, "--help")
        assert result.exit_code == 0 and "--json" in result.stdout and "--out" in result.stdout


def test_a_suite_on_fixed_scenarios_runs_each_named_scenario_with_the_repeat_as_seed(tmp_path):
    out = tmp_path / "fixed"
    result = afsp_here("suite", "run", "--scenarios", "paper-s1,moving-lead", "--families", "static", "--stacks",
                       "mpc", "--repeats", "2", "--sim", "kinematic", "--max-time", "4", "--workers", "1",
                       "--out", str(out), "--json")
    assert result.exit_code == 0, result.output
    rows = [json.loads(line) for line in (out / "runs.jsonl").read_text().splitlines()]
    assert sorted((r["scene_seed"], r["scenario"], r["repeat"], r["run_seed"]) for r in rows) == [
        (0, "paper-s1", 0, 0), (0, "paper-s1", 1, 1), (1, "moving-lead", 0, 0), (1, "moving-lead", 1, 1)]
