"""``afsp bench planner|mpc|closed-loop``: measured speed, medians and ratios from one run."""

from __future__ import annotations

import typer
from rich.console import Console
from rich.table import Table

from afsp.cli.app import app, print_json, user_errors
from afsp.cli.options import MPC_SIDE_HELP, MPC_SOLVER_HELP

bench_app = typer.Typer(help="Benchmarks (medians and ratios measured in one run).", no_args_is_help=True)
app.add_typer(bench_app, name="bench")


@bench_app.command("planner")
@user_errors
def bench_planner_command(
    repeats: int = typer.Option(300, "--repeats", min=5, help="Timed runs per planner on paper-s1."),
    repeats_large: int = typer.Option(20, "--repeats-large", min=3, help="Timed runs per planner on the 1 km case."),
    seed: int = typer.Option(0, "--seed", min=0, help="Seed of the generated 1 km road."),
    json_out: bool = typer.Option(False, "--json", help="Print machine-readable JSON."),
) -> None:
    """Semantic-Guided A*, vanilla A* and networkx's astar_path on paper-s1 and a 1 km x 6-lane road."""
    from afsp.planning.bench import bench_planner

    result = bench_planner(repeats, repeats_large, seed)
    if json_out:
        print_json(result)
        return
    table = Table(title="Planner benchmark (prebuilt grid, same weights and heuristic)")
    for column in ("case", "planner", "grid", "median ms", "p95 ms", "expansions", "cost"):
        table.add_column(column)
    for row in result["cases"]:
        table.add_row(row["case"], row["planner"], f"{row['rows']}x{row['lanes']}", f"{row['median_ms']:.3f}",
                      f"{row['p95_ms']:.3f}", str(row["expansions"] or "-"), f"{row['cost']:.2f}")
    console = Console(width=120)
    console.print(table)
    for case, ratio in result["ratios"].items():
        console.print(f"{case}: semantic/vanilla {ratio['semantic_over_vanilla']:.2f}x, "
                      f"vanilla/networkx {ratio['vanilla_over_networkx']:.2f}x")
    for name, met in result["targets"].items():
        console.print(f"target {name}: {'met' if met else 'NOT met'}")


@bench_app.command("mpc")
@user_errors
def bench_mpc_command(
    solves: int = typer.Option(500, "--solves", min=10, help="MPC solves to time."),
    horizon: int = typer.Option(15, "--horizon", min=2, help="Prediction horizon H."),
    obstacles: int = typer.Option(7, "--obstacles", min=0, help="Obstacles around the lane change."),
    mpc_side: str = typer.Option("reference", "--mpc-side", help=MPC_SIDE_HELP),
    mpc_solver: str = typer.Option("osqp", "--mpc-solver", help=MPC_SOLVER_HELP),
    seed: int = typer.Option(0, "--seed", min=0, help="Seed of the obstacle layout."),
    json_out: bool = typer.Option(False, "--json", help="Print machine-readable JSON."),
) -> None:
    """QP solve time of the LTV-MPC (OSQP, or PIQP with --mpc-solver piqp): a lane change among obstacles, a
    stopped car on the lane and moving traffic (a lead car to follow, cars passing from behind), each against the
    p99 <= 10 ms target."""
    from afsp.control import bench_mpc

    result = bench_mpc(solves=solves, horizon=horizon, obstacles=obstacles, seed=seed, side_rule=mpc_side,
                       qp_solver=mpc_solver)
    if json_out:
        print_json(result)
        return
    cases = {"lane change (static)": result, "blocked lane (static)": result["blocked_lane"],
             "traffic (moving)": result["traffic"]}
    table = Table(title=f"LTV-MPC, H = {horizon}, {solves} solves per case (QP time: data update + OSQP)")
    for column in ("case", "median ms", "p99 ms", "max ms", "fallbacks", "passed", "min clearance m",
                   "min headway s", "standstill s", "p99 <= 10 ms"):
        table.add_column(column)

    def num(value, fmt=".2f") -> str:
        return "-" if value is None else format(value, fmt)

    for name, case in cases.items():
        passed = f"{case['passes']}/{case['episodes_finished']}" if "passes" in case else "-"
        table.add_row(name, num(case["median_ms"], ".3f"), num(case["p99_ms"], ".3f"), num(case["max_ms"], ".3f"),
                      str(case["fallbacks"]), passed, num(case.get("min_clearance_m")),
                      num(case.get("min_time_headway_s")), num(case.get("standstill_s"), ".1f"),
                      "met" if case["p99_ms"] <= 10.0 else "NOT met")
    Console(width=160).print(table)
    typer.echo(f"{'wall_s':<24} {result['wall_s']:.3f}")


@bench_app.command("closed-loop")
@user_errors
def bench_closed_loop_command(
    repeats: int = typer.Option(10, "--repeats", min=1, help="Runs per scenario and method (10 = the full sweep)."),
    workers: int = typer.Option(0, "--workers", min=0, help="Worker processes (0: one per CPU)."),
    json_out: bool = typer.Option(False, "--json", help="Print machine-readable JSON."),
) -> None:
    """Wall time and real-time factor of the Experiment-3 sweep (3 scenarios x 3 stacks x repeats)."""
    import os

    from afsp.cli.progress import progress
    from afsp.experiments.exp3 import SCENARIOS, run_exp3
    from afsp.stacks import BUILTIN_STACKS

    total = len(SCENARIOS) * len(BUILTIN_STACKS) * repeats
    with progress("bench closed-loop", total, "runs", transient=json_out) as tick:
        result = run_exp3(repeats=repeats, workers=workers or None, progress=tick)
    data = {"runs": len(result.records), "workers": workers or os.cpu_count(), "wall_s": result.wall_s,
            "sim_s": result.sim_s, "real_time_factor": result.real_time_factor,
            "run_wall_s_median": sorted(r["wall_s"] for r in result.records)[len(result.records) // 2],
            "mpc_ms_median": sorted(r["mpc_ms_median"] or 0.0 for r in result.records)[len(result.records) // 2],
            "target_le_60s": result.wall_s <= 60.0}
    if json_out:
        print_json(data)
        return
    for key, value in data.items():
        typer.echo(f"{key:<20} {value:.3f}" if isinstance(value, float) else f"{key:<20} {value}")


@bench_app.command("suite")
@user_errors
def bench_suite_command(
    scenes: int = typer.Option(20, "--scenes", min=1, max=1000, help="Scenes of the static suite (x 3 stacks = runs)."),
    engines: str = typer.Option("local,ray", "--engines", help="Engines to compare: local, ray or both."),
    sim: str = typer.Option("highway", "--sim", help="Simulator: highway (paper-sized scenes), kinematic, ..."),
    workers: int = typer.Option(0, "--workers", min=0, help="Worker processes / Ray CPUs (0: one per CPU)."),
    address: str | None = typer.Option(None, "--address", help="Ray cluster to join (default: a local instance)."),
    profile: bool = typer.Option(False, "--profile", help="Instead: cProfile one 20-s AFSP run, time per part."),
    json_out: bool = typer.Option(False, "--json", help="Print machine-readable JSON."),
) -> None:
    """The same static suite (paper-sized scenes x MPC, A*, AFSP) on each engine: runs/s side by side."""
    from afsp.cli.progress import progress
    from afsp.suite.bench import bench_suite, profile_run
    from afsp.suite.engine import ENGINES, ray_module

    if profile:
        data = profile_run(simulator=sim)
        if json_out:
            print_json(data)
            return
        typer.echo(f"one {data['sim_time_s']:.1f} s run ({data['steps']} steps, {sim}): {data['total_s']:.1f} s "
                   f"profiled, cold first run {data['cold_run_s']:.1f} s, load average {data['load_avg_1min']:.1f}")
        for part, seconds in data["parts_s"].items():
            typer.echo(f"  {part:<66} {seconds:7.2f} s {data['parts_pct'][part]:5.1f} %")
        return
    names = tuple(dict.fromkeys(e.strip() for e in engines.split(",") if e.strip()))
    if not names or any(e not in ENGINES for e in names):
        raise ValueError(f"--engines: expected local, ray or local,ray, got {engines!r}")
    if "ray" in names:
        ray_module()
    with progress("bench suite", scenes * 3 * len(names), "runs", transient=json_out) as tick:
        done: dict[str, int] = {}

        def report(engine: str, count: int, total: int) -> None:
            done[engine] = count
            tick(sum(done.values()), scenes * 3 * len(names))

        data = bench_suite(names, scenes, sim, workers or None, address, progress=report)
    if json_out:
        print_json(data)
        return
    table = Table(title=f"Suite throughput: {data['suite']['runs']} static runs on {sim} "
                        f"({data['workers']} workers, load average {data['load_avg_1min']:.1f})")
    for column in ("engine", "runs", "wall s", "runs/s", "start-up s", "median run s"):
        table.add_column(column)
    for engine, row in data["engines"].items():
        table.add_row(engine, str(row["runs"]), f"{row['wall_s']:.1f}", f"{row['runs_per_s'] or 0:.2f}",
                      f"{row['init_s']:.1f}", f"{row['run_wall_s_median'] or 0:.2f}")
    Console(width=120).print(table)
    if "ray_over_local" in data:
        typer.echo(f"ray/local {data['ray_over_local']:.2f} (target >= 0.85: "
                   f"{'met' if data['target_ray_within_15pct_met'] else 'NOT met'}); rows equal: {data['rows_equal']}")
    met = "met" if data["target_runs_per_s_met"] else "NOT met"
    typer.echo(f"target >= {data['target_runs_per_s']:g} runs/s: {met}")
