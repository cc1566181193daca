"""``afsp exp2``: Experiment 2, robustness of semantic guidance to map misalignment."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console
from rich.table import Table

from afsp.cli.app import app, ensure_out_dir, print_json, user_errors
from afsp.cli.options import parse_theta
from afsp.cli.paths import check_out_dir
from afsp.experiments.exp2 import exp2_figure, run_exp2
from afsp.planning import SemanticCosts
from afsp.scenario import load_scenario


@app.command()
@user_errors
def exp2(
    scenario: str = typer.Option("exp2", "--scenario", "-s", help="Scenario to shift (default: the built-in exp2)."),
    theta: str | None = typer.Option(None, "--theta", help="C_CORR,C_DELAY,C_WRONG,C_OVER (default -5,1,5,0.8)."),
    heuristic: str = typer.Option("default", "--heuristic", help="default or none (Dijkstra: exact optimum)."),
    out: Path = typer.Option(Path("afsp-out/exp2"), "--out", help="Directory for the figure and the JSON."),
    json_out: bool = typer.Option(False, "--json", help="Print the results as JSON."),
) -> None:
    """Run vanilla A* and the guides G1-G3 on three map shifts; print the realized sequences and write a figure."""
    check_out_dir(out)
    base = load_scenario(scenario)
    if heuristic not in ("default", "none"):
        raise ValueError(f"--heuristic: expected default or none, got {heuristic!r}")
    result = run_exp2(base, parse_theta(theta) or SemanticCosts(), heuristic)  # type: ignore[arg-type]
    out_dir = ensure_out_dir(out)
    figure = exp2_figure(result, out_dir / "exp2.png", base.road.lanes)
    data = result.to_json() | {"figure": str(figure)}
    (out_dir / "exp2.json").write_text(__import__("json").dumps(data, indent=2) + "\n", encoding="utf-8")
    if json_out:
        print_json(data)
        return
    table = Table(title=f"Experiment 2 on {base.name} (θ = {tuple(result.theta)}, heuristic {heuristic})")
    for column in ("shift", "planner", "guide", "complete", "realized sequence", "intent-consistent"):
        table.add_column(column)
    for row in result.rows:
        table.add_row(row.shift, row.planner, ",".join(d.value for d in row.guide) or "-", str(row.complete),
                      ",".join(d.value for d in row.sequence) or "(straight)",
                      "[green]yes[/]" if row.consistent else "[red]no[/]")
    Console(width=120).print(table)
    typer.echo(f"wrote {figure} and {out_dir / 'exp2.json'}")
