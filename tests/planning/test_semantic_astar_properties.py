"""Property tests of the Semantic-Guided A* on random small grids, against brute-force enumeration.

The brute force below is written from DESIGN §4 and docs/planner.md, not from the search code: it walks every
sequence of moves (F one row, FL/FR ``n`` rows), checks the cells the written rule says a move needs, and scores
Φ's table with the reverting rule kept as a stack of standing realizations.
"""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from afsp.planning import Category, LaneGrid, Move, PlannerParams, SemanticCosts, plan_path, vanilla_astar
from afsp.planning.semantic_astar import LaneChangeUnderWay
from afsp.scenario import Directive

LATERAL = {"F": 0, "FL": 1, "FR": -1}
WANTED = {Directive.LEFT: "FL", Directive.RIGHT: "FR", Directive.KEEP: "F"}


def make_grid(blocked: np.ndarray, start_lane: int, goal_lane: int, cell_length: float = 3.0,
              lane_width: float = 3.0) -> LaneGrid:
    rows, lanes = blocked.shape
    return LaneGrid(rows=rows, lanes=lanes, cell_length=cell_length, lane_width=lane_width, origin_x=0.0,
                    lateral_offset=0.0, start=(0, start_lane), goal=(rows - 1, goal_lane),
                    blocked=blocked.astype(bool), obstacles=(), inflated=(), ego_half_width=1.0,
                    cell_clearance=np.full((rows, lanes), 5.0))


def span(move, previous, n, done=0):
    """(rows, rows still in the old lane): a lane change takes n rows and switches lanes after n // 2 of
    them; right after one in the same direction it continues it, switching at once, over ceil((n+1)/2) rows.
    A first move that continues a lane change under way with ``done`` of its rows behind the start takes the
    n - done rows left and switches after the n // 2 - done rows of its first half left (at once if none)."""
    if move == "F":
        return 1, 0
    if move == previous:
        return math.ceil((n + 1) / 2), 0
    return n - done, max(n // 2 - done, 0)


def first_done(under_way, index, move):
    """Rows behind the start of move ``index`` when ``under_way`` = (move name, rows done) is under way."""
    return under_way[1] if under_way and index == 0 and move == under_way[0] else 0


def row_lanes(start_lane: int, moves, n: int, under_way=None) -> list[int]:
    """The lane of every row the moves pass."""
    lanes, previous = [start_lane], "F"
    for index, move in enumerate(moves):
        lane, delta = lanes[-1], LATERAL[move]
        rows, before = span(move, previous, n, first_done(under_way, index, move))
        lanes += [lane if r <= before else lane + delta for r in range(1, rows + 1)]
        previous = move
    return lanes


def sequences(grid, n, under_way=None):
    """Every move sequence that ends on the goal row over free cells only."""
    def extend(row, lane, previous, moves):
        if row == grid.rows - 1:
            yield tuple(moves)
            return
        for move, delta in LATERAL.items():
            rows, before = span(move, previous, n, first_done(under_way, len(moves), move))
            end, new = row + rows, lane + delta
            if end >= grid.rows or not 0 <= new < grid.lanes:
                continue
            if any(grid.blocked[r, lane if r - row <= before else new] for r in range(row + 1, end + 1)):
                continue
            yield from extend(end, new, move, moves + [move])

    if not grid.blocked[grid.start]:
        yield from extend(0, grid.start[1], "F", [])


def score(grid, moves, directives, costs, n, params=PlannerParams(), legacy=False, under_way=None):
    """(cost, realized k at the end) of a move sequence, straight from the written rules (``legacy``: the
    original table alone, without target lanes or reverting)."""
    width = grid.lane_width
    lanes = row_lanes(grid.start[1], moves, n, under_way)
    route = grid.goal[1]
    standing: list[int] = []  # indices of the directives realized and not reverted
    # Directive q asks for the lane start + (lefts - rights) among the first q+1 directives.
    wanted_lane = np.cumsum([LATERAL[WANTED[d]] for d in directives]) + grid.start[1]
    previous, total, row = "F", 0.0, 0
    for index, move in enumerate(moves):
        length = span(move, previous, n, first_done(under_way, index, move))[0]
        rows = range(row + 1, row + length + 1)
        geometric = grid.cell_length if move == "F" else math.hypot(length * grid.cell_length, width)
        geometric += params.w_dev * width * sum(abs(lanes[r] - route) for r in rows)
        row += length
        semantic = 0.0
        if costs is not None:
            k = len(standing)
            current = directives[k] if k < len(directives) else None
            if current is not None and move == WANTED[current] and (legacy or lanes[row] == wanted_lane[k]):
                semantic = costs.c_corr
                standing.append(k)
            elif move == "F":
                semantic = 0.0 if current is None else costs.c_delay
            else:
                semantic = costs.c_over if move == previous else costs.c_wrong
                lateral = [p for p in standing if directives[p] is not Directive.KEEP]
                reverts = lateral and LATERAL[WANTED[directives[lateral[-1]]]] == -LATERAL[move]
                if current is not None and reverts and not legacy:
                    undone = standing[standing.index(lateral[-1]):]
                    semantic -= len(undone) * costs.c_corr  # their rewards are taken back
                    del standing[standing.index(lateral[-1]):]
        total += max(geometric + semantic, params.eps)
        previous = move
    return total, len(standing)


def move_end_rows(moves, n) -> list[int]:
    """The row each move ends on."""
    rows, row, previous = [], 0, "F"
    for move in moves:
        row += span(move.name, previous, n)[0]
        rows.append(row)
        previous = move.name
    return rows


def brute_force(grid, directives, costs, n, under_way=None):
    """[(cost, moves, k)] of every drivable path to the goal cell."""
    out = []
    for moves in sequences(grid, n, under_way):
        if row_lanes(grid.start[1], moves, n, under_way)[-1] == grid.goal[1]:
            cost, k = score(grid, moves, directives, costs, n, under_way=under_way)
            out.append((cost, moves, k))
    return out


@st.composite
def problems(draw):
    rows = draw(st.integers(2, 8))
    lanes = draw(st.integers(1, 4))
    cells = draw(st.lists(st.booleans(), min_size=rows * lanes, max_size=rows * lanes))
    blocked = np.array(cells).reshape(rows, lanes) & (draw(st.floats(0, 1)) < 0.8)
    start, goal = draw(st.integers(0, lanes - 1)), draw(st.integers(0, lanes - 1))
    blocked[0, start] = draw(st.booleans()) and draw(st.booleans()) and blocked[0, start]
    directives = tuple(draw(st.lists(st.sampled_from(list(Directive)), max_size=3)))
    costs = SemanticCosts(draw(st.sampled_from([-5.0, -1.0, -0.2])), draw(st.sampled_from([1.0, 0.3, 0.0])),
                          draw(st.sampled_from([5.0, 2.0])), draw(st.sampled_from([0.8, 3.0])))
    n = draw(st.sampled_from([1, 1, 2, 3]))
    return make_grid(blocked, start, goal), directives, costs, n


@given(problems())
def test_dijkstra_returns_the_brute_force_minimum(problem):
    grid, directives, costs, n = problem
    result = plan_path(grid, directives, costs, heuristic="none", params=PlannerParams(transition_rows=n))
    paths = brute_force(grid, directives, costs, n)
    complete_costs = [c for c, _, k in paths if k == len(directives)]
    if complete_costs:
        assert result.complete
        assert math.isclose(result.cost, min(complete_costs), rel_tol=1e-9, abs_tol=1e-9)
    else:
        assert not result.complete and result.reason
        best = max((k for _, _, k in paths), default=None)
        if best is not None:
            # The partial path realizes the longest realizable prefix (at least what any path keeps at the end).
            assert result.found and len(result.realized) >= best
            assert f"only {len(result.realized)} of {len(directives)}" in result.reason


@given(problems(), st.integers(2, 5), st.sampled_from(["FL", "FR"]), st.floats(0.01, 0.49))
def test_a_start_part_of_the_way_into_a_lane_change_gives_the_brute_force_minimum(problem, n, move, done):
    """Re-planning during a lane change: its first move may continue the change over the rows left, which the
    docs put at round(done·n), at most n // 2, behind the start; the minimum and the path follow that rule.
    When the first directive asks for that change, the cheapest complete path that continues it wins, and only
    without one the cheapest of all."""
    grid, directives, costs, _ = problem
    rows_done = min(round(done * n), n // 2)
    result = plan_path(grid, directives, costs, heuristic="none", params=PlannerParams(transition_rows=n),
                       under_way=LaneChangeUnderWay(Move[move], done))
    paths = brute_force(grid, directives, costs, n, (move, rows_done))
    complete_costs = [c for c, _, k in paths if k == len(directives)]
    asked = bool(directives) and directives[0] is {"FL": Directive.LEFT, "FR": Directive.RIGHT}[move]
    continuing = [c for c, moves, k in paths if k == len(directives) and moves and moves[0] == move]
    if asked and continuing:
        complete_costs = continuing
    assert result.complete == bool(complete_costs)
    if complete_costs:
        assert math.isclose(result.cost, min(complete_costs), rel_tol=1e-9, abs_tol=1e-9)
    if result.found:
        names = tuple(m.name for m in result.moves)
        assert [j for _, j in result.cells] == row_lanes(grid.start[1], names, n, (move, rows_done))
        continues = bool(names) and names[0] == move and rows_done > 0
        assert result.under_way == (done if continues else 0.0)


@given(problems())
def test_the_legacy_switch_is_the_original_search(problem):
    grid, directives, costs, _ = problem
    result = plan_path(grid, directives, costs, heuristic="none", params=PlannerParams(legacy=True))
    assert result.params.transition_rows == 1
    scored = [(score(grid, m, directives, costs, 1, legacy=True), m) for m in sequences(grid, 1)
              if row_lanes(grid.start[1], m, 1)[-1] == grid.goal[1]]
    complete = [c for (c, k), _ in scored if k == len(directives)]
    assert result.complete == bool(complete)
    if complete:
        assert math.isclose(result.cost, min(complete), rel_tol=1e-9, abs_tol=1e-9)


def test_the_legacy_switch_reproduces_the_original_paths():
    """Paths and costs printed by the search before issue 14 (commit 824a9ff) on the paper's scenes."""
    from afsp.planning import plan_scenario
    from afsp.scenario import load_scenario

    recorded = {"paper-s1": (85.388, "10012222222222222211111111111"),
                "paper-s2": (108.459, "10000122221111122221000000111"),
                "paper-s3": (108.159, "10000122211111122210000001111")}
    for name, (cost, lanes) in recorded.items():
        result = plan_scenario(load_scenario(name), params=PlannerParams(legacy=True)).result
        assert round(result.cost, 3) == cost and "".join(str(j) for _, j in result.cells) == lanes


@given(problems())
def test_vanilla_dijkstra_returns_the_geometric_minimum(problem):
    grid, _, _, n = problem
    result = vanilla_astar(grid, heuristic="none", params=PlannerParams(transition_rows=n))
    all_costs = [c for c, _, _ in brute_force(grid, (), None, n)]
    assert result.found == bool(all_costs)
    if all_costs:
        assert math.isclose(result.cost, min(all_costs), rel_tol=1e-9, abs_tol=1e-9)
        assert set(result.categories) <= {Category.NEUTRAL}


@given(problems(), st.sampled_from(["default", "none"]))
def test_paths_are_drivable_move_sequences_over_free_cells(problem, heuristic):
    grid, directives, costs, n = problem
    result = plan_path(grid, directives, costs, heuristic=heuristic, params=PlannerParams(transition_rows=n))
    if not result.found:
        return
    names = tuple(m.name for m in result.moves)
    assert names in set(sequences(grid, n))
    assert [j for _, j in result.cells] == row_lanes(grid.start[1], names, n)
    assert [i for i, _ in result.cells] == list(range(grid.rows))
    assert result.cells[-1] == grid.goal and len(result.categories) == len(result.moves)
    if result.complete:
        cost, k = score(grid, names, directives, costs, n)
        assert k == len(directives) and math.isclose(result.cost, cost, rel_tol=1e-9, abs_tol=1e-9)


@given(problems(), st.sampled_from(["default", "none"]))
def test_a_complete_result_realizes_the_directives_in_order(problem, heuristic):
    grid, directives, costs, n = problem
    result = plan_path(grid, directives, costs, heuristic=heuristic, params=PlannerParams(transition_rows=n))
    feasible = any(k == len(directives) for _, _, k in brute_force(grid, directives, costs, n))
    assert result.complete == feasible
    if not result.complete:
        return
    assert tuple(r.directive for r in result.realized) == directives
    indices = [r.index for r in result.realized]
    assert indices == sorted(set(indices))
    end_rows = move_end_rows(result.moves, n)
    for r in result.realized:
        assert result.moves[r.index].name == WANTED[r.directive]
        assert result.categories[r.index] is Category.CORRECT
        assert r.cell == result.cells[end_rows[r.index]]


@given(problems(), st.sampled_from(["default", "none"]))
def test_a_realized_lateral_directive_is_not_driven_back_before_the_guide_moves_on(problem, heuristic):
    """The reverting rule seen in lanes: after a lateral directive is realized, the path does not return to
    the lane it left before the next lateral directive is realized (or, after the last one, before every
    directive is)."""
    grid, directives, costs, n = problem
    result = plan_path(grid, directives, costs, heuristic=heuristic, params=PlannerParams(transition_rows=n))
    if not result.complete:
        return
    lanes = [j for _, j in result.cells]
    end_rows = [0, *move_end_rows(result.moves, n)]
    for p, r in enumerate(result.realized):
        if r.directive is Directive.KEEP:
            continue
        side = LATERAL[WANTED[r.directive]]
        later = [q for q in range(p + 1, len(directives)) if directives[q] is not Directive.KEEP]
        # Up to the start of the next lateral directive's move, or the end of the last directive's move.
        until = end_rows[result.realized[later[0]].index] if later else end_rows[result.realized[-1].index + 1]
        reached = r.cell[1]
        assert all((lane - reached) * side >= 0 for lane in lanes[r.cell[0]:until + 1])


@given(problems())
def test_a_grid_reused_by_other_requests_still_gives_the_brute_force_minimum(problem):
    # A grid caches its search tables; requests with other directives, costs, heuristic and parameters made on it
    # first must not change the answer. The brute-force minimum is the independent expectation, and a repeat of
    # the same request must give the same path (ties break on insertion order, not on leftover state).
    grid, directives, costs, n = problem
    params = PlannerParams(transition_rows=n)
    plan_path(grid, directives, costs, heuristic="none", params=PlannerParams(w_dev=2.5, transition_rows=n))
    plan_path(grid, directives[::-1] + (Directive.LEFT,), SemanticCosts(-0.2, 0.0, 2.0, 3.0), heuristic="none",
              params=PlannerParams(transition_rows=max(1, n - 1)))
    vanilla_astar(grid, heuristic="none", params=params)
    plan_path(grid, directives, costs, heuristic="default", params=params)
    result = plan_path(grid, directives, costs, heuristic="none", params=params)
    complete_costs = [c for c, _, k in brute_force(grid, directives, costs, n) if k == len(directives)]
    assert result.complete == bool(complete_costs)
    if complete_costs:
        assert math.isclose(result.cost, min(complete_costs), rel_tol=1e-9, abs_tol=1e-9)
    again = plan_path(grid, directives, costs, heuristic="none", params=params)
    assert (again.cells, again.moves, again.categories) == (result.cells, result.moves, result.categories)


def test_an_infeasible_request_says_why_instead_of_raising():
    one_row = PlannerParams(transition_rows=1)
    blocked = np.zeros((5, 2), dtype=bool)
    blocked[2, :] = True
    result = plan_path(make_grid(blocked, 0, 0), (Directive.LEFT,), params=one_row)
    assert not result.found and "no collision-free path" in result.reason
    start_blocked = np.zeros((5, 2), dtype=bool)
    start_blocked[0, 0] = True
    assert "start cell" in plan_path(make_grid(start_blocked, 0, 0), (), params=one_row).reason
    goal_blocked = np.zeros((5, 2), dtype=bool)
    goal_blocked[4, 1] = True
    assert "goal cell" in plan_path(make_grid(goal_blocked, 0, 1), (), params=one_row).reason
    # A one-lane road cannot realize LEFT: the path keeps what it can and says which directive failed.
    partial = plan_path(make_grid(np.zeros((6, 1), dtype=bool), 0, 0), (Directive.KEEP, Directive.LEFT),
                        params=one_row)
    assert partial.found and not partial.complete and "only 1 of 2" in partial.reason and "left" in partial.reason
    # A grid built by hand has no target speed: the drivable move set needs one.
    try:
        plan_path(make_grid(np.zeros((6, 1), dtype=bool), 0, 0))
    except ValueError as exc:
        assert "speed" in str(exc)
    else:
        raise AssertionError("expected a ValueError naming the missing speed")


def test_a_lane_change_needs_its_span_and_falls_back_to_shorter_ones_at_a_lower_speed():
    # Lane 1 is free only from row 4 on and lane 0 is blocked from row 4: the change must switch lanes
    # between rows 3 and 4, so a 5-row change (switching after 2 rows) starts at row 1.
    blocked = np.zeros((12, 2), dtype=bool)
    blocked[4:, 0] = True
    blocked[:4, 1] = True
    planned = plan_path(make_grid(blocked, 0, 1), speed=4.2)
    assert planned.complete and planned.speed == 4.2 and planned.params.transition_rows == 5
    assert [j for _, j in planned.cells][:7] == [0, 0, 0, 0, 1, 1, 1]
    # On a 5-row grid a 5-row change cannot end on the goal row; a 4-row one can, at the speed that makes
    # 12 m long enough: 5.77 · 3 / 12² = 2 / v².
    short = np.zeros((5, 2), dtype=bool)
    short[3:, 0] = True
    short[:3, 1] = True
    slower = plan_path(make_grid(short, 0, 1), speed=4.2)
    assert slower.complete and slower.params.transition_rows == 4
    assert slower.speed == pytest.approx(math.sqrt(2.0 / (10 / math.sqrt(3) * 3.0 / 12.0**2)))
    assert [j for _, j in slower.cells] == [0, 0, 0, 1, 1]
    # Switching after row 1 is drivable at no speed (9 m would need more than 0.2 /m): the one-row moves are
    # the last resort, and the result says so.
    short[2, 0], short[2, 1] = True, False
    last = plan_path(make_grid(short, 0, 1), speed=4.2)
    assert last.complete and last.params.transition_rows == 1 and last.speed is None
    assert "one-row lane changes" in last.reason


def test_paper_s1_realizes_right_where_the_reference_drives_it():
    from afsp.planning import plan_scenario
    from afsp.scenario import load_scenario

    scenario = load_scenario("paper-s1")
    for theta in (SemanticCosts(), SemanticCosts(-5.0, 0.3, 5.0, 0.8)):
        planned = plan_scenario(scenario, theta=theta)
        result, ref = planned.result, planned.reference
        assert result.complete and result.speed == scenario.target_speed
        right = result.realized[0]
        assert right.directive is Directive.RIGHT
        reached = ref.x[np.abs(ref.y - planned.grid.lane_y(0)) < 0.01]
        assert reached.size and reached.min() <= right.xy[0] + 1e-9
    # With C_DELAY = 0.3 the path stays in lane 0 past the first stopped vehicle.
    lanes_by_x = {planned.grid.cell_center(i, j)[0]: j for i, j in result.cells}
    assert lanes_by_x[21.0] == 0
