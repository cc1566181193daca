"""Statistics of a suite's rows: paired differences with bootstrap intervals, win rates, Wilson intervals.

Pairs: two stacks' runs with the same (family, level, scene seed, repeat, config hash) drove the same scene
with the same seed, so the difference treatment − baseline of a metric is a paired difference; its mean gets a
95 % bootstrap interval (:func:`scipy.stats.bootstrap`, BCa, a fixed seed so a report is reproducible). FTime
is compared only on pairs where both runs reached the goal. The win rate is the share of pairs where the
treatment is better (lower, except for the minimum clearance, where higher is better), ties counting a half.

Success and collision rates get Wilson score intervals: for k successes in n runs, p̂ = k/n and

    centre = (p̂ + z²/2n) / (1 + z²/n),  half width = z / (1 + z²/n) · sqrt(p̂(1 − p̂)/n + z²/4n²)

(Wilson 1927), which stays inside [0, 1] and is sensible at k = 0 or k = n, unlike the normal interval.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Sequence
from typing import Any

import numpy as np

METRICS = ("ftime", "tlen", "avg_ld", "svar", "mlat", "min_clearance")
HIGHER_IS_BETTER = frozenset({"min_clearance"})
Z95 = 1.959963984540054
BOOTSTRAP_RESAMPLES = 2000
BOOTSTRAP_SEED = 0


def wilson(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a proportion k/n (module docstring); (0, 1) when n = 0."""
    if n <= 0:
        return 0.0, 1.0
    if not 0 <= k <= n:
        raise ValueError(f"wilson: expected 0 <= k <= n, got k={k}, n={n}")
    p = k / n
    denominator = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denominator
    half = z / denominator * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    # At k = 0 (k = n) the bound is exactly 0 (1); the subtraction would leave a rounding error there.
    low = 0.0 if k == 0 else max(0.0, centre - half)
    high = 1.0 if k == n else min(1.0, centre + half)
    return low, high


def bootstrap_mean_ci(values: Sequence[float], confidence: float = 0.95) -> tuple[float | None, float | None]:
    """95 % bootstrap interval of the mean of ``values`` (BCa; percentile when BCa is undefined)."""
    from scipy.stats import bootstrap

    data = np.asarray(values, dtype=float)
    if len(data) < 2:
        return None, None
    if np.all(data == data[0]):
        return float(data[0]), float(data[0])  # no spread: every resample has this mean
    for method in ("BCa", "percentile"):
        result = bootstrap((data,), np.mean, confidence_level=confidence, n_resamples=BOOTSTRAP_RESAMPLES,
                           method=method, random_state=np.random.default_rng(BOOTSTRAP_SEED))
        low, high = result.confidence_interval
        if math.isfinite(low) and math.isfinite(high):
            return float(low), float(high)
    return None, None


def _pair_key(row: dict) -> tuple:
    return (row["family"], row["level"], row["scene_seed"], row["repeat"], row["config_hash"])


def pairs(rows: Sequence[dict], treatment: str, baseline: str) -> list[tuple[dict, dict]]:
    """(treatment row, baseline row) for every pair key both stacks ran."""
    base = {_pair_key(r): r for r in rows if r["stack"] == baseline}
    return [(r, base[_pair_key(r)]) for r in rows if r["stack"] == treatment and _pair_key(r) in base]


def _usable(row: dict, metric: str) -> bool:
    if row.get(metric) is None or row.get("error"):
        return False
    return metric != "ftime" or bool(row.get("success"))


def paired_difference(rows: Sequence[dict], metric: str, treatment: str, baseline: str) -> dict[str, Any]:
    """Mean paired difference treatment − baseline of ``metric``, its bootstrap interval and the win rate."""
    diffs = [float(t[metric]) - float(b[metric]) for t, b in pairs(rows, treatment, baseline)
             if _usable(t, metric) and _usable(b, metric)]
    better = [d > 0 if metric in HIGHER_IS_BETTER else d < 0 for d in diffs]
    ties = sum(d == 0 for d in diffs)
    low, high = bootstrap_mean_ci(diffs)
    return {"metric": metric, "treatment": treatment, "baseline": baseline, "pairs": len(diffs),
            "mean_diff": statistics.fmean(diffs) if diffs else None, "ci_low": low, "ci_high": high,
            "win_rate": (sum(better) + 0.5 * ties) / len(diffs) if diffs else None}


def group_rows(rows: Sequence[dict], *fields: str) -> dict[tuple, list[dict]]:
    groups: dict[tuple, list[dict]] = {}
    for row in rows:
        groups.setdefault(tuple(row[f] for f in fields), []).append(row)
    return groups


def stack_order(rows: Sequence[dict]) -> list[str]:
    from afsp.stacks import BUILTIN_STACKS

    seen = list(dict.fromkeys(r["stack"] for r in rows))
    return [s for s in BUILTIN_STACKS if s in seen] + [s for s in seen if s not in BUILTIN_STACKS]


def rate_row(group: Sequence[dict]) -> dict[str, Any]:
    n = len(group)
    success = sum(bool(r.get("success")) for r in group)
    collisions = sum(bool(r.get("collisions")) for r in group)
    row: dict[str, Any] = {"runs": n, "success": success, "collisions": collisions,
                           "errors": sum(bool(r.get("error")) for r in group)}
    row["success_rate"] = success / n if n else None
    row["success_ci"] = list(wilson(success, n))
    row["collision_rate"] = collisions / n if n else None
    row["collision_ci"] = list(wilson(collisions, n))
    for metric in METRICS:
        values = [float(r[metric]) for r in group if _usable(r, metric)]
        row[metric] = statistics.fmean(values) if values else None
    return row


def family_table(rows: Sequence[dict]) -> list[dict]:
    """One row per (family, stack), over all levels: rates with Wilson intervals and metric means."""
    groups = group_rows(rows, "family", "stack")
    order = stack_order(rows)
    table = []
    for family in dict.fromkeys(r["family"] for r in rows):
        for stack in order:
            if (family, stack) in groups:
                table.append({"family": family, "stack": stack, **rate_row(groups[family, stack])})
    return table


def level_table(rows: Sequence[dict]) -> list[dict]:
    """One row per (family, level, stack): what the success-against-level plot draws."""
    groups = group_rows(rows, "family", "level", "stack")
    order = stack_order(rows)
    return [{"family": f, "level": lv, "stack": s, **rate_row(groups[f, lv, s])}
            for f, lv in sorted({(r["family"], r["level"]) for r in rows}) for s in order if (f, lv, s) in groups]


def paired_table(rows: Sequence[dict], treatment: str = "afsp", baselines: Sequence[str] | None = None,
                 metrics: Sequence[str] = METRICS) -> list[dict]:
    """Per family, baseline and metric: the paired difference treatment − baseline (all levels pooled)."""
    stacks = stack_order(rows)
    if treatment not in stacks:
        return []
    baselines = [s for s in (baselines or stacks) if s != treatment and s in stacks]
    table = []
    for family, group in group_rows(rows, "family").items():
        for baseline in baselines:
            for metric in metrics:
                table.append({"family": family[0], **paired_difference(group, metric, treatment, baseline)})
    return table


def summary(rows: Sequence[dict], treatment: str = "afsp") -> dict[str, Any]:
    return {"runs": len(rows), "families": family_table(rows), "levels": level_table(rows),
            "paired": paired_table(rows, treatment)}
