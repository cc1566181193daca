"""``afsp scenarios list|show``."""

from __future__ import annotations

import typer

from afsp.cli.app import app, print_json, user_errors
from afsp.scenario import builtin_names, builtin_yaml, load_scenario

scenarios_app = typer.Typer(help="List and show the built-in scenarios.", no_args_is_help=True)
app.add_typer(scenarios_app, name="scenarios")


@scenarios_app.command("list")
@user_errors
def list_scenarios(json_out: bool = typer.Option(False, "--json", help="Print machine-readable JSON.")) -> None:
    """List the built-in scenarios with their descriptions."""
    rows = []
    for name in builtin_names():
        scenario = load_scenario(name)
        rows.append({"name": name, "description": scenario.description, "lanes": scenario.road.lanes,
                     "obstacles": len(scenario.obstacles),
                     "guide": [d.value for d in scenario.guide] if scenario.guide else None})
    if json_out:
        print_json(rows)
        return
    for row in rows:
        typer.echo(f"{row['name']:<12} {row['description']}")


@scenarios_app.command("show")
@user_errors
def show_scenario(
    name: str = typer.Argument(..., help="Built-in scenario name or a YAML file."),
    json_out: bool = typer.Option(False, "--json", help="Print the validated scenario as JSON."),
) -> None:
    """Print a scenario's YAML (or its validated JSON form)."""
    scenario = load_scenario(name)
    if json_out:
        print_json(scenario.model_dump(mode="json"))
        return
    typer.echo(builtin_yaml(name) if name in builtin_names() else open(name, encoding="utf-8").read(), nl=False)
