"""Planner benchmark: prints the JSON of `afsp bench planner` (run: python benchmarks/bench_planner.py)."""

import json

from afsp.planning.bench import bench_planner

if __name__ == "__main__":
    print(json.dumps(bench_planner(), indent=2))
