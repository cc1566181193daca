"""``afsp bench planner|mpc|closed-loop``: measured speed, medians and ratios from one run."""

from __future__ import annotations

import typer
from rich.console import Console
from rich.table import Table

from afsp.cli.app import app, print_json, user_errors

bench_app = typer.Typer(help="Benchmarks (medians and ratios measured in one run).", no_args_is_help=True)
app.add_typer(bench_app, name="bench")


@bench_app.command("planner")
@user_errors
def bench_planner_command(
    repeats: int = typer.Option(300, "--repeats", min=5, help="Timed runs per planner on paper-s1."),
    repeats_large: int = typer.Option(20, "--repeats-large", min=3, help="Timed runs per planner on the 1 km case."),
    seed: int = typer.Option(0, "--seed", help="Seed of the generated 1 km road."),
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
