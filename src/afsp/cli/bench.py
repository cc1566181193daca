"""``afsp bench planner|mpc|closed-loop``: measured speed, medians and ratios from one run."""

from __future__ import annotations

import typer
from rich.console import Console
from rich.table import Table

from afsp.cli.app import app, print_json, user_errors
from afsp.cli.options import MPC_SIDE_HELP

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
    mpc_side: str = typer.Option("commit", "--mpc-side", help=MPC_SIDE_HELP),
    seed: int = typer.Option(0, "--seed", min=0, help="Seed of the obstacle layout."),
    json_out: bool = typer.Option(False, "--json", help="Print machine-readable JSON."),
) -> None:
    """OSQP solve time of the LTV-MPC: a lane change among obstacles, a stopped car on the lane and moving
    traffic (a lead car to follow, cars passing from behind), each against the p99 <= 10 ms target."""
    from afsp.control import bench_mpc

    result = bench_mpc(solves=solves, horizon=horizon, obstacles=obstacles, seed=seed, side_rule=mpc_side)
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
    from afsp.experiments.exp3 import METHOD_ORDER, SCENARIOS, run_exp3

    total = len(SCENARIOS) * len(METHOD_ORDER) * repeats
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
