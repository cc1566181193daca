"""MPC timing benchmark on a closed-loop-like sequence (``afsp bench mpc``).

Two sequences, both with the MPC driving :func:`~afsp.control.vehicle.bicycle_step` at 10 Hz (plant at
20 Hz): a 3 m lane change with seven obstacles (three cars as box covers, four small static objects)
scattered around the route, so the constraint set and the linearisation change every step as they would in
a run; and a stopped car on the lane-keeping reference of a 3-lane road, which the MPC passes through its
obstacle constraints alone (committed passing side, road edges), the hard case for the solver. A third,
``traffic``, has moving obstacles (:func:`_traffic_sequence`): a slower lead car to follow at a time headway,
or a stopped car with faster cars coming from behind in the next lane, the MPC predicting each at constant
velocity over its horizon; its plant cannot reverse, as in the simulators.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass

import numpy as np

from afsp.control.mpc import LTVMPC, MPCConfig, ObstacleCircle, circles_for_box
from afsp.control.switching import lane_keeping_reference
from afsp.control.vehicle import VehicleParams, bicycle_step
from afsp.scenario.reference import Reference
from afsp.scenario.state import Control, VehicleState
from afsp.sim.bicycle import no_reverse_accel

logger = logging.getLogger(__name__)


def lane_change_reference(
    y0: float, dy: float, x_start: float, change_length: float, speed: float,
    x_min: float = -10.0, x_max: float = 150.0, spacing: float = 0.5,
) -> Reference:
    """A smooth (quintic) lane change from y0 to y0 + dy [m] over x in [x_start, x_start + change_length],
    sampled every ``spacing`` m from ``x_min`` to ``x_max``."""
    if change_length <= 0 or spacing <= 0 or x_max <= x_min:
        raise ValueError("lane_change_reference: expected change_length > 0, spacing > 0, x_max > x_min")
    x = np.arange(x_min, x_max + 1e-9, spacing)
    t = np.clip((x - x_start) / change_length, 0.0, 1.0)
    y = y0 + dy * (10 * t**3 - 15 * t**4 + 6 * t**5)
    dydx = dy / change_length * (30 * t**2 - 60 * t**3 + 30 * t**4)
    d2 = dy / change_length**2 * (60 * t - 180 * t**2 + 120 * t**3)
    return Reference.from_columns(x, y, np.arctan(dydx), d2 / (1 + dydx**2) ** 1.5, speed, source="bench")


def _scene(rng: np.random.Generator, obstacles: int) -> list[ObstacleCircle]:
    """Obstacles off the lane-change path: cars in the neighbouring lanes, small objects on the road edges."""
    out: list[ObstacleCircle] = []
    for i in range(obstacles):
        x = 8.0 + 70.0 * rng.random()
        if i < 3:
            lane_y = [-3.0, 6.0, -3.0][i]
            out.extend(circles_for_box(x, lane_y, 0.0, 4.5, 1.8, inflate=1.1, speed=float(rng.uniform(0, 2))))
        else:
            out.append(ObstacleCircle(x, float(rng.choice([-4.6, 7.6])) + rng.normal(0, 0.2), 0.4))
    return out


def _stats(times: list[float], totals: list[float], iters: list[int]) -> dict:
    arr, tot = np.array(times), np.array(totals)
    return {
        "median_ms": float(np.median(arr)),
        "p99_ms": float(np.percentile(arr, 99)),
        "mean_ms": float(arr.mean()),
        "max_ms": float(arr.max()),
        "total_median_ms": float(np.median(tot)),
        "total_p99_ms": float(np.percentile(tot, 99)),
        "mean_iterations": float(np.mean(iters)),
    }


def _blocked_lane_sequence(solves: int, horizon: int, slots: int, rng: np.random.Generator,
                           params: VehicleParams, config: MPCConfig) -> dict:
    """A stopped car on the lane-keeping reference of a 3-lane road; the MPC has to swerve around it.

    Lanes 3 m wide at y = 0, 3, 6 (edges -1.5 and 7.5); the ego keeps lane 1 at 4.2 m/s, the car (4.5 x 1.8,
    covered with ``inflate=1.1``) stands in lane 1 20-30 m ahead, four small props sit on the road edges away
    from it. An episode ends at x = 60 m (a pass) or after 25 s (stuck), then a new one starts.
    """
    mpc = LTVMPC(params, config)
    speed, lane_y, road = 4.2, 3.0, (-1.5, 7.5)
    offsets, disc_r = params.footprint_circles(3)
    times: list[float] = []
    totals: list[float] = []
    iters: list[int] = []
    episodes = passes = fallbacks = 0
    min_clearance = math.inf

    def restart() -> tuple[VehicleState, Control | None, list[ObstacleCircle], int]:
        mpc.reset()
        car_x = 20.0 + 10.0 * rng.random()
        scene = circles_for_box(car_x, lane_y, 0.0, 4.5, 1.8, inflate=1.1, obstacle_id=0)
        for k in range(4):
            x = car_x + float(rng.choice([-1.0, 1.0])) * (12.0 + 15.0 * rng.random())
            scene.append(ObstacleCircle(x, float(rng.choice([-1.45, 7.45])), 0.3, obstacle_id=k + 1))
        return VehicleState(0.0, lane_y + float(rng.normal(0, 0.2)), 0.0, speed), None, scene, 0

    state, prev, scene, steps = restart()
    for _ in range(solves):
        ref = lane_keeping_reference(state, lane_y, speed, length=60.0)
        sol = mpc.solve(state, ref, scene, prev, road=road)
        times.append(sol.solve_ms)
        totals.append(sol.total_ms)
        iters.append(sol.iterations)
        fallbacks += int(sol.used_fallback)
        prev = sol.control
        discs_x = state.x + offsets * math.cos(state.psi)
        discs_y = state.y + offsets * math.sin(state.psi)
        for o in scene:
            gap = float(np.min(np.hypot(discs_x - o.x, discs_y - o.y))) - o.radius - disc_r
            min_clearance = min(min_clearance, gap)
        for _sub in range(2):
            state = bicycle_step(state, prev, 0.05, params)
        steps += 1
        if state.x > 60.0 or steps >= 250:
            episodes += 1
            passes += int(state.x > 60.0)
            state, prev, scene, steps = restart()
    out = _stats(times, totals, iters)
    out.update({"episodes_finished": episodes, "passes": passes, "failures": mpc.failures,
                "fallbacks": fallbacks, "min_clearance_m": min_clearance})
    return out


@dataclass(frozen=True, slots=True)
class _Mover:
    """A car of the traffic sequence at constant velocity: x at t = 0 [m], lane centre y [m], speed [m/s]."""

    x0: float
    y: float
    speed: float
    ident: int

    def x(self, t: float) -> float:
        return self.x0 + self.speed * t


def _traffic_episode(rng: np.random.Generator, lanes: int, lane_w: float) -> tuple[float, list[_Mover]]:
    """One episode's cars: (the ego's lane y, cars). Even draws: a 2-3 m/s lead car 12-25 m ahead in the ego's
    lane with 6 m/s cars passing in both neighbours; odd draws: a stopped car 20-30 m ahead in the ego's lane of
    a two-lane road and one to three 6 m/s cars coming from behind in the free lane."""
    if rng.random() < 0.5:
        lane_y = lane_w
        cars = [_Mover(12.0 + 13.0 * rng.random(), lane_y, float(rng.uniform(2.0, 3.0)), 0)]
        for k, y in enumerate((0.0, 2 * lane_w)[: lanes - 1]):
            cars.append(_Mover(-8.0 - 12.0 * rng.random(), y, 6.0, 1 + k))
        return lane_y, cars
    lane_y = lane_w
    cars = [_Mover(20.0 + 10.0 * rng.random(), lane_y, 0.0, 0)]
    x = -5.0 * rng.random()
    for k in range(int(rng.integers(1, 4))):
        cars.append(_Mover(x, 0.0, 6.0, 1 + k))
        x -= 18.0 + 10.0 * rng.random()
    return lane_y, cars


def _traffic_sequence(solves: int, slots: int, rng: np.random.Generator, params: VehicleParams,
                      config: MPCConfig) -> dict:
    """Moving traffic (:func:`_traffic_episode`), each car covered with ``inflate=1.1`` discs with its velocity.

    Lanes 3 m wide at y = 0, 3 (, 6); the ego keeps lane 1 at 4.2 m/s. An episode ends 30 m past the stopped car
    or at x = 60 m behind a lead car (finished), or after 30 s (stuck). Besides the timing keys it reports the
    smallest time-aligned disc clearance to any car [m], the smallest time headway behind a lead car in the
    ego's lane once 10 s have passed [s], and the seconds spent at a standstill.
    """
    mpc = LTVMPC(params, config)
    lane_w, speed = 3.0, 4.2
    offsets, disc_r = params.footprint_circles(3)
    times: list[float] = []
    totals: list[float] = []
    iters: list[int] = []
    episodes = finished = fallbacks = steps = 0
    min_clearance = min_headway = math.inf
    standstill = 0.0

    def restart():
        mpc.reset()
        lanes = 3 if rng.random() < 0.5 else 2
        lane_y, cars = _traffic_episode(rng, lanes, lane_w)
        if cars[0].speed == 0.0:
            lanes = 2
        road = (-0.5 * lane_w, (lanes - 0.5) * lane_w)
        return VehicleState(0.0, lane_y + float(rng.normal(0, 0.2)), 0.0, speed), None, cars, lane_y, road, 0

    state, prev, cars, lane_y, road, steps = restart()
    for _ in range(solves):
        t = steps * 0.1
        scene: list[ObstacleCircle] = []
        for car in cars:
            scene.extend(circles_for_box(car.x(t), car.y, 0.0, 4.5, 1.8, inflate=1.1, speed=car.speed,
                                         obstacle_id=car.ident))
        ref = lane_keeping_reference(state, lane_y, speed, length=60.0)
        sol = mpc.solve(state, ref, scene, prev, road=road)
        times.append(sol.solve_ms)
        totals.append(sol.total_ms)
        iters.append(sol.iterations)
        fallbacks += int(sol.used_fallback)
        prev = sol.control
        for _sub in range(2):  # 10 Hz control, plant at 20 Hz; braking stops, it never reverses
            accel = no_reverse_accel(prev.accel, state.v, 0.05)
            state = bicycle_step(state, Control(accel, prev.steer), 0.05, params)
            if state.v < 0.0:
                state = VehicleState(state.x, state.y, state.psi, 0.0)
        steps += 1
        t = steps * 0.1
        standstill += 0.1 if state.v < 0.1 else 0.0
        discs_x = state.x + offsets * math.cos(state.psi)
        discs_y = state.y + offsets * math.sin(state.psi)
        for car in cars:
            for o in circles_for_box(car.x(t), car.y, 0.0, 4.5, 1.8):
                gap = float(np.min(np.hypot(discs_x - o.x, discs_y - o.y))) - o.radius - disc_r
                min_clearance = min(min_clearance, gap)
        lead = cars[0]
        if lead.speed > 0 and t >= 10.0 and abs(state.y - lead.y) < 0.5 * lane_w and state.v > 0.1:
            min_headway = min(min_headway, (lead.x(t) - 2.25 - state.x - 0.5 * params.length) / state.v)
        done = state.x > (60.0 if lead.speed > 0 else lead.x0 + 30.0)
        if done or steps >= 300:
            episodes += 1
            finished += int(done)
            state, prev, cars, lane_y, road, steps = restart()
    out = _stats(times, totals, iters)
    out.update({"episodes_finished": episodes, "passes": finished, "failures": mpc.failures,
                "fallbacks": fallbacks, "min_clearance_m": min_clearance,
                "min_time_headway_s": min_headway if math.isfinite(min_headway) else None,
                "standstill_s": standstill})
    return out


def bench_mpc(solves: int = 500, horizon: int = 15, obstacles: int = 7, seed: int = 0,
              time_limit: float | None = None, side_rule: str = "reference", qp_solver: str = "osqp") -> dict:
    """Time ``solves`` MPC calls closed-loop against the bicycle at 10 Hz; restart the drive when it ends.

    Returns {median_ms, p99_ms, mean_ms, max_ms, total_median_ms, total_p99_ms, solves, horizon, obstacles,
    constraint_slots, failures, fallbacks, mean_iterations, wall_s, blocked_lane}; ``*_ms`` is the QP time
    (data update + OSQP), ``total_*`` the whole ``solve`` call including the reference projection. The top
    level is the lane-change sequence among ``obstacles`` scattered obstacles; ``blocked_lane`` holds the same
    timing keys (plus episodes_finished, passes, failures, fallbacks, min_clearance_m [m] between the ego's
    and the obstacles' discs) for ``solves`` calls of a second sequence where a stopped car sits on the
    lane-keeping reference (see :func:`_blocked_lane_sequence`); ``traffic`` the same for moving traffic
    (:func:`_traffic_sequence`: episodes_finished, passes, min_clearance_m, min_time_headway_s,
    standstill_s). ``time_limit`` [s] replaces the MPC's real-time
    limit on a solve (a test of what the controller does, not of how fast, sets it high: on a loaded machine
    the real-time limit turns slow solves into fallbacks); ``side_rule`` is the MPC's ``--mpc-side``, ``qp_solver``
    its ``--mpc-solver``.
    """
    if solves < 1 or horizon < 2 or obstacles < 0:
        raise ValueError("bench_mpc: expected solves >= 1, horizon >= 2, obstacles >= 0")
    rng = np.random.default_rng(seed)
    params = VehicleParams()
    slots = max(10, 3 * min(obstacles, 3) + max(obstacles - 3, 0))
    config = MPCConfig(horizon=horizon, max_obstacles=slots, side_rule=side_rule, qp_solver=qp_solver,
                       **({"time_limit": time_limit} if time_limit is not None else {}))
    mpc = LTVMPC(params, config)
    speed = 4.2
    ref = lane_change_reference(0.0, 3.0, 15.0, 25.0, speed)
    times, totals, iters = [], [], []
    fallbacks = 0

    def restart() -> tuple[VehicleState, Control | None, list[ObstacleCircle]]:
        mpc.reset()
        return VehicleState(0.0, float(rng.normal(0, 0.2)), 0.0, speed), None, _scene(rng, obstacles)

    state, prev, scene = restart()
    wall0 = time.perf_counter()
    for _ in range(solves):
        sol = mpc.solve(state, ref, scene, prev)
        times.append(sol.solve_ms)
        totals.append(sol.total_ms)
        iters.append(sol.iterations)
        fallbacks += int(sol.used_fallback)
        prev = sol.control
        for _sub in range(2):  # 10 Hz control, plant integrated at 20 Hz
            state = bicycle_step(state, prev, 0.05, params)
        scene = [ObstacleCircle(o.x + 0.1 * o.vx, o.y + 0.1 * o.vy, o.radius, o.vx, o.vy) for o in scene]
        if state.x > 120.0:
            state, prev, scene = restart()
    result = _stats(times, totals, iters)
    result.update({
        "solves": solves,
        "horizon": horizon,
        "obstacles": obstacles,
        "constraint_slots": slots,
        "failures": mpc.failures,
        "fallbacks": fallbacks,
    })
    result["blocked_lane"] = _blocked_lane_sequence(solves, horizon, slots, rng, params, config)
    result["traffic"] = _traffic_sequence(solves, slots, rng, params, config)
    result["wall_s"] = time.perf_counter() - wall0
    logger.info("bench_mpc", extra={k: v for k, v in result.items() if k != "blocked_lane"})
    return result


__all__ = ["bench_mpc", "lane_change_reference"]
