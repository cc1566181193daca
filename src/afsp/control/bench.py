"""MPC timing benchmark on a closed-loop-like sequence (``afsp bench mpc``).

The MPC drives :func:`~afsp.control.vehicle.bicycle_step` at 10 Hz along a 3 m lane change with seven
obstacles (three cars as box covers, four small static objects) scattered around the route, so the
constraint set and the linearisation change every step as they would in a run.
"""

from __future__ import annotations

import logging
import time

import numpy as np

from afsp.control.mpc import LTVMPC, MPCConfig, ObstacleCircle, circles_for_box
from afsp.control.vehicle import VehicleParams, bicycle_step
from afsp.scenario.state import Control, VehicleState

logger = logging.getLogger(__name__)


def lane_change_reference(
    y0: float, dy: float, x_start: float, change_length: float, speed: float,
    x_min: float = -10.0, x_max: float = 150.0, spacing: float = 0.5,
) -> np.ndarray:
    """A smooth (quintic) lane change from y0 to y0 + dy [m] over x in [x_start, x_start + change_length].

    Returns the (N, 5) reference [x, y, psi, kappa, v] sampled every ``spacing`` m from ``x_min`` to
    ``x_max``.
    """
    if change_length <= 0 or spacing <= 0 or x_max <= x_min:
        raise ValueError("lane_change_reference: expected change_length > 0, spacing > 0, x_max > x_min")
    x = np.arange(x_min, x_max + 1e-9, spacing)
    t = np.clip((x - x_start) / change_length, 0.0, 1.0)
    y = y0 + dy * (10 * t**3 - 15 * t**4 + 6 * t**5)
    dydx = dy / change_length * (30 * t**2 - 60 * t**3 + 30 * t**4)
    d2 = dy / change_length**2 * (60 * t - 180 * t**2 + 120 * t**3)
    ref = np.empty((x.size, 5))
    ref[:, 0], ref[:, 1] = x, y
    ref[:, 2] = np.arctan(dydx)
    ref[:, 3] = d2 / (1 + dydx**2) ** 1.5
    ref[:, 4] = speed
    return ref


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


def bench_mpc(solves: int = 500, horizon: int = 15, obstacles: int = 7, seed: int = 0) -> dict:
    """Time ``solves`` MPC calls closed-loop against the bicycle at 10 Hz; restart the drive when it ends.

    Returns {median_ms, p99_ms, mean_ms, max_ms, total_median_ms, total_p99_ms, solves, horizon, obstacles,
    constraint_slots, failures, fallbacks, mean_iterations}; ``*_ms`` is the QP time (data update + OSQP),
    ``total_*`` the whole ``solve`` call including the reference projection.
    """
    if solves < 1 or horizon < 2 or obstacles < 0:
        raise ValueError("bench_mpc: expected solves >= 1, horizon >= 2, obstacles >= 0")
    rng = np.random.default_rng(seed)
    params = VehicleParams()
    slots = max(10, 3 * min(obstacles, 3) + max(obstacles - 3, 0))
    mpc = LTVMPC(params, MPCConfig(horizon=horizon, max_obstacles=slots))
    speed = 4.2
    ref = lane_change_reference(0.0, 3.0, 15.0, 25.0, speed)
    times, totals, iters = [], [], []
    failures = fallbacks = 0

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
    failures = mpc.failures
    arr, tot = np.array(times), np.array(totals)
    result = {
        "median_ms": float(np.median(arr)),
        "p99_ms": float(np.percentile(arr, 99)),
        "mean_ms": float(arr.mean()),
        "max_ms": float(arr.max()),
        "total_median_ms": float(np.median(tot)),
        "total_p99_ms": float(np.percentile(tot, 99)),
        "solves": solves,
        "horizon": horizon,
        "obstacles": obstacles,
        "constraint_slots": slots,
        "failures": failures,
        "fallbacks": fallbacks,
        "mean_iterations": float(np.mean(iters)),
        "wall_s": time.perf_counter() - wall0,
    }
    logger.info("bench_mpc", extra=result)
    return result


__all__ = ["bench_mpc", "lane_change_reference"]
