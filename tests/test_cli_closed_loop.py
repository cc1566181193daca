"""The closed-loop commands as a user runs them: afsp run, exp3, demo and the benchmarks."""

import csv
import json
import subprocess
import sys

import imageio.v3 as iio
import pytest

RUN_KEYS = ("success", "collisions", "ftime", "tlen", "avg_ld", "svar", "mlat", "min_clearance", "mpc_ms_median",
            "mpc_ms_p99", "missed_deadlines", "steps")


def afsp(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "afsp.cli.main", *args], capture_output=True, text=True,
                          timeout=timeout)


def test_run_prints_the_record_and_writes_a_gif(tmp_path):
    gif = tmp_path / "run.gif"
    result = afsp("run", "--scenario", "paper-s1", "--method", "astar", "--seed", "2", "--json", "--gif", str(gif),
                  "--out", str(tmp_path))
    assert result.returncode == 0, result.stderr
    record = json.loads(result.stdout)
    for key in RUN_KEYS:
        assert key in record
    assert record["success"] and record["method"] == "astar" and record["seed"] == 2
    frames = iio.imread(gif, index=None)
    assert frames.shape[0] > 20 and frames.shape[-1] == 3
    assert json.loads((tmp_path / "run.json").read_text())["ftime"] == record["ftime"]


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["run", "--method", "rocket"], "--method"),
        (["run", "--scenario", "nope"], "unknown built-in scenario"),
        (["run", "--sim", "carla9"], "simulator"),
        (["run", "--theta", "a,b,c,d"], "theta"),
        (["exp3", "--methods", "mpc,foo"], "--method"),
        (["exp3", "--engine", "spark"], "--engine"),
        (["exp3", "--address", "auto"], "--address"),
    ],
)
def test_bad_closed_loop_options_give_one_line_and_exit_2(args, message):
    result = afsp(*args)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and "Traceback" not in result.stderr


def test_exp3_with_one_repeat_writes_records_csv_table_and_figures(tmp_path):
    result = afsp("exp3", "--repeats", "1", "--scenarios", "paper-s1,paper-s2", "--workers", "2", "--out",
                  str(tmp_path))
    assert result.returncode == 0, result.stderr
    assert "Experiment 3" in result.stdout and "afsp vs mpc ftime" in result.stdout
    rows = list(csv.DictReader((tmp_path / "runs.csv").open()))
    assert len(rows) == 6 and {r["method"] for r in rows} == {"mpc", "astar", "afsp"}
    lines = (tmp_path / "runs.jsonl").read_text().splitlines()  # the suite's journal: one row per run
    assert len(lines) == 6 and all("ftime" in json.loads(line) for line in lines)
    assert {json.loads(line)["family"] for line in lines} == {"static"} and (tmp_path / "runs.parquet").is_file()
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert len(summary["summary"]) == 6
    assert summary["summary"][0]["paper"]["ftime"] == 17.04
    for name in ("trajectories-paper-s1.png", "trajectories-paper-s2.png", "bars-ftime.png", "bars-mlat.png"):
        assert (tmp_path / name).stat().st_size > 10_000


def _scenario_file(path, name, speed):
    text = afsp("scenarios", "show", "paper-s1").stdout
    text = text.replace("name: paper-s1", f"name: {name}").replace("speed: 4.2", f"speed: {speed}")
    path.write_text(text)
    return path


def test_exp3_on_a_scenario_file_keys_records_and_figures_by_its_name(tmp_path):
    own = _scenario_file(tmp_path / "fast.yaml", "fast-s1", 5.7)
    result = afsp("exp3", "--repeats", "1", "--scenarios", str(own), "--methods", "mpc,afsp", "--workers", "1",
                  "--out", str(tmp_path / "out"), "--json")
    assert result.returncode == 0, result.stderr
    records = [json.loads(line) for line in (tmp_path / "out" / "runs.jsonl").read_text().splitlines()]
    assert {r["scenario"] for r in records} == {"fast-s1"} and len(records) == 2
    assert (tmp_path / "out" / "trajectories-fast-s1.png").stat().st_size > 10_000
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert all(row["paper"] is None for row in summary["summary"])  # the paper has no numbers for it


def test_exp3_refuses_two_scenarios_with_one_name(tmp_path):
    one = _scenario_file(tmp_path / "a.yaml", "same", 4.2)
    two = _scenario_file(tmp_path / "b.yaml", "same", 5.0)
    result = afsp("exp3", "--repeats", "1", "--scenarios", f"{one},{two}", "--out", str(tmp_path / "out"))
    assert result.returncode == 2
    assert "both named 'same'" in result.stderr and "Traceback" not in result.stderr


def test_demo_writes_the_figure_and_the_afsp_gif(tmp_path):
    result = afsp("demo", "--out", str(tmp_path), "--json")
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    assert [r["method"] for r in data["records"]] == ["mpc", "astar", "afsp"]
    assert all(r["collisions"] == 0 for r in data["records"])
    assert (tmp_path / "trajectories.png").stat().st_size > 10_000
    assert iio.imread(tmp_path / "afsp.gif", index=None).shape[0] > 20


def test_bench_mpc_json():
    result = afsp("bench", "mpc", "--solves", "30", "--json")
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    assert {"median_ms", "p99_ms", "solves", "horizon", "obstacles"} <= set(data)
    assert data["horizon"] == 15 and data["obstacles"] == 7 and data["median_ms"] > 0
    assert data["traffic"]["median_ms"] > 0 and "min_time_headway_s" in data["traffic"]


def test_bench_mpc_table_reports_the_traffic_case_beside_the_static_ones():
    result = afsp("bench", "mpc", "--solves", "20")
    assert result.returncode == 0, result.stderr
    for case in ("lane change (static)", "blocked lane (static)", "traffic (moving)"):
        assert case in result.stdout


def test_bench_planner_json():
    result = afsp("bench", "planner", "--repeats", "5", "--repeats-large", "3", "--json")
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    assert {(c["case"], c["planner"]) for c in data["cases"]} == {
        (case, planner) for case in ("paper-s1", "1km") for planner in ("semantic", "vanilla", "networkx")}
    assert all(c["median_ms"] > 0 and c["p95_ms"] >= c["median_ms"] for c in data["cases"])
    assert all(c["complete"] for c in data["cases"])
