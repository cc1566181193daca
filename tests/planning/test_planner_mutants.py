"""Small planner facts that the brute-force property tests do not pin (mutation survivors of
``semantic_astar.py``, docs/testing.md): the heuristic's distance term, speed resolution from the grid, timing
fields and the JSON contract's keys."""

from __future__ import annotations

import math

import numpy as np
import pytest

from afsp.planning import PlannerParams, build_grid, plan_path, vanilla_astar
from afsp.planning.reference import transition_rows
from afsp.planning.semantic_astar import _heuristic_table
from afsp.scenario import Directive, load_scenario


def test_the_default_heuristic_without_the_potential_is_the_distance_to_the_goal_cell():
    grid = build_grid(load_scenario("paper-s1"))
    h = _heuristic_table(grid, PlannerParams(w_rep=0.0, w_goal=1.0), "default")
    gi, gj = grid.goal
    for i, j in [(0, 0), (0, 2), (5, 1), (gi, gj), (gi, 0)]:
        expected = math.hypot((gi - i) * grid.cell_length, (gj - j) * grid.lane_width)
        assert h[i, j] == pytest.approx(expected)
    assert np.all(_heuristic_table(grid, PlannerParams(), "none") == 0.0)


def test_without_a_speed_the_lane_change_span_comes_from_the_grid_target_speed():
    grid = build_grid(load_scenario("paper-s1"))  # target speed 4.2 m/s
    resolved = PlannerParams().resolved(grid)
    assert resolved.transition_rows == transition_rows(grid.cell_length, grid.lane_width, 4.2)
    assert PlannerParams().resolved(grid, speed=9.0).transition_rows > resolved.transition_rows


@pytest.mark.parametrize("guide", [(Directive.RIGHT, Directive.KEEP, Directive.LEFT), (Directive.LEFT,) * 4])
def test_every_result_is_timed_and_carries_the_json_contract(guide):
    grid = build_grid(load_scenario("paper-s1"))
    result = plan_path(grid, guide)  # the second guide cannot be realized: a partial plan
    assert result.time_ms > 0.0
    data = result.to_json()
    assert {"found", "complete", "reason", "cells", "moves", "categories", "cost", "realized", "expansions",
            "time_ms", "heuristic", "params"} <= set(data)
    assert {"theta", "eps", "w_dev", "w_goal", "w_rep", "influence", "transition_rows"} <= set(data["params"])
    assert data["cost"] == pytest.approx(result.cost, abs=1e-6)
    first = data["realized"][0]
    assert first["cell"] == list(result.realized[0].cell)
    assert first["clearance"] == pytest.approx(result.realized[0].clearance, abs=1e-3)


def test_vanilla_astar_defaults_to_the_distance_heuristic():
    grid = build_grid(load_scenario("paper-s1"))
    assert vanilla_astar(grid).heuristic == "default"


def test_an_infeasible_result_is_timed_and_its_json_has_no_cost():
    # Every lane blocked across one row: no path; its cost is infinite and the JSON says null.
    grid = build_grid(load_scenario("paper-s1"))
    blocked = grid.blocked.copy()
    blocked[10, :] = True
    walled = type(grid)(**{**{f: getattr(grid, f) for f in grid.__dataclass_fields__ if f != "cache"},
                           "blocked": blocked})
    for result in (plan_path(walled, (Directive.KEEP,)), vanilla_astar(walled)):
        assert not result.found and result.time_ms > 0.0
        assert result.to_json()["cost"] is None
