"""Closed-loop metrics of Experiment 3 (DESIGN §6) and the run record every run writes.

FTime [s]: time until the ego's centre passes the goal x (None when it never does). TLen [m]: path length
driven until then (or until the run ended). AvgLD and MLat [m]: mean and max of |y - y_route| over the same
span, with y_route the centre of the start lane. SVar [m/s]: standard deviation of the speed over the span.
Minimum clearance [m]: smallest distance between the ego's covering discs and a true obstacle footprint at the
same step (time-aligned: a moving car is measured where it was then, from the per-step object states the trace
records).

Traffic fields (``docs/traffic.md``). The *lead* at a step is the nearest object ahead of the ego (centre x greater)
whose lateral extent overlaps the ego's (|Δy| < half the two widths; boxes taken along the road); its *gap* is
bumper to bumper along x, at least 0. ``min_time_headway_s``: smallest gap / ego speed over the steps where the
ego moves faster than ``HEADWAY_MIN_SPEED``; ``min_ttc_s``: smallest gap / closing speed (ego speed along x minus
the lead's) over the steps where the gap closes; both None when no step qualifies. ``mean_speed``: mean ego
speed over the run [m/s]; ``lane_changes``: how often the lane the ego is in changes, with the fast loop's
half-lane hysteresis (the lane changes once the ego is more than 0.75 lane widths from its centre);
``progress_m``: x driven [m]; ``progress``: that as a fraction of the start-to-goal distance, in [0, 1].
MPC solve times are the QP times of every control step; a missed deadline is a control step whose whole compute
(perception, reference, MPC) took longer than the 100 ms period (on the wall clock: counted from the step's
scheduled start, so a late start counts too).

Runtime fields: ``z_mean`` (mean weight of τ_cloud), ``reference_age_max_s`` / ``reference_age_mean_s`` (age of
the cloud reference whenever the MPC used it, from the time of its observation), ``cloud_first_used_s``,
``faults`` ({kind: count}, every configured kind listed), ``slow_jobs`` (one line per resolved slow job),
``uplink_bytes`` (topology text sent up, all decisions) and, per decision, ``uplink_bytes_per_decision``
against ``jpeg_bytes_per_decision`` (a JPEG of the front camera frame of the same observation).
"""

from __future__ import annotations

import math

import numpy as np

from afsp.runtime import CONTROL_BUDGET_MS, RunTrace

RECORD_VERSION = 2
METRIC_KEYS = ("ftime", "tlen", "avg_ld", "svar", "mlat")


def _percentile(values: np.ndarray, q: float) -> float | None:
    return float(np.percentile(values, q)) if len(values) else None


FAILURES = ("collision", "stall", "timeout")


def failure_reason(trace: RunTrace) -> str | None:
    """Why a run did not reach the goal: ``collision``; ``stall`` when the ego ended standing still (below the
    switching rule's stall speed for its stall time, 0.3 m/s for 3 s by default); else ``timeout`` (still moving
    when the time ran out). None for a successful run."""
    if trace.reached_goal:
        return None
    if trace.collided:
        return "collision"
    switching = trace.config.runtime.switching
    if not len(trace.t) or trace.t[-1] < switching.stall_s:
        return "timeout"
    recent = trace.t >= trace.t[-1] - switching.stall_s
    return "stall" if np.all(trace.states[recent, 3] < switching.stall_speed) else "timeout"


HEADWAY_MIN_SPEED = 0.1
"""Ego speed [m/s] below which no time headway is taken (standing still, any gap is an infinite headway)."""


def lead_gaps(states: np.ndarray, objects, ego_length: float, ego_width: float) -> tuple[np.ndarray, np.ndarray]:
    """(N,) gap [m] to the lead at each step and (N,) the lead's speed along x [m/s]; NaN where none (module
    docstring). ``objects`` holds each step's object states."""
    gaps, lead_speeds = np.full(len(states), np.nan), np.full(len(states), np.nan)
    for i, ((x, y, _psi, _v), step_objects) in enumerate(zip(states, objects, strict=True)):
        best = None
        for obj in step_objects:
            if obj.x <= x or abs(obj.y - y) >= 0.5 * (ego_width + obj.width):
                continue
            gap = max(obj.x - x - 0.5 * (ego_length + obj.length), 0.0)
            if best is None or gap < best[0]:
                best = (gap, obj.velocity[0])
        if best is not None:
            gaps[i], lead_speeds[i] = best
    return gaps, lead_speeds


def min_time_headway(states: np.ndarray, gaps: np.ndarray) -> float | None:
    """Smallest gap / ego speed [s] over the steps with a lead and a speed above ``HEADWAY_MIN_SPEED``."""
    speed = states[:, 3] * np.cos(states[:, 2])
    ok = np.isfinite(gaps) & (speed > HEADWAY_MIN_SPEED)
    return float(np.min(gaps[ok] / speed[ok])) if ok.any() else None


def min_time_to_collision(states: np.ndarray, gaps: np.ndarray, lead_speeds: np.ndarray) -> float | None:
    """Smallest gap / closing speed [s] over the steps where the ego closes on its lead."""
    closing = states[:, 3] * np.cos(states[:, 2]) - lead_speeds
    ok = np.isfinite(gaps) & (closing > 0)
    return float(np.min(gaps[ok] / closing[ok])) if ok.any() else None


def lane_changes(y: np.ndarray, lane_width: float, lanes: int) -> int:
    """Lane changes along lateral positions ``y`` [m], with the fast loop's hysteresis (module docstring)."""
    if not len(y):
        return 0

    def nearest(value: float) -> int:
        return int(min(max(round(value / lane_width), 0), lanes - 1))

    lane, changes = nearest(y[0]), 0
    for value in y[1:]:
        if abs(value - lane * lane_width) > 0.75 * lane_width:
            new = nearest(value)
            changes += new != lane
            lane = new
    return changes


def traffic_metrics(trace: RunTrace) -> dict:
    """The traffic fields of the run record (module docstring)."""
    scenario, states = trace.scenario, trace.states
    objects = trace.objects if len(trace.objects) == len(states) else [()] * len(states)
    gaps, lead_speeds = lead_gaps(states, objects, scenario.ego.length, scenario.ego.width)
    x = states[:, 0]
    progress = float(x[-1] - x[0]) if len(x) else 0.0
    span = scenario.goal.x - (x[0] if len(x) else scenario.ego.x)
    return {
        "min_time_headway_s": min_time_headway(states, gaps),
        "min_ttc_s": min_time_to_collision(states, gaps, lead_speeds),
        "mean_speed": float(states[:, 3].mean()) if len(states) else 0.0,
        "lane_changes": lane_changes(states[:, 1], scenario.road.lane_width, scenario.road.lanes),
        "progress_m": progress,
        "progress": float(min(max(progress / span, 0.0), 1.0)) if span > 0 else 1.0,
    }


def run_record(trace: RunTrace) -> dict:
    """The JSON run record of one closed-loop run (DESIGN §9)."""
    scenario, config = trace.scenario, trace.config
    states = trace.states
    x, y, v = states[:, 0], states[:, 1], states[:, 3]
    lateral = np.abs(y - scenario.start_lane_y)
    tlen = float(np.sum(np.hypot(np.diff(x), np.diff(y))))
    decision = trace.decision
    plan = trace.plan
    runtime = config.runtime
    slow = trace.slow
    first = slow.first if slow is not None else None
    ages = trace.ref_age if trace.ref_age is not None else np.array([])
    used = ages[np.isfinite(ages)]
    used_steps = np.flatnonzero(trace.z > 0) if len(trace.z) else np.array([], dtype=int)
    # θ: what the first usable plan was made with, else the stack's fixed θ (None for stacks without one).
    theta = list(first.theta) if first is not None and first.theta is not None else (
        list(trace.fixed_theta) if trace.fixed_theta is not None else None)
    faults = {kind: 0 for kind in runtime.faults.kinds}
    if slow is not None:
        faults.update(slow.faults)
    jpeg = slow.jpeg_bytes if slow is not None else []
    per_decision = slow.uplink_bytes / slow.decisions if slow is not None and slow.decisions else None
    record = {
        "version": RECORD_VERSION,
        "scenario": scenario.name,
        "method": trace.stack,
        "seed": config.seed,
        "simulator": config.simulator,
        "clock": runtime.clock,
        "latency": runtime.latency.name,
        "slow_delay_s": runtime.latency.fixed_s,
        "success": bool(trace.reached_goal),
        "failure": failure_reason(trace),
        "collisions": int(trace.collided),
        "ftime": trace.goal_time,
        "tlen": tlen,
        "final_x": float(x[-1]),
        "avg_ld": float(lateral.mean()),
        "mlat": float(lateral.max()),
        "svar": float(v.std()),
        "min_clearance": float(trace.clearance.min()) if np.isfinite(trace.clearance).any() else None,
        **traffic_metrics(trace),
        "replan_period_s": trace.replan_period_s,
        "mpc_ms_median": _percentile(trace.mpc_ms, 50),
        "mpc_ms_p99": _percentile(trace.mpc_ms, 99),
        "step_ms_median": _percentile(trace.step_ms, 50),
        "step_ms_max": float(trace.step_ms.max()) if len(trace.step_ms) else None,
        "deadline_ms": CONTROL_BUDGET_MS,
        "missed_deadlines": int(np.sum(trace.step_ms > CONTROL_BUDGET_MS)),
        "mpc_fallbacks": int(trace.fallbacks),
        "steps": int(len(trace.mpc_ms)),
        "sim_time": float(trace.t[-1]) if len(trace.t) else 0.0,
        "wall_s": trace.wall_s,
        "z_mean": float(trace.z.mean()) if len(trace.z) else 0.0,
        "cloud_first_used_s": float(trace.t[used_steps[0]]) if len(used_steps) else None,
        "reference_age_max_s": float(used.max()) if len(used) else None,
        "reference_age_mean_s": float(used.mean()) if len(used) else None,
        "local_fallbacks": int(trace.local_fallbacks),
        **trace.stack_stats,
        "decider": decision.source if decision is not None else None,
        "directives": [d.value for d in decision.directives] if decision is not None else None,
        "theta": theta,
        "refine_trials": (first.refine or {}).get("trials", 0) if first is not None and first.theta is not None
        else None,
        "refine_accepted": (first.refine or {}).get("accepted") if first is not None else None,
        "decision_latency_s": decision.latency_s if decision is not None else None,
        "plan_verification": dict(sorted(slow.verification.items())) if slow is not None else {},
        "uplink_bytes": slow.uplink_bytes if slow is not None else 0,
        "uplink_bytes_per_decision": per_decision,
        "jpeg_bytes_per_decision": float(np.mean(jpeg)) if jpeg else None,
        "downlink_bytes": slow.downlink_bytes if slow is not None else 0,
        "invalid_llm_answers": slow.invalid_answers if slow is not None else 0,
        "fallbacks": slow.fallbacks if slow is not None else 0,
        "faults": faults,
        "slow_jobs": slow.jobs if slow is not None else [],
        "slow_jobs_unresolved": slow.unresolved if slow is not None else [],
        "stalls": sum(e["event"] == "stalled" for e in slow.events) if slow is not None else 0,
        "plan": None if plan is None else {
            "found": plan.result.found, "complete": plan.result.complete, "reason": plan.result.reason,
            "moves": [m.name for m in plan.result.moves], "realized": [r.to_json() for r in plan.result.realized]},
    }
    return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in record.items()}
