"""Closed-loop metrics of Experiment 3 (DESIGN §6) and the run record every run writes.

FTime [s]: time until the ego's centre passes the goal x (None when it never does). TLen [m]: path length
driven until then (or until the run ended). AvgLD and MLat [m]: mean and max of |y - y_route| over the same
span, with y_route the centre of the start lane. SVar [m/s]: standard deviation of the speed over the span.
Minimum clearance [m]: smallest distance between the ego's covering discs and a true obstacle footprint.
MPC solve times are the QP times of every control step; a missed deadline is a control step whose whole compute
(perception, reference, MPC) took longer than the 100 ms period.
"""

from __future__ import annotations

import math

import numpy as np

from afsp.runtime import CONTROL_BUDGET_MS, RunTrace

RECORD_VERSION = 1
METRIC_KEYS = ("ftime", "tlen", "avg_ld", "svar", "mlat")


def _percentile(values: np.ndarray, q: float) -> float | None:
    return float(np.percentile(values, q)) if len(values) else None


def run_record(trace: RunTrace) -> dict:
    """The JSON run record of one closed-loop run (DESIGN §9)."""
    scenario, config = trace.scenario, trace.config
    states = trace.states
    x, y, v = states[:, 0], states[:, 1], states[:, 3]
    lateral = np.abs(y - scenario.start_lane_y)
    tlen = float(np.sum(np.hypot(np.diff(x), np.diff(y))))
    decision = trace.decision
    plan = trace.plan
    record = {
        "version": RECORD_VERSION,
        "scenario": scenario.name,
        "method": config.method,
        "seed": config.seed,
        "simulator": config.simulator,
        "success": bool(trace.reached_goal),
        "collisions": int(trace.collided),
        "ftime": trace.goal_time,
        "tlen": tlen,
        "avg_ld": float(lateral.mean()),
        "mlat": float(lateral.max()),
        "svar": float(v.std()),
        "min_clearance": float(trace.clearance.min()) if np.isfinite(trace.clearance).any() else None,
        "mpc_ms_median": _percentile(trace.mpc_ms, 50),
        "mpc_ms_p99": _percentile(trace.mpc_ms, 99),
        "step_ms_median": _percentile(trace.step_ms, 50),
        "missed_deadlines": int(np.sum(trace.step_ms > CONTROL_BUDGET_MS)),
        "mpc_fallbacks": int(trace.fallbacks),
        "steps": int(len(trace.mpc_ms)),
        "sim_time": float(trace.t[-1]) if len(trace.t) else 0.0,
        "wall_s": trace.wall_s,
        "z_mean": float(trace.z.mean()) if len(trace.z) else 0.0,
        "decider": decision.source if decision is not None else None,
        "directives": [d.value for d in decision.directives] if decision is not None else None,
        "theta": list(config.theta) if config.method == "afsp" else None,
        "decision_latency_s": decision.latency_s if decision is not None else None,
        "uplink_bytes": decision.uplink_bytes if decision is not None else 0,
        "invalid_llm_answers": decision.invalid_answers if decision is not None else 0,
        "fallbacks": decision.fallbacks if decision is not None else 0,
        "plan": None if plan is None else {
            "found": plan.result.found, "complete": plan.result.complete, "reason": plan.result.reason,
            "moves": [m.name for m in plan.result.moves], "realized": [r.to_json() for r in plan.result.realized]},
    }
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in record.items()}


def trajectory(trace: RunTrace) -> np.ndarray:
    """(N, 2) driven positions."""
    return trace.states[:, :2]
