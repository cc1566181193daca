"""Experiment 3: closed-loop comparison of MPC, A*-MPC and AFSP on paper-s1/s2/s3 (DESIGN §6, §7).

Experiment 3 is a suite (:mod:`afsp.suite`, docs/suite.md): the ``static`` family at level 0 on fixed
scenarios, every stack, seeds 0..R-1, run by the suite's engine (a local process pool or Ray) into a suite
folder (``runs.jsonl`` journal, ``runs.parquet``), so an interrupted Exp 3 resumes. From the rows of this
configuration it writes a CSV of all runs, the table of mean ± std, the average relative change of AFSP
against MPC and A* next to the paper's, and the figures.

The latency sweep (:func:`run_latency_sweep`) is the suite's ``latency`` family at the sweep's levels on the
same scenarios: a fixed slow-layer latency L per job (each stack's cloud reference is usable only from request
time + L), reported as FTime, MLat and collisions against L. The MPC stack has no slow layer, so its runs are
made once (at the first L) and listed under every L.
"""

from __future__ import annotations

import csv
import json
import math
import statistics
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from afsp.experiments.metrics import FAILURES, METRIC_KEYS
from afsp.runtime import RunConfig
from afsp.safe_names import file_stem
from afsp.scenario import Scenario, load_scenario
from afsp.stacks import BUILTIN_STACKS, has_slow_work
from afsp.suite import RunKey, RunSettings, SuiteResult, SuiteSpec, read_rows, run_suite
from afsp.suite.store import JOURNAL, TABLE, Journal, done_keys, write_table

SCENARIOS = ("paper-s1", "paper-s2", "paper-s3")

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


@dataclass
class Exp3Result:
    records: list[dict]
    summary: list[dict]
    relative: dict
    wall_s: float
    sim_s: float
    files: dict[str, str] = field(default_factory=dict)
    scenarios: dict[str, Scenario] = field(default_factory=dict)
    """The scenarios run, by the name their records carry (a file's ``name``, not its path)."""
    suite: SuiteResult | None = None
    """What the suite engine did: runs made now and runs found in the folder (a resumed Exp 3)."""

    @property
    def real_time_factor(self) -> float:
        return self.sim_s / self.wall_s if self.wall_s > 0 else math.inf

    def to_json(self) -> dict:
        return {"summary": self.summary, "relative": self.relative, "runs": len(self.records),
                "wall_s": self.wall_s, "sim_s": self.sim_s, "real_time_factor": self.real_time_factor,
                "suite": _suite_json(self.suite), "files": self.files}


def _suite_json(result: SuiteResult | None) -> dict | None:
    if result is None:
        return None
    return {k: v for k, v in result.to_json().items() if k in ("total", "new", "skipped", "engine", "failures",
                                                               "worker_retries", "files")}


def _mean_std(values: Sequence[float]) -> tuple[float | None, float | None]:
    clean = [v for v in values if v is not None]
    if not clean:
        return None, None
    return statistics.fmean(clean), (statistics.stdev(clean) if len(clean) > 1 else 0.0)


def stack_order(records: Sequence[dict]) -> list[str]:
    """The stacks of ``records``: the built-ins in their usual order, then the user's in order of appearance."""
    seen = list(dict.fromkeys(r["method"] for r in records))
    return [m for m in BUILTIN_STACKS if m in seen] + [m for m in seen if m not in BUILTIN_STACKS]


def summarize(records: Sequence[dict]) -> list[dict]:
    """Mean ± std of each metric per scenario and method, over successful runs for FTime."""
    rows = []
    for scenario in dict.fromkeys(r["scenario"] for r in records):
        for method in stack_order(records):
            group = [r for r in records if r["scenario"] == scenario and r["method"] == method]
            if not group:
                continue
            # A run that raised or whose worker died is a failure of its own kind, listed when it happens.
            kinds = list(FAILURES) + sorted({r["failure"] for r in group if r.get("failure")} - set(FAILURES))
            row = {"scenario": scenario, "method": method, "runs": len(group),
                   "success": sum(r["success"] for r in group), "collisions": sum(r["collisions"] for r in group),
                   "failures": {kind: sum(r.get("failure") == kind for r in group) for kind in kinds}}
            for key in METRIC_KEYS:
                mean, std = _mean_std([r.get(key) for r in group])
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


def exp3_spec(scenarios: Sequence[str] = SCENARIOS, methods: Sequence[str] = BUILTIN_STACKS, repeats: int = 10,
              config: RunConfig = RunConfig(), latencies: Sequence[float] | None = None) -> SuiteSpec:
    """Exp 3 as a suite: the ``static`` family on ``scenarios`` (or, with ``latencies``, the ``latency`` family
    at those levels, stacks without slow work at the first only), ``config`` driven by every stack."""
    settings = RunSettings.of_config(config, scenarios=tuple(dict.fromkeys(scenarios)), keep_paths=latencies is None)
    common = {"stacks": tuple(dict.fromkeys(methods)), "scenes": len(settings.scenarios), "repeats": repeats,
              "settings": settings}
    if latencies is None:
        return SuiteSpec(families=("static",), **common)
    levels = tuple(dict.fromkeys(float(v) for v in latencies))
    return SuiteSpec(families=("latency",), levels=(("latency", levels),),
                     level_free=tuple(m for m in methods if not has_slow_work(m)), **common)


@dataclass
class _Made:
    records: list[dict]
    suite: SuiteResult
    new_sim_s: float


def _run(spec: SuiteSpec, out: Path | None, engine: str, workers: int | None, address: str | None,
         progress: Callable[[int, int], None] | None, command: Sequence[str]) -> _Made:
    """The runs of ``spec`` missing from ``out`` on the engine, then ``spec``'s rows in key order (a folder can
    hold rows of other settings too; they are left out)."""
    if spec.settings.simulator == "carla":
        if engine != "local":
            raise ValueError("--engine: the carla simulator drives one synchronous world; use --engine local")
        workers = 1  # every worker would drive the same synchronous CARLA world
    with tempfile.TemporaryDirectory(prefix="afsp-exp3-") as scratch:
        folder = Path(out) if out is not None else Path(scratch)
        before = {RunKey.of(r) for r in read_rows(folder)}
        suite = run_suite(spec, folder, engine=engine, workers=workers, address=address,
                          command=command, progress=progress)
        rows = {RunKey.of(r): r for r in read_rows(folder)}
    keys = spec.keys()
    records = [_named(rows[key], spec.settings) for key in keys]
    return _Made(records, suite, sum(rows[key].get("sim_time") or 0.0 for key in keys if key not in before))


def _named(row: dict, settings: RunSettings) -> dict:
    """A row as the tables read it. A run that raised (or whose worker died) has no record, only its key and
    ``error``: it is named as a record would be, so the table counts it as a failure of its own kind."""
    if "scenario" in row:
        return row
    return {**row, "scenario": settings.start_scene(row["scene_seed"]).name, "method": row["stack"],
            "seed": row["run_seed"], "sim_time": 0.0}


def run_exp3(
    scenarios: Sequence[str] = SCENARIOS,
    methods: Sequence[str] = BUILTIN_STACKS,
    repeats: int = 10,
    config: RunConfig = RunConfig(),
    workers: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    *,
    out: Path | None = None,
    engine: str = "local",
    address: str | None = None,
    command: Sequence[str] = (),
) -> Exp3Result:
    """Run Exp 3 as a suite into the folder ``out`` (None: a temporary one), resuming what it holds.
    ``workers`` defaults to the CPU count; 1 runs in this process. ``wall_s`` and ``sim_s`` cover the runs made
    now; ``command`` is the command line recorded in the folder's ``suite.json``."""
    loaded = load_distinct(scenarios)  # fails fast, before starting workers
    made = _run(exp3_spec(scenarios, methods, repeats, config), out, engine, workers, address, progress, command)
    summary = summarize(made.records)
    return Exp3Result(made.records, summary, relative_changes(summary), made.suite.wall_s, made.new_sim_s,
                      scenarios=loaded, suite=made.suite)


def load_distinct(sources: Sequence[str]) -> dict[str, Scenario]:
    """Built-in names or YAML paths → {scenario name: scenario}; two sources with one name are refused, since
    records, tables and figures are keyed by the name."""
    loaded: dict[str, Scenario] = {}
    origin: dict[str, str] = {}
    for source in dict.fromkeys(sources):
        scenario = load_scenario(source)
        if scenario.name in loaded:
            raise ValueError(f"--scenarios: {origin[scenario.name]} and {source} are both named "
                             f"{scenario.name!r}; give each scenario its own name")
        loaded[scenario.name], origin[scenario.name] = scenario, source
    return loaded


@dataclass
class SweepResult:
    """The latency sweep: every run's record, summaries per (L, stack) and per (L, scenario, stack)."""

    latencies: tuple[float, ...]
    records: list[dict]
    rows: list[dict]
    by_scenario: list[dict]
    wall_s: float
    files: dict[str, str] = field(default_factory=dict)

    def to_json(self) -> dict:
        return {"latencies_s": list(self.latencies), "runs": len(self.records), "rows": self.rows,
                "by_scenario": self.by_scenario, "wall_s": self.wall_s, "files": self.files}


def _sweep_row(group: Sequence[dict], **keys: object) -> dict:
    row: dict = dict(keys)
    row.update({"runs": len(group), "success": sum(r["success"] for r in group),
                "collisions": sum(r["collisions"] for r in group)})
    for key in ("ftime", "mlat", "avg_ld", "z_mean", "cloud_first_used_s", "reference_age_max_s"):
        values = [r.get(key) for r in group if not (key == "ftime" and not r["success"])]
        row[key], row[f"{key}_std"] = _mean_std(values)
    row["faults"] = sum(r.get("faults_total") or 0 for r in group)
    return row


def summarize_sweep(records: Sequence[dict]) -> tuple[list[dict], list[dict]]:
    """Rows per (L, method) over all scenarios, and per (L, scenario, method)."""
    rows, by_scenario = [], []
    for latency in sorted(dict.fromkeys(r["latency_s"] for r in records)):
        for method in stack_order(records):
            group = [r for r in records if r["latency_s"] == latency and r["method"] == method]
            if group:
                rows.append(_sweep_row(group, latency_s=latency, method=method))
            for scenario in dict.fromkeys(r["scenario"] for r in group):
                sub = [r for r in group if r["scenario"] == scenario]
                by_scenario.append(_sweep_row(sub, latency_s=latency, scenario=scenario, method=method))
    return rows, by_scenario


def run_latency_sweep(
    latencies: Sequence[float],
    scenarios: Sequence[str] = SCENARIOS,
    methods: Sequence[str] = BUILTIN_STACKS,
    repeats: int = 10,
    config: RunConfig = RunConfig(),
    workers: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    *,
    out: Path | None = None,
    engine: str = "local",
    address: str | None = None,
    command: Sequence[str] = (),
) -> SweepResult:
    """Experiment 3 at each fixed slow-layer latency L [s] (module docstring), as a suite into ``out``. The
    sweep's L replaces the config's latency model; its faults and other runtime options stay."""
    load_distinct(scenarios)
    spec = exp3_spec(scenarios, methods, repeats, config, latencies)
    made = _run(spec, out, engine, workers, address, progress, command)
    levels = spec.family_levels("latency")
    records = [{**row, "latency_s": row["level"]} for row in made.records]
    # A stack without slow work (pure MPC) drives the same run at every L: its rows stand for every L.
    records.extend({**row, "latency_s": level} for row in made.records if row["stack"] in spec.level_free
                   for level in levels[1:])
    rows, by_scenario = summarize_sweep(records)
    return SweepResult(levels, records, rows, by_scenario, made.suite.wall_s)


def store_rows(records: Sequence[dict], out: Path) -> dict[str, str]:
    """Make ``out`` the suite folder of ``records``: its journal gets the rows it lacks (none when the runs were
    made there) and its table is rebuilt then."""
    out.mkdir(parents=True, exist_ok=True)
    have = done_keys(out)
    missing = []
    for row in records:
        key = RunKey.of(row)
        if key not in have:  # once per key: a sweep lists each MPC row under every L
            have.add(key)
            missing.append(row)
    if missing:
        with Journal(out) as journal:
            for row in missing:
                journal.write(row)
    if missing or not (out / TABLE).exists():
        write_table(out)
    return {"runs_jsonl": str(out / JOURNAL), "runs_parquet": str(out / TABLE)}


def write_sweep_outputs(result: SweepResult, out: Path) -> dict[str, str]:
    """sweep-runs.jsonl (every run under each L it stands for), sweep.csv (one row per L and stack), sweep.json
    and latency-sweep.png (runs.jsonl and runs.parquet: :func:`store_rows`)."""
    from afsp.experiments.timeline import save_latency_sweep_plot

    files = store_rows(result.records, out)
    with (out / "sweep-runs.jsonl").open("w", encoding="utf-8") as handle:
        for record in result.records:
            handle.write(json.dumps(record) + "\n")
    files["sweep_runs_jsonl"] = str(out / "sweep-runs.jsonl")
    columns = ["latency_s", "method", "runs", "success", "collisions", "ftime", "ftime_std", "mlat", "mlat_std",
               "avg_ld", "z_mean", "cloud_first_used_s", "reference_age_max_s", "faults"]
    with (out / "sweep.csv").open("w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=columns, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(result.rows)
    files["sweep_csv"] = str(out / "sweep.csv")
    files["plot"] = str(save_latency_sweep_plot(out / "latency-sweep.png", result.rows))
    result.files = files
    (out / "sweep.json").write_text(json.dumps(result.to_json(), indent=2) + "\n", encoding="utf-8")
    files["sweep_json"] = str(out / "sweep.json")
    return files


def write_outputs(result: Exp3Result, out: Path) -> dict[str, str]:
    """runs.csv, summary.json and the figures (runs.jsonl and runs.parquet: :func:`store_rows`)."""
    from afsp.experiments.plots import save_bar_plots, save_trajectory_figure

    files = store_rows(result.records, out)
    columns = ["scenario", "method", "seed", "success", "failure", "collisions", *METRIC_KEYS, "min_clearance",
               "mpc_ms_median", "mpc_ms_p99", "missed_deadlines", "mpc_fallbacks", "steps", "wall_s", "latency",
               "z_mean", "cloud_first_used_s", "reference_age_max_s", "uplink_bytes", "jpeg_bytes_per_decision",
               "invalid_llm_answers", "fallbacks", "refine_trials"]
    table = out / "runs.csv"
    with table.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=columns, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(result.records)
    files["runs_csv"] = str(table)
    for scenario in dict.fromkeys(r["scenario"] for r in result.records):
        runs = [r for r in result.records if r["scenario"] == scenario and "trajectory" in r]
        if runs:
            world = result.scenarios.get(scenario) or load_scenario(scenario)
            path = save_trajectory_figure(out / f"trajectories-{file_stem(scenario)}.png", world, runs)
            files[f"trajectories_{scenario}"] = str(path)
    files.update(save_bar_plots(out, result.summary))
    result.files = files
    (out / "summary.json").write_text(json.dumps(result.to_json(), indent=2) + "\n", encoding="utf-8")
    files["summary_json"] = str(out / "summary.json")
    return files
