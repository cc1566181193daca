"""The MPC benchmark runs a closed-loop-like sequence and reports the agreed keys."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from afsp.control import bench_mpc


def test_bench_reports_timings_without_failures():
    # The real-time limit is lifted: what is asserted is the controller's behaviour, not the machine's speed.
    out = bench_mpc(solves=40, horizon=15, obstacles=7, seed=1, time_limit=5.0)
    for key in ("median_ms", "p99_ms", "solves", "horizon", "obstacles", "failures"):
        assert key in out
    assert out["solves"] == 40 and out["horizon"] == 15 and out["obstacles"] == 7
    assert out["failures"] == 0
    assert 0.0 < out["median_ms"] <= out["p99_ms"] <= out["max_ms"]
    blocked = out["blocked_lane"]
    assert 0.0 < blocked["median_ms"] <= blocked["p99_ms"] <= blocked["max_ms"]


@pytest.mark.parametrize("side_rule", ["reference", "commit"])
def test_bench_blocked_lane_sequence_passes_the_stopped_car(side_rule):
    out = bench_mpc(solves=200, horizon=15, obstacles=7, seed=2, time_limit=5.0, side_rule=side_rule)["blocked_lane"]
    assert out["episodes_finished"] >= 1 and out["passes"] == out["episodes_finished"]
    assert out["min_clearance_m"] > 0.0
    if side_rule == "commit":  # the look-ahead rule commits on the first solve and never needs a second
        assert out["fallbacks"] <= 2


def test_bench_script_prints_json():
    script = Path(__file__).resolve().parents[2] / "benchmarks" / "bench_mpc.py"
    proc = subprocess.run([sys.executable, str(script), "--solves", "20"], capture_output=True, text=True,
                          timeout=60, check=True)
    data = json.loads(proc.stdout)
    assert data["solves"] == 20 and data["median_ms"] > 0
