"""Experiment 3: closed-loop comparison of MPC, A*-MPC and AFSP on paper-s1/s2/s3 (DESIGN §6, §7).

Every run is independent (its own simulator and seed), so the sweep fans out over worker processes. Each run
writes one record (JSON line); the sweep writes a CSV of all runs, the table of mean ± std, the average
relative change of AFSP against MPC and A* next to the paper's, and the figures.
"""

from __future__ import annotations

import csv
import json
import math
import os
import statistics
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from afsp.experiments.metrics import METRIC_KEYS, run_record
from afsp.runtime import RunConfig, run_closed_loop
from afsp.scenario import load_scenario

SCENARIOS = ("paper-s1", "paper-s2", "paper-s3")
METHOD_ORDER = ("mpc", "astar", "afsp")
METHOD_LABEL = {"mpc": "MPC", "astar": "A*", "afsp": "AFSP"}

PAPER_TABLE: dict[tuple[str, str], dict[str, float]] = {
    ("paper-s1", "mpc"): {"ftime": 17.04, "tlen": 85.96, "avg_ld": 2.00, "svar": 3.01, "mlat": 6.30},
    ("paper-s1", "astar"): {"ftime": 17.26, "tlen": 85.91, "avg_ld": 1.92, "svar": 2.13, "mlat": 6.22},
    ("paper-s1", "afsp"): {"ftime": 14.85, "tlen": 84.21, "avg_ld": 1.21, "svar": 1.56, "mlat": 3.72},
    ("paper-s2", "mpc"): {"ftime": 16.80, "tlen": 85.70, "avg_ld": 1.89, "svar": 2.81, "mlat": 6.26},
    ("paper-s2", "astar"): {"ftime": 16.63, "tlen": 83.57, "avg_ld": 0.98, "svar": 1.55, "mlat": 4.17},
    ("paper-s2", "afsp"): {"ftime": 15.02, "tlen": 83.86, "avg_ld": 1.01, "svar": 1.30, "mlat": 3.23},
    ("paper-s3", "mpc"): {"ftime": 16.90, "tlen": 85.54, "avg_ld": 1.77, "svar": 2.70, "mlat": 6.25},
    ("paper-s3", "astar"): {"ftime": 16.62, "tlen": 85.49, "avg_ld": 1.70, "svar": 2.46, "mlat": 5.92},
    ("paper-s3", "afsp"): {"ftime": 14.73, "tlen": 83.72, "avg_ld": 1.02, "svar": 1.48, "mlat": 3.42},
}
"""The paper's Experiment-3 table (CARLA, 10 runs each)."""


@dataclass(frozen=True)
class RunSpec:
    scenario: str
    method: str
    seed: int
    config: RunConfig
    keep_trajectory: bool = False


def run_spec(spec: RunSpec) -> dict:
    """One run in a worker: the run record, plus the driven path when asked (for the figures)."""
    trace = run_closed_loop(load_scenario(spec.scenario), replace(spec.config, method=spec.method, seed=spec.seed))
    record = run_record(trace)
    if spec.keep_trajectory:
        record["trajectory"] = np.round(trace.states[:, :2], 3).tolist()
        if trace.plan is not None and trace.plan.reference is not None:
            record["reference_xy"] = np.round(trace.plan.reference.samples[::2, :2], 3).tolist()
    return record


@dataclass
class Exp3Result:
    records: list[dict]
    summary: list[dict]
    relative: dict
    wall_s: float
    sim_s: float
    files: dict[str, str] = field(default_factory=dict)

    @property
    def real_time_factor(self) -> float:
        return self.sim_s / self.wall_s if self.wall_s > 0 else math.inf

    def to_json(self) -> dict:
        return {"summary": self.summary, "relative": self.relative, "runs": len(self.records),
                "wall_s": self.wall_s, "sim_s": self.sim_s, "real_time_factor": self.real_time_factor,
                "files": self.files}


def _mean_std(values: Sequence[float]) -> tuple[float | None, float | None]:
    clean = [v for v in values if v is not None]
    if not clean:
        return None, None
    return statistics.fmean(clean), (statistics.stdev(clean) if len(clean) > 1 else 0.0)


def summarize(records: Sequence[dict]) -> list[dict]:
    """Mean ± std of each metric per scenario and method, over successful runs for FTime."""
    rows = []
    for scenario in dict.fromkeys(r["scenario"] for r in records):
        for method in METHOD_ORDER:
            group = [r for r in records if r["scenario"] == scenario and r["method"] == method]
            if not group:
                continue
            row = {"scenario": scenario, "method": method, "runs": len(group),
                   "success": sum(r["success"] for r in group), "collisions": sum(r["collisions"] for r in group)}
            for key in METRIC_KEYS:
                mean, std = _mean_std([r[key] for r in group])
                row[key], row[f"{key}_std"] = mean, std
            row["paper"] = PAPER_TABLE.get((scenario, method))
            rows.append(row)
    return rows


def relative_changes(summary: Sequence[dict]) -> dict:
    """Average relative change [%] of AFSP's FTime and MLat against MPC and A*, ours and the paper's."""
    def by(table: dict, scenario: str, method: str, key: str) -> float | None:
        return table.get((scenario, method), {}).get(key)

    ours = {(r["scenario"], r["method"]): r for r in summary}
    result: dict[str, dict[str, float | None]] = {}
    for baseline in ("mpc", "astar"):
        for key in ("ftime", "mlat"):
            changes, paper_changes = [], []
            for scenario in dict.fromkeys(r["scenario"] for r in summary):
                a, b = by(ours, scenario, "afsp", key), by(ours, scenario, baseline, key)
                if a is not None and b:
                    changes.append(100.0 * (a - b) / b)
                pa, pb = by(PAPER_TABLE, scenario, "afsp", key), by(PAPER_TABLE, scenario, baseline, key)
                if pa is not None and pb:
                    paper_changes.append(100.0 * (pa - pb) / pb)
            result[f"afsp_vs_{baseline}_{key}"] = {
                "ours_pct": statistics.fmean(changes) if changes else None,
                "paper_pct": statistics.fmean(paper_changes) if paper_changes else None,
            }
    return result


def run_exp3(
    scenarios: Sequence[str] = SCENARIOS,
    methods: Sequence[str] = METHOD_ORDER,
    repeats: int = 10,
    config: RunConfig = RunConfig(),
    workers: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> Exp3Result:
    """Run the sweep. ``workers`` defaults to the CPU count; 1 runs in this process."""
    specs = [RunSpec(s, m, seed, config, keep_trajectory=seed == 0)
             for s in scenarios for m in methods for seed in range(repeats)]
    for name in dict.fromkeys(scenarios):
        load_scenario(name)  # fail fast on a bad name, before starting workers
    workers = workers or os.cpu_count() or 1
    started = time.perf_counter()
    records: list[dict] = []
    if workers == 1:
        for spec in specs:
            records.append(run_spec(spec))
            if progress:
                progress(len(records), len(specs))
    else:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            for record in pool.map(run_spec, specs):
                records.append(record)
                if progress:
                    progress(len(records), len(specs))
    wall = time.perf_counter() - started
    summary = summarize(records)
    return Exp3Result(records, summary, relative_changes(summary), wall, sum(r["sim_time"] for r in records))


def write_outputs(result: Exp3Result, out: Path) -> dict[str, str]:
    """runs.jsonl, runs.csv, summary.json and the figures."""
    from afsp.experiments.plots import save_bar_plots, save_trajectory_figure

    out.mkdir(parents=True, exist_ok=True)
    files: dict[str, str] = {}
    jsonl = out / "runs.jsonl"
    with jsonl.open("w", encoding="utf-8") as handle:
        for record in result.records:
            handle.write(json.dumps({k: v for k, v in record.items() if k not in ("trajectory", "reference_xy")})
                         + "\n")
    files["runs_jsonl"] = str(jsonl)
    columns = ["scenario", "method", "seed", "success", "collisions", *METRIC_KEYS, "min_clearance",
               "mpc_ms_median", "mpc_ms_p99", "missed_deadlines", "mpc_fallbacks", "steps", "wall_s"]
    table = out / "runs.csv"
    with table.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=columns, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(result.records)
    files["runs_csv"] = str(table)
    for scenario in dict.fromkeys(r["scenario"] for r in result.records):
        runs = [r for r in result.records if r["scenario"] == scenario and "trajectory" in r]
        if runs:
            path = save_trajectory_figure(out / f"trajectories-{scenario}.png", load_scenario(scenario), runs)
            files[f"trajectories_{scenario}"] = str(path)
    files.update(save_bar_plots(out, result.summary))
    result.files = files
    (out / "summary.json").write_text(json.dumps(result.to_json(), indent=2) + "\n", encoding="utf-8")
    files["summary_json"] = str(out / "summary.json")
    return files
