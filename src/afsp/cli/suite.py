"""``afsp suite run|merge|report``: benchmark suites of scenario families (docs/suite.md)."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import typer
from rich.console import Console
from rich.table import Table

from afsp.cli.app import UsageError, app, ensure_out_dir, print_json, user_errors
from afsp.cli.paths import check_out_dir
from afsp.cli.progress import progress

suite_app = typer.Typer(help="Benchmark suites: scenario families x scenes x stacks, paired statistics, a report.",
                        no_args_is_help=True)
app.add_typer(suite_app, name="suite")
console = Console(stderr=True)


def parse_names(text: str, option: str) -> tuple[str, ...]:
    names = tuple(dict.fromkeys(p.strip() for p in text.split(",") if p.strip()))
    if not names:
        raise UsageError(f"{option}: expected a comma-separated list, got {text!r}")
    return names


def parse_levels(text: str | None, families: tuple[str, ...]) -> tuple[tuple[str, tuple[float, ...]], ...]:
    """``misalignment=0,1,2;latency=0,4`` → per-family levels."""
    if not text:
        return ()
    result = []
    for part in (p.strip() for p in text.split(";") if p.strip()):
        family, sep, values = part.partition("=")
        if not sep or family.strip() not in families:
            raise UsageError(f"--levels: expected FAMILY=L1,L2;... for families of --families, got {part!r}")
        try:
            levels = tuple(float(v) for v in values.split(",") if v.strip())
        except ValueError:
            raise UsageError(f"--levels: expected numbers after {family}=, got {values!r}") from None
        if not levels or any(not (math.isfinite(v) and 0 <= v <= 50) for v in levels):
            raise UsageError(f"--levels: expected finite levels 0..50 for {family}, got {values!r}")
        result.append((family.strip(), tuple(dict.fromkeys(levels))))
    return tuple(result)


@suite_app.command("run")
@user_errors
def suite_run(
    families: str = typer.Option("static", "--families", help="Comma-separated families: static, misalignment, "
                                 "perception-noise, latency, wrong-directives, moving-traffic."),
    scenes: int | None = typer.Option(None, "--scenes", help="Generated scenes per family and level (scene seeds "
                                      "SEED..SEED+N-1; default 10)."),
    scenarios: str | None = typer.Option(None, "--scenarios", help="Fixed scenarios instead of generated scenes: "
                                         "comma-separated built-in names or YAML files (run seeds 0..R-1)."),
    stacks: str = typer.Option("mpc,astar,afsp", "--stacks", help="Comma-separated stacks: mpc, astar, afsp or "
                               "module:ClassName (importable on every worker)."),
    repeats: int = typer.Option(1, "--repeats", help="Runs per scene and stack (different run seeds)."),
    levels: str | None = typer.Option(None, "--levels", help="Levels per family, e.g. 'misalignment=0,1;latency=0,2' "
                                      "(default: each family's own)."),
    seed: int = typer.Option(0, "--seed", help="First scene seed."),
    engine: str = typer.Option("local", "--engine", help="local (a process pool) or ray (needs the [ray] extra)."),
    address: str | None = typer.Option(None, "--address", help="Ray cluster to join (e.g. auto, or HOST:6379); "
                                       "default: start a local Ray instance."),
    workers: int = typer.Option(0, "--workers", min=0, help="Worker processes / local Ray CPUs (0: one per CPU)."),
    retries: int = typer.Option(2, "--retries", min=0, max=10, help="Resubmissions of a run whose worker died."),
    sim: str = typer.Option("highway", "--sim", help="Simulator: highway, kinematic or module:ClassName."),
    length: float = typer.Option(100.0, "--length", help="Road length of the generated scenes [m] (40..1000)."),
    lanes: int = typer.Option(3, "--lanes", help="Lanes of the generated scenes (2..8)."),
    obstacles: int = typer.Option(7, "--obstacles", help="Obstacles per generated scene (0..100)."),
    max_time: float = typer.Option(45.0, "--max-time", help="Give up a run after this much simulated time [s]."),
    prediction: str | None = typer.Option(None, "--prediction", help="How the planners (A*, AFSP) predict moving "
                                          "vehicles in every scene: constant-velocity or lane-following "
                                          "(default: each scene's own, constant velocity)."),
    limit: int | None = typer.Option(None, "--limit", min=1, help="Stop after this many new runs (resume later)."),
    out: Path = typer.Option(Path("afsp-out/suite"), "--out", help="Suite folder (runs.jsonl, runs.parquet)."),
    json_out: bool = typer.Option(False, "--json", help="Print the result as JSON."),
) -> None:
    """Run a suite (or the part of it not yet in --out: a rerun with the same arguments resumes)."""
    from afsp.suite import ENGINES, RunSettings, SceneParams, SuiteSpec, run_suite

    check_out_dir(out)
    if engine not in ENGINES:
        raise UsageError(f"--engine: expected one of {', '.join(ENGINES)}, got {engine!r}")
    if address and engine != "ray":
        raise UsageError("--address: only with --engine ray")
    fixed = parse_names(scenarios, "--scenarios") if scenarios is not None else ()
    if fixed and scenes is not None:
        raise UsageError("--scenes: not with --scenarios (each fixed scenario is one scene)")
    scenes = len(fixed) if fixed else (10 if scenes is None else scenes)
    if scenes < 1:
        raise UsageError(f"--scenes: expected at least 1 scene, got {scenes}")
    names = parse_names(families, "--families")
    settings = RunSettings(simulator=sim, scene=SceneParams(length=length, lanes=lanes, obstacles=obstacles),
                           max_time=max_time, scenarios=fixed, prediction=prediction)
    spec = SuiteSpec(families=names, stacks=parse_names(stacks, "--stacks"), scenes=scenes, first_seed=seed,
                     repeats=repeats, levels=parse_levels(levels, names), settings=settings)
    if engine == "ray":
        from afsp.suite.engine import ray_module

        ray_module()
    spec.check_components()
    with progress(f"suite ({engine})", spec.total, "runs", transient=json_out, console=console) as tick:
        result = run_suite(spec, ensure_out_dir(out), engine=engine, workers=workers or None, address=address,
                           retries=retries, command=["afsp", *sys.argv[1:]], progress=tick, limit=limit)
    if json_out:
        print_json(result.to_json())
        return
    rate = f"{result.runs_per_s:.2f} runs/s" if result.runs_per_s else "-"
    typer.echo(f"{result.new} new runs ({result.skipped} already in {out}) of {result.total}, "
               f"{result.wall_s:.1f} s, {rate}; failures {result.failures or 'none'}, "
               f"worker retries {result.worker_retries}")
    typer.echo(f"wrote {out}/runs.jsonl, runs.parquet and suite.json; next: afsp suite report {out}")


@suite_app.command("merge")
@user_errors
def suite_merge(
    sources: list[Path] = typer.Argument(..., help="Suite folders to merge (e.g. one per machine)."),
    out: Path = typer.Option(..., "--out", help="Folder of the merged suite."),
    json_out: bool = typer.Option(False, "--json", help="Print the counts as JSON."),
) -> None:
    """Merge suite folders by run key; a key with two different rows is reported and the first is kept."""
    from afsp.suite import merge

    check_out_dir(out)
    for source in sources:
        if not source.is_dir():
            raise UsageError(f"SOURCES: {source} is not a folder; expected a suite folder")
    result = merge(sources, ensure_out_dir(out))
    if json_out:
        print_json(result)
        return
    typer.echo(f"merged {sum(result['sources'].values())} rows from {len(sources)} folders into {result['rows']} "
               f"runs in {out}; conflicts: {len(result['conflicts'])}")


@suite_app.command("report")
@user_errors
def suite_report(
    folder: Path = typer.Argument(..., help="Suite folder (with runs.jsonl)."),
    treatment: str = typer.Option("afsp", "--treatment", help="The stack compared against every other one."),
    out: Path | None = typer.Option(None, "--out", help="Folder for report.html (default: FOLDER)."),
    json_out: bool = typer.Option(False, "--json", help="Print the statistics as JSON."),
) -> None:
    """Write FOLDER/report.html: family x stack table, paired differences, figures, how to reproduce."""
    from afsp.suite.report import render_report
    from afsp.suite.stats import summary
    from afsp.suite.store import read_rows

    if not (folder / "runs.jsonl").is_file():
        raise UsageError(f"FOLDER: {folder} has no runs.jsonl; expected a folder written by 'afsp suite run'")
    target = check_out_dir(out) or folder
    rows = read_rows(folder)
    path = ensure_out_dir(target) / "report.html"
    path.write_text(render_report(folder, treatment), encoding="utf-8")
    stats = summary(rows, treatment)
    if json_out:
        print_json({**stats, "files": {"report": str(path)}})
        return
    table = Table(title=f"Suite {folder} ({len(rows)} runs)")
    for column in ("family", "stack", "runs", "success", "collisions", "FTime s", "MLat m"):
        table.add_column(column)
    for r in stats["families"]:
        means = ["-" if r[m] is None else f"{r[m]:.2f}" for m in ("ftime", "mlat")]
        table.add_row(r["family"], r["stack"], str(r["runs"]), f"{r['success']}/{r['runs']}", str(r["collisions"]),
                      *means)
    Console(width=120).print(table)
    typer.echo(f"wrote {path}")
