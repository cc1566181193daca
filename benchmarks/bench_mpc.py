"""Time the LTV-MPC closed-loop-like sequence and print the figures as JSON.

Usage: .venv/bin/python benchmarks/bench_mpc.py [--solves N] [--horizon H] [--obstacles K] [--seed S]
"""

from __future__ import annotations

import argparse
import json

from afsp.control.bench import bench_mpc


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--solves", type=int, default=500)
    parser.add_argument("--horizon", type=int, default=15)
    parser.add_argument("--obstacles", type=int, default=7)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    result = bench_mpc(solves=args.solves, horizon=args.horizon, obstacles=args.obstacles, seed=args.seed)
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
