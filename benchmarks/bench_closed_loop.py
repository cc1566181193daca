"""Experiment-3 sweep timing: prints the JSON of `afsp bench closed-loop` (python benchmarks/bench_closed_loop.py)."""

import json

from afsp.experiments.exp3 import run_exp3

if __name__ == "__main__":
    result = run_exp3(repeats=10)
    print(json.dumps({"runs": len(result.records), "wall_s": result.wall_s, "sim_s": result.sim_s,
                      "real_time_factor": result.real_time_factor}, indent=2))
