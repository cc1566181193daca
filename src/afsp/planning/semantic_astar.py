"""Semantic-Guided A* (DESIGN §4; the paper's Algorithm 1).

The search runs over states s = (i, j, m_prev, k): the cell, the previous move and how many of the directives
A = (a_1 … a_T) are realized. Each move advances one row: F keeps the lane, FL moves one lane left (+y), FR one
lane right. The translation logic Φ turns (current directive, move, previous move) into a semantic category
whose cost θ is added to the move's geometric cost; a step never costs less than ε, so the search stays a
shortest-path problem on positive costs. A goal state is the goal cell with k = T.

Vanilla A* is the same search with no directives and the semantic costs switched off.
"""

from __future__ import annotations

import functools
import heapq
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from enum import IntEnum, StrEnum
from typing import Literal, NamedTuple

import numpy as np

from afsp.planning.grid import LaneGrid
from afsp.scenario.model import Directive


class Move(IntEnum):
    """A move to the next row: its value indexes the lane change ``LANE_DELTA``."""

    F = 0
    FL = 1
    FR = 2


LANE_DELTA = {Move.F: 0, Move.FL: +1, Move.FR: -1}
REALIZING_MOVE = {Directive.LEFT: Move.FL, Directive.KEEP: Move.F, Directive.RIGHT: Move.FR}


class Category(StrEnum):
    CORRECT = "CORRECT"
    DELAY = "DELAY"
    WRONG = "WRONG"
    OVERACT = "OVERACT"
    NEUTRAL = "NEUTRAL"


class SemanticCosts(NamedTuple):
    """θ = (C_CORR, C_DELAY, C_WRONG, C_OVER): costs of the semantic categories (C_CORR < 0 rewards)."""

    c_corr: float = -5.0
    c_delay: float = 1.0
    c_wrong: float = 5.0
    c_over: float = 0.8

    def of(self, category: Category) -> float:
        if category is Category.NEUTRAL:
            return 0.0
        return self[_COST_INDEX[category]]

    @classmethod
    def parse(cls, text: str, name: str = "theta") -> SemanticCosts:
        """Parse ``"c1,c2,c3,c4"``; ``name`` is the field the error messages name (e.g. ``--theta``)."""
        expected = f"{name}: expected four numbers C_CORR,C_DELAY,C_WRONG,C_OVER, got {text!r}"
        parts = text.split(",")
        try:
            values = [float(v) for v in parts]
        except ValueError:
            raise ValueError(expected) from None
        if len(values) != 4:
            raise ValueError(expected)
        for label, part, value in zip(("C_CORR", "C_DELAY", "C_WRONG", "C_OVER"), parts, values, strict=True):
            # float() accepts "nan" and "inf"; a NaN cost breaks the search's ordering and --json's output.
            if not math.isfinite(value):
                raise ValueError(f"{name}: {label} must be a finite number, got {part.strip()!r}")
        return cls(*values)


_COST_INDEX = {Category.CORRECT: 0, Category.DELAY: 1, Category.WRONG: 2, Category.OVERACT: 3}
DEFAULT_COSTS = SemanticCosts()


def translate(directive: Directive | None, move: Move, previous: Move) -> tuple[Category, bool]:
    """Φ: the category of ``move`` under the current directive (None once all are done) and whether it
    realizes that directive. Precedence follows the table of DESIGN §4, left to right."""
    if directive is not None and move is REALIZING_MOVE[directive]:
        return Category.CORRECT, True
    if move is Move.F:
        return (Category.NEUTRAL if directive is None else Category.DELAY), False
    return (Category.OVERACT if move is previous else Category.WRONG), False


@dataclass(frozen=True)
class PlannerParams:
    """Search parameters that are not θ."""

    eps: float = 1e-3
    """Smallest step cost."""
    w_dev: float = 0.05
    """Cost per metre of lateral distance from the route lane, per step."""
    w_goal: float = 1.0
    """Heuristic weight of the straight-line distance to the goal cell."""
    w_rep: float = 1.0
    """Heuristic weight of the obstacles' repulsive potential."""
    influence: float = 3.0
    """Distance [m] beyond which an obstacle adds no repulsive potential."""

    def to_json(self) -> dict:
        return {"eps": self.eps, "w_dev": self.w_dev, "w_goal": self.w_goal, "w_rep": self.w_rep,
                "influence": self.influence}


Heuristic = Literal["default", "none"]


@dataclass(frozen=True)
class Realization:
    """Where a directive was realized: the move's index, the cell it leads to, its world position and the
    clearance [m] to the nearest true obstacle there."""

    directive: Directive
    index: int
    cell: tuple[int, int]
    xy: tuple[float, float]
    clearance: float

    def to_json(self) -> dict:
        return {"directive": self.directive.value, "index": self.index, "cell": list(self.cell),
                "xy": [round(self.xy[0], 3), round(self.xy[1], 3)],
                "clearance": None if math.isinf(self.clearance) else round(self.clearance, 3)}


@dataclass(frozen=True)
class PlanResult:
    """The outcome of one search. ``found``: a path to the goal cell; ``complete``: it realizes every directive
    (k = T). When not complete, ``reason`` says why, and the path (if any) realizes as many as possible."""

    found: bool
    complete: bool
    reason: str
    directives: tuple[Directive, ...]
    theta: SemanticCosts | None
    cells: tuple[tuple[int, int], ...] = ()
    moves: tuple[Move, ...] = ()
    categories: tuple[Category, ...] = ()
    cost: float = math.inf
    realized: tuple[Realization, ...] = ()
    expansions: int = 0
    time_ms: float = 0.0
    heuristic: str = "default"
    params: PlannerParams = field(default_factory=PlannerParams)

    @property
    def overacts(self) -> int:
        return sum(c is Category.OVERACT for c in self.categories)

    def to_json(self) -> dict:
        theta = list(self.theta) if self.theta is not None else None
        return {
            "found": self.found, "complete": self.complete, "reason": self.reason,
            "directives": [d.value for d in self.directives],
            "cost": None if math.isinf(self.cost) else round(self.cost, 6),
            "cells": [list(c) for c in self.cells], "moves": [m.name for m in self.moves],
            "categories": [c.value for c in self.categories], "realized": [r.to_json() for r in self.realized],
            "expansions": self.expansions, "time_ms": round(self.time_ms, 4), "heuristic": self.heuristic,
            "params": {"theta": theta, **self.params.to_json()},
        }


def _heuristic_table(grid: LaneGrid, params: PlannerParams, heuristic: Heuristic) -> np.ndarray:
    """h(i, j): weighted distance to the goal cell plus the repulsive potential of the obstacles."""
    if heuristic == "none":
        return np.zeros((grid.rows, grid.lanes))
    rows = np.arange(grid.rows)[:, None] * grid.cell_length
    lanes = np.arange(grid.lanes)[None, :] * grid.lane_width
    gi, gj = grid.goal
    distance = np.hypot(gi * grid.cell_length - rows, gj * grid.lane_width - lanes)
    clearance = np.maximum(grid.cell_clearance, 0.1)
    potential = np.where(clearance < params.influence, 0.5 * (1.0 / clearance - 1.0 / params.influence) ** 2, 0.0)
    return params.w_goal * distance + params.w_rep * potential


def _successors(grid: LaneGrid, params: PlannerParams, heuristic: Heuristic) -> list[list[tuple]]:
    """For every cell index c = i·lanes + j: the free cells one row ahead as (move, c', geometric cost, h(c')).

    The table depends only on the grid and the parameters, so it is built once per grid and reused by every
    search on it (like a graph library's adjacency structure)."""
    cache_key = ("successors", heuristic, params)
    table = grid.cache.get(cache_key)
    if table is not None:
        return table
    lanes, gj = grid.lanes, grid.goal[1]
    h = _heuristic_table(grid, params, heuristic).tolist()
    blocked = grid.blocked.tolist()
    diagonal = math.hypot(grid.cell_length, grid.lane_width)
    geometric = (grid.cell_length, diagonal, diagonal)
    table = []
    for i in range(grid.rows):
        for j in range(lanes):
            successors = []
            if i + 1 < grid.rows:
                for move in (Move.F, Move.FL, Move.FR):
                    j2 = j + LANE_DELTA[move]
                    if 0 <= j2 < lanes and not blocked[i + 1][j2]:
                        cost = geometric[move] + params.w_dev * abs(j2 - gj) * grid.lane_width
                        successors.append((int(move), (i + 1) * lanes + j2, cost, h[i + 1][j2]))
            table.append(successors)
    grid.cache[cache_key] = table
    return table


@functools.lru_cache(maxsize=256)
def _semantic_table(directives: tuple[Directive, ...], theta: SemanticCosts
                    ) -> tuple[list[list[list[tuple]]], list[list[list[tuple[Category, bool]]]]]:
    """From Φ, for every k, previous move and move: the search's (semantic cost, k after the move, state offset
    of (move, k') within a cell), and the (category, advances) pair for tracing a path."""
    layers = len(directives) + 1
    search, trace = [], []
    for k in range(layers):
        directive = directives[k] if k < len(directives) else None
        search_k, trace_k = [], []
        for previous in Move:
            outcomes = [translate(directive, move, previous) for move in Move]
            trace_k.append(outcomes)
            search_k.append([(theta.of(category), k + int(advances), int(move) * layers + k + int(advances))
                             for move, (category, advances) in zip(Move, outcomes, strict=True)])
        search.append(search_k)
        trace.append(trace_k)
    return search, trace


def plan_path(
    grid: LaneGrid,
    directives: Sequence[Directive] = (),
    theta: SemanticCosts | None = DEFAULT_COSTS,
    heuristic: Heuristic = "default",
    params: PlannerParams = PlannerParams(),
) -> PlanResult:
    """Search the lane grid for a path to the goal that realizes ``directives`` in order.

    ``theta=None`` switches the semantic costs off (vanilla A*, which must be given no directives).
    ``heuristic="none"`` makes the search Dijkstra's, which returns the minimum-cost path. Ties break on
    insertion order, so the same input always gives the same path. Never raises on an infeasible request: the
    result says why.
    """
    started = time.perf_counter()
    directives = tuple(directives)
    if theta is None and directives:
        raise ValueError("directives need semantic costs: pass theta=SemanticCosts() or no directives")
    if heuristic not in ("default", "none"):
        raise ValueError(f"heuristic: expected 'default' or 'none', got {heuristic!r}")
    total = len(directives)

    def result(**kwargs: object) -> PlanResult:
        return PlanResult(directives=directives, theta=theta, heuristic=heuristic, params=params,
                          time_ms=(time.perf_counter() - started) * 1e3, **kwargs)  # type: ignore[arg-type]

    (si, sj), (gi, gj) = grid.start, grid.goal
    if grid.blocked[si, sj]:
        return result(found=False, complete=False, reason=f"start cell {grid.start} is blocked by obstacle(s) "
                      f"{list(grid.blocked_by.get(grid.start, ()))}")
    if grid.blocked[gi, gj]:
        return result(found=False, complete=False, reason=f"goal cell {grid.goal} is blocked by obstacle(s) "
                      f"{list(grid.blocked_by.get(grid.goal, ()))}")

    successors = _successors(grid, params, heuristic)
    eps = params.eps
    lanes = grid.lanes
    # A state is an integer: ((cell · 3) + previous move) · (T + 1) + k. Without semantic costs the previous
    # move changes no cost, so vanilla search keeps it at 0 and its state space is just the cells.
    semantic = theta is not None
    step = _semantic_table(directives, theta)[0] if semantic else None
    layers = total + 1
    stride = 3 * layers
    start_cell, goal_cell = si * lanes + sj, gi * lanes + gj
    start_state = start_cell * 3 * layers
    size = grid.rows * lanes * 3 * layers
    g_score = [math.inf] * size
    closed = bytearray(size)
    parent = [-1] * size
    g_score[start_state] = 0.0
    heap = [(0.0, 0, start_state, start_cell, 0, 0)]
    counter = expansions = 0
    goal_state = -1
    pop, push = heapq.heappop, heapq.heappush
    while heap:
        _, _, s, c, m_prev, k = pop(heap)
        if closed[s]:
            continue
        closed[s] = 1
        expansions += 1
        if c == goal_cell and k == total:
            goal_state = s
            break
        g = g_score[s]
        if semantic:
            options = step[k][m_prev]  # type: ignore[index]
            for m, c2, base, h2 in successors[c]:
                semantic_cost, k2, offset = options[m]
                s2 = c2 * stride + offset
                if closed[s2]:
                    continue
                cost = base + semantic_cost
                g2 = g + (cost if cost > eps else eps)
                if g2 < g_score[s2]:
                    g_score[s2] = g2
                    parent[s2] = s * 3 + m
                    counter += 1
                    push(heap, (g2 + h2, counter, s2, c2, m, k2))
        else:
            for m, c2, base, h2 in successors[c]:
                s2 = c2 * stride
                if closed[s2]:
                    continue
                g2 = g + (base if base > eps else eps)
                if g2 < g_score[s2]:
                    g_score[s2] = g2
                    parent[s2] = s * 3 + m
                    counter += 1
                    push(heap, (g2 + h2, counter, s2, c2, 0, 0))

    reason = ""
    complete = goal_state >= 0
    if not complete:
        # The search ran out, so every reachable state is closed. Keep the goal-cell state with the most
        # directives realized (then the lowest cost): the caller still gets a path, and the reason.
        best = None
        for k in range(total, -1, -1):
            candidates = [(g_score[s], s) for s in ((goal_cell * 3 + m) * layers + k for m in range(3)) if closed[s]]
            if candidates:
                best = (k, min(candidates)[1])
                break
        if best is None:
            return result(found=False, complete=False, expansions=expansions,
                          reason="no collision-free path reaches the goal cell")
        k_best, goal_state = best
        reason = (f"only {k_best} of {total} directives can be realized before the goal; "
                  f"directive {k_best + 1} ({directives[k_best].value}) cannot be realized")

    path_moves: list[Move] = []
    s = goal_state
    while s != start_state:
        s, m = divmod(parent[s], 3)
        path_moves.append(_MOVES[m])
    path_moves.reverse()
    return _trace(grid, directives, theta, path_moves, g_score[goal_state], result, expansions, complete, reason)


_MOVES = tuple(Move)


def _trace(grid, directives, theta, path_moves, cost, result, expansions, complete, reason) -> PlanResult:
    """Replay a move sequence through Φ to recover cells, categories and realization markers."""
    i, j = grid.start
    cells = [(i, j)]
    categories: list[Category] = []
    realized: list[Realization] = []
    outcomes = _semantic_table(directives, theta)[1] if theta is not None else None
    previous, k = Move.F, 0
    for index, move in enumerate(path_moves):
        i, j = i + 1, j + LANE_DELTA[move]
        cells.append((i, j))
        if theta is None:
            categories.append(Category.NEUTRAL)
            continue
        category, advances = outcomes[k][previous][move]  # type: ignore[index]
        categories.append(category)
        if advances:
            xy = grid.cell_center(i, j)
            realized.append(Realization(directives[k], index, (i, j), xy, float(grid.cell_clearance[i, j])))
            k += 1
        previous = move
    return result(found=True, complete=complete, reason=reason, cells=tuple(cells), moves=tuple(path_moves),
                  categories=tuple(categories), cost=cost, realized=tuple(realized), expansions=expansions)


def vanilla_astar(grid: LaneGrid, heuristic: Heuristic = "default", params: PlannerParams = PlannerParams()
                  ) -> PlanResult:
    """Vanilla A*: the same search with no directives and no semantic costs."""
    return plan_path(grid, (), theta=None, heuristic=heuristic, params=params)
