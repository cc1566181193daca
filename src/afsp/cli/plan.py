"""``afsp plan``: run the Semantic-Guided A* (or vanilla A*) on a scenario."""

from __future__ import annotations

from pathlib import Path

import typer

from afsp.cli.app import app, print_json, user_errors
from afsp.cli.options import parse_theta
from afsp.cli.paths import FIGURE_SUFFIXES, check_out_file
from afsp.planning import PlannerParams, SemanticCosts, parse_guide, plan_scenario
from afsp.scenario import load_scenario
from afsp.scenario.traffic import spawn_traffic


@app.command()
@user_errors
def plan(
    scenario: str = typer.Option(..., "--scenario", "-s", help="Built-in scenario name or YAML file."),
    guide: str | None = typer.Option(None, "--guide", help="Directives, e.g. right,keep,left (default: the "
                                     "scenario's guide)."),
    theta: str | None = typer.Option(None, "--theta", help="C_CORR,C_DELAY,C_WRONG,C_OVER (default -5,1,5,0.8)."),
    heuristic: str = typer.Option("default", "--heuristic", help="default (distance + repulsive potential) or "
                                  "none (Dijkstra: exact minimum cost)."),
    vanilla: bool = typer.Option(False, "--vanilla", help="Vanilla A*: no directives, no semantic costs."),
    transition_rows: int | None = typer.Option(None, "--transition-rows", help="Rows a lane change spans "
                                               "(default: what the reference needs at the target speed; 1: the "
                                               "original one-row moves)."),
    legacy: bool = typer.Option(False, "--legacy", help="The original search exactly (one-row moves, no target "
                                "lanes, no reverting), for regression runs."),
    plot: Path | None = typer.Option(None, "--plot", help="Write a figure of the grid, obstacles and path."),
    seed: int = typer.Option(0, "--seed", min=0, help="Seed of the vehicles a scenario's traffic: block spawns "
                             "(docs/traffic.md); as in afsp run."),
    json_out: bool = typer.Option(False, "--json", help="Print the plan as JSON (DESIGN §9)."),
) -> None:
    """Plan a path through the scenario's lane grid that realizes the directives in order."""
    if heuristic not in ("default", "none"):
        raise ValueError(f"--heuristic: expected default or none, got {heuristic!r}")
    check_out_file(plot, "--plot", FIGURE_SUFFIXES)
    loaded = spawn_traffic(load_scenario(scenario), seed)
    costs = parse_theta(theta) or SemanticCosts()
    directives = parse_guide(guide) if guide else None
    params = PlannerParams(transition_rows=transition_rows, legacy=legacy)
    planned = plan_scenario(loaded, directives, costs, vanilla=vanilla, heuristic=heuristic,  # type: ignore[arg-type]
                            params=params)
    result = planned.result
    if plot is not None:
        from afsp.experiments.plots import PlanDrawing, save_plan_figure

        label = "vanilla A*" if not result.directives else "guided " + ",".join(d.value for d in result.directives)
        save_plan_figure(plot, planned.grid, [PlanDrawing(label, result, planned.reference)],
                         title=f"{loaded.name}: {label}", road_lanes=loaded.road.lanes)
    if json_out:
        print_json(planned.to_json())
        return
    directives_text = ",".join(d.value for d in result.directives) or "(vanilla)"
    typer.echo(f"scenario {loaded.name}  directives {directives_text}  heuristic {heuristic}")
    typer.echo(f"found {result.found}  complete {result.complete}  cost {result.cost:.3f}  "
               f"expansions {result.expansions}  time {result.time_ms:.3f} ms")
    drivable = f", drivable at {result.speed:g} m/s" if result.speed is not None else ""
    typer.echo(f"lane changes span {result.params.transition_rows} rows{drivable}")
    if result.reason:
        typer.echo(f"reason: {result.reason}")
    if result.found:
        typer.echo("lanes  " + " ".join(str(j) for _, j in result.cells))
        typer.echo("moves  " + " ".join(m.name for m in result.moves))
        for r in result.realized:
            typer.echo(f"  {r.directive.value:<5} at step {r.index:>3} cell {r.cell} xy ({r.xy[0]:.1f}, {r.xy[1]:.1f}) "
                       f"clearance {r.clearance:.2f} m")
    if plot is not None:
        typer.echo(f"wrote {plot}")
