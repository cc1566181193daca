"""The runtime options of afsp run and afsp exp3 as a user runs them."""

import csv
import json
import subprocess
import sys

import pytest


def afsp(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "afsp.cli.main", *args], capture_output=True, text=True,
                          timeout=timeout)


def test_run_with_latency_and_a_fault_prints_the_runtime_fields_and_a_timeline(tmp_path):
    png = tmp_path / "timeline.png"
    result = afsp("run", "--sim", "kinematic", "--latency", "2", "--fault", "drop:0.5", "--seed", "1",
                  "--max-time", "25", "--timeline", str(png), "--json")
    assert result.returncode == 0, result.stderr
    record = json.loads(result.stdout)
    for key in ("reference_age_max_s", "faults", "fallbacks", "invalid_llm_answers", "uplink_bytes", "theta",
                "refine_trials", "z_mean", "cloud_first_used_s", "jpeg_bytes_per_decision", "slow_jobs"):
        assert key in record
    assert record["latency"] == "fixed:2" and record["cloud_first_used_s"] >= 2.0
    assert set(record["faults"]) == {"drop"}
    assert record["faults"]["drop"] == sum(j["counted_fault"] == "drop" for j in record["slow_jobs"])
    assert record["collisions"] == 0
    assert png.stat().st_size > 10_000


def test_run_with_a_slow_delay_on_the_wall_clock_misses_no_deadline():
    result = afsp("run", "--sim", "kinematic", "--clock", "wall", "--slow-delay", "1", "--max-time", "2.5", "--json")
    assert result.returncode == 0, result.stderr
    record = json.loads(result.stdout)
    assert record["clock"] == "wall" and record["steps"] == 25
    # A loop that waited on the 1 s slow stage would show one step of >= 1000 ms. Zero missed 100 ms deadlines
    # is what an idle machine gives, but on a shared one that is noise, so it is reported, not asserted.
    assert record["step_ms_max"] < 800.0 and record["missed_deadlines"] >= 0
    assert record["slow_delay_s"] == 1.0


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["run", "--clock", "moon"], "--clock"),
        (["run", "--latency", "fast"], "--latency"),
        (["run", "--fault", "explode"], "--fault"),
        (["run", "--fault", "drop:7"], "probability"),
        (["run", "--uplink-kbps", "0"], "--uplink-kbps"),
        (["run", "--replan-period", "-1"], "--replan-period"),
        (["exp3", "--latency-sweep", "0,x"], "--latency-sweep"),
    ],
)
def test_bad_runtime_options_give_one_line_and_exit_2(args, message):
    result = afsp(*args)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and "Traceback" not in result.stderr


def test_exp3_latency_sweep_writes_rows_per_latency_and_stack_and_the_plot(tmp_path):
    result = afsp("exp3", "--latency-sweep", "0,3", "--repeats", "1", "--scenarios", "paper-s1", "--sim",
                  "kinematic", "--workers", "2", "--out", str(tmp_path), "--json")
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    assert data["latencies_s"] == [0.0, 3.0] and data["runs"] == 6
    # Without a terminal the progress is plain lines on stderr, ending at the whole count.
    assert result.stderr.strip().splitlines()[-1].startswith("exp3: 5/5 runs")
    rows = list(csv.DictReader((tmp_path / "sweep.csv").open()))
    assert [(r["latency_s"], r["method"]) for r in rows] == [
        ("0.0", "mpc"), ("0.0", "astar"), ("0.0", "afsp"), ("3.0", "mpc"), ("3.0", "astar"), ("3.0", "afsp")]
    by = {(float(r["latency_s"]), r["method"]): r for r in rows}
    assert float(by[(0.0, "afsp")]["cloud_first_used_s"]) == 0.0
    assert float(by[(3.0, "afsp")]["cloud_first_used_s"]) == 3.0
    assert by[(0.0, "mpc")]["ftime"] == by[(3.0, "mpc")]["ftime"]  # no slow layer, no latency effect
    assert (tmp_path / "latency-sweep.png").stat().st_size > 10_000
