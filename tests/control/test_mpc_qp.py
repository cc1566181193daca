"""The MPC's plan against an independent build of the QP the module docstring describes.

``reference_plan`` below poses the documented problem from scratch, in the full variables (states, inputs,
slacks: no deviations from the nominal, no sparsity pattern), with the dynamics linearised by central finite
differences of :func:`afsp.control.vehicle.bicycle_step` (the MPC's prediction model) around the documented
nominal (cold start: zero acceleration, the curvature's steering; each further pass: the previous pass's
plan), the cost term by term as the docstring lists it, the obstacle half-spaces from the geometry (nearest
ego disc at the nominal, normal from the obstacle predicted at constant velocity, committed or followed
normal) and the road-edge rows from the body's corners. It is solved with OSQP at a tight tolerance and
polished, and the MPC (at a tight tolerance too) must return the same inputs. A wrong Jacobian entry, a
cost weight in the wrong place, a bound off by a sign or a constraint in the wrong row moves the optimum.

The scenes are chosen so that the answer is not the nominal (the plan must move far from it) and, where an
obstacle or a road edge is in the scene, so that its row is active (checked by the control assertions).
"""

from __future__ import annotations

import math

import numpy as np
import osqp
import pytest
import scipy.sparse as sp

from afsp.control import LTVMPC, MPCConfig, ObstacleCircle, VehicleParams, bicycle_step, lane_keeping_reference
from afsp.control.passing import FOLLOW
from afsp.control.vehicle import steer_for_curvature
from afsp.scenario import Reference
from afsp.scenario.state import Control, VehicleState

PARAMS = VehicleParams()
# Tight tolerances and no real-time limit: the comparison is of optima, not of a loaded machine's speed.
TIGHT = dict(eps_abs=1e-8, eps_rel=1e-8, max_iter=400000, time_limit=30.0)
ATOL = 2e-4  # [m/s^2], [rad]: both solvers' residuals are far below it; the mutants move inputs by 1e-3 to 1


def _step(z: np.ndarray, u: np.ndarray, dt: float, params: VehicleParams) -> np.ndarray:
    s = bicycle_step(VehicleState(*z), Control(float(u[0]), float(u[1])), dt, params)
    return np.array([s.x, s.y, s.psi, s.v])


def _jacobians(z: np.ndarray, u: np.ndarray, dt: float, params: VehicleParams) -> tuple[np.ndarray, np.ndarray]:
    """d step / d z and d step / d u by central differences (independent of any analytic derivative)."""
    h = 1e-6
    jz = np.column_stack([(_step(z + h * e, u, dt, params) - _step(z - h * e, u, dt, params)) / (2 * h)
                          for e in np.eye(4)])
    ju = np.column_stack([(_step(z, u + h * e, dt, params) - _step(z, u - h * e, dt, params)) / (2 * h)
                          for e in np.eye(2)])
    return jz, ju


class _QP:
    """A dense QP 0.5 w'Pw + q'w, l <= Aw <= u, assembled row by row and term by term."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.P = np.zeros((n, n))
        self.q = np.zeros(n)
        self.rows: list[np.ndarray] = []
        self.lo: list[float] = []
        self.hi: list[float] = []

    def square(self, weight: float, coeffs: dict[int, float], target: float = 0.0) -> None:
        """Add weight * (sum coeffs[i] w_i - target)^2."""
        a = np.zeros(self.n)
        for i, c in coeffs.items():
            a[i] += c
        self.P += 2.0 * weight * np.outer(a, a)
        self.q += -2.0 * weight * target * a

    def linear(self, weight: float, i: int) -> None:
        self.q[i] += weight

    def row(self, coeffs: dict[int, float], lo: float, hi: float) -> None:
        a = np.zeros(self.n)
        for i, c in coeffs.items():
            a[i] += c
        self.rows.append(a)
        self.lo.append(lo)
        self.hi.append(hi)

    def solve(self) -> np.ndarray:
        solver = osqp.OSQP()
        solver.setup(sp.csc_matrix(np.triu(self.P)), self.q, sp.csc_matrix(np.array(self.rows)),
                     np.array(self.lo), np.array(self.hi), eps_abs=1e-10, eps_rel=1e-10, max_iter=400000,
                     polishing=True, verbose=False)
        res = solver.solve(raise_error=False)
        assert res.info.status == "solved", res.info.status
        self.objective = 0.5 * res.x @ self.P @ res.x + self.q @ res.x
        return res.x


def reference_plan(state: VehicleState, href: np.ndarray, config: MPCConfig, params: VehicleParams,
                   obstacles: list[ObstacleCircle] = (), sides: list[int] | None = None,
                   road: tuple[float, float] | None = None, u_prev: Control | None = None,
                   nominal: np.ndarray | None = None, passes: int | None = None) -> dict:
    """The documented MPC problem for the horizon reference ``href`` ((H+1, 5) [x, y, psi, kappa, v]),
    solved ``passes`` times (each linearised around the previous pass's plan). Returns the inputs, the
    states of the linear model, the slacks, and the nominal of the last pass."""
    cfg = config
    h, dt = cfg.horizon, cfg.dt
    n_obs = len(obstacles)
    sides = [0] * n_obs if sides is None else list(sides)
    offsets, r_e = params.footprint_circles(cfg.ego_circles)
    steer_ff = [steer_for_curvature(float(k), params) for k in href[:h, 3]]
    ubar = np.column_stack([np.zeros(h), steer_ff]) if nominal is None else np.array(nominal, dtype=float)
    passes = cfg.cold_start_iterations if passes is None else passes
    st = np.array([state.x, state.y, state.psi, state.v])

    iz = lambda k, i: 4 * k + i  # noqa: E731 - index helpers of the decision vector
    iu = lambda k, j: 4 * (h + 1) + 2 * k + j  # noqa: E731
    i_s = lambda k, o: 4 * (h + 1) + 2 * h + (k - 1) * n_obs + o  # noqa: E731 - k = 1..H
    i_r = lambda k: 4 * (h + 1) + 2 * h + h * n_obs + (k - 1)  # noqa: E731
    nvar = 4 * (h + 1) + 2 * h + h * n_obs + h
    out: dict = {}
    for _ in range(passes):
        zbar = [st]
        for k in range(h):
            zbar.append(_step(zbar[-1], ubar[k], dt, params))
        zbar = np.array(zbar)
        qp = _QP(nvar)
        for i in range(4):
            qp.row({iz(0, i): 1.0}, st[i], st[i])
        for k in range(h):
            jz, ju = _jacobians(zbar[k], ubar[k], dt, params)
            const = _step(zbar[k], ubar[k], dt, params) - jz @ zbar[k] - ju @ ubar[k]
            for i in range(4):
                coeffs = {iz(k + 1, i): 1.0}
                for c in range(4):
                    coeffs[iz(k, c)] = coeffs.get(iz(k, c), 0.0) - jz[i, c]
                for j in range(2):
                    coeffs[iu(k, j)] = -ju[i, j]
                qp.row(coeffs, const[i], const[i])
        # cost: position error in the reference's frame, heading, speed; terminal step weighted more
        for k in range(1, h + 1):
            wk = cfg.terminal_factor if k == h else 1.0
            xr, yr, pr, _, vr = href[k]
            c, s = math.cos(pr), math.sin(pr)
            lon = {iz(k, 0): c, iz(k, 1): s}
            lat = {iz(k, 0): -s, iz(k, 1): c}
            qp.square(wk * cfg.w_s * cfg.longitudinal_factor, lon, c * xr + s * yr)
            qp.square(wk * cfg.w_s, lat, -s * xr + c * yr)
            qp.square(wk * cfg.w_psi, {iz(k, 2): 1.0}, pr)
            qp.square(wk * cfg.w_u, {iz(k, 3): 1.0}, vr)
        # inputs: magnitudes (steering relative to the feed-forward), rates (the first against u_prev)
        for k in range(h):
            qp.square(cfg.w_accel, {iu(k, 0): 1.0})
            qp.square(cfg.w_steer, {iu(k, 1): 1.0}, steer_ff[k])
            qp.row({iu(k, 0): 1.0}, params.accel_min, params.accel_max)
            qp.row({iu(k, 1): 1.0}, -params.steer_max, params.steer_max)
        for k in range(1, h):
            qp.square(cfg.w_accel_rate, {iu(k, 0): 1.0, iu(k - 1, 0): -1.0})
            qp.square(cfg.w_steer_rate, {iu(k, 1): 1.0, iu(k - 1, 1): -1.0})
            qp.row({iu(k, 0): 1.0, iu(k - 1, 0): -1.0}, -params.jerk_max * dt, params.jerk_max * dt)
            qp.row({iu(k, 1): 1.0, iu(k - 1, 1): -1.0}, -params.steer_rate_max * dt, params.steer_rate_max * dt)
        if u_prev is not None:
            qp.square(cfg.w_accel_rate, {iu(0, 0): 1.0}, u_prev.accel)
            qp.square(cfg.w_steer_rate, {iu(0, 1): 1.0}, u_prev.steer)
            da, dd = params.jerk_max * cfg.control_period, params.steer_rate_max * cfg.control_period
            qp.row({iu(0, 0): 1.0}, u_prev.accel - da, u_prev.accel + da)
            qp.row({iu(0, 1): 1.0}, u_prev.steer - dd, u_prev.steer + dd)
        # obstacles: n . (disc centre - obstacle) >= r_o + r_e + d0 - s, the disc centre linearised in psi
        for k in range(1, h + 1):
            px, py, ppsi = zbar[k, :3]
            e = np.array([math.cos(ppsi), math.sin(ppsi)])
            t = np.array([-math.sin(ppsi), math.cos(ppsi)])
            for o, ob in enumerate(obstacles):
                okx, oky = ob.x + ob.vx * k * dt, ob.y + ob.vy * k * dt
                discs = [np.array([px, py]) + off * e for off in offsets]
                jn = int(np.argmin([math.hypot(d[0] - okx, d[1] - oky) for d in discs]))
                off = offsets[jn]
                rx, ry = discs[jn][0] - okx, discs[jn][1] - oky
                clear = ob.radius + r_e + cfg.safety_distance
                if math.hypot(rx, ry) < 1e-6:  # a disc centred on the obstacle: pushed back along the heading
                    rx, ry = -e
                if sides[o] == FOLLOW and rx < 0:
                    n = np.array([-1.0, 0.0])
                elif sides[o] in (1, -1):
                    ry = sides[o] * max(sides[o] * ry, cfg.pass_lean * clear)
                    n = np.array([rx, ry]) / math.hypot(rx, ry)
                else:
                    n = np.array([rx, ry]) / math.hypot(rx, ry)
                nt = off * float(n @ t)
                rhs = clear + n[0] * okx + n[1] * oky - off * float(n @ e) + nt * ppsi
                qp.row({iz(k, 0): n[0], iz(k, 1): n[1], iz(k, 2): nt, i_s(k, o): 1.0}, rhs, np.inf)
                qp.row({i_s(k, o): 1.0}, 0.0, np.inf)
                qp.linear(cfg.slack_weight, i_s(k, o))
                qp.square(cfg.slack_quadratic, {i_s(k, o): 1.0})
        # road edges: each body corner y + f L/2 sin(psi) + l W/2 cos(psi) (linearised in psi) kept
        # road_margin inside, one slack per step
        for k in range(1, h + 1):
            qp.row({i_r(k): 1.0}, 0.0, np.inf)
            qp.linear(cfg.road_slack_weight, i_r(k))
            qp.square(cfg.road_slack_quadratic, {i_r(k): 1.0})
            if road is None:
                continue
            ppsi = zbar[k, 2]
            for front in (1.0, -1.0):
                for left in (1.0, -1.0):
                    y0 = front * params.length / 2 * math.sin(ppsi) + left * params.width / 2 * math.cos(ppsi)
                    slope = front * params.length / 2 * math.cos(ppsi) - left * params.width / 2 * math.sin(ppsi)
                    coeffs = {iz(k, 1): 1.0, iz(k, 2): slope}
                    base = y0 - slope * ppsi
                    if left > 0:  # y_corner - r <= y_max - margin
                        qp.row({**coeffs, i_r(k): -1.0}, -np.inf, road[1] - cfg.road_margin - base)
                    else:
                        qp.row({**coeffs, i_r(k): 1.0}, road[0] + cfg.road_margin - base, np.inf)
        w = qp.solve()
        u = np.array([[w[iu(k, 0)], w[iu(k, 1)]] for k in range(h)])
        out = {"inputs": u, "states": np.array([w[iz(k, 0): iz(k, 0) + 4] for k in range(h + 1)]),
               "slacks": np.array([[w[i_s(k, o)] for o in range(n_obs)] for k in range(1, h + 1)]),
               "road_slacks": np.array([w[i_r(k)] for k in range(1, h + 1)]), "nominal": ubar.copy(),
               "objective": qp.objective}
        ubar = u
    return out


def _line(x0: float, y0: float, heading: float, speed: float, length: float = 80.0) -> Reference:
    """A straight reference through (x0, y0) at ``heading`` from 10 m behind to ``length`` m ahead."""
    s = np.arange(-10.0, length, 0.5)
    return Reference.from_columns(x0 + s * math.cos(heading), y0 + s * math.sin(heading), heading, 0.0, speed)


def _arc(radius: float, speed: float) -> Reference:
    """A left-turning arc of ``radius`` starting at the origin heading +x."""
    ang = np.arange(-0.3, 2.0, 0.5 / radius)
    return Reference.from_columns(radius * np.sin(ang), radius * (1 - np.cos(ang)), ang, 1.0 / radius, speed)


def _check(sol, ref: dict, without: dict | None = None) -> None:
    """The MPC's inputs are the reference optimum's; control: that optimum is far from the nominal the QP was
    linearised around, or (``without``) from the optimum of the same scene without its obstacle or road, so
    that the data under test shaped the answer."""
    assert not sol.used_fallback, sol.reason
    np.testing.assert_allclose(sol.inputs, ref["inputs"], atol=ATOL)
    other = ref["nominal"] if without is None else without["inputs"]
    assert np.abs(ref["inputs"] - other).max() > 0.05


@pytest.mark.parametrize("passes", [1, 2])
def test_plan_from_an_offset_on_a_slanted_line_is_the_documented_qp_optimum(passes):
    # A line at 0.5 rad: the lateral/longitudinal split of the position cost mixes x and y (rotation terms).
    cfg = MPCConfig(horizon=8, cold_start_iterations=passes, **TIGHT)
    state = VehicleState(1.0, -0.8, 0.2, 3.0)
    mpc = LTVMPC(PARAMS, cfg)
    sol = mpc.solve(state, _line(0.0, 0.0, 0.5, 5.0))
    # the horizon reference: the ego's foot on the line, then 5 m/s * 0.2 s = 1 m per step along it
    foot = 1.0 * math.cos(0.5) - 0.8 * math.sin(0.5)
    s_k = foot + np.arange(9) * 1.0
    np.testing.assert_allclose(sol.reference[:, 0], s_k * math.cos(0.5), atol=1e-9)
    np.testing.assert_allclose(sol.reference[:, 1], s_k * math.sin(0.5), atol=1e-9)
    ref = reference_plan(state, sol.reference, cfg, PARAMS)
    _check(sol, ref)


# Rate bounds loose enough that the first input is not held by them: its cost terms (magnitude, feed-forward,
# rate against the previous command) then set it.
NIMBLE = VehicleParams(steer_rate_max=3.0, jerk_max=20.0)


@pytest.mark.parametrize("params", [PARAMS, NIMBLE], ids=["default", "nimble"])
def test_plan_on_a_tight_arc_with_a_previous_command_is_the_documented_qp_optimum(params):
    # Curvature 1/12 m: the steering feed-forward (~0.4 rad) is far from zero, where slip-angle derivative
    # terms matter; the previous command anchors the first rate term and bound.
    cfg = MPCConfig(horizon=10, **TIGHT)
    state = VehicleState(0.5, 0.6, 0.15, 4.5)
    prev = Control(0.5, 0.2)
    sol = LTVMPC(params, cfg).solve(state, _arc(12.0, 4.0), previous_control=prev)
    ref = reference_plan(state, sol.reference, cfg, params, u_prev=prev)
    _check(sol, ref)
    step = np.array([params.jerk_max, params.steer_rate_max]) * cfg.control_period
    gap = step - np.abs(sol.inputs[0] - [prev.accel, prev.steer])
    assert np.all(gap >= -1e-9)
    if params is NIMBLE:
        assert np.all(gap > 0.05)  # control: the first input is inside its bounds


def test_first_input_is_held_within_one_control_period_of_the_previous_command():
    # Far below the reference speed with full braking before, and left of the lane while steering left: the
    # jerk bound and the steering-rate bound over 0.1 s bind (upwards and downwards).
    cfg = MPCConfig(horizon=8, **TIGHT)
    state = VehicleState(0.0, 0.3, 0.0, 1.0)
    prev = Control(-4.0, 0.4)
    sol = LTVMPC(PARAMS, cfg).solve(state, lane_keeping_reference(state, 0.0, 8.0), previous_control=prev)
    ref = reference_plan(state, sol.reference, cfg, PARAMS, u_prev=prev)
    _check(sol, ref)
    assert sol.inputs[0, 0] == pytest.approx(prev.accel + PARAMS.jerk_max * cfg.control_period, abs=1e-4)
    assert sol.inputs[0, 1] == pytest.approx(prev.steer - PARAMS.steer_rate_max * cfg.control_period, abs=1e-4)


@pytest.mark.parametrize(("obstacle", "side"), [
    # the reference runs through the obstacle's disc, so no side is committed and the half-space's normal points
    # from the obstacle to the nearest ego disc
    (ObstacleCircle(9.0, -0.9, 1.0), 0),
    # the reference runs beside the obstacle (above it): the reference's side (left) is committed and the
    # normal's lateral part is floored at pass_lean * clearance
    (ObstacleCircle(12.0, -1.3, 1.0), 1),
], ids=["ordinary-normal", "committed-side"])
def test_plan_beside_a_stopped_obstacle(obstacle, side):
    cfg = MPCConfig(horizon=10, side_rule="local", **TIGHT)
    state = VehicleState(0.0, 0.0, 0.0, 4.0)
    mpc = LTVMPC(PARAMS, cfg)
    sol = mpc.solve(state, lane_keeping_reference(state, 0.0, 4.0), [obstacle])
    assert list(mpc.last_sides) == [side]
    ref = reference_plan(state, sol.reference, cfg, PARAMS, [obstacle], sides=[side])
    _check(sol, ref, without=reference_plan(state, sol.reference, cfg, PARAMS))


def test_plan_behind_a_followed_moving_car_uses_the_longitudinal_normal():
    # A car ahead in the lane, faster than pass_speed_max: followed; behind it the normal points straight
    # back, and the horizon's speed is capped by the time-headway law.
    cfg = MPCConfig(horizon=10, side_rule="local", **TIGHT)
    state = VehicleState(0.0, 0.3, 0.0, 6.0)
    lead = ObstacleCircle(6.5, 0.0, 1.2, vx=1.1)
    mpc = LTVMPC(PARAMS, cfg)
    sol = mpc.solve(state, lane_keeping_reference(state, 0.0, 6.0), [lead])
    assert list(mpc.last_sides) == [FOLLOW]
    # gap = obstacle rear - ego front = 6.5 - 1.2 - 0 - 2.5; cap = (gap - standstill 2 m) / headway 1.5 s
    cap = (6.5 - 1.2 - 2.5 - cfg.standstill_gap) / cfg.time_headway
    assert mpc.last_speed_cap == pytest.approx(cap)
    np.testing.assert_allclose(sol.reference[:, 4], cap)
    np.testing.assert_allclose(np.diff(sol.reference[:, 0]), cap * cfg.dt)
    ref = reference_plan(state, sol.reference, cfg, PARAMS, [lead], sides=[FOLLOW])
    _check(sol, ref, without=reference_plan(state, sol.reference, cfg, PARAMS))


def test_plan_between_road_edges_keeps_every_corner_inside():
    # A reference along the road's right edge: the right-hand corners' rows bind (with a little slack).
    cfg = MPCConfig(horizon=10, **TIGHT)
    state = VehicleState(0.0, 0.0, 0.1, 4.0)
    road = (-1.6, 4.0)
    sol = LTVMPC(PARAMS, cfg).solve(state, lane_keeping_reference(state, -1.5, 4.0), road=road)
    ref = reference_plan(state, sol.reference, cfg, PARAMS, road=road)
    _check(sol, ref, without=reference_plan(state, sol.reference, cfg, PARAMS))


def test_plan_near_the_left_edge_keeps_the_left_corners_inside():
    cfg = MPCConfig(horizon=10, **TIGHT)
    state = VehicleState(0.0, 0.5, -0.1, 4.0)
    road = (-4.0, 1.6)
    sol = LTVMPC(PARAMS, cfg).solve(state, lane_keeping_reference(state, 1.5, 4.0), road=road)
    ref = reference_plan(state, sol.reference, cfg, PARAMS, road=road)
    _check(sol, ref, without=reference_plan(state, sol.reference, cfg, PARAMS))


def test_a_road_narrower_than_the_car_is_aimed_at_its_middle():
    # 1.8 m between the edges, less than the 2 m car: both edges (after the margins) collapse onto the
    # middle, y = 0.5, i.e. the rows of a road whose edges lie one margin either side of it.
    cfg = MPCConfig(horizon=8, **TIGHT)
    state = VehicleState(0.0, 0.0, 0.0, 4.0)
    sol = LTVMPC(PARAMS, cfg).solve(state, lane_keeping_reference(state, 0.0, 4.0), road=(-0.4, 1.4))
    collapsed = (0.5 - cfg.road_margin, 0.5 + cfg.road_margin)
    ref = reference_plan(state, sol.reference, cfg, PARAMS, road=collapsed)
    _check(sol, ref, without=reference_plan(state, sol.reference, cfg, PARAMS))


@pytest.mark.parametrize(("period", "shift"), [(0.1, 0), (0.2, 1), (0.3, 1)])
def test_the_next_solve_is_linearised_around_the_previous_plan_shifted_by_the_elapsed_time(period, shift):
    # The previous plan is piecewise constant on [k dt, (k+1) dt); the next solve samples it at the step
    # midpoints shifted by one control period: 0.1 s (half a 0.2 s step) keeps the same inputs, 0.2 s and
    # 0.3 s move them one step on (the last one held past the end).
    cfg = MPCConfig(horizon=8, control_period=period, **TIGHT)
    state = VehicleState(0.0, 0.6, 0.0, 3.0)
    path = lane_keeping_reference(state, 0.0, 5.0)
    mpc = LTVMPC(PARAMS, cfg)
    first = mpc.solve(state, path)
    state2 = bicycle_step(state, first.control, period, PARAMS)
    second = mpc.solve(state2, path, previous_control=first.control)
    idx = np.minimum(np.arange(cfg.horizon) + shift, cfg.horizon - 1)
    ref = reference_plan(state2, second.reference, cfg, PARAMS, u_prev=first.control, nominal=first.inputs[idx],
                         passes=1)
    np.testing.assert_allclose(second.inputs, ref["inputs"], atol=ATOL)


def test_plan_of_a_smaller_car_uses_its_own_geometry_and_limits():
    # Every vehicle number differs from the defaults: wheelbase (slip point), body (discs, road corners) and
    # the actuator envelope (bounds, rates); the prediction is the rollout of the plan under these params.
    params = VehicleParams(length=4.0, width=1.7, accel_min=-4.0, accel_max=2.0, steer_max=0.5,
                           steer_rate_max=0.6, jerk_max=4.0, comfort_decel=2.5)
    cfg = MPCConfig(horizon=10, ego_circles=3, side_rule="local", **TIGHT)
    state = VehicleState(0.0, 0.8, 0.1, 3.0)
    obstacle = ObstacleCircle(8.0, -0.8, 0.8)
    road = (-2.0, 1.2)
    prev = Control(1.0, 0.1)
    mpc = LTVMPC(params, cfg)
    sol = mpc.solve(state, lane_keeping_reference(state, 0.0, 6.0), [obstacle], prev, road=road)
    ref = reference_plan(state, sol.reference, cfg, params, [obstacle], sides=list(mpc.last_sides), road=road,
                         u_prev=prev)
    _check(sol, ref, without=reference_plan(state, sol.reference, cfg, params, u_prev=prev))
    rollout = [state]
    for a, d in sol.inputs:
        rollout.append(bicycle_step(rollout[-1], Control(float(a), float(d)), cfg.dt, params))
    np.testing.assert_allclose(sol.predicted, [[s.x, s.y, s.psi, s.v] for s in rollout], atol=1e-12)


def test_a_previous_command_beyond_the_bounds_is_clipped_before_it_anchors_the_rates():
    # A command outside the envelope (e.g. a human's) counts as the nearest one inside it: steer 0.6, accel 3.
    cfg = MPCConfig(horizon=8, **TIGHT)
    state = VehicleState(0.0, 0.0, 0.0, 4.0)
    sol = LTVMPC(PARAMS, cfg).solve(state, lane_keeping_reference(state, 0.0, 4.0),
                                    previous_control=Control(9.0, 1.5))
    ref = reference_plan(state, sol.reference, cfg, PARAMS, u_prev=Control(PARAMS.accel_max, PARAMS.steer_max))
    _check(sol, ref)
    below = LTVMPC(PARAMS, cfg).solve(state, lane_keeping_reference(state, 0.0, 4.0),
                                      previous_control=Control(-9.0, -1.5))
    ref = reference_plan(state, below.reference, cfg, PARAMS, u_prev=Control(PARAMS.accel_min, -PARAMS.steer_max))
    _check(below, ref)


@pytest.mark.parametrize("offset", [-0.4, 0.4])
@pytest.mark.parametrize("passes", [1, 2])
def test_an_undecided_side_is_decided_for_the_cheaper_plan(passes, offset):
    # side_rule "reference": the reference runs through a stopped obstacle 0.4 m to one side of it, so the MPC
    # solves for both sides and keeps the cheaper plan; the independent QP says that is the other side (the
    # shorter swerve) by a wide margin. With two cold-start passes each side's second QP is linearised around
    # its own first plan, so the comparison must include the nominal's own cost (this test found that it did
    # not: the dearer side won).
    cfg = MPCConfig(horizon=15, cold_start_iterations=passes, **TIGHT)
    state = VehicleState(0.0, 0.0, 0.0, 4.0)
    obstacle = ObstacleCircle(14.0, offset, 1.0)
    mpc = LTVMPC(PARAMS, cfg)
    sol = mpc.solve(state, lane_keeping_reference(state, 0.0, 4.0), [obstacle])
    plans = {side: reference_plan(state, sol.reference, cfg, PARAMS, [obstacle], sides=[side]) for side in (1, -1)}
    free = 1 if offset < 0 else -1
    assert plans[free]["objective"] < plans[-free]["objective"] - 1.0  # control: the free side is clearly cheaper
    assert list(mpc.last_sides) == [free]
    np.testing.assert_allclose(sol.inputs, plans[free]["inputs"], atol=ATOL)


def test_plan_beside_an_obstacle_crossing_the_road():
    # A pedestrian-like disc walking across (vy only): its predicted positions move in y, not in x.
    cfg = MPCConfig(horizon=10, side_rule="local", **TIGHT)
    state = VehicleState(0.0, 0.0, 0.0, 4.0)
    walker = ObstacleCircle(9.0, -3.0, 0.5, vx=0.0, vy=0.8)
    mpc = LTVMPC(PARAMS, cfg)
    sol = mpc.solve(state, lane_keeping_reference(state, 0.0, 4.0), [walker])
    ref = reference_plan(state, sol.reference, cfg, PARAMS, [walker], sides=list(mpc.last_sides))
    _check(sol, ref, without=reference_plan(state, sol.reference, cfg, PARAMS))


def test_an_obstacle_on_a_disc_centre_pushes_the_ego_back_along_its_heading():
    # Standing still (the nominal stays put): the obstacle sits exactly on the centre of the disc 1 m ahead of
    # the ego's centre at every step, where no direction from it exists; the documented normal is then the
    # ego's heading reversed.
    # the guard would refuse this plan (an obstacle inside a disc); the QP's solution is what is checked here
    cfg = MPCConfig(horizon=6, side_rule="local", plan_slack_limit=math.inf, **TIGHT)
    state = VehicleState(0.0, 0.0, 0.3, 0.0)
    offsets, _ = PARAMS.footprint_circles(cfg.ego_circles)
    on_disc = ObstacleCircle(offsets[3] * math.cos(0.3), offsets[3] * math.sin(0.3), 0.3)
    mpc = LTVMPC(PARAMS, cfg)
    path = _line(0.0, 0.0, 0.3, 3.0)
    sol = mpc.solve(state, path, [on_disc])
    ref = reference_plan(state, sol.reference, cfg, PARAMS, [on_disc], sides=list(mpc.last_sides))
    _check(sol, ref, without=reference_plan(state, sol.reference, cfg, PARAMS))
