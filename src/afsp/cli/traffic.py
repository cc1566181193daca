"""``afsp traffic``: our stacks and highway-env's IDM + MOBIL on highway-env's own environments."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console
from rich.table import Table

from afsp.cli.app import app, ensure_out_dir, print_json, user_errors
from afsp.cli.paths import check_out_dir


@app.command()
@user_errors
def traffic(
    env: str = typer.Option("highway-v0", "--env", help="highway-env environment: highway-v0 or highway-fast-v0."),
    config: str | None = typer.Option(None, "--config", help="JSON object of highway-env keys: lanes_count (1-8), "
                                      "vehicles_count (0-150), vehicles_density (0-5], duration (0-120] s; "
                                      "the rest is highway-env's default."),
    stacks: str = typer.Option("afsp,astar,mpc,idm-mobil", "--stacks",
                               help="Comma-separated stacks: afsp, astar, mpc, idm-mobil (highway-env's IDM + MOBIL "
                                    "drives the ego) or module:ClassName."),
    episodes: int = typer.Option(5, "--episodes", min=1, max=200, help="Episodes per stack (seeds S, S+1, ...)."),
    seed: int = typer.Option(0, "--seed", min=0, help="First seed; every stack drives the same seeds."),
    target_speed: float = typer.Option(25.0, "--target-speed", help="Cruise speed of every stack, IDM's too [m/s]."),
    prediction: str = typer.Option("constant-velocity", "--prediction",
                                   help="How the planners (A*, AFSP) predict moving vehicles: constant-velocity "
                                        "(default, along the heading) or lane-following (a lane change ends at the "
                                        "centre of the lane it enters)."),
    gif: bool = typer.Option(True, "--gif/--no-gif", help="Write a GIF of the first episode per stack."),
    out: Path = typer.Option(Path("afsp-out/traffic"), "--out", help="Directory for traffic.json, the figure, GIFs."),
    json_out: bool = typer.Option(False, "--json", help="Print the result as JSON."),
) -> None:
    """Drive highway-env's own road and traffic with each stack: collision rate, mean speed, distance, lane
    changes per km and min TTC with 95 % intervals (t; Wilson for the collision rate)."""
    from afsp.cli.progress import progress
    from afsp.experiments.traffic import TrafficConfig, run_traffic
    from afsp.sim.highway_env_world import parse_env_config

    check_out_dir(out)
    names = tuple(s.strip() for s in stacks.split(",") if s.strip())
    cfg = TrafficConfig(env_id=env, env=parse_env_config(config), stacks=names, episodes=episodes, seed=seed,
                        target_speed=target_speed, prediction=prediction)
    for name in names:
        if ":" in name:
            from afsp.stacks import check_stack

            check_stack(name)
    with progress("traffic", episodes * len(names), "episodes", transient=json_out) as tick:
        result = run_traffic(cfg, ensure_out_dir(out), gif=gif, progress=tick)
    if json_out:
        print_json(result)
        return
    print_traffic(result)
    typer.echo(f"wrote {out}/traffic.json, traffic.png" + ("" if not result["gifs"] else " and one GIF per stack"))


def print_traffic(result: dict) -> None:
    from afsp.experiments.traffic import config_label
    from afsp.stacks import stack_label

    table = Table(title=f"{result['env']} ({config_label(result)}), seeds {result['seeds'][0]}..{result['seeds'][-1]}: "
                        "mean [95 % interval]")
    for column in ("stack", "episodes", "collision_rate", "mean_speed m/s", "distance m", "lane_changes/km",
                   "min_ttc s"):
        table.add_column(column)
    def cell(s: dict, key: str, fmt: str = ".2f") -> str:
        m = s[key]
        lo, hi = m["ci95"]
        if lo is None:  # one episode: no interval
            return f"{m['mean']:{fmt}} [n/a]"
        return f"{m['mean']:{fmt}} [{lo:{fmt}}, {hi:{fmt}}]"

    for name, s in result["summary"].items():
        table.add_row(stack_label(name), str(s["episodes"]), cell(s, "collision_rate"), cell(s, "mean_speed", ".1f"),
                      cell(s, "distance", ".0f"), cell(s, "lane_changes_per_km", ".1f"), cell(s, "min_ttc"))
    Console(width=150).print(table)
    for name, rows in result["episodes"].items():
        for e in rows:
            if e.get("impact"):
                i = e["impact"]
                typer.echo(f"collision: {stack_label(name)}, seed {e['seed']}, t = {e['time']:.1f} s: ego at "
                           f"{i['ego_speed']:.1f} m/s, the vehicle {i['other']} at {i['other_speed']:.1f} m/s")
    for key, met in result["target"].items():
        typer.echo(f"target {key}: {'met' if met else 'NOT met'}")
