"""Runtime figures: the timeline of one run (z_t, reference age, slow-layer events) and the latency sweep.

Matplotlib with the Agg backend (no display needed).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from afsp.runtime import RunTrace  # noqa: E402


def save_timeline(path: Path, trace: RunTrace) -> Path:
    """z_t and the age of the cloud reference the MPC used, per control step, with the slow layer's requests
    (dashed), arrivals (solid) and faults (red crosses)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    steps = len(trace.z)
    t = trace.t[:steps]
    fig, (ax_z, ax_age) = plt.subplots(2, 1, figsize=(8, 4.8), sharex=True)
    ax_z.step(t, trace.z, where="post", color="#d62728", label="z_t")
    ax_z.set_ylim(-0.05, 1.1)
    ax_z.set_ylabel("z (weight of τ_cloud)")
    ages = trace.ref_age if trace.ref_age is not None else np.full(steps, np.nan)
    ax_age.plot(t, ages[:steps], color="#1f77b4", label="reference age")
    ax_age.set_ylabel("reference age [s]")
    ax_age.set_xlabel("simulated time [s]")
    events = trace.slow.events if trace.slow is not None else []
    for ax in (ax_z, ax_age):
        for event in events:
            if event["event"] == "request":
                ax.axvline(event["t"], color="#555555", linestyle="--", linewidth=0.8)
            elif event["event"] == "ready":
                ax.axvline(event["t"], color="#2ca02c", linewidth=1.0)
    faults = [e for e in events if e["event"] in ("fault", "failed")]
    if faults:
        ax_z.plot([e["t"] for e in faults], [0.5] * len(faults), "x", color="red", markersize=8, label="fault/failure")
    ax_z.plot([], [], "--", color="#555555", label="request")
    ax_z.plot([], [], color="#2ca02c", label="reference ready")
    ax_z.legend(loc="lower right", fontsize=8, ncols=2)
    config = trace.config
    ax_z.set_title(f"{trace.scenario.name} {trace.stack} seed {config.seed}: latency "
                   f"{config.runtime.latency.name}, clock {config.runtime.clock}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def save_latency_sweep_plot(path: Path, rows: Sequence[dict]) -> Path:
    """FTime, MLat and collisions against the slow-layer latency, one line per stack (mean over scenarios,
    error bars: std over runs). ``rows``: the sweep's per-(latency, method) summary rows."""
    from matplotlib.ticker import MaxNLocator

    from afsp.experiments.plots import METHOD_COLORS, METHOD_NAMES, METHOD_STYLES

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.9), layout="constrained")
    methods = [m for m in ("mpc", "astar", "afsp") if any(r["method"] == m for r in rows)]
    latencies = sorted({r["latency_s"] for r in rows})
    # A*-MPC and AFSP often agree to the millimetre: each stack is shifted a little along L, with its own
    # marker and line style, so that no series hides another.
    dodge = 0.02 * (max(latencies) - min(latencies) or 1.0)
    most = 0
    for n, method in enumerate(methods):
        group = sorted((r for r in rows if r["method"] == method), key=lambda r: r["latency_s"])
        xs = np.array([r["latency_s"] for r in group]) + (n - (len(methods) - 1) / 2) * dodge
        style = {"color": METHOD_COLORS[method], "marker": METHOD_STYLES[method]["marker"], "markersize": 5,
                 "linestyle": ("-", "--", ":")[n % 3], "linewidth": 1.4}
        label = METHOD_NAMES[method] + (" (no slow layer)" if method == "mpc" else "")
        for ax, key in zip(axes[:2], ("ftime", "mlat"), strict=True):
            ys = [np.nan if r[key] is None else r[key] for r in group]
            errs = [0.0 if r[f"{key}_std"] is None else r[f"{key}_std"] for r in group]
            ax.errorbar(xs, ys, yerr=errs, capsize=3, label=label if key == "ftime" else None, **style)
        collisions = [r["collisions"] for r in group]
        most = max([most, *collisions])
        axes[2].plot(xs, collisions, **style)
    for ax, (title, unit) in zip(axes, (("FTime (successful runs)", "FTime [s]"), ("MLat", "MLat [m]"),
                                        ("collisions", "runs with a collision")), strict=True):
        ax.set_xlabel("slow-layer latency L [s]")
        ax.set_ylabel(unit)
        ax.set_title(title, fontsize=10)
        ax.set_xticks(latencies)
        ax.grid(alpha=0.3)
    axes[2].yaxis.set_major_locator(MaxNLocator(integer=True))
    axes[2].set_ylim(-0.2, max(1, most) + 0.5)  # counts: never the -0.04 ... 0.04 of an all-zero autoscale
    fig.legend(loc="outside lower center", ncol=len(methods), frameon=False)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
