"""Property tests of the Semantic-Guided A* on random small grids, against brute-force enumeration."""

import itertools
import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from afsp.planning import Category, LaneGrid, PlannerParams, SemanticCosts, plan_path, vanilla_astar
from afsp.scenario import Directive


def make_grid(blocked: np.ndarray, start_lane: int, goal_lane: int, cell_length: float = 3.0,
              lane_width: float = 3.0) -> LaneGrid:
    rows, lanes = blocked.shape
    return LaneGrid(rows=rows, lanes=lanes, cell_length=cell_length, lane_width=lane_width, origin_x=0.0,
                    lateral_offset=0.0, start=(0, start_lane), goal=(rows - 1, goal_lane),
                    blocked=blocked.astype(bool), obstacles=(), inflated=(), ego_half_width=1.0,
                    cell_clearance=np.full((rows, lanes), 5.0))


LATERAL = {"F": 0, "FL": 1, "FR": -1}
WANTED = {Directive.LEFT: "FL", Directive.RIGHT: "FR", Directive.KEEP: "F"}


def enumerate_costs(grid, directives, costs, params=PlannerParams()):
    """Every forward move sequence, scored straight from DESIGN §4's table; yields (cost, moves, realized_k)."""
    width, diagonal = grid.lane_width, math.hypot(grid.cell_length, grid.lane_width)
    for moves in itertools.product(("F", "FL", "FR"), repeat=grid.rows - 1):
        lane, previous, k, total = grid.start[1], "F", 0, 0.0
        feasible = True
        for row, move in enumerate(moves, start=1):
            lane += LATERAL[move]
            if not 0 <= lane < grid.lanes or grid.blocked[row, lane]:
                feasible = False
                break
            if costs is None:
                semantic = 0.0
            else:
                current = directives[k] if k < len(directives) else None
                if current is not None and move == WANTED[current]:
                    semantic, k = costs.c_corr, k + 1
                elif move == "F":
                    semantic = 0.0 if current is None else costs.c_delay
                elif move == previous:
                    semantic = costs.c_over
                else:
                    semantic = costs.c_wrong
            geometric = grid.cell_length if move == "F" else diagonal
            total += max(geometric + params.w_dev * abs(lane - grid.goal[1]) * width + semantic, params.eps)
            previous = move
        if feasible and lane == grid.goal[1] and not grid.blocked[0, grid.start[1]]:
            yield total, moves, k


@st.composite
def problems(draw):
    rows = draw(st.integers(2, 7))
    lanes = draw(st.integers(1, 4))
    cells = draw(st.lists(st.booleans(), min_size=rows * lanes, max_size=rows * lanes))
    blocked = np.array(cells).reshape(rows, lanes) & (draw(st.floats(0, 1)) < 0.8)
    start, goal = draw(st.integers(0, lanes - 1)), draw(st.integers(0, lanes - 1))
    blocked[0, start] = draw(st.booleans()) and draw(st.booleans()) and blocked[0, start]
    directives = tuple(draw(st.lists(st.sampled_from(list(Directive)), max_size=3)))
    costs = SemanticCosts(draw(st.sampled_from([-5.0, -1.0, -0.2])), draw(st.sampled_from([1.0, 0.3, 0.0])),
                          draw(st.sampled_from([5.0, 2.0])), draw(st.sampled_from([0.8, 3.0])))
    return make_grid(blocked, start, goal), directives, costs


@given(problems())
def test_dijkstra_returns_the_brute_force_minimum(problem):
    grid, directives, costs = problem
    result = plan_path(grid, directives, costs, heuristic="none")
    complete_costs = [c for c, _, k in enumerate_costs(grid, directives, costs) if k == len(directives)]
    if complete_costs:
        assert result.complete
        assert math.isclose(result.cost, min(complete_costs), rel_tol=1e-9, abs_tol=1e-9)
    else:
        assert not result.complete and result.reason


@given(problems())
def test_vanilla_dijkstra_returns_the_geometric_minimum(problem):
    grid, _, _ = problem
    result = vanilla_astar(grid, heuristic="none")
    all_costs = [c for c, _, _ in enumerate_costs(grid, (), None)]
    assert result.found == bool(all_costs)
    if all_costs:
        assert math.isclose(result.cost, min(all_costs), rel_tol=1e-9, abs_tol=1e-9)
        assert set(result.categories) <= {Category.NEUTRAL}


@given(problems(), st.sampled_from(["default", "none"]))
def test_paths_stay_on_free_cells_and_advance_one_row_per_move(problem, heuristic):
    grid, directives, costs = problem
    result = plan_path(grid, directives, costs, heuristic=heuristic)
    if not result.found:
        return
    assert result.cells[0] == grid.start and result.cells[-1] == grid.goal
    assert len(result.moves) == len(result.categories) == len(result.cells) - 1 == grid.rows - 1
    for (i0, j0), (i1, j1), move in zip(result.cells, result.cells[1:], result.moves, strict=False):
        assert i1 == i0 + 1 and j1 - j0 == LATERAL[move.name]
        assert 0 <= j1 < grid.lanes and not grid.blocked[i1, j1]
    recomputed = [c for c, moves, _ in enumerate_costs(grid, directives, costs)
                  if moves == tuple(m.name for m in result.moves)]
    assert recomputed and math.isclose(result.cost, recomputed[0], rel_tol=1e-9, abs_tol=1e-9)


@given(problems(), st.sampled_from(["default", "none"]))
def test_a_complete_result_realizes_the_directives_in_order(problem, heuristic):
    grid, directives, costs = problem
    result = plan_path(grid, directives, costs, heuristic=heuristic)
    feasible = any(k == len(directives) for _, _, k in enumerate_costs(grid, directives, costs))
    assert result.complete == feasible
    if not result.complete:
        return
    assert tuple(r.directive for r in result.realized) == directives
    indices = [r.index for r in result.realized]
    assert indices == sorted(set(indices))
    for r in result.realized:
        assert result.moves[r.index].name == WANTED[r.directive]
        assert result.categories[r.index] is Category.CORRECT
        assert result.cells[r.index + 1] == r.cell
    assert sum(c is Category.CORRECT for c in result.categories) == len(directives)


@given(problems())
def test_a_grid_reused_by_other_requests_still_gives_the_brute_force_minimum(problem):
    # A grid caches its search tables; requests with other directives, costs, heuristic and parameters made on it
    # first must not change the answer. The brute-force minimum is the independent expectation, and a repeat of
    # the same request must give the same path (ties break on insertion order, not on leftover state).
    grid, directives, costs = problem
    plan_path(grid, directives, costs, heuristic="none", params=PlannerParams(w_dev=2.5))
    plan_path(grid, directives[::-1] + (Directive.LEFT,), SemanticCosts(-0.2, 0.0, 2.0, 3.0), heuristic="none")
    vanilla_astar(grid, heuristic="none")
    plan_path(grid, directives, costs, heuristic="default")
    result = plan_path(grid, directives, costs, heuristic="none")
    complete_costs = [c for c, _, k in enumerate_costs(grid, directives, costs) if k == len(directives)]
    assert result.complete == bool(complete_costs)
    if complete_costs:
        assert math.isclose(result.cost, min(complete_costs), rel_tol=1e-9, abs_tol=1e-9)
    again = plan_path(grid, directives, costs, heuristic="none")
    assert (again.cells, again.moves, again.categories) == (result.cells, result.moves, result.categories)


def test_an_infeasible_request_says_why_instead_of_raising():
    blocked = np.zeros((5, 2), dtype=bool)
    blocked[2, :] = True
    result = plan_path(make_grid(blocked, 0, 0), (Directive.LEFT,))
    assert not result.found and "no collision-free path" in result.reason
    start_blocked = np.zeros((5, 2), dtype=bool)
    start_blocked[0, 0] = True
    assert "start cell" in plan_path(make_grid(start_blocked, 0, 0), ()).reason
    goal_blocked = np.zeros((5, 2), dtype=bool)
    goal_blocked[4, 1] = True
    assert "goal cell" in plan_path(make_grid(goal_blocked, 0, 1), ()).reason
    # A one-lane road cannot realize LEFT: the path keeps what it can and says which directive failed.
    partial = plan_path(make_grid(np.zeros((6, 1), dtype=bool), 0, 0), (Directive.KEEP, Directive.LEFT))
    assert partial.found and not partial.complete and "only 1 of 2" in partial.reason and "left" in partial.reason


def test_a_lower_delay_cost_keeps_paper_s1_in_the_lower_corridor():
    from afsp.planning import build_grid
    from afsp.scenario import load_scenario

    scenario = load_scenario("paper-s1")
    grid = build_grid(scenario)
    eager = plan_path(grid, scenario.guide, SemanticCosts())
    patient = plan_path(grid, scenario.guide, SemanticCosts(-5.0, 0.3, 5.0, 0.8))
    assert eager.complete and patient.complete
    # With C_DELAY = 1 waiting for the return costs more than two WRONG moves later: all three directives are
    # realized in the first moves and the obstacles are passed with extra lane changes.
    assert eager.realized[-1].index <= 3
    assert sum(m.name != "F" for m in eager.moves) > 2
    # With C_DELAY = 0.3 the path stays in lane 0 past both stopped vehicles and returns once.
    assert [m.name for m in patient.moves if m.name != "F"] == ["FR", "FL"]
    lanes_by_x = {grid.cell_center(i, j)[0]: j for i, j in patient.cells}
    assert lanes_by_x[21.0] == 0 and lanes_by_x[48.0] == 0
