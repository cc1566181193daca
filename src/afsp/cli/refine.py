"""``afsp refine``: refine θ on a scene (rules or llm refiner) with the memory; ``afsp memory``: inspect,
export and import the memory."""

from __future__ import annotations

from pathlib import Path

import typer

from afsp.cli.app import app, configure_logging, print_json, user_errors
from afsp.cli.options import PLANNER_MOVES_HELP
from afsp.cli.paths import FIGURE_SUFFIXES, check_memory_file, check_out_dir, check_out_file
from afsp.planning import parse_guide, planner_params
from afsp.planning.refinement import DEFAULT_MAX_RETRIES, Memory, RefinementOutcome, default_memory_path, refine_theta
from afsp.planning.refinement.tools import ArtifactStore
from afsp.scenario import load_scenario

memory_app = typer.Typer(help="The refinement memory: list, export and import rows (JSON lines).",
                         no_args_is_help=True)
app.add_typer(memory_app, name="memory")

_MEMORY_HELP = "Memory database (default $AFSP_MEMORY, else ~/.cache/afsp/memory.sqlite)."


def _theta_text(theta) -> str:
    return "(" + ", ".join(f"{v:g}" for v in theta) + ")"


def _open_memory(path: Path | None, reset: bool) -> Memory:
    return Memory.open(check_memory_file(path or default_memory_path()), reset=reset)  # type: ignore[arg-type]


def _print_trace(outcome: RefinementOutcome, memory: Memory | None) -> None:
    warm = outcome.warm_start
    source = warm["source"]
    if warm.get("neighbour"):
        n = warm["neighbour"]
        source += f" (row {n['id']}, scene {n['scene']}, distance {n['distance']:g})"
    typer.echo(f"scene {outcome.scene}  guidance {','.join(d.value for d in outcome.guidance)}  refiner "
               f"{outcome.refiner}  warm start {_theta_text(warm['theta'])} from {source}")
    for t in outcome.trials:
        typer.echo(f"trial {t.trial}  theta {_theta_text(t.theta)}  {'ACCEPTABLE' if t.acceptable else 'rejected'}")
        for d in t.feedback["directives"]:
            if not d["realized"]:
                typer.echo(f"    {d['directive']:<5} not realized")
                continue
            o = d["obstacle"]
            related = f"{o['category']} #{o['index']} at x={o['x']:g}" if o else "no obstacle"
            distance = "" if d["distance"] is None else f"  distance {d['distance']:.2f} m"
            typer.echo(f"    {d['directive']:<5} {d['kind']:<6} triggered at step {d['step']:>2} "
                       f"x={d['xy'][0]:.1f} y={d['xy'][1]:.1f}  related {related}{distance}")
        f = t.feedback
        clearance = "n/a" if f["min_clearance"] is None else f"{f['min_clearance']:.2f} m"
        typer.echo(f"    complete {f['complete']}  clearance {clearance}  OVERACT {f['overacts']}  "
                   f"contradictions {f['contradictions']}  detours {f['detours']}  artifact {f['artifact']}")
        for v in t.violations:
            typer.echo(f"    x {v['kind']}: {v['message']}")
        if t.next_theta is not None:
            typer.echo(f"    -> next theta {_theta_text(t.next_theta)}: {t.why}")
    for event in outcome.events:
        typer.echo(f"event: {event}")
    verdict = "accepted" if outcome.accepted else "NOT accepted"
    saved = f"saved as row {outcome.saved_id} of {memory.path}" if outcome.saved and memory else "not saved"
    typer.echo(f"{verdict}: theta {_theta_text(outcome.theta)}  {saved}  ({outcome.stop_reason})")


@app.command()
@user_errors
def refine(
    scenario: str = typer.Option(..., "--scenario", "-s", help="Built-in scenario name or YAML file "
                                 "(the paper's case study: refine-case)."),
    guide: str | None = typer.Option(None, "--guide", help="Directives, e.g. right,keep,left (default: the "
                                     "scenario's guide)."),
    refiner: str = typer.Option("rules", "--refiner", help="rules (offline, deterministic) or llm (a model "
                                "calls the tools; OpenAI-compatible API)."),
    memory: Path | None = typer.Option(None, "--memory", help=_MEMORY_HELP),
    no_memory: bool = typer.Option(False, "--no-memory", help="Start from theta0 and save nothing."),
    reset_memory: bool = typer.Option(False, "--reset-memory", help="Delete the memory file first (also one "
                                      "that is corrupt or not an AFSP memory)."),
    max_retries: int = typer.Option(DEFAULT_MAX_RETRIES, "--max-retries", help="Re-plans after the first "
                                    "trial (at most K+1 trials)."),
    artifacts: Path | None = typer.Option(None, "--artifacts", help="Directory for the trials' full plans "
                                          "(default: 'trials' next to the memory; kept in memory with "
                                          "--no-memory)."),
    plot: Path | None = typer.Option(None, "--plot", help="Write a figure of every trial's path over the grid."),
    base_url: str | None = typer.Option(None, "--base-url", help="llm: OpenAI-compatible endpoint (default "
                                        "$OPENAI_BASE_URL)."),
    model: str | None = typer.Option(None, "--model", help="llm: model name (default deepseek-chat)."),
    time_budget: float = typer.Option(300.0, "--time-budget", help="llm: limit on the whole refinement, seconds."),
    request_timeout: float = typer.Option(60.0, "--request-timeout", help="llm: limit on one request, seconds."),
    planner_moves: str = typer.Option("drivable", "--planner-moves", help=PLANNER_MOVES_HELP),
    json_out: bool = typer.Option(False, "--json", help="Print the outcome as JSON (DESIGN §9)."),
    verbose: bool = typer.Option(False, "--verbose", "-v", help="Log each step."),
) -> None:
    """Refine theta on a scene: warm start from memory, plan, judge the feedback, adjust, retry, save."""
    configure_logging(verbose)
    if refiner not in ("rules", "llm"):
        raise ValueError(f"--refiner: expected rules or llm, got {refiner!r}")
    if max_retries < 0:
        raise ValueError(f"--max-retries: expected an integer >= 0, got {max_retries}")
    if time_budget <= 0 or request_timeout <= 0:
        raise ValueError("--time-budget/--request-timeout: expected positive seconds")
    check_out_file(plot, "--plot", FIGURE_SUFFIXES)
    check_out_dir(artifacts, "--artifacts")
    planner = planner_params(planner_moves)
    loaded = load_scenario(scenario)
    directives = parse_guide(guide) if guide else None
    store = None if no_memory else _open_memory(memory, reset_memory)
    if artifacts is None and store is not None:
        artifacts = store.path.parent / "trials"
    llm = None
    if refiner == "llm":
        from afsp.decision.backends import DEFAULT_MODEL
        from afsp.planning.refinement.agent import LLMConfig

        llm = LLMConfig(model=model or DEFAULT_MODEL, base_url=base_url, time_budget_s=time_budget,
                        timeout_s=request_timeout)
    outcome = refine_theta(loaded, directives, refiner, store, max_retries, artifacts=ArtifactStore(artifacts),
                           llm=llm, planner=planner)
    if plot is not None:
        from afsp.experiments.plots import COLORS, PlanDrawing, save_plan_figure

        drawings = [PlanDrawing(f"trial {r.feedback.trial} {_theta_text(r.feedback.theta)} "
                                f"{'ok' if r.verdict.acceptable else 'x'}", r.plan.result, r.plan.reference,
                                COLORS[n % len(COLORS)]) for n, r in enumerate(outcome.records)]
        grid = outcome.records[0].plan.grid if outcome.records else None
        if grid is None:
            raise ValueError("--plot: no trial was run, nothing to draw")
        save_plan_figure(plot, grid, drawings, title=f"{loaded.name}: refinement ({outcome.refiner})",
                         road_lanes=loaded.road.lanes)
    if json_out:
        data = outcome.to_json()
        data["memory"] = str(store.path) if store is not None else None
        print_json(data)
        return
    _print_trace(outcome, store)
    if plot is not None:
        typer.echo(f"wrote {plot}")


@memory_app.command("show")
@user_errors
def memory_show(
    memory: Path | None = typer.Option(None, "--memory", help=_MEMORY_HELP),
    json_out: bool = typer.Option(False, "--json", help="Print the rows as JSON."),
) -> None:
    """List the stored rows."""
    store = _open_memory(memory, False)
    rows = store.rows()
    if json_out:
        print_json({"memory": str(store.path), "rows": [r.to_json() for r in rows]})
        return
    typer.echo(f"memory {store.path}: {len(rows)} row(s)")
    for r in rows:
        typer.echo(f"  #{r.id} {r.scene}  guidance {','.join(d.value for d in r.guidance)}  theta "
                   f"{_theta_text(r.theta)}  accepted {r.accepted}  source {r.source}")


@memory_app.command("export")
@user_errors
def memory_export(
    out: Path = typer.Option(..., "--out", help="JSON-lines file to write."),
    memory: Path | None = typer.Option(None, "--memory", help=_MEMORY_HELP),
    json_out: bool = typer.Option(False, "--json", help="Print {memory, out, rows} as JSON."),
) -> None:
    """Write every row as one JSON line."""
    check_out_file(out, "--out")
    store = _open_memory(memory, False)
    count = store.export_jsonl(out)
    if json_out:
        print_json({"memory": str(store.path), "out": str(out), "rows": count})
    else:
        typer.echo(f"wrote {count} row(s) to {out}")


@memory_app.command("import")
@user_errors
def memory_import(
    file: Path = typer.Option(..., "--file", help="JSON-lines file written by 'afsp memory export'."),
    memory: Path | None = typer.Option(None, "--memory", help=_MEMORY_HELP),
    json_out: bool = typer.Option(False, "--json", help="Print {memory, file, rows} as JSON."),
) -> None:
    """Add the rows of a JSON-lines file (all or nothing)."""
    if not file.is_file():
        raise FileNotFoundError(f"--file: no such file {file}")
    store = _open_memory(memory, False)
    count = store.import_jsonl(file)
    if json_out:
        print_json({"memory": str(store.path), "file": str(file), "rows": count})
    else:
        typer.echo(f"imported {count} row(s) into {store.path}")
