"""Record the run records the stacks regression test compares against (tests/runtime/test_stack_regression.py).

Run once, on the commit *before* a refactor that must not change behaviour, and commit the output with that
commit's id in it; never regenerate it from the code under test (the test would then compare the code with
itself). The fixture in the repository was recorded by this script's first version at 423aeea (before
``afsp.stacks``, with ``RunConfig(method=...)``); this version records the same runs through today's API with the
options that restore that commit's baselines (``--mpc-side commit --astar-heuristic potential``). Usage::

    python scripts/record_stack_regression.py tests/fixtures/stack_regression.json
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from afsp.control import MPCConfig
from afsp.experiments.metrics import run_record
from afsp.runtime import RunConfig, run_closed_loop
from afsp.scenario import load_scenario
from afsp.stacks import StackConfig

SCENARIOS = ("paper-s1", "paper-s2", "paper-s3")
METHODS = ("mpc", "astar", "afsp")
SEEDS = (0, 1)
SIMULATORS = ("kinematic", "highway")
WALL_CLOCK_FIELDS = ("wall_s", "mpc_ms_median", "mpc_ms_p99", "step_ms_median", "step_ms_max",
                     "missed_deadlines", "decision_latency_s")
"""Fields measured on the wall clock: they differ between any two runs, refactor or not."""


def main(out: Path) -> None:
    commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True).stdout.strip()
    runs = []
    for simulator in SIMULATORS:
        for name in SCENARIOS:
            scenario = load_scenario(name)
            for method in METHODS:
                for seed in SEEDS:
                    config = RunConfig(stack=StackConfig(method, astar_heuristic="potential"), seed=seed,
                                       simulator=simulator, mpc=MPCConfig(side_rule="commit"))
                    record = run_record(run_closed_loop(scenario, config))
                    for key in WALL_CLOCK_FIELDS:
                        record.pop(key, None)
                    runs.append(record)
                    print(f"{simulator} {name} {method} seed {seed}: ftime {record['ftime']}", file=sys.stderr)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"commit": commit, "wall_clock_fields": list(WALL_CLOCK_FIELDS), "runs": runs},
                              indent=1) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main(Path(sys.argv[1]))
