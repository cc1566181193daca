"""The README's first command: the three stacks on paper-s1, a trajectory figure and an AFSP GIF."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from afsp.experiments.metrics import run_record
from afsp.experiments.plots import save_trajectory_figure
from afsp.experiments.video import write_run_gif
from afsp.runtime import RunConfig, run_closed_loop
from afsp.scenario import load_scenario


def run_demo(out: Path, scenario_name: str = "paper-s1", seed: int = 0, config: RunConfig = RunConfig()) -> dict:
    scenario = load_scenario(scenario_name)
    records, runs = [], []
    for method in ("mpc", "astar", "afsp"):
        trace = run_closed_loop(scenario, replace(config, method=method, seed=seed,
                                                  record_frames=method == "afsp"))
        record = run_record(trace)
        records.append(record)
        run = {"method": method, "seed": seed, "trajectory": trace.states[:, :2].tolist()}
        if trace.plan is not None and trace.plan.reference is not None:
            run["reference_xy"] = np.asarray(trace.plan.reference.samples[::2, :2]).tolist()
        runs.append(run)
        if method == "afsp":
            gif = write_run_gif(trace, out / "afsp.gif")
    figure = save_trajectory_figure(out / "trajectories.png", scenario, runs)
    return {"records": records, "files": {"figure": str(figure), "gif": str(gif)}}
