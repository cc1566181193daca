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

_METHOD_STYLE = {"mpc": ("MPC", "#7f7f7f"), "astar": ("A*", "#1f77b4"), "afsp": ("AFSP", "#d62728")}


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
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6))
    for method, (label, colour) in _METHOD_STYLE.items():
        group = sorted((r for r in rows if r["method"] == method), key=lambda r: r["latency_s"])
        if not group:
            continue
        xs = [r["latency_s"] for r in group]
        for ax, key in zip(axes[:2], ("ftime", "mlat"), strict=True):
            ys = [np.nan if r[key] is None else r[key] for r in group]
            errs = [0.0 if r[f"{key}_std"] is None else r[f"{key}_std"] for r in group]
            ax.errorbar(xs, ys, yerr=errs, marker="o", capsize=3, color=colour, label=label)
        axes[2].plot(xs, [r["collisions"] for r in group], marker="o", color=colour, label=label)
    for ax, title in zip(axes, ("FTime [s] (successful runs)", "MLat [m]", "collisions (runs)"), strict=True):
        ax.set_xlabel("slow-layer latency L [s]")
        ax.set_title(title)
        ax.grid(alpha=0.3)
    axes[0].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
