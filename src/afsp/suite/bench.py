"""``afsp bench suite``: the same static suite on each engine, runs/s side by side, and where one run's time goes.

The suite is the static family on paper-sized generated scenes (100 m, 3 lanes, 7 obstacles) × MPC, A*, AFSP,
on the highway simulator by default: 20 scenes × 3 stacks = 60 runs. Each engine writes to its own temporary
folder, so neither resumes the other; the rows of the two must agree field for field (timings aside).
"""

from __future__ import annotations

import cProfile
import os
import pstats
import tempfile
import time
from pathlib import Path
from typing import Any

from afsp.suite.runner import run_suite
from afsp.suite.spec import RunKey, RunSettings, RunTask, SuiteSpec, run_task
from afsp.suite.store import deterministic, read_rows, sorted_rows

TARGET_RUNS_PER_S = 6.0
TARGET_RAY_GAP = 0.15


def bench_spec(scenes: int = 20, simulator: str = "highway") -> SuiteSpec:
    return SuiteSpec(families=("static",), stacks=("mpc", "astar", "afsp"), scenes=scenes,
                     settings=RunSettings(simulator=simulator))


def bench_suite(engines: tuple[str, ...] = ("local", "ray"), scenes: int = 20, simulator: str = "highway",
                workers: int | None = None, address: str | None = None, progress=None) -> dict[str, Any]:
    spec = bench_spec(scenes, simulator)
    results: dict[str, Any] = {}
    rows: dict[str, list[dict]] = {}
    with tempfile.TemporaryDirectory(prefix="afsp-bench-suite-") as tmp:
        for engine in engines:
            folder = Path(tmp) / engine
            started = time.perf_counter()
            if engine == "ray":  # the instance's start-up is reported apart from the runs
                from afsp.suite.engine import init_ray

                init_ray(address, workers)
            init_s = time.perf_counter() - started
            result = run_suite(spec, folder, engine=engine, workers=workers, address=address,
                               progress=(lambda d, t, e=engine: progress(e, d, t)) if progress else None)
            engine_rows = sorted_rows(read_rows(folder))
            rows[engine] = engine_rows
            results[engine] = {"runs": result.new, "wall_s": result.wall_s, "runs_per_s": result.runs_per_s,
                               "init_s": init_s, "failures": result.failures,
                               "failures_by_stack": {s: {f: sum(r["stack"] == s and r.get("failure") == f
                                                                for r in engine_rows)
                                                         for f in result.failures} for s in spec.stacks},
                               "run_wall_s_median": sorted(r.get("wall_s") or 0.0 for r in engine_rows)[
                                   len(engine_rows) // 2] if engine_rows else None}
    data: dict[str, Any] = {"suite": {"families": list(spec.families), "stacks": list(spec.stacks), "scenes": scenes,
                                      "simulator": simulator, "runs": spec.total},
                            "workers": workers or os.cpu_count(), "cpus": os.cpu_count(),
                            "load_avg_1min": os.getloadavg()[0], "engines": results,
                            "target_runs_per_s": TARGET_RUNS_PER_S}
    rates = [r["runs_per_s"] for r in results.values() if r["runs_per_s"]]
    data["target_runs_per_s_met"] = bool(rates) and max(rates) >= TARGET_RUNS_PER_S
    if "local" in results and "ray" in results and results["local"]["runs_per_s"]:
        ratio = (results["ray"]["runs_per_s"] or 0.0) / results["local"]["runs_per_s"]
        data["ray_over_local"] = ratio
        data["target_ray_within_15pct_met"] = ratio >= 1.0 - TARGET_RAY_GAP
        data["rows_equal"] = [deterministic(r) for r in rows["local"]] == [deterministic(r) for r in rows["ray"]]
    return data


# What run_closed_loop calls directly, grouped: (part, function name, a piece of its file's path).
CALLS = (
    ("simulator start-up (make, reset)", "make_simulator", "afsp/sim/"),
    ("simulator start-up (make, reset)", "reset", "afsp/sim/"),
    ("stack set-up", "make_stack", "afsp/stacks/"),
    ("stack set-up", "setup", "afsp/stacks/"),
    ("simulator steps", "step", "afsp/sim/"),
    ("simulator steps", "objects", "afsp/sim/"),
    ("slow layer (perception, decision, planning)", "step", "afsp/runtime/orchestrator"),
    ("MPC solve (assembly + OSQP)", "solve", "afsp/control/mpc"),
    ("perceived obstacles, clearance", "perceived_obstacles", "afsp/runtime/closed_loop"),
    ("perceived obstacles, clearance", "body_clearance", "afsp/runtime/closed_loop"),
)


def breakdown(stats: pstats.Stats, total_s: float) -> dict[str, float]:
    """Seconds per part of a run: the time of each function when called from ``run_closed_loop`` (so nested
    calls are not counted twice); OSQP's own solve is split out of the MPC's."""
    table = stats.stats  # type: ignore[attr-defined]
    loop = next(key for key in table if key[2] == "run_closed_loop")
    parts: dict[str, float] = {}
    for label, function, where in CALLS:
        for (filename, _line, func), (_cc, _nc, _tt, _ct, callers) in table.items():
            if func == function and where in filename.replace("\\", "/") and loop in callers:
                parts[label] = parts.get(label, 0.0) + callers[loop][3]
    osqp = sum(ct for (filename, _l, func), (_cc, _nc, _tt, ct, _c) in table.items()
               if func == "solve" and "osqp" in filename and "afsp" not in filename)
    if "MPC solve (assembly + OSQP)" in parts:  # OSQP is called only by the MPC
        parts["MPC: OSQP solve"] = osqp
        parts["MPC: assembly (linearise, build and update the QP, side choice)"] = parts.pop(
            "MPC solve (assembly + OSQP)") - osqp
    parts["other (loop, record, profiler overhead)"] = total_s - sum(parts.values())
    return parts


def profile_run(stack: str = "afsp", simulator: str = "highway", scene_seed: int = 0,
                out: Path | None = None) -> dict[str, Any]:
    """cProfile of one paper-sized static run (about 20 s simulated) in a warm process (a worker pays its
    imports once, not per run): seconds per part and the functions with the most own time. The first, cold run's
    wall time is reported next to it."""
    settings = RunSettings(simulator=simulator)
    task = RunTask(RunKey("static", 0.0, scene_seed, stack, 0, settings.config_hash()), settings)
    started = time.perf_counter()
    run_task(task)
    cold = time.perf_counter() - started
    profiler = cProfile.Profile()
    started = time.perf_counter()
    profiler.enable()
    row = run_task(task)
    profiler.disable()
    total = time.perf_counter() - started
    stats = pstats.Stats(profiler)
    parts = breakdown(stats, total)
    if out is not None:
        stats.dump_stats(str(out))
    top = sorted(stats.stats.items(), key=lambda item: -item[1][2])[:12]  # type: ignore[attr-defined]
    return {"stack": stack, "simulator": simulator, "sim_time_s": row.get("sim_time"), "steps": row.get("steps"),
            "cold_run_s": cold, "total_s": total, "parts_s": parts,
            "parts_pct": {k: 100 * v / total for k, v in parts.items()},
            "top_tottime": [{"function": f"{Path(f).name}:{line}({func})", "tottime_s": tt, "calls": nc}
                            for (f, line, func), (_cc, nc, tt, _ct, _c) in top],
            "load_avg_1min": os.getloadavg()[0]}
