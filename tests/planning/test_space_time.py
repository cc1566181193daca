"""Space–time blocking: moving obstacles block the cells where they will be when the ego gets there, and a plan
passes a slower car where a gap lets it and follows it otherwise."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_semantic_astar_properties import brute_force

from afsp.planning import DEFAULT_COSTS, PlannerParams, build_grid, plan_path, plan_scenario
from afsp.planning.grid import Prediction, arrival_time
from afsp.scenario import Directive, Scenario, load_scenario

EXACT = Prediction(0.0, 0.0, 0.0, 0.0, horizon=math.inf)
"""No growth, no horizon: the blocking geometry alone (the horizon has tests of its own)."""
FULL = Prediction(horizon=math.inf)
"""The default growth, no horizon."""


def scene(*obstacles: dict, lanes: int = 3, goal_x: float = 90.0, ego_lane: int = 1, speed: float = 4.0,
          guide: list[str] | None = None) -> Scenario:
    data = {"name": "st", "road": {"length": goal_x + 30.0, "lanes": lanes, "lane_width": 3.0},
            "ego": {"lane": ego_lane, "x": 0.0, "speed": speed}, "goal": {"lane": ego_lane, "x": goal_x},
            "target_speed": speed, "obstacles": list(obstacles)}
    if guide:
        data["guide"] = guide
    return Scenario.model_validate(data)


def car(x: float, lane: int, speed: float = 0.0) -> dict:
    return {"category": "vehicle", "x": x, "lane": lane, "length": 4.5, "width": 1.8, "speed": speed}


def test_a_moving_car_blocks_the_rows_where_the_ego_meets_it():
    # Ego 4 m/s, rows 3 m apart: row i is reached at t = 0.75 i. A car at x = 30 m going 2 m/s is at 30 + 1.5 i
    # then. Row i's drivable line [3i - 1.5, 3i + 1.5] overlaps the car grown by its inflated half length
    # (2.475 m), the ego half width (1.0 m) and half the way it covers while the ego crosses a row (0.75 m):
    # |3i - (30 + 1.5 i)| < 1.5 + 2.475 + 1.0 + 0.75  ->  16.18 < i < 23.82.
    grid = build_grid(scene(car(30.0, 1, 2.0)), prediction=EXACT)
    assert [i for i in range(grid.rows) if grid.blocked[i, 1]] == list(range(17, 24))
    assert not grid.blocked[:, 0].any() and not grid.blocked[:, 2].any()
    assert grid.moving == (0,) and grid.planned_speed == 4.0


def test_the_prediction_grows_with_the_look_ahead():
    exact = build_grid(scene(car(30.0, 1, 2.0)), prediction=EXACT)
    grown = build_grid(scene(car(30.0, 1, 2.0)), prediction=FULL)
    assert grown.blocked.sum() > exact.blocked.sum()
    assert np.all(grown.blocked >= exact.blocked)  # growing never frees a cell
    with pytest.raises(ValueError, match="lateral_growth"):
        Prediction(lateral_growth=math.nan)


@pytest.mark.parametrize("horizon", [6.0, 12.0, 20.0])
def test_the_prediction_stops_at_its_horizon_but_keeps_a_conflict_under_way(horizon):
    # The car of the first test is met over rows 17..23 (t = 0.75 i: 12.75 s to 17.25 s).
    grid = build_grid(scene(car(30.0, 1, 2.0)), prediction=Prediction(0.0, 0.0, 0.0, 0.0, horizon))
    rows = [i for i in range(grid.rows) if grid.blocked[i, 1]]
    # Met after the horizon: nothing. Under way at it (12 s < 12.75 s: not yet; 20 s: all of it within).
    assert rows == ([] if horizon < 12.75 else list(range(17, 24)))
    # A horizon inside the conflict keeps all of it: its first row is within the horizon, the rest follows.
    inside = build_grid(scene(car(30.0, 1, 2.0)), prediction=Prediction(0.0, 0.0, 0.0, 0.0, 13.0))
    assert [i for i in range(inside.rows) if inside.blocked[i, 1]] == list(range(17, 24))
    # Its clearance counts where it is predicted (to the end of the conflict), not beyond.
    assert np.isinf(inside.cell_clearance[24:, :]).all() and np.isfinite(inside.cell_clearance[:24, :]).all()
    with pytest.raises(ValueError, match="horizon"):
        Prediction(horizon=0.0)
    with pytest.raises(ValueError, match="horizon"):
        Prediction(horizon=math.nan)


def test_a_slower_car_a_minute_ahead_does_not_block_the_goal():
    # At 25 m/s on 12.5 m cells the goal 1 km ahead is reached after 40 s; a 20 m/s car 200 m ahead is there
    # by then (200 + 800 m). Predicted to the goal it blocks the goal cell and there is no plan; with the 8 s
    # horizon (met at 40 s: beyond it) the lane is free.
    data = {"name": "far", "road": {"length": 1100.0, "lanes": 2, "lane_width": 4.0},
            "ego": {"lane": 0, "x": 0.0, "speed": 25.0}, "goal": {"lane": 0, "x": 1000.0}, "target_speed": 25.0,
            "grid": {"cell_time": 0.5}, "obstacles": [car(200.0, 0, 20.0)]}
    world = Scenario.model_validate(data)
    far = build_grid(world, prediction=FULL)
    assert far.blocked[far.goal]
    planned = plan_scenario(world, vanilla=True)
    assert planned.result.complete and not planned.grid.blocked.any() and "following" not in planned.result.reason


def test_a_car_as_fast_as_the_ego_never_meets_it_and_an_oncoming_one_sooner():
    same = build_grid(scene(car(30.0, 1, 4.0)), prediction=EXACT)
    assert not same.blocked.any()
    # Oncoming at 2 m/s from x = 60: meets the ego row when |3i - (60 - 1.5 i)| < 5.725 -> 12.06 < i < 14.61.
    oncoming = build_grid(scene({**car(60.0, 1, 2.0), "heading": math.pi}), prediction=EXACT)
    assert [i for i in range(oncoming.rows) if oncoming.blocked[i, 1]] == [13, 14]


def test_a_scene_without_speeds_gives_the_same_grid_at_every_planned_speed():
    world = load_scenario("paper-s1")
    base = build_grid(world)
    for speed in (1.0, 2.5, 9.0):
        other = build_grid(world, speed=speed)
        assert np.array_equal(other.blocked, base.blocked) and other.blocked_by == base.blocked_by
        assert np.array_equal(other.cell_clearance, base.cell_clearance)


def test_a_lead_car_close_ahead_does_not_block_the_start_cell():
    grid = build_grid(scene(car(3.5, 1, 3.0)))
    assert not grid.blocked[0, 1]
    static = build_grid(scene(car(3.5, 1, 0.0)))
    assert static.blocked[0, 1]  # a stopped car there does: the ego is touching it


def test_the_search_passes_a_slower_car_where_a_lane_is_free():
    world = scene(car(20.0, 1, 2.0), goal_x=100.0)
    plan = plan_scenario(world, vanilla=True)
    assert plan.result.complete and not plan.result.reason
    lanes = [j for _, j in plan.result.cells]
    assert set(lanes) - {1}  # it leaves the lane to pass
    assert plan.reference is not None and np.max(plan.reference.speed) <= world.target_speed + 1e-9


def test_with_no_gap_the_plan_follows_the_lead_at_its_speed():
    # Both lanes of a two-lane road are taken by 2.5 m/s cars side by side ahead: no way past.
    world = scene(car(12.0, 0, 2.5), car(10.0, 1, 2.5), lanes=2, ego_lane=0, speed=4.2, goal_x=100.0)
    plan = plan_scenario(world, vanilla=True)
    assert plan.result.complete and "following vehicle 0 at 2.5 m/s" in plan.result.reason
    assert [j for _, j in plan.result.cells] == [0] * plan.grid.rows
    assert plan.grid.planned_speed == 2.5
    # The speed profile (tests/planning/test_speed_profile.py): the bumper gap is 12 - 2.25 - 2.5 = 7.25 m, so it
    # starts at (7.25 - 2) / 1.5 = 3.5 m/s < 4.2 m/s, and it settles at the lead's 2.5 m/s.
    ref = plan.reference
    assert np.max(ref.speed) == pytest.approx(3.5, abs=1e-6)
    assert np.allclose(ref.speed[ref.x > 60.0], 2.5, atol=0.05)


def _inside(box_x, box_y, heading, half_length, half_width, px, py) -> bool:
    c, s = math.cos(heading), math.sin(heading)
    lx, ly = c * (px - box_x) + s * (py - box_y), -s * (px - box_x) + c * (py - box_y)
    return abs(lx) < half_length and abs(ly) < half_width


@st.composite
def moving_scenes(draw):
    lanes = draw(st.integers(2, 3))
    obstacles = []
    for _ in range(draw(st.integers(1, 3))):
        obstacles.append(car(draw(st.floats(6.0, 60.0)), draw(st.integers(0, lanes - 1)),
                             draw(st.sampled_from([0.0, 1.0, 2.0, 3.0, 5.0]))))
    return scene(*obstacles, lanes=lanes, ego_lane=draw(st.integers(0, lanes - 1)), goal_x=60.0,
                 speed=draw(st.sampled_from([3.0, 4.2, 6.0])))


@settings(max_examples=40, deadline=None)
@given(moving_scenes(), st.sampled_from([Prediction(), FULL]))
def test_no_cell_of_a_returned_path_is_occupied_at_its_arrival_time(world, prediction):
    # Independent check: each obstacle's planner box (x 1.1), moved to where it is when the ego reaches the row
    # and grown by the ego half width, must not contain any point of the row's lane-centre stretch. With the
    # default prediction this holds for the rows the ego reaches within the horizon; without one, for all.
    plan = plan_scenario(world, vanilla=True, prediction=prediction)
    if not plan.result.found:
        return
    grid = plan.grid
    dt = grid.cell_length / grid.planned_speed
    for i, j in plan.result.cells[1:]:
        cx, cy = grid.cell_center(i, j)
        t = i * dt
        if t > prediction.horizon:
            break
        for o in world.obstacles:
            half_length, half_width = o.length * 0.55 + 1.0, o.width * 0.55 + 1.0
            ox = o.x + o.speed * math.cos(o.heading) * t
            oy = o.y_world(3.0) + o.speed * math.sin(o.heading) * t
            for px in np.linspace(cx - 1.5, cx + 1.5, 13):
                assert not _inside(ox, oy, o.heading, half_length, half_width, px, cy), (i, j, o)


@settings(max_examples=25, deadline=None)
@given(st.lists(st.tuples(st.floats(4.0, 24.0), st.integers(0, 2), st.sampled_from([0.0, 1.0, 2.5, 6.0])),
                min_size=1, max_size=3),
       st.lists(st.sampled_from(["left", "right", "keep"]), max_size=2), st.sampled_from([1, 2, 3]))
def test_dijkstra_on_the_time_indexed_grid_returns_the_brute_force_minimum(cars, guide, n):
    # A row is a moment, so the time-indexed grid is one blocked array and the brute force of the search's
    # property tests (every drivable move sequence over free cells, scored from the written rules) applies.
    world = scene(*(car(x, lane, v) for x, lane, v in cars), goal_x=21.0, guide=guide or None)
    grid = build_grid(world)
    directives = tuple(world.guide or ())
    result = plan_path(grid, directives, DEFAULT_COSTS, heuristic="none", params=PlannerParams(transition_rows=n))
    complete = [c for c, _, k in brute_force(grid, directives, DEFAULT_COSTS, n) if k == len(directives)]
    assert result.complete == bool(complete)
    if complete:
        assert math.isclose(result.cost, min(complete), rel_tol=1e-9, abs_tol=1e-9)


def first_return(plan) -> int:
    """The first row back in lane 1 after the path has left it."""
    lanes = [j for _, j in plan.result.cells]
    out = next(i for i, j in enumerate(lanes) if j != 1)
    return next(i for i in range(out, len(lanes)) if lanes[i] == 1)


def test_past_a_slower_car_the_plan_returns_to_the_goal_lane_only_beyond_the_horizon():
    # Ego 4 m/s on 3 m rows (0.75 s each): the 8 s horizon ends at row 10, so with directives rows from 11 on
    # pay the goal-lane deviation. A 1 m/s car 12 m ahead is passed within the horizon; [LEFT] (a decision that
    # leaves the return to a later plan) used to go back to lane 1 as soon as it was past.
    world = scene(car(12.0, 1, 1.0), goal_x=300.0)
    grid = build_grid(world)
    assert grid.cell_length == pytest.approx(3.0) and grid.deviation_from_row == 11
    assert first_return(plan_scenario(world, (Directive.LEFT,))) >= grid.deviation_from_row
    # Vanilla A* keeps its route-lane cost on every row: it returns as soon as it is past.
    assert first_return(plan_scenario(world, vanilla=True)) < grid.deviation_from_row
    # At rest, or with the goal within the horizon, every row pays it as before.
    assert build_grid(scene(car(12.0, 1), goal_x=300.0)).deviation_from_row == 0
    assert build_grid(scene(car(12.0, 1, 1.0), goal_x=30.0)).deviation_from_row == 0


def test_a_pass_that_must_be_driven_slower_than_the_lead_loses_to_following_it():
    # Two lanes, a 6 m/s car 8 m ahead of the 8 m/s ego: the only paths past it have lane changes shortened to
    # five rows, drivable at 5.1 m/s, slower than the car itself (it would never be passed). Following it at
    # 6 m/s is the faster plan.
    world = scene(car(8.0, 1, 6.0), lanes=2, ego_lane=1, speed=8.0, goal_x=90.0)
    plan = plan_scenario(world, vanilla=True)
    assert plan.result.complete and "following vehicle 0 at 6 m/s" in plan.result.reason
    assert {j for _, j in plan.result.cells} == {1} and plan.grid.planned_speed == 6.0
    # A lane change shortened to a speed at or above the lead's still passes it (the 24 m of the tests above).
    past = plan_scenario(scene(car(20.0, 1, 2.0), goal_x=100.0), vanilla=True)
    assert past.result.complete and "following" not in past.result.reason


def test_a_car_behind_in_the_egos_lane_follows_it_and_blocks_none_of_that_lane():
    # The ego (lane 1, x = 20 m) at 4 m/s with an 8 m/s car 15 m behind in its lane: at constant velocity it
    # catches up over rows 3-10, but it adapts its speed to the ego's (traffic rules, IDM), so the ego's lane
    # stays open and the plan keeps it. The same car in the next lane blocks the rows where it passes the ego.
    def behind(lane: int) -> Scenario:
        world = scene(car(5.0, lane, 8.0), goal_x=100.0)
        return world.with_changes(ego=world.ego.model_copy(update={"x": 20.0}))

    follower = build_grid(behind(1))
    assert not follower.blocked.any() and np.isinf(follower.cell_clearance[:, 1]).all()
    assert {j for _, j in plan_scenario(behind(1), vanilla=True).result.cells} == {1}
    passing = build_grid(behind(0))
    assert passing.blocked[:, 0].any() and not passing.blocked[:, 1:].any()


def test_a_car_passing_in_the_next_lane_before_the_ego_reaches_row_1_blocks_row_1_there():
    # At 0.5 m/s a 3 m row takes 6 s, and row i stands for [t_i - 3 s, t_i + 3 s]: a 6 m/s car 1 m behind the ego
    # in lane 2 passes it within the first 3 s, which belonged to row 0 (never blocked), so a lane change into
    # lane 2 at once looked free (highway-v0 dense seed 8: the ego crept into a car passing it). Row 1 of the
    # other lanes now also covers [0, t_1].
    world = scene(car(19.0, 2, 6.0), speed=0.5, goal_x=100.0)
    world = world.with_changes(ego=world.ego.model_copy(update={"x": 20.0}))
    grid = build_grid(world)
    assert grid.blocked[1, 2] and not grid.blocked[1, 1] and not grid.blocked[1, 0]
    assert grid.blocked_by[(1, 2)] == (0,)


def test_arrival_time_brakes_to_the_planned_speed_before_driving_at_it():
    # 10 -> 2 m/s at 2 m/s² takes 4 s over (100 - 4) / 4 = 24 m; 9 m into it v² = 100 - 36, v = 8 m/s after 1 s.
    assert arrival_time(9.0, 10.0, 2.0) == pytest.approx(1.0)
    assert arrival_time(24.0, 10.0, 2.0) == pytest.approx(4.0)
    assert arrival_time(34.0, 10.0, 2.0) == pytest.approx(9.0)
    assert arrival_time(10.0, 1.0, 2.0) == pytest.approx(5.0)  # a slower ego is given the planned speed


@given(distance=st.floats(0.0, 500.0), start=st.floats(0.0, 40.0), planned=st.floats(0.5, 40.0))
def test_an_ego_faster_than_the_plan_arrives_no_later_than_the_plan_says(distance, start, planned):
    t = arrival_time(distance, start, planned)
    assert 0.0 <= t <= distance / planned + 1e-9
    assert arrival_time(distance + 1.0, start, planned) > t  # later rows are reached later


def test_a_car_from_behind_in_the_next_lane_blocks_the_rows_a_braking_ego_reaches_beside_it():
    # Planned at 2 m/s, a 3 m row takes 1.5 s and the 8 m/s car 2 m behind in lane 2 is past by row 2. An ego
    # still at 10 m/s brakes for 4 s over 24 m (row 8) and has the car beside it until t = 2.7 s (row 6.6, where
    # 18 + 8t = 20 + 10t - t²): a plan made for the crawl into lane 2 there runs into the car.
    rows_blocked = {}
    for ego_speed in (2.0, 10.0):
        world = scene(car(18.0, 2, 8.0), speed=2.0, goal_x=80.0)
        world = world.with_changes(ego=world.ego.model_copy(update={"speed": ego_speed, "x": 20.0}))
        grid = build_grid(world, speed=2.0)
        assert not grid.blocked[:, :2].any()
        rows_blocked[ego_speed] = [i for i in range(grid.rows) if grid.blocked[i, 2]]
    assert rows_blocked[2.0] == [1]
    assert set(range(1, 8)) <= set(rows_blocked[10.0]) and max(rows_blocked[10.0]) < 10
