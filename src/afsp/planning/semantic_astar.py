"""Semantic-Guided A* (DESIGN §4; the paper's Algorithm 1).

The search runs over states s = (i, j, m_prev, k): the cell, the previous move and how many of the directives
A = (a_1 … a_T) are realized. F keeps the lane and advances one row; FL moves one lane left (+y), FR one lane
right, and a lateral move spans ``transition_rows`` rows (see :class:`PlannerParams`): the rows its smooth
lane-change step needs at the planned speed, so every path the search returns can be driven and every directive
it realizes shows in the reference. The translation logic Φ turns (current directive, move, previous move) into
a semantic category whose cost θ is added to the move's geometric cost, and says how k moves: up by one when
the move realizes the current directive, back when it reverts an earlier realization (:func:`advance`). A step
never costs less than ε, so the search stays a shortest-path problem on positive costs. A goal state is the
goal cell with k = T.

Vanilla A* is the same search with no directives and the semantic costs switched off.
"""

from __future__ import annotations

import functools
import heapq
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from enum import IntEnum, StrEnum
from typing import Literal, NamedTuple

import numpy as np

from afsp.planning.grid import LaneGrid
from afsp.planning.reference import ReferenceParams, drivable_speed, transition_rows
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


def translate(directive: Directive | None, move: Move, previous: Move, on_target: bool = True
              ) -> tuple[Category, bool]:
    """Φ: the category of ``move`` under the current directive (None once all are done) and whether it
    realizes that directive. Precedence follows the table of DESIGN §4, left to right. ``on_target``: the move
    ends in the directive's target lane (:func:`target_lanes`); only then can it realize the directive, and
    otherwise it is judged as any other move (an F is a DELAY, a lateral move WRONG or OVERACT)."""
    if directive is not None and move is REALIZING_MOVE[directive] and on_target:
        return Category.CORRECT, True
    if move is Move.F:
        return (Category.NEUTRAL if directive is None else Category.DELAY), False
    return (Category.OVERACT if move is previous else Category.WRONG), False


def target_lanes(directives: Sequence[Directive], start_lane: int) -> tuple[int, ...]:
    """The lane each directive leaves the car in when the guide is followed from ``start_lane``: LEFT one lane
    left of the previous directive's lane, RIGHT one right, KEEP the same (the first relative to the start).
    A directive is realized only by its move into that lane, so detours the path makes in between (to pass
    an obstacle) neither realize a directive nor cancel one: the wiggle FR, FL does not realize LEFT, and
    LEFT, LEFT from the middle of three lanes targets a fourth lane, which does not exist."""
    lanes, lane = [], start_lane
    for directive in directives:
        lane += LANE_DELTA[REALIZING_MOVE[directive]]
        lanes.append(lane)
    return tuple(lanes)


def advance(directives: Sequence[Directive], k: int, move: Move, previous: Move, on_target: bool = True
            ) -> tuple[Category, int]:
    """Φ with its bookkeeping: the category of ``move`` when ``k`` of ``directives`` are realized, and k after it
    (docs/planner.md, "Reverting a realization").

    - A move that realizes the current directive A[k] (its realizing move, into its target lane:
      ``on_target``) advances k by one (Φ's table, :func:`translate`).
    - **Reverting a realization.** While a directive is still pending (k < T), a lateral move that does not
      realize it and goes opposite to the most recent realized lateral directive A[p] (p the largest index
      below k with A[p] LEFT or RIGHT) undoes that realization: k ← p, so A[p] and every KEEP realized after
      it must be realized again (A[p] by moving back into its target lane). Its category is what the table
      says (WRONG, or OVERACT when it repeats the previous move), and its cost adds back the C_CORR each
      undone realization earned (:func:`semantic_cost`): undoing and redoing a directive costs C_WRONG, not
      C_WRONG + C_CORR = 0. Without this the wiggle FL, FR, FL would keep LEFT realized while the car drives
      back out of the lane it asked for.
    - Once every directive is realized (k = T) nothing is reverted: the lane change back to the route lane
      after the last directive is the ordinary end of a manoeuvre, priced by the table, and the plan stays
      complete. A realizing move never reverts (a RIGHT after a LEFT is what the guide asked for).
    """
    total = len(directives)
    category, realizes = translate(directives[k] if k < total else None, move, previous, on_target)
    if realizes:
        return category, k + 1
    if move is Move.F or k == total:
        return category, k
    for p in range(k - 1, -1, -1):
        if directives[p] is not Directive.KEEP:
            if LANE_DELTA[REALIZING_MOVE[directives[p]]] == -LANE_DELTA[move]:
                return category, p
            break
    return category, k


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
    transition_rows: int | None = None
    """Rows a lateral move (FL, FR) spans. None (default): derived from the planned speed, the lane width, the
    cell length and the reference's curvature bound (:func:`afsp.planning.reference.transition_rows`; 5 rows
    for 3 m cells and lanes at 4.2 m/s), so that the lane-change step of the reference fits inside the move.
    1 is the one-row move set of the original search, which the reference cannot drive at speed (kept for
    regression runs of the old behaviour)."""

    legacy: bool = False
    """The original search, exactly, for regression runs of the old behaviour: one-row moves (whatever
    ``transition_rows`` says), Φ without target lanes or reverting, and the heuristic without the pending
    rewards. Its paths realize directives the reference cannot drive and let a wiggle realize LEFT, LEFT."""

    def __post_init__(self) -> None:
        rows = self.transition_rows
        if rows is not None and (isinstance(rows, bool) or not isinstance(rows, int) or rows < 1):
            raise ValueError(f"transition_rows: expected a whole number of rows >= 1 or None, got {rows!r}")

    def to_json(self) -> dict:
        return {"eps": self.eps, "w_dev": self.w_dev, "w_goal": self.w_goal, "w_rep": self.w_rep,
                "influence": self.influence, "transition_rows": self.transition_rows, "legacy": self.legacy}

    def resolved(self, grid: LaneGrid, speed: float | None = None,
                 reference_params: ReferenceParams = ReferenceParams()) -> PlannerParams:
        """These parameters with ``transition_rows`` fixed: kept when set, else derived at ``speed`` (default:
        the grid's target speed)."""
        if self.legacy:
            return replace(self, transition_rows=1)
        if self.transition_rows is not None:
            return self
        speed = speed if speed is not None else grid.target_speed
        if speed is None:
            raise ValueError("transition_rows: a drivable lane change depends on the planned speed; pass speed= "
                             "or PlannerParams(transition_rows=...)")
        rows = transition_rows(grid.cell_length, grid.lane_width, speed, reference_params)
        return replace(self, transition_rows=rows)


PLANNER_MOVES = ("drivable", "legacy")


def planner_params(moves: str = "drivable", **changes: float) -> PlannerParams:
    """The planner parameters of ``--planner-moves``: ``drivable`` (default) spans each lane change over the
    rows the reference needs to drive it, with target lanes and reverting in Φ (docs/planner.md);
    ``legacy`` is the original search (one-row moves, Φ's table alone), for regression runs."""
    if moves not in PLANNER_MOVES:
        raise ValueError(f"--planner-moves: expected one of {', '.join(PLANNER_MOVES)}, got {moves!r}")
    return PlannerParams(legacy=moves == "legacy", **changes)


Heuristic = Literal["default", "none"]


@dataclass(frozen=True)
class LaneChangeUnderWay:
    """A lane change the car is part of the way through when the plan starts (re-planning while it drives
    one): ``move`` (FL or FR) out of the start cell's lane, and ``done``, the fraction ξ ∈ (0, ½) of its
    step's length already driven (the car has not crossed into the new lane yet). A plan whose first move
    continues it spans only the rows left, and its reference continues the step from where the car is on it
    (:func:`afsp.planning.reference.lane_change_under_way`), instead of starting a new one at the lane centre:
    at highway speed a change takes longer than the time between two plans, so restarting it each plan means
    it is never completed."""

    move: Move
    done: float

    def __post_init__(self) -> None:
        if self.move is Move.F:
            raise ValueError("LaneChangeUnderWay.move: expected FL or FR, got F")
        if not 0.0 < self.done < 0.5:
            raise ValueError(f"LaneChangeUnderWay.done: expected a fraction in (0, 0.5), got {self.done!r}")

    def rows_done(self, transition_rows: int) -> int:
        """The rows of an n-row lane change behind the start: round(ξ·n), at most n // 2."""
        return min(round(self.done * transition_rows), transition_rows // 2)


@dataclass(frozen=True)
class Realization:
    """Where a directive was realized: the move's index, the cell it leads to (for a lane change: the end of
    its span, where the car is at the new lane's centre), its world position and the clearance [m] to the
    nearest true obstacle there."""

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
    (k = T). When not complete, ``reason`` says why, and the path (if any) realizes as many as possible.

    ``cells`` has one cell per grid row (a lane change reports the old lane for the first half of its span and
    the new lane after); ``moves`` and ``categories`` have one entry per move, and a lateral move spans
    ``params.transition_rows`` rows (``params`` is resolved: the number of rows used is always set)."""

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
    speed: float | None = None
    """The speed [m/s] the path's lane changes are drivable at: the planned speed, or lower when only shorter
    lane changes leave a path (the reference must then run at it). None when ``transition_rows`` was fixed by
    the caller, or when only the one-row moves of the last resort leave a path (``reason`` then says so)."""
    under_way: float = 0.0
    """The fraction of its step the path's first move had driven before the start: ``done`` of the lane change
    under way that it continues (:class:`LaneChangeUnderWay`), else 0 (the reference then starts a new step)."""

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
            "speed": None if self.speed is None else round(self.speed, 4),
            "under_way": round(self.under_way, 4),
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


def move_span(move: Move, previous: Move, transition_rows: int, rows_done: int = 0) -> tuple[int, int]:
    """(rows the move advances, rows of it reported in the old lane) for ``move`` after ``previous``.

    - F: one row.
    - A lane change: n = ``transition_rows`` rows; the lane index switches after n // 2 of them, where the
      reference centres the move's step (at most n·Δx long): the step starts no earlier than the move, so the
      steps of consecutive moves never overlap and the first is never pushed forward by the start.
    - A lane change right after one in the same direction continues it (a double lane change): it switches at
      once and spans ceil((n+1)/2) rows. The reference only needs same-direction steps D/2 apart (their sum
      keeps the single-step curvature bound), and this spacing leaves an opposite change after it a full D.
    - The first move of a plan that continues a lane change under way (:class:`LaneChangeUnderWay`) has
      ``rows_done`` of its n rows behind the start: it spans the n - rows_done left, and switches after the
      n // 2 - rows_done of its first half that are left (at once when the car is about to cross).
    With n = 1 all three are the original one-row moves.
    """
    if move is Move.F:
        return 1, 0
    if move is previous:
        return (transition_rows + 2) // 2, 0
    return transition_rows - rows_done, max(transition_rows // 2 - rows_done, 0)


def _successors(grid: LaneGrid, params: PlannerParams, heuristic: Heuristic,
                deviation_from: int = 0) -> list[list[tuple]]:
    """For every cell index c = i·lanes + j and previous move m: at ``c·3 + m`` the cells a move reaches as
    (move, c', geometric cost, h(c'), lane of c'); spans as :func:`move_span` says.

    The cells the path reports for the rows a move spans must be free, as every cell of a path is. (Requiring
    both lanes over a lane change's whole span instead would close every slalom of the paper's scenes; how
    close the smooth step passes an obstacle is judged on the reference by the refiner's acceptance and kept
    clear by the MPC.) A lane change costs the chord sqrt((rows·Δx)² + W²) plus w_dev for each row it spans, in
    the lane the path reports for that row, so a long move pays the same deviation as the rows it replaces;
    rows before ``deviation_from`` pay none (``LaneGrid.deviation_from_row``, for a search with directives).

    The table depends only on the grid and the (resolved) parameters, so it is built once per grid and reused
    by every search on it (like a graph library's adjacency structure)."""
    cache_key = ("successors", heuristic, params, deviation_from)
    table = grid.cache.get(cache_key)
    if table is not None:
        return table
    n = params.transition_rows
    assert n is not None, "resolve PlannerParams before searching"
    moves_from = _move_builder(grid, params, heuristic, deviation_from)
    spans = [[move_span(m, p, n) for m in Move] for p in Move]
    table = [moves_from(i, j, spans[previous]) for i in range(grid.rows) for j in range(grid.lanes)
             for previous in Move]
    grid.cache[cache_key] = table
    return table


def _move_builder(grid: LaneGrid, params: PlannerParams, heuristic: Heuristic, deviation_from: int = 0):
    """``moves_from(i, j, spans)``: the successor entries of cell (i, j) when move m spans ``spans[m]`` (rows,
    rows in the old lane), as :func:`_successors` lists them. Kept in the grid's cache, like the table: a start
    under way rebuilds the start's entry for every span and prefix the search tries."""
    cache_key = ("moves_from", heuristic, params, deviation_from)
    cached = grid.cache.get(cache_key)
    if cached is not None:
        return cached
    lanes, gj = grid.lanes, grid.goal[1]
    h = _heuristic_table(grid, params, heuristic).tolist()
    blocked = grid.blocked.tolist()
    deviation = params.w_dev * grid.lane_width

    def paying(a: int, b: int) -> int:
        """How many of rows a..b pay the goal-lane deviation (those from row ``deviation_from`` on)."""
        return max(0, b - max(a, deviation_from) + 1)

    def moves_from(i: int, j: int, spans: Sequence[tuple[int, int]]) -> list[tuple]:
        successors = []
        for move in Move:
            rows, before = spans[move]
            end, j2 = i + rows, j + LANE_DELTA[move]
            if end >= grid.rows or not 0 <= j2 < lanes:
                continue
            if any(blocked[r][j if r - i <= before else j2] for r in range(i + 1, end + 1)):
                continue
            geometric = grid.cell_length if move is Move.F else math.hypot(rows * grid.cell_length, grid.lane_width)
            cost = geometric + deviation * (paying(i + 1, i + before) * abs(j - gj)
                                            + paying(i + before + 1, end) * abs(j2 - gj))
            successors.append((int(move), end * lanes + j2, cost, h[end][j2], j2))
        return successors

    grid.cache[cache_key] = moves_from
    return moves_from


_DIRECTIVE_MOVE = {Directive.LEFT: Move.FL, Directive.RIGHT: Move.FR}


def _with_start_under_way(grid: LaneGrid, params: PlannerParams, heuristic: Heuristic, table: list[list[tuple]],
                          under_way: LaneChangeUnderWay | None, commit: bool = False,
                          deviation_from: int = 0) -> list[list[tuple]]:
    """``table`` with the start state's moves replaced by those of a start part of the way into ``under_way``:
    its move then spans only the rows left (:func:`move_span`). No state but the start is on row 0, so only
    its entry changes. A continued change costs the chord of its remaining rows, like any lane change.
    ``commit``: the continued change is the start's only move (module docstring of :func:`plan_path`)."""
    n = params.transition_rows
    assert n is not None
    done = under_way.rows_done(n) if under_way is not None else 0
    if done == 0 and not commit:
        return table
    assert under_way is not None
    spans = [move_span(m, Move.F, n, done if m is under_way.move else 0) for m in Move]
    si, sj = grid.start
    table = list(table)
    successors = _move_builder(grid, params, heuristic, deviation_from)(si, sj, spans)
    if commit:
        successors = [entry for entry in successors if entry[0] == int(under_way.move)]
    table[(si * grid.lanes + sj) * 3 + Move.F] = successors
    return table


def _legacy_advance(directives: Sequence[Directive], k: int, move: Move, previous: Move) -> tuple[Category, int]:
    category, realizes = translate(directives[k] if k < len(directives) else None, move, previous)
    return category, k + int(realizes)


def semantic_cost(theta: SemanticCosts, category: Category, k: int, k_after: int) -> float:
    """The semantic cost of a move that takes k to ``k_after``: θ of its category, and for a move that reverts
    realizations (k_after < k) their rewards back, -C_CORR each, so that every directive earns C_CORR once,
    for the realization that stands, and undoing one costs its category's price on top of the reward lost."""
    return theta.of(category) - max(k - k_after, 0) * theta.c_corr


@functools.lru_cache(maxsize=256)
def _semantic_table(directives: tuple[Directive, ...], theta: SemanticCosts, legacy: bool = False
                    ) -> tuple[list, list]:
    """From Φ (:func:`advance`), for every k, previous move and whether the move ends in A[k]'s target lane:
    per move the search's (semantic cost, k after the move, state offset of (move, k') within a cell), and
    the (category, k') pair for tracing a path."""
    layers = len(directives) + 1
    search, trace = [], []
    for k in range(layers):
        search_k, trace_k = [], []
        for previous in Move:
            both_search, both_trace = [], []
            for on_target in (True, False):
                if legacy:  # the original Φ: any realizing move realizes, nothing is reverted
                    outcomes = [_legacy_advance(directives, k, move, previous) for move in Move]
                else:
                    outcomes = [advance(directives, k, move, previous, on_target) for move in Move]
                both_trace.append(outcomes)
                both_search.append([(semantic_cost(theta, category, k, k2), k2, int(move) * layers + k2)
                                    for move, (category, k2) in zip(Move, outcomes, strict=True)])
            search_k.append(both_search)
            trace_k.append(both_trace)
        search.append(search_k)
        trace.append(trace_k)
    return search, trace


def plan_path(
    grid: LaneGrid,
    directives: Sequence[Directive] = (),
    theta: SemanticCosts | None = DEFAULT_COSTS,
    heuristic: Heuristic = "default",
    params: PlannerParams = PlannerParams(),
    *,
    speed: float | None = None,
    reference_params: ReferenceParams = ReferenceParams(),
    under_way: LaneChangeUnderWay | None = None,
) -> PlanResult:
    """Search the lane grid for a path to the goal that realizes ``directives`` in order.

    ``theta=None`` switches the semantic costs off (vanilla A*, which must be given no directives).
    ``heuristic="none"`` makes the search Dijkstra's, which returns the minimum-cost path. Ties break on
    insertion order, so the same input always gives the same path. Lane changes span the rows the reference
    needs at ``speed`` (default: the grid's target speed) under ``reference_params``, unless
    ``params.transition_rows`` fixes them; when no path fits those, shorter lane changes (down to the vehicle's
    tightest curvature) are tried and the result's ``speed`` says how slow the path must then be driven.
    Never raises on an infeasible request: the result says why, and when the path can realize only the first k'
    directives it is the best path for those k' (the rest dropped). ``under_way``: the car starts part of the
    way through a lane change, which the first move may continue over the rows left (:class:`LaneChangeUnderWay`;
    the result's ``under_way`` says whether the path does); a leading KEEP before a directive for that change is
    already driven and is dropped (the result's ``directives`` are those searched).
    """
    started = time.perf_counter()
    directives = tuple(directives)
    if theta is None and directives:
        raise ValueError("directives need semantic costs: pass theta=SemanticCosts() or no directives")
    if (under_way is not None and len(directives) > 1 and directives[0] is Directive.KEEP
            and _DIRECTIVE_MOVE.get(directives[1]) is under_way.move):
        # The KEEP was driven before the change it precedes began: the change is under way. Searched again, the
        # KEEP took the car back to its lane centre to be realized, and a decision that re-planned every half
        # second ([KEEP, RIGHT] while the change began) was never driven (highway-v0 dense seed 2).
        directives = directives[1:]
    if heuristic not in ("default", "none"):
        raise ValueError(f"heuristic: expected 'default' or 'none', got {heuristic!r}")
    derived = params.transition_rows is None and not params.legacy
    params = params.resolved(grid, speed, reference_params)
    spans = [params.transition_rows]
    planned_speed = None
    if derived:
        planned_speed = speed if speed is not None else grid.target_speed
        # When no path fits lane changes of the planned length, shorter ones down to the vehicle's tightest
        # curvature are tried, each drivable at a lower speed: a slower plan beats none (or a partial one).
        while spans[-1] > 1 and drivable_speed(spans[-1] - 1, grid.cell_length, grid.lane_width,
                                               reference_params) is not None:
            spans.append(spans[-1] - 1)
        # The last resort is the original one-row move set: a path whose lane changes the reference smooths
        # over more rows than the grid checked (the MPC then keeps the clearance). Its result says so.
        if spans[-1] > 1:
            spans.append(1)
    total = len(directives)
    expansions = 0
    # With directives the decision owns the return to the goal lane (a later plan makes it when the goal lies
    # beyond the prediction horizon, LaneGrid.deviation_from_row); vanilla A* keeps its route-lane cost on
    # every row, the baseline's definition.
    deviation_from = grid.deviation_from_row if directives else 0

    def result(**kwargs: object) -> PlanResult:
        return PlanResult(directives=directives, theta=theta, heuristic=heuristic,
                          time_ms=(time.perf_counter() - started) * 1e3, expansions=expansions,
                          **kwargs)  # type: ignore[arg-type]

    (si, sj), (gi, gj) = grid.start, grid.goal
    if grid.blocked[si, sj]:
        return result(found=False, complete=False, params=params, reason=f"start cell {grid.start} is blocked by "
                      f"obstacle(s) {list(grid.blocked_by.get(grid.start, ()))}")
    if grid.blocked[gi, gj]:
        return result(found=False, complete=False, params=params, reason=f"goal cell {grid.goal} is blocked by "
                      f"obstacle(s) {list(grid.blocked_by.get(grid.goal, ()))}")

    def attempt(span: int, realizable: int, commit: bool = False) -> PlanResult | None:
        """The best path with lane changes over ``span`` rows realizing the first ``realizable`` directives
        (``commit``: continuing the change under way)."""
        nonlocal expansions
        at = replace(params, transition_rows=span)
        table = _with_start_under_way(grid, at, heuristic, _successors(grid, at, heuristic, deviation_from),
                                      under_way, commit, deviation_from)
        moves, cost, more = _search(grid, table, directives[:realizable], theta, at.eps,
                                    heuristic == "default" and not at.legacy, at.legacy)
        expansions += more
        if moves is None:
            return None
        at_speed = None
        if derived and span == spans[0]:
            at_speed = planned_speed
        elif derived:
            at_speed = drivable_speed(span, grid.cell_length, grid.lane_width, reference_params)
        reason = "" if realizable == total else (
            f"only {realizable} of {total} directives can be realized before the goal; directive "
            f"{realizable + 1} ({directives[realizable].value}) cannot be realized")
        if derived and span == 1 and spans[0] > 1:
            slowest = drivable_speed(spans[-2], grid.cell_length, grid.lane_width, reference_params)
            reason = "; ".join(filter(None, (reason, (
                f"no path with drivable lane changes ({spans[0]} rows at {planned_speed:g} m/s, down to "
                f"{spans[-2]} rows at {slowest:.2f} m/s): planned with one-row lane changes, which the "
                f"reference smooths over more rows than the grid checked"))))
        return _trace(grid, directives[:realizable], theta, at, at_speed, moves, cost, result,
                      realizable == total, reason, under_way)

    # Preference, first found wins: every directive with drivable lane changes (the longest span first, i.e.
    # the fastest); then the longest prefix of them with drivable lane changes (realizing a prefix is
    # monotone: a path that realizes k' directives also completes any shorter prefix, since after the last
    # one nothing is reverted); only then, where nothing is drivable, the one-row moves of the last resort.
    drivable = [span for span in spans if span > 1 or not derived or spans[0] == 1]
    last_resort = [span for span in spans if span not in drivable]
    order = [(span, total, False) for span in drivable]
    order += [(span, k, False) for k in range(total - 1, -1, -1) for span in drivable]
    order += [(span, k, False) for span in last_resort for k in range(total, -1, -1)]
    # A change under way that the first directive asks for is continued: only if no complete path continues it
    # is it left (the car steered back). As one option among others the search took the car back whenever an F
    # move was marginally cheaper (a small C_DELAY after refinement, a heuristic's potential near the next car)
    # and started the change again later, and in traffic that re-plans every half second it was never driven.
    if under_way is not None and directives and _DIRECTIVE_MOVE.get(directives[0]) is under_way.move:
        order = [(span, total, True) for span in drivable] + order
    for span, realizable, commit in order:
        found = attempt(span, realizable, commit)
        if found is not None:
            return replace(found, directives=directives, expansions=expansions,
                           time_ms=(time.perf_counter() - started) * 1e3)
    return result(found=False, complete=False, params=params, reason="no collision-free path reaches the goal cell")


def _search(grid: LaneGrid, successors: list[list[tuple]], directives: tuple[Directive, ...],
            theta: SemanticCosts | None, eps: float, guided: bool = True, legacy: bool = False
            ) -> tuple[list[Move] | None, float, int]:
    """A* (Dijkstra with h ≡ 0) to a goal state with k = T: its moves and cost, or None, and the expansions.

    ``guided``: while a directive is pending the heuristic also counts the next reward, C_CORR, so that a
    state that has not yet realized it is not judged worse for a reward it will still earn; without it the
    search runs down whichever branch realized its directives first (with lane changes spanning several rows,
    the first goal it pops is then far from the cheapest, and θ stops changing the path). Counting every
    pending reward, (T - k)·C_CORR, finds the cheapest path on the paper's scenes too, but expands 1.6 times
    as many states on the 1 km benchmark."""
    total = len(directives)
    lanes = grid.lanes
    (si, sj), (gi, gj) = grid.start, grid.goal
    # A state is an integer: ((cell · 3) + previous move) · (T + 1) + k. The previous move sets the span of a
    # lane change (a continued one is shorter), so vanilla search keeps it too, with k always 0.
    semantic = theta is not None
    step = _semantic_table(directives, theta, legacy)[0] if semantic else None
    pending = [min(total - k, 1) * theta.c_corr if semantic and guided else 0.0 for k in range(total + 1)]
    # The lane A[k] must be realized into; -1 once all are done (no lane matches, nothing more is realized).
    targets = (*target_lanes(directives, sj), -1)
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
            on_target, off_target = step[k][m_prev]  # type: ignore[index]
            target = targets[k]
            for m, c2, base, h2, j2 in successors[c * 3 + m_prev]:
                semantic_cost, k2, offset = (on_target if j2 == target else off_target)[m]
                s2 = c2 * stride + offset
                if closed[s2]:
                    continue
                cost = base + semantic_cost
                g2 = g + (cost if cost > eps else eps)
                if g2 < g_score[s2]:
                    g_score[s2] = g2
                    parent[s2] = s * 3 + m
                    counter += 1
                    push(heap, (g2 + h2 + pending[k2], counter, s2, c2, m, k2))
        else:
            for m, c2, base, h2, _ in successors[c * 3 + m_prev]:
                s2 = c2 * stride + m
                if closed[s2]:
                    continue
                g2 = g + (base if base > eps else eps)
                if g2 < g_score[s2]:
                    g_score[s2] = g2
                    parent[s2] = s * 3 + m
                    counter += 1
                    push(heap, (g2 + h2, counter, s2, c2, m, 0))
    if goal_state < 0:
        return None, math.inf, expansions
    path_moves: list[Move] = []
    s = goal_state
    while s != start_state:
        s, m = divmod(parent[s], 3)
        path_moves.append(_MOVES[m])
    path_moves.reverse()
    return path_moves, g_score[goal_state], expansions


_MOVES = tuple(Move)


def _trace(grid, directives, theta, params, speed, path_moves, cost, result, complete, reason, under_way=None
           ) -> PlanResult:
    """Replay a move sequence through Φ to recover the cells (one per row), the categories and the standing
    realizations (a reverted realization is dropped; its directive is realized again later)."""
    i, j = grid.start
    cells = [(i, j)]
    categories: list[Category] = []
    realized: list[Realization] = []
    outcomes = _semantic_table(directives, theta, params.legacy)[1] if theta is not None else None
    targets = target_lanes(directives, grid.start[1])
    previous, k = Move.F, 0
    done = under_way.rows_done(params.transition_rows) if under_way is not None else 0
    continues = done > 0 and bool(path_moves) and path_moves[0] is under_way.move
    for index, move in enumerate(path_moves):
        rows_done = done if index == 0 and continues else 0
        (rows, before), j2 = move_span(move, previous, params.transition_rows, rows_done), j + LANE_DELTA[move]
        cells.extend((i + r, j if r <= before else j2) for r in range(1, rows + 1))
        i, j = i + rows, j2
        if theta is None:
            categories.append(Category.NEUTRAL)
            previous = move
            continue
        on_target = k < len(directives) and j == targets[k]
        category, k2 = outcomes[k][previous][0 if on_target else 1][move]  # type: ignore[index]
        categories.append(category)
        del realized[k2:]
        if k2 > k:
            realized.append(Realization(directives[k], index, (i, j), grid.cell_center(i, j),
                                        float(grid.cell_clearance[i, j])))
        k = k2
        previous = move
    return result(found=True, complete=complete, reason=reason, cells=tuple(cells), moves=tuple(path_moves),
                  categories=tuple(categories), cost=cost, realized=tuple(realized), params=params, speed=speed,
                  under_way=under_way.done if continues else 0.0)


def vanilla_astar(grid: LaneGrid, heuristic: Heuristic = "default", params: PlannerParams = PlannerParams(),
                  *, speed: float | None = None) -> PlanResult:
    """Vanilla A*: the same search with no directives and no semantic costs (and the same drivable moves)."""
    return plan_path(grid, (), theta=None, heuristic=heuristic, params=params, speed=speed)
