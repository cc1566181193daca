"""``afsp run``: one closed-loop run of one stack on one scenario."""

from __future__ import annotations

from pathlib import Path

import typer

from afsp.cli.app import app, print_json, user_errors
from afsp.cli.options import decision_source, parse_method, parse_theta
from afsp.experiments.metrics import run_record
from afsp.runtime import RunConfig, run_closed_loop
from afsp.scenario import load_scenario


@app.command()
@user_errors
def run(
    scenario: str = typer.Option("paper-s1", "--scenario", "-s", help="Built-in scenario name or YAML file."),
    method: str = typer.Option("afsp", "--method", "-m", help="mpc (lane keeping), astar (vanilla A* reference) or "
                               "afsp (Semantic-Guided A* with directives)."),
    seed: int = typer.Option(0, "--seed", help="Seed of the perception noise and the initial-state jitter."),
    sim: str = typer.Option("highway", "--sim", help="Simulator backend: highway (default) or kinematic."),
    guide: str | None = typer.Option(None, "--guide", help="Fixed directives for afsp, e.g. right,keep,left."),
    decider: str = typer.Option("rules", "--decider", help="Where afsp's directives come from: rules (offline "
                                "decision maker, default), scenario (the file's guide), openai, replay."),
    base_url: str | None = typer.Option(None, "--base-url", help="OpenAI-compatible server for --decider openai "
                                        "(default: $OPENAI_BASE_URL)."),
    model: str | None = typer.Option(None, "--model", help="Model name for --decider openai/replay."),
    cassette: str | None = typer.Option(None, "--cassette", help="Recorded answers for --decider replay."),
    theta: str | None = typer.Option(None, "--theta", help="C_CORR,C_DELAY,C_WRONG,C_OVER for afsp."),
    max_time: float = typer.Option(45.0, "--max-time", min=1.0, help="Simulated time limit [s]."),
    gif: Path | None = typer.Option(None, "--gif", help="Write an animated GIF of the top-down view."),
    out: Path | None = typer.Option(None, "--out", help="Directory to write the run record (run.json) into."),
    json_out: bool = typer.Option(False, "--json", help="Print the run record as JSON."),
) -> None:
    """Drive a scenario with one stack and print its run record (FTime, TLen, AvgLD, SVar, MLat, ...)."""
    loaded = load_scenario(scenario)
    config = RunConfig(method=parse_method(method), seed=seed, simulator=sim, max_time=max_time,
                       theta=parse_theta(theta), **decision_source(guide, decider, base_url, model, cassette),
                       record_frames=gif is not None)
    trace = run_closed_loop(loaded, config)
    record = run_record(trace)
    if gif is not None:
        from afsp.experiments.video import write_gif

        write_gif(trace.frames, gif)
        record["gif"] = str(gif)
    if out is not None:
        import json

        out.mkdir(parents=True, exist_ok=True)
        (out / "run.json").write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")
    if json_out:
        print_json(record)
        return
    typer.echo(f"{record['scenario']} {record['method']} seed {seed}: "
               f"{'success' if record['success'] else 'FAILED'}, collisions {record['collisions']}")
    for key in ("ftime", "tlen", "avg_ld", "svar", "mlat", "min_clearance", "mpc_ms_median", "mpc_ms_p99",
                "missed_deadlines", "steps"):
        value = record[key]
        typer.echo(f"  {key:<16} {value:.3f}" if isinstance(value, float) else f"  {key:<16} {value}")
    if record["directives"] is not None:
        typer.echo(f"  directives       {','.join(record['directives']) or '(none)'} from {record['decider']}")
    if gif is not None:
        typer.echo(f"wrote {gif}")
