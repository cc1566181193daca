"""Lane grid construction: blocking with inflation, and the planner-side perturbation."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from afsp.planning import build_grid
from afsp.planning.grid import Footprint
from afsp.scenario import Scenario

BASE = {
    "name": "g",
    "road": {"length": 60.0, "lanes": 3, "lane_width": 3.0},
    "ego": {"lane": 1, "x": 0.0, "speed": 4.0},
    "goal": {"lane": 1, "x": 30.0},
    "target_speed": 4.0,
}


def scenario(*obstacles: dict, **perturbation: object) -> Scenario:
    return Scenario.model_validate(BASE | {"obstacles": list(obstacles), "perturbation": perturbation or {}})


def test_geometry_rows_start_goal():
    grid = build_grid(scenario())
    assert (grid.rows, grid.lanes) == (11, 3)
    assert grid.start == (0, 1) and grid.goal == (10, 1)
    assert grid.cell_center(2, 0) == (6.0, 0.0) and grid.cell_center(0, 2) == (0.0, 6.0)
    assert not grid.blocked.any()


def test_a_lane_centred_vehicle_blocks_its_lane_only_over_its_inflated_length():
    # 4.5 m x 1.1 = 4.95 m long -> half 2.475 m, plus 1.0 m ego half-width -> x in (16.525, 23.475).
    grid = build_grid(scenario({"category": "vehicle", "x": 20.0, "lane": 1, "length": 4.5, "width": 1.8}))
    blocked = set(grid.blocked_cells())
    # Cells span [3i - 1.5, 3i + 1.5]: rows 6 (16.5-19.5), 7 (19.5-22.5) and 8 (22.5-25.5) overlap.
    assert blocked == {(6, 1), (7, 1), (8, 1)}
    assert grid.blocked_by[(7, 1)] == (0,)


def test_a_cone_blocks_a_lane_when_its_enlarged_radius_plus_half_width_reaches_the_centre_line():
    cone = {"category": "traffic_cone", "x": 15.0, "y": 4.4, "radius": 0.3}
    # Distance to lane 1 centre (y = 3) is 1.4 m; 0.3 + 1.0 = 1.3 < 1.4: free.
    assert not build_grid(scenario(cone)).blocked.any()
    # Enlarged: 0.3 * 1.5 + 0 = 0.45, + 1.0 = 1.45 > 1.4: blocks lane 1 at row 5 (13.5-16.5) only.
    assert set(build_grid(scenario(cone, radius_scale=1.5)).blocked_cells()) == {(5, 1)}
    assert set(build_grid(scenario(cone, static_inflation=0.2)).blocked_cells()) == {(5, 1)}


def test_the_map_shift_moves_the_grid_but_not_the_obstacles():
    car = {"category": "vehicle", "x": 20.0, "lane": 2, "length": 4.5, "width": 1.8}
    nominal = build_grid(scenario(car))
    shifted = build_grid(scenario(car, map_shift=(1.0, 2.0)))
    assert shifted.cell_center(0, 1) == (1.0, 5.0)
    assert shifted.obstacles == nominal.obstacles
    assert {j for _, j in nominal.blocked_cells()} == {2}
    # After the shift the planner's lane 2 line (y = 8) is 2 m from the car centre, beyond its inflated
    # half-width 0.99 + 1.0; its lane 1 line (y = 5) is 1 m away: the car now blocks the planner's lane 1.
    assert {j for _, j in shifted.blocked_cells()} == {1}


def test_footprint_distance_and_segment_overlap():
    box = Footprint(0, "vehicle", 0.0, 0.0, heading=0.0, half_length=2.0, half_width=1.0)
    assert box.distance(5.0, 0.0) == pytest.approx(3.0)
    assert box.distance(5.0, 5.0) == pytest.approx(math.hypot(3.0, 4.0))
    assert box.distance(0.5, 0.5) == 0.0
    assert box.overlaps_segment(-10.0, 10.0, 1.9, margin=1.0)
    assert not box.overlaps_segment(-10.0, 10.0, 2.0, margin=1.0)  # touching is not overlapping
    assert not box.overlaps_segment(3.5, 10.0, 0.0, margin=1.0)
    # The segment starts (ends) exactly on the grown box's front (back) face at x = +-3: touching, not overlapping.
    assert not box.overlaps_segment(3.0, 10.0, 0.0, margin=1.0) and not box.overlaps_segment(-10.0, -3.0, 0.0, 1.0)
    assert box.overlaps_segment(2.999, 10.0, 0.0, margin=1.0)
    turned = Footprint(0, "vehicle", 0.0, 0.0, heading=math.pi / 2, half_length=2.0, half_width=1.0)
    assert turned.overlaps_segment(-10.0, 10.0, 1.5, margin=0.0) and not box.overlaps_segment(-10.0, 10.0, 1.5, 0.0)
    circle = Footprint(1, "traffic_cone", 0.0, 0.0, radius=0.5)
    assert circle.distance(3.0, 4.0) == pytest.approx(4.5)
    assert circle.overlaps_segment(0.0, 1.0, 1.2, margin=1.0) and not circle.overlaps_segment(2.0, 3.0, 1.2, 1.0)


@st.composite
def obstacle_sets(draw):
    obstacles = []
    for _ in range(draw(st.integers(0, 6))):
        x = draw(st.floats(2.0, 58.0))
        y = draw(st.floats(-1.5, 7.5))
        if draw(st.booleans()):
            obstacles.append({"category": "vehicle", "x": x, "y": y, "length": draw(st.floats(1.0, 8.0)),
                              "width": draw(st.floats(0.5, 3.0)), "heading": draw(st.floats(-3.2, 3.2))})
        else:
            obstacles.append({"category": "traffic_cone", "x": x, "y": y, "radius": draw(st.floats(0.1, 2.0))})
    shift = (draw(st.floats(-2.0, 2.0)), draw(st.floats(-2.0, 2.0)))
    return obstacles, shift


def _box_signed_distance(f: Footprint, px: float, py: float, margin: float) -> float:
    """max(|lx| - hx, |ly| - hy) of the grown box: negative strictly inside, 0 on the boundary."""
    c, s = math.cos(f.heading), math.sin(f.heading)
    lx, ly = c * (px - f.x) + s * (py - f.y), -s * (px - f.x) + c * (py - f.y)
    return max(abs(lx) - (f.half_length + margin), abs(ly) - (f.half_width + margin))


def _segment_inside_depth(f: Footprint, x0: float, x1: float, y: float, margin: float) -> float:
    """How deep [m] the segment [x0, x1] x {y} reaches into the grown shape (> 0: overlap, < 0: apart).

    An independent reference for ``overlaps_segment``: for a circle the distance from its centre to the segment
    (perpendicular foot or nearer end); for a box the minimum of the signed box distance along the segment, which
    is convex and piecewise linear in the segment parameter, so it is attained at an end or where two of its four
    linear pieces cross.
    """
    if f.radius is not None:
        ends = [math.hypot(x0 - f.x, y - f.y), math.hypot(x1 - f.x, y - f.y)]
        if x0 <= f.x <= x1:
            ends.append(abs(y - f.y))
        return f.radius + margin - min(ends)
    c, s = math.cos(f.heading), math.sin(f.heading)
    hx, hy = f.half_length + margin, f.half_width + margin
    # Each piece a + b t of the signed distance along p(t) = (x0 + t (x1 - x0), y).
    ax, bx = c * (x0 - f.x) + s * (y - f.y), c * (x1 - x0)
    ay, by = -s * (x0 - f.x) + c * (y - f.y), -s * (x1 - x0)
    pieces = [(ax - hx, bx), (-ax - hx, -bx), (ay - hy, by), (-ay - hy, -by)]
    ts = [0.0, 1.0]
    for k, (a1, b1) in enumerate(pieces):
        for a2, b2 in pieces[k + 1:]:
            if b1 != b2:
                t = (a2 - a1) / (b1 - b2)
                if 0.0 < t < 1.0:
                    ts.append(t)
    return -min(_box_signed_distance(f, x0 + t * (x1 - x0), y, margin) for t in ts)


def _point_distance(f: Footprint, px: float, py: float) -> float:
    """Distance to the true shape, by a different route than ``Footprint.distance``: 0 inside, else the nearest of
    the four edges of the box (point-to-segment distances), or centre distance less the radius."""
    if f.radius is not None:
        return max(math.hypot(px - f.x, py - f.y) - f.radius, 0.0)
    if _box_signed_distance(f, px, py, 0.0) <= 0.0:
        return 0.0
    c, s = math.cos(f.heading), math.sin(f.heading)
    corners = [(f.x + c * u - s * v, f.y + s * u + c * v)
               for u, v in ((f.half_length, f.half_width), (-f.half_length, f.half_width),
                            (-f.half_length, -f.half_width), (f.half_length, -f.half_width))]
    best = math.inf
    for (ax, ay), (bx, by) in zip(corners, corners[1:] + corners[:1], strict=True):
        ex, ey = bx - ax, by - ay
        t = min(max(((px - ax) * ex + (py - ay) * ey) / (ex * ex + ey * ey), 0.0), 1.0)
        best = min(best, math.hypot(px - (ax + t * ex), py - (ay + t * ey)))
    return best


@given(obstacle_sets())
def test_the_grid_matches_a_cell_by_cell_check_of_every_obstacle(case):
    obstacles, shift = case
    grid = build_grid(scenario(*obstacles, map_shift=shift, radius_scale=1.2, static_inflation=0.1))
    half = 0.5 * grid.cell_length
    for i in range(grid.rows):
        for j in range(grid.lanes):
            cx, cy = grid.cell_center(i, j)
            depths = [_segment_inside_depth(f, cx - half, cx + half, cy, grid.ego_half_width) for f in grid.inflated]
            if any(abs(d) < 1e-9 for d in depths):
                continue  # touching to within rounding: the exact-touch tests below pin that case
            hits = tuple(f.index for f, d in zip(grid.inflated, depths, strict=True) if d > 0.0)
            assert bool(grid.blocked[i, j]) == bool(hits)
            assert grid.blocked_by.get((i, j), ()) == hits
            expected = min((_point_distance(f, cx, cy) for f in grid.obstacles), default=math.inf)
            assert grid.cell_clearance[i, j] == pytest.approx(expected, abs=1e-9)


def test_a_cone_exactly_at_the_touching_distance_blocks_nothing():
    # Radius 0.5 + ego half-width 1.0 = 1.5 m, and y = 4.5 is exactly 1.5 m from both lane lines y = 3 and y = 6
    # (all exact in binary): the inflated disc touches them and touching is not overlapping.
    assert not build_grid(scenario({"category": "traffic_cone", "x": 15.0, "y": 4.5, "radius": 0.5})).blocked.any()
    # One millimetre nearer lane 1 it overlaps lane 1's line in row 5 (13.5-16.5) only.
    nearer = build_grid(scenario({"category": "traffic_cone", "x": 15.0, "y": 4.499, "radius": 0.5}))
    assert set(nearer.blocked_cells()) == {(5, 1)}


def test_a_lane_centred_cone_touching_the_next_cells_ends_blocks_only_its_own_row():
    # Row 6 spans x in [16.5, 19.5]; a cone at x = 18 with radius 0.5 + 1.0 reaches x in (16.5, 19.5) exactly:
    # it touches the ends of rows 5 and 7 without overlapping them.
    grid = build_grid(scenario({"category": "traffic_cone", "x": 18.0, "lane": 1, "radius": 0.5}))
    assert set(grid.blocked_cells()) == {(6, 1)}


@st.composite
def footprints(draw):
    x, y = draw(st.floats(-20.0, 20.0)), draw(st.floats(-20.0, 20.0))
    if draw(st.booleans()):
        return Footprint(0, "vehicle", x, y, heading=draw(st.floats(-3.2, 3.2)),
                         half_length=draw(st.floats(0.2, 5.0)), half_width=draw(st.floats(0.2, 2.0)))
    return Footprint(0, "traffic_cone", x, y, radius=draw(st.floats(0.1, 3.0)))


@given(footprints(), st.floats(-30.0, 30.0), st.floats(-30.0, 30.0))
def test_the_distance_to_a_footprint_anywhere_matches_an_edge_by_edge_computation(f, px, py):
    # Off the origin and turned, so that a sign slip in the offset or the rotation shows.
    expected = _point_distance(f, px, py)
    assert f.distance(px, py) == pytest.approx(expected, abs=1e-9)
    assert float(f.distance_field(np.array([px]), np.array([py]))[0]) == pytest.approx(expected, abs=1e-9)


def test_the_grid_clearance_is_the_distance_to_the_nearest_true_footprint():
    cone = {"category": "traffic_cone", "x": 12.0, "y": 7.0, "radius": 0.5}
    car = {"category": "vehicle", "x": 30.0, "lane": 0, "length": 4.0, "width": 2.0}
    grid = build_grid(scenario(cone, car))
    # (12, 3): 4 m below the cone centre -> 3.5 m; (26, 0): 2 m behind the car's rear at x = 28 -> 2 m.
    assert grid.clearance(12.0, 3.0) == pytest.approx(3.5)
    assert grid.clearance(26.0, 0.0) == pytest.approx(2.0)
    assert build_grid(scenario()).clearance(5.0, 5.0) == math.inf


def test_the_x_extent_of_a_shape_and_of_its_grown_version():
    box = Footprint(0, "vehicle", 10.0, 2.0, heading=0.0, half_length=2.0, half_width=1.0)
    assert box.x_extent() == pytest.approx((8.0, 12.0))
    assert box.x_extent(0.5) == pytest.approx((7.5, 12.5))
    turned = Footprint(0, "vehicle", 10.0, 2.0, heading=math.pi / 2, half_length=2.0, half_width=1.0)
    assert turned.x_extent() == pytest.approx((9.0, 11.0))
    assert Footprint(0, "traffic_cone", 10.0, 2.0, radius=0.5).x_extent(1.0) == pytest.approx((8.5, 11.5))


def test_the_planner_inflates_vehicles_by_1_1_and_every_shape_by_the_radius_scale():
    car = {"category": "vehicle", "x": 20.0, "lane": 1, "length": 4.0, "width": 2.0}
    barrier = {"category": "barrier", "x": 40.0, "lane": 0, "length": 1.0, "width": 0.5}
    cone = {"category": "traffic_cone", "x": 50.0, "lane": 2, "radius": 0.4}
    grid = build_grid(scenario(car, barrier, cone, radius_scale=2.0, static_inflation=0.3))
    inflated_car, inflated_barrier, inflated_cone = grid.inflated
    assert (inflated_car.half_length, inflated_car.half_width) == pytest.approx((2.0 * 1.1 * 2.0, 1.0 * 1.1 * 2.0))
    # A box that is not a vehicle gets the radius scale only; a circle also the static inflation.
    assert (inflated_barrier.half_length, inflated_barrier.half_width) == pytest.approx((0.5 * 2.0, 0.25 * 2.0))
    assert inflated_cone.radius == pytest.approx(0.4 * 2.0 + 0.3)
    # The true footprints stay as they are, and every shape keeps its index and category.
    assert [(f.half_length, f.half_width) for f in grid.obstacles[:2]] == [(2.0, 1.0), (0.5, 0.25)]
    assert grid.obstacles[2].radius == 0.4
    for shapes in (grid.obstacles, grid.inflated):
        assert [(f.index, f.category) for f in shapes] == [(0, "vehicle"), (1, "barrier"), (2, "traffic_cone")]


def test_rows_follow_the_goal_distance_from_a_start_away_from_the_origin():
    base = BASE | {"ego": {"lane": 1, "x": 10.0, "speed": 4.0}, "goal": {"lane": 1, "x": 40.0}}
    grid = build_grid(Scenario.model_validate(base))
    assert (grid.rows, grid.goal) == (11, (10, 1)) and grid.cell_center(0, 1) == (10.0, 3.0)
    # A goal closer than one cell still leaves one move: rows 0 and 1.
    near = build_grid(Scenario.model_validate(base | {"goal": {"lane": 1, "x": 11.0}}))
    assert (near.rows, near.goal) == (2, (1, 1))
    assert near.blocked.dtype == bool


def test_an_obstacle_just_behind_the_start_that_reaches_into_row_0_blocks_the_start_row():
    # Start at x = 5: row 0 spans x in [3.5, 6.5]; a cone at x = 3 reaches x = 3 + 0.5 + 1.0 = 4.5 in the
    # planner's view, so it blocks row 0 although its centre is behind the start.
    base = BASE | {"ego": {"lane": 1, "x": 5.0, "speed": 4.0}, "goal": {"lane": 1, "x": 35.0},
                   "obstacles": [{"category": "traffic_cone", "x": 3.0, "lane": 1, "radius": 0.5}]}
    assert set(build_grid(Scenario.model_validate(base)).blocked_cells()) == {(0, 1)}


def test_the_grid_as_json():
    grid = build_grid(scenario({"category": "vehicle", "x": 20.0, "lane": 1, "length": 4.5, "width": 1.8}))
    # The cells blocked by a lane-centred car, as worked out in the test above.
    assert grid.to_json() == {"rows": 11, "lanes": 3, "cell_length": 3.0, "lane_width": 3.0, "origin": [0.0, 0.0],
                              "start": [0, 1], "goal": [10, 1], "blocked": [[6, 1], [7, 1], [8, 1]]}
