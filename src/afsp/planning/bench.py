"""Planner benchmark: Semantic-Guided A*, vanilla A* and networkx's ``astar_path`` on the same grids.

All three search a prebuilt grid (ours caches its adjacency on the grid; networkx gets the same graph built
once), with the same edge weights and the same heuristic, so the figures compare searches, not set-up.
"""

from __future__ import annotations

import math
import statistics
import time
from collections.abc import Callable

import networkx as nx

from afsp.planning.grid import LaneGrid, build_grid
from afsp.planning.semantic_astar import (
    PlannerParams,
    _heuristic_table,
    _successors,
    plan_path,
    vanilla_astar,
)
from afsp.scenario import Directive, Scenario, load_scenario
from afsp.scenario.generate import random_scenario

L, K, R = Directive.LEFT, Directive.KEEP, Directive.RIGHT
KM_DIRECTIVES = (L, K, R, K, R, K, L, K, L, R)
"""The ten directives of the 1 km case."""


def km_scenario(seed: int = 0) -> Scenario:
    """The generated 1 km × 6-lane road with 40 obstacles."""
    return random_scenario(seed, length=1000.0, lanes=6, n_obstacles=40, name="1km")


GOAL = "goal"
"""The graph's sink: every state on the goal cell leads to it at no cost."""


def grid_graph(grid: LaneGrid, params: PlannerParams = PlannerParams()) -> nx.DiGraph:
    """Our vanilla search space as a networkx graph: nodes (i, j, previous move), since a lane change right
    after one in the same direction is shorter, the same (drivable) moves and weights, and a sink ``GOAL``."""
    params = params.resolved(grid)
    graph = nx.DiGraph()
    table = _successors(grid, params, "none")
    for index, successors in enumerate(table):
        c, previous = divmod(index, 3)
        i, j = divmod(c, grid.lanes)
        if grid.blocked[i, j]:
            continue
        for move, c2, cost, _, _ in successors:
            graph.add_edge((i, j, previous), (*divmod(c2, grid.lanes), move), weight=max(cost, params.eps))
    for previous in range(3):
        if (*grid.goal, previous) in graph:
            graph.add_edge((*grid.goal, previous), GOAL, weight=0.0)
    return graph


def _timed(func: Callable[[], object], repeats: int) -> list[float]:
    func()  # warm-up: fills the grid's cached tables and the interpreter's caches
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        func()
        times.append((time.perf_counter() - started) * 1e3)
    return times


def _row(case: str, planner: str, times: list[float], **extra: object) -> dict:
    ordered = sorted(times)
    return {"case": case, "planner": planner, "median_ms": statistics.median(ordered),
            "p95_ms": ordered[min(len(ordered) - 1, math.ceil(0.95 * len(ordered)) - 1)], "runs": len(ordered),
            **extra}


def bench_planner(repeats_small: int = 300, repeats_large: int = 20, seed: int = 0,
                  params: PlannerParams = PlannerParams()) -> dict:
    """Median and p95 plan time [ms] of the three planners on ``paper-s1`` and the 1 km case (``params``:
    e.g. ``PlannerParams(transition_rows=1)`` for the original one-row moves)."""
    cases = [("paper-s1", load_scenario("paper-s1"), None, repeats_small),
             ("1km", km_scenario(seed), KM_DIRECTIVES, repeats_large)]
    rows = []
    for case, scenario, directives, repeats in cases:
        started = time.perf_counter()
        grid = build_grid(scenario)
        build_ms = (time.perf_counter() - started) * 1e3
        guide = directives or scenario.guide or ()
        semantic = plan_path(grid, guide, params=params)
        vanilla = vanilla_astar(grid, params=params)
        graph = grid_graph(grid, vanilla.params)
        h = _heuristic_table(grid, params, "default")

        def networkx_astar(graph: nx.DiGraph = graph, grid: LaneGrid = grid, h=h) -> list:
            return nx.astar_path(graph, (*grid.start, 0), GOAL,
                                 heuristic=lambda u, _: 0.0 if u == GOAL else h[u[0], u[1]], weight="weight")

        nx_path = networkx_astar()
        nx_cost = sum(graph.edges[a, b]["weight"] for a, b in zip(nx_path, nx_path[1:], strict=False))
        shape = {"transition_rows": semantic.params.transition_rows, "rows": grid.rows, "lanes": grid.lanes,
                 "obstacles": len(scenario.obstacles),
                 "directives": len(guide), "grid_build_ms": round(build_ms, 3)}
        rows.append(_row(case, "semantic", _timed(lambda g=grid, d=guide: plan_path(g, d, params=params), repeats),
                         complete=semantic.complete, expansions=semantic.expansions, cost=semantic.cost, **shape))
        rows.append(_row(case, "vanilla", _timed(lambda g=grid: vanilla_astar(g, params=params), repeats),
                         complete=vanilla.found, expansions=vanilla.expansions, cost=vanilla.cost, **shape))
        rows.append(_row(case, "networkx", _timed(networkx_astar, repeats), complete=bool(nx_path),
                         expansions=None, cost=nx_cost, **shape))
    by = {(r["case"], r["planner"]): r["median_ms"] for r in rows}
    ratios = {case: {"semantic_over_vanilla": by[(case, "semantic")] / by[(case, "vanilla")],
                     "vanilla_over_networkx": by[(case, "vanilla")] / by[(case, "networkx")]}
              for case, *_ in cases}
    targets = {
        "paper_grid_semantic_median_le_1ms": by[("paper-s1", "semantic")] <= 1.0,
        "semantic_le_2x_vanilla_paper_grid": ratios["paper-s1"]["semantic_over_vanilla"] <= 2.0,
        "vanilla_faster_than_networkx": all(r["vanilla_over_networkx"] < 1.0 for r in ratios.values()),
        "km_semantic_median_le_50ms": by[("1km", "semantic")] <= 50.0,
    }
    return {"cases": rows, "ratios": ratios, "targets": targets}
