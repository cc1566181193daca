"""``afsp run``: one closed-loop run of one stack on one scenario."""

from __future__ import annotations

from pathlib import Path

import typer

from afsp.cli.app import app, print_json, user_errors
from afsp.cli.options import (
    ASTAR_HEURISTIC_HELP,
    MPC_SIDE_HELP,
    MPC_SOLVER_HELP,
    PLANNER_MOVES_HELP,
    mpc_config,
    runtime_config,
    stack_config,
)
from afsp.cli.paths import FIGURE_SUFFIXES, check_out_dir, check_out_file
from afsp.experiments.metrics import run_record
from afsp.runtime import RunConfig, check_components, run_closed_loop
from afsp.scenario import load_scenario


@app.command()
@user_errors
def run(
    scenario: str = typer.Option("paper-s1", "--scenario", "-s", help="Built-in scenario name or YAML file."),
    method: str = typer.Option("afsp", "--method", "-m", help="mpc (lane keeping), astar (vanilla A* reference), "
                               "afsp (Semantic-Guided A* with directives) or module:ClassName (your own stack, "
                               "see afsp.stacks)."),
    seed: int = typer.Option(0, "--seed", min=0, help="Seed of the perception noise and the initial-state jitter."),
    sim: str = typer.Option("highway", "--sim", help="Simulator backend: highway (default), kinematic, carla "
                              "(CARLA_HOST/CARLA_PORT, needs the [carla] extra) or module:ClassName (your own)."),
    guide: str | None = typer.Option(None, "--guide", help="Fixed directives for afsp, e.g. right,keep,left."),
    decider: str = typer.Option("rules", "--decider", help="Where afsp's directives come from: rules (offline "
                                "decision maker, default), scenario (the file's guide), openai, replay."),
    base_url: str | None = typer.Option(None, "--base-url", help="OpenAI-compatible server for --decider openai "
                                        "(default: $OPENAI_BASE_URL)."),
    model: str | None = typer.Option(None, "--model", help="Model name for --decider openai/replay."),
    cassette: str | None = typer.Option(None, "--cassette", help="Recorded answers for --decider replay."),
    theta: str | None = typer.Option(None, "--theta", help="C_CORR,C_DELAY,C_WRONG,C_OVER for afsp."),
    max_time: float = typer.Option(45.0, "--max-time", min=1.0, help="Simulated time limit [s]."),
    clock: str = typer.Option("sim", "--clock", help="sim: deterministic simulated time (default); wall: slow "
                              "stages in worker threads, the loop keeps a real 100 ms period."),
    latency: str = typer.Option("zero", "--latency", help="Slow-layer latency model: zero (reference ready at the "
                                "start, the paper's setting), paper (4.13 s mean LLM latency), measured (real "
                                "call times) or a fixed latency in seconds."),
    slow_delay: float = typer.Option(0.0, "--slow-delay", min=0.0, help="Extra fixed delay on every slow-layer "
                                     "call [s] (a real sleep with --clock wall)."),
    fault: str | None = typer.Option(None, "--fault", help="Inject faults: KIND[:P][,KIND[:P]...] with kinds "
                                     "timeout, drop, garbage, planner-fail and P the probability per slow job."),
    uplink_kbps: float | None = typer.Option(None, "--uplink-kbps", help="Uplink bandwidth [kbit/s] (latency "
                                             "+= bytes / bandwidth)."),
    rtt_ms: float | None = typer.Option(None, "--rtt-ms", help="Vehicle-cloud round-trip time [ms]."),
    replan_period: float | None = typer.Option(None, "--replan-period", help="Also re-plan every this many "
                                               "seconds (default: every 1 s when anything in the scene moves, "
                                               "else never; 0: never)."),
    job_timeout: float | None = typer.Option(None, "--job-timeout", help="Give up on a slow job after this "
                                             "many seconds (default 12)."),
    refine: bool = typer.Option(True, "--refine/--no-refine", help="Refine theta in afsp's slow layer (rules "
                                "refiner; a fixed --theta is never refined)."),
    cloud: str | None = typer.Option(None, "--cloud", help="Run the slow layer on an `afsp serve` service at this "
                                     "URL (token from $AFSP_SERVICE_TOKEN); the vehicle keeps its local reference "
                                     "when the service fails."),
    detector: str = typer.Option("oracle", "--detector", help="Topology detector: oracle (ground truth + noise), "
                                 "vlm:PATH (a local VLM checkpoint, needs the [vlm] extra) or module:ClassName "
                                 "(your own, with detect(objects, ego))."),
    mpc_side: str = typer.Option("reference", "--mpc-side", help=MPC_SIDE_HELP),
    mpc_solver: str = typer.Option("osqp", "--mpc-solver", help=MPC_SOLVER_HELP),
    astar_heuristic: str = typer.Option("plain", "--astar-heuristic", help=ASTAR_HEURISTIC_HELP),
    planner_moves: str = typer.Option("drivable", "--planner-moves", help=PLANNER_MOVES_HELP),
    timeline: Path | None = typer.Option(None, "--timeline", help="Write a PNG of z_t and the reference age."),
    gif: Path | None = typer.Option(None, "--gif", help="Write an animated GIF of the top-down view."),
    out: Path | None = typer.Option(None, "--out", help="Directory to write the run record (run.json) into."),
    json_out: bool = typer.Option(False, "--json", help="Print the run record as JSON."),
) -> None:
    """Drive a scenario with one stack and print its run record (FTime, TLen, AvgLD, SVar, MLat, ...)."""
    check_out_dir(out)
    check_out_file(gif, "--gif", (".gif",))
    check_out_file(timeline, "--timeline", FIGURE_SUFFIXES)
    loaded = load_scenario(scenario)
    stack = stack_config(method, theta=theta, guide=guide, decider=decider, base_url=base_url, model=model,
                         cassette=cassette, refine=refine, detector=detector, astar_heuristic=astar_heuristic,
                         planner_moves=planner_moves)
    config = RunConfig(stack=stack, seed=seed, simulator=sim, max_time=max_time, record_frames=gif is not None,
                       mpc=mpc_config(mpc_side, mpc_solver),
                       runtime=runtime_config(clock=clock, latency=latency, slow_delay=slow_delay, fault=fault,
                                              uplink_kbps=uplink_kbps, rtt_ms=rtt_ms, replan_period=replan_period,
                                              job_timeout=job_timeout))
    check_components(config)  # a bad --method, --sim or --detector is one line now, not a fault in every job
    remote = None
    if cloud is not None:
        from afsp.service.remote import RemoteStack

        remote = RemoteStack(stack, cloud, timeout_s=config.runtime.triggers.job_timeout_s)
    trace = run_closed_loop(loaded, config, stack=remote)
    record = run_record(trace)
    if gif is not None:
        from afsp.experiments.video import write_run_gif

        write_run_gif(trace, gif)
        record["gif"] = str(gif)
    if timeline is not None:
        from afsp.experiments.timeline import save_timeline

        record["timeline"] = str(save_timeline(timeline, trace))
    if out is not None:
        import json

        out.mkdir(parents=True, exist_ok=True)
        (out / "run.json").write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")
    if json_out:
        print_json(record)
        return
    typer.echo(f"{record['scenario']} {record['method']} seed {seed}: {_outcome(record, max_time)}, "
               f"collisions {record['collisions']}")
    for key in ("ftime", "tlen", "avg_ld", "svar", "mlat", "min_clearance", "min_time_headway_s", "min_ttc_s",
                "mean_speed", "lane_changes", "progress", "mpc_ms_median", "mpc_ms_p99",
                "missed_deadlines", "steps", "z_mean", "cloud_first_used_s", "reference_age_max_s", "uplink_bytes",
                "jpeg_bytes_per_decision", "invalid_llm_answers", "fallbacks"):
        value = record[key]
        typer.echo(f"  {key:<24} {_number(key, value)}")
    if record["directives"] is not None:
        typer.echo(f"  directives       {','.join(record['directives']) or '(none)'} from {record['decider']}")
    if record["faults"]:
        typer.echo("  faults           " + ", ".join(f"{k} {v}" for k, v in record["faults"].items()))
    for path in (gif, timeline):
        if path is not None:
            typer.echo(f"wrote {path}")


def _outcome(record: dict, max_time: float) -> str:
    if record["success"]:
        return "success"
    if record["failure"] == "collision":
        return "FAILED (collision)"
    if record["failure"] == "stall":
        return f"FAILED (stall: the ego stood still at x = {record['final_x']:.1f} m until --max-time {max_time:g} s)"
    return f"FAILED (timeout: goal not reached within --max-time {max_time:g} s)"


def _number(key: str, value: object) -> str:
    if isinstance(value, float):
        # Byte counts are means of whole bytes: 21257, not 21257.000.
        return f"{value:.0f}" if "bytes" in key else f"{value:.3f}"
    return str(value)
