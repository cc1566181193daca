"""The README's first command: the three stacks on paper-s1, a trajectory figure and an AFSP GIF."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from afsp.experiments.metrics import run_record
from afsp.experiments.plots import save_trajectory_figure
from afsp.experiments.video import write_run_gif
from afsp.runtime import RunConfig, run_closed_loop
from afsp.scenario import load_scenario
from afsp.stacks import BUILTIN_STACKS


def run_demo(out: Path, scenario_name: str = "paper-s1", seed: int = 0, config: RunConfig = RunConfig(),
             stacks: Sequence[str] = BUILTIN_STACKS, gif_stack: str = "afsp") -> dict:
    """Drive ``scenario_name`` with each of ``stacks``; the run of ``gif_stack`` is also written as a GIF."""
    scenario = load_scenario(scenario_name)
    records, runs = [], []
    gif = None
    for name in stacks:
        filmed = name == gif_stack
        trace = run_closed_loop(scenario, config.with_stack(name, seed=seed, record_frames=filmed))
        record = run_record(trace)
        records.append(record)
        run = {"method": trace.stack, "seed": seed, "trajectory": trace.states[:, :2].tolist()}
        if trace.plan is not None and trace.plan.reference is not None:
            reference = trace.plan.reference
            run["reference_xy"] = np.column_stack([reference.x, reference.y])[::2].tolist()
        runs.append(run)
        if filmed:
            gif = write_run_gif(trace, out / f"{name}.gif")
    figure = save_trajectory_figure(out / "trajectories.png", scenario, runs)
    files = {"figure": str(figure)}
    if gif is not None:
        files["gif"] = str(gif)
    return {"records": records, "files": files}
