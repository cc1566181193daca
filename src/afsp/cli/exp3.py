"""``afsp exp3`` and ``afsp demo``: the closed-loop comparison of MPC, A*-MPC and AFSP."""

from __future__ import annotations

import sys
from pathlib import Path

import typer
from rich.console import Console
from rich.table import Table

from afsp.cli.app import UsageError, app, ensure_out_dir, print_json, user_errors
from afsp.cli.options import (
    ASTAR_HEURISTIC_HELP,
    MPC_SIDE_HELP,
    PLANNER_MOVES_HELP,
    mpc_config,
    parse_latencies,
    parse_methods,
    runtime_config,
    stack_config,
)
from afsp.cli.paths import check_out_dir
from afsp.cli.progress import progress
from afsp.experiments.exp3 import (
    SCENARIOS,
    Exp3Result,
    SweepResult,
    exp3_spec,
    run_exp3,
    run_latency_sweep,
    write_outputs,
    write_sweep_outputs,
)
from afsp.runtime import RunConfig
from afsp.stacks import stack_label
from afsp.suite.engine import ENGINES, ray_module

console = Console(stderr=True)


def _fmt(mean: float | None, std: float | None) -> str:
    return "-" if mean is None else f"{mean:.2f} ± {std:.2f}"


def print_exp3(result: Exp3Result) -> None:
    out = Console(width=140)
    table = Table(title=f"Experiment 3 ({len(result.records)} runs; paper's value in brackets)")
    for column in ("scenario", "method", "success", "failures", "FTime s", "TLen m", "AvgLD m", "SVar m/s",
                   "MLat m"):
        table.add_column(column)
    for row in result.summary:
        paper = row.get("paper") or {}
        cells = [f"{_fmt(row[k], row[f'{k}_std'])} [{paper[k]:.2f}]" if k in paper else _fmt(row[k], row[f"{k}_std"])
                 for k in ("ftime", "tlen", "avg_ld", "svar", "mlat")]
        failures = ", ".join(f"{kind} {n}" for kind, n in row["failures"].items() if n) or "-"
        table.add_row(row["scenario"], stack_label(row["method"]), f"{row['success']}/{row['runs']}", failures,
                      *cells)
    out.print(table)
    out.print("Means over all runs; FTime over successful runs only. Failures: collision, stall (ended standing "
              "still), timeout (still moving at --max-time).")
    for name, change in result.relative.items():
        ours = "-" if change["ours_pct"] is None else f"{change['ours_pct']:+.1f} %"
        paper = "-" if change["paper_pct"] is None else f"{change['paper_pct']:+.1f} %"
        out.print(f"{name.replace('_', ' ')}: ours {ours}, paper {paper}")
    if result.suite is None or result.suite.new:
        out.print(f"wall time {result.wall_s:.1f} s for {result.sim_s:.0f} s simulated "
                  f"(real-time factor {result.real_time_factor:.0f}x)")
    errors = [r for r in result.records if r.get("error")]
    if errors:
        out.print(f"{len(errors)} runs raised or lost their worker (failure 'error' / 'worker-died'); the first: "
                  f"{errors[0]['error'].splitlines()[0][:300]}")
    if result.suite is not None and result.suite.skipped:
        made = "the wall time covers the runs made now" if result.suite.new else "no run was made"
        out.print(f"{result.suite.skipped} of the {len(result.records)} runs were already in the folder (resumed); "
                  f"{made}")


def print_sweep(result: SweepResult) -> None:
    out = Console(width=140)
    table = Table(title=f"Experiment 3 against slow-layer latency ({len(result.records)} runs; mean over scenarios)")
    for column in ("L s", "method", "success", "coll.", "FTime s", "MLat m", "z mean", "cloud from s"):
        table.add_column(column)
    for row in result.rows:
        first = "-" if row["cloud_first_used_s"] is None else f"{row['cloud_first_used_s']:.2f}"
        table.add_row(f"{row['latency_s']:g}", stack_label(row["method"]), f"{row['success']}/{row['runs']}",
                      str(row["collisions"]), _fmt(row["ftime"], row["ftime_std"]), _fmt(row["mlat"], row["mlat_std"]),
                      f"{row['z_mean']:.2f}", first)
    out.print(table)
    out.print(f"wall time {result.wall_s:.1f} s")


@app.command()
@user_errors
def exp3(
    repeats: int = typer.Option(10, "--repeats", min=1, help="Runs per scenario and method (seeds 0..N-1)."),
    scenarios: str = typer.Option(",".join(SCENARIOS), "--scenarios", help="Comma-separated scenarios."),
    methods: str = typer.Option("mpc,astar,afsp", "--methods", help="Comma-separated stacks: mpc, astar, afsp or "
                                "module:ClassName (your own; importable in the worker processes too)."),
    workers: int = typer.Option(0, "--workers", min=0, help="Worker processes / local Ray CPUs (0: one per CPU)."),
    sim: str = typer.Option("highway", "--sim", help="Simulator backend: highway (default), kinematic, carla "
                              "(one worker) or module:ClassName (your own)."),
    guide: str | None = typer.Option(None, "--guide", help="Fixed directives for afsp (default: the scenario's)."),
    decider: str = typer.Option("rules", "--decider", help="Where afsp's directives come from: rules (default), "
                                "scenario (the file's guide), openai, replay."),
    base_url: str | None = typer.Option(None, "--base-url", help="OpenAI-compatible server for --decider openai."),
    model: str | None = typer.Option(None, "--model", help="Model name for --decider openai/replay."),
    cassette: str | None = typer.Option(None, "--cassette", help="Recorded answers for --decider replay."),
    theta: str | None = typer.Option(None, "--theta", help="C_CORR,C_DELAY,C_WRONG,C_OVER for afsp."),
    latency: str = typer.Option("zero", "--latency", help="Slow-layer latency: zero (the paper's setting: the "
                                "reference is ready at the start), paper (4.13 s mean LLM latency), measured "
                                "(real call times) or seconds."),
    latency_sweep: str | None = typer.Option(None, "--latency-sweep", help="Run the experiment at each fixed "
                                             "slow-layer latency, e.g. 0,1,2,4,8 [s] (overrides --latency)."),
    slow_delay: float = typer.Option(0.0, "--slow-delay", min=0.0, help="Extra fixed delay per slow call [s]."),
    fault: str | None = typer.Option(None, "--fault", help="Inject faults: KIND[:P],... (timeout, drop, garbage, "
                                     "planner-fail)."),
    refine: bool = typer.Option(True, "--refine/--no-refine", help="Refine theta in afsp's slow layer."),
    jpeg: bool = typer.Option(True, "--jpeg/--no-jpeg", help="Record the JPEG size of each decision's front frame."),
    mpc_side: str = typer.Option("reference", "--mpc-side", help=MPC_SIDE_HELP),
    astar_heuristic: str = typer.Option("plain", "--astar-heuristic", help=ASTAR_HEURISTIC_HELP),
    planner_moves: str = typer.Option("drivable", "--planner-moves", help=PLANNER_MOVES_HELP),
    engine: str = typer.Option("local", "--engine", help="local (a process pool) or ray (needs the [ray] extra)."),
    address: str | None = typer.Option(None, "--address", help="Ray cluster to join with --engine ray (e.g. auto); "
                                       "default: start a local Ray instance."),
    out: Path = typer.Option(Path("afsp-out/exp3"), "--out", help="Suite folder for the runs (runs.jsonl, "
                             "runs.parquet; a rerun resumes), CSV, table and figures."),
    json_out: bool = typer.Option(False, "--json", help="Print the summary as JSON."),
) -> None:
    """Run MPC, A*-MPC and AFSP on the paper's three scenarios; print the paper's table and write the plots."""
    check_out_dir(out)  # now, not after a sweep of minutes
    config = RunConfig(stack=stack_config("afsp", theta=theta, guide=guide, decider=decider, base_url=base_url,
                                          model=model, cassette=cassette, refine=refine,
                                          astar_heuristic=astar_heuristic, planner_moves=planner_moves),
                       simulator=sim, mpc=mpc_config(mpc_side),
                       runtime=runtime_config(latency=latency, slow_delay=slow_delay, fault=fault, jpeg_compare=jpeg))
    names = [s.strip() for s in scenarios.split(",") if s.strip()]
    stacks = parse_methods(methods)
    latencies = parse_latencies(latency_sweep) if latency_sweep is not None else None
    if engine not in ENGINES:
        raise UsageError(f"--engine: expected one of {', '.join(ENGINES)}, got {engine!r}")
    if address and engine != "ray":
        raise UsageError("--address: only with --engine ray")
    if engine == "ray":
        ray_module()  # the missing extra is one line before anything starts
    total = exp3_spec(names, stacks, repeats, config, latencies).total
    folder = ensure_out_dir(out)  # the suite folder: an interrupted exp3 rerun with the same options resumes
    run = {"workers": workers or None, "out": folder, "engine": engine, "address": address,
           "command": ["afsp", *sys.argv[1:]]}
    with progress("exp3", total, "runs", transient=json_out, console=console) as tick:
        if latencies:
            sweep = run_latency_sweep(latencies, names, stacks, repeats, config, progress=tick, **run)
        else:
            result = run_exp3(names, stacks, repeats, config, progress=tick, **run)
    if latencies:
        write_sweep_outputs(sweep, folder)
        if json_out:
            print_json(sweep.to_json())
            return
        print_sweep(sweep)
        typer.echo(f"wrote {out}/runs.jsonl, runs.parquet, sweep-runs.jsonl, sweep.csv, sweep.json and "
                   "latency-sweep.png")
        return
    write_outputs(result, folder)
    if json_out:
        print_json(result.to_json())
        return
    print_exp3(result)
    typer.echo(f"wrote {out}/runs.jsonl, runs.parquet, runs.csv, summary.json and figures")


@app.command()
@user_errors
def demo(
    out: Path = typer.Option(Path("afsp-demo"), "--out", help="Directory for the figure and the AFSP GIF."),
    scenario: str = typer.Option("paper-s1", "--scenario", "-s", help="Scenario to drive."),
    seed: int = typer.Option(0, "--seed", min=0, help="Seed of the runs."),
    mpc_side: str = typer.Option("reference", "--mpc-side", help=MPC_SIDE_HELP),
    astar_heuristic: str = typer.Option("plain", "--astar-heuristic", help=ASTAR_HEURISTIC_HELP),
    planner_moves: str = typer.Option("drivable", "--planner-moves", help=PLANNER_MOVES_HELP),
    json_out: bool = typer.Option(False, "--json", help="Print the three run records as JSON."),
) -> None:
    """MPC, A*-MPC and AFSP on paper-s1 with the embedded defaults: records side by side, a figure and a GIF."""
    from afsp.experiments.demo import run_demo

    check_out_dir(out)
    config = RunConfig(stack=stack_config(astar_heuristic=astar_heuristic, planner_moves=planner_moves),
                       mpc=mpc_config(mpc_side))
    result = run_demo(ensure_out_dir(out), scenario, seed, config)
    if json_out:
        print_json(result)
        return
    table = Table(title=f"AFSP demo on {scenario} (highway-env, seed {seed})")
    table.add_column("metric")
    for record in result["records"]:
        table.add_column(stack_label(record["method"]))
    for key in ("success", "collisions", "ftime", "tlen", "avg_ld", "svar", "mlat", "min_clearance",
                "mpc_ms_median", "mpc_ms_p99", "missed_deadlines", "steps"):
        table.add_row(key, *[f"{r[key]:.2f}" if isinstance(r[key], float) else str(r[key])
                             for r in result["records"]])
    Console(width=120).print(table)
    for path in result["files"].values():
        typer.echo(f"wrote {path}")
