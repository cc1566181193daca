"""Figures: plans over the lane grid, closed-loop trajectories, bar charts. Matplotlib with the Agg backend."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.axes import Axes  # noqa: E402
from matplotlib.patches import Circle, Polygon, Rectangle  # noqa: E402

from afsp.planning.grid import Footprint, LaneGrid  # noqa: E402
from afsp.planning.reference import ReferenceTrajectory  # noqa: E402
from afsp.planning.semantic_astar import PlanResult  # noqa: E402

COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b")


@dataclass(frozen=True)
class PlanDrawing:
    label: str
    result: PlanResult
    reference: ReferenceTrajectory | None = None
    color: str = COLORS[0]


def _footprint_patch(f: Footprint, **style: object):
    if f.radius is not None:
        return Circle((f.x, f.y), f.radius, **style)
    c, s = math.cos(f.heading), math.sin(f.heading)
    corners = [(f.x + c * dx - s * dy, f.y + s * dx + c * dy)
               for dx, dy in ((f.half_length, f.half_width), (-f.half_length, f.half_width),
                              (-f.half_length, -f.half_width), (f.half_length, -f.half_width))]
    return Polygon(corners, closed=True, **style)


def draw_obstacles(ax: Axes, obstacles: Sequence[Footprint], inflated: Sequence[Footprint] = ()) -> None:
    for f in inflated:
        ax.add_patch(_footprint_patch(f, fill=False, edgecolor="0.4", linestyle="--", linewidth=0.8))
    for f in obstacles:
        color = "#444444" if f.radius is None else "#ff8c00"
        ax.add_patch(_footprint_patch(f, facecolor=color, edgecolor="black", linewidth=0.6, zorder=3))


def draw_grid(ax: Axes, grid: LaneGrid, road_lanes: int | None = None) -> None:
    """Cells as the planner believes them (shifted map), blocked cells shaded, start and goal marked."""
    half_x, half_y = 0.5 * grid.cell_length, 0.5 * grid.lane_width
    for i in range(grid.rows):
        for j in range(grid.lanes):
            cx, cy = grid.cell_center(i, j)
            blocked = bool(grid.blocked[i, j])
            ax.add_patch(Rectangle((cx - half_x, cy - half_y), grid.cell_length, grid.lane_width,
                                   facecolor="#f4c7c3" if blocked else "none", edgecolor="0.85", linewidth=0.4,
                                   zorder=0))
    lanes = road_lanes or grid.lanes
    x0, x1 = grid.origin_x - half_x - 5.0, grid.cell_center(grid.rows - 1, 0)[0] + half_x + 5.0
    for j in range(lanes + 1):
        y = (j - 0.5) * grid.lane_width
        ax.plot([x0, x1], [y, y], color="0.2" if j in (0, lanes) else "0.6",
                linestyle="-" if j in (0, lanes) else (0, (6, 6)), linewidth=0.9, zorder=1)
    sx, sy = grid.cell_center(*grid.start)
    gx, gy = grid.cell_center(*grid.goal)
    ax.plot([sx], [sy], marker="o", color="black", zorder=5)
    ax.plot([gx], [gy], marker="*", markersize=12, color="gold", markeredgecolor="black", zorder=5)


def draw_plan(ax: Axes, grid: LaneGrid, drawing: PlanDrawing) -> None:
    if drawing.result.cells:
        xs, ys = zip(*(grid.cell_center(i, j) for i, j in drawing.result.cells), strict=True)
        ax.plot(xs, ys, color=drawing.color, linewidth=0.8, linestyle=":", marker=".", markersize=3, zorder=4)
    if drawing.reference is not None:
        ax.plot(drawing.reference.x, drawing.reference.y, color=drawing.color, linewidth=1.8, label=drawing.label,
                zorder=4)
    for r in drawing.result.realized:
        ax.plot([r.xy[0]], [r.xy[1]], marker="D", markersize=6, color=drawing.color, markeredgecolor="black",
                zorder=6)
        ax.annotate(r.directive.value[0].upper(), r.xy, textcoords="offset points", xytext=(3, 4), fontsize=7,
                    color=drawing.color)


def plan_axes(ax: Axes, grid: LaneGrid, drawings: Sequence[PlanDrawing], title: str = "",
              road_lanes: int | None = None) -> None:
    draw_grid(ax, grid, road_lanes)
    draw_obstacles(ax, grid.obstacles, grid.inflated)
    for drawing in drawings:
        draw_plan(ax, grid, drawing)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    if title:
        ax.set_title(title, fontsize=9)
    ax.autoscale_view()


def save_plan_figure(path: Path, grid: LaneGrid, drawings: Sequence[PlanDrawing], title: str = "",
                     road_lanes: int | None = None) -> Path:
    width = max(8.0, min(20.0, grid.rows * grid.cell_length / 8.0))
    fig, ax = plt.subplots(figsize=(width, 3.2))
    plan_axes(ax, grid, drawings, title, road_lanes)
    if any(d.reference is not None for d in drawings):
        ax.legend(loc="upper right", fontsize=7)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


METHOD_COLORS = {"mpc": "#d62728", "astar": "#1f77b4", "afsp": "#2ca02c"}
METHOD_NAMES = {"mpc": "MPC", "astar": "A*-MPC", "afsp": "AFSP"}


def save_trajectory_figure(path: Path, scenario, runs: Sequence[dict]) -> Path:
    """The driven paths of the stacks over the true obstacles and lanes (like the paper's scenario figure)."""
    from afsp.planning.grid import build_grid

    grid = build_grid(scenario)
    fig, ax = plt.subplots(figsize=(12, 3.4))
    road = scenario.road
    for j in range(road.lanes + 1):
        y = (j - 0.5) * road.lane_width
        ax.plot([-5, road.length], [y, y], color="0.2" if j in (0, road.lanes) else "0.6",
                linestyle="-" if j in (0, road.lanes) else (0, (6, 6)), linewidth=0.9)
    draw_obstacles(ax, grid.obstacles, grid.inflated)
    for run in runs:
        xy = np.asarray(run["trajectory"])
        method = run["method"]
        ax.plot(xy[:, 0], xy[:, 1], color=METHOD_COLORS.get(method, "black"), linewidth=1.8,
                label=f"{METHOD_NAMES.get(method, method)} (seed {run['seed']})")
        if run.get("reference_xy"):
            ref = np.asarray(run["reference_xy"])
            ax.plot(ref[:, 0], ref[:, 1], color=METHOD_COLORS.get(method, "black"), linewidth=0.8, linestyle="--")
    ax.axvline(scenario.goal.x, color="gold", linewidth=1.2)
    ax.set_xlim(-5, scenario.goal.x + 10)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{scenario.name}: driven paths (solid) and cloud references (dashed)", fontsize=9)
    ax.legend(loc="upper right", fontsize=7, ncol=3)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


def save_bar_plots(out: Path, summary: Sequence[dict]) -> dict[str, str]:
    """Bar plots of FTime and MLat per scenario and method (mean ± std), ours beside the paper's."""
    files = {}
    scenarios = list(dict.fromkeys(r["scenario"] for r in summary))
    methods = [m for m in ("mpc", "astar", "afsp") if any(r["method"] == m for r in summary)]
    for key, label in (("ftime", "FTime [s]"), ("mlat", "MLat [m]")):
        fig, ax = plt.subplots(figsize=(7, 3.2))
        width = 0.8 / max(len(methods), 1)
        for n, method in enumerate(methods):
            rows = [next((r for r in summary if r["scenario"] == s and r["method"] == method), None)
                    for s in scenarios]
            means = [r[key] if r and r[key] is not None else np.nan for r in rows]
            stds = [r[f"{key}_std"] if r and r[f"{key}_std"] is not None else 0.0 for r in rows]
            paper = [r["paper"][key] if r and r.get("paper") else np.nan for r in rows]
            xs = np.arange(len(scenarios)) + (n - (len(methods) - 1) / 2) * width
            ax.bar(xs, means, width * 0.9, yerr=stds, color=METHOD_COLORS[method],
                   label=f"{METHOD_NAMES[method]} (ours)", capsize=3)
            ax.scatter(xs, paper, marker="_", s=250, color="black", zorder=5,
                       label="paper" if n == 0 else None)
        ax.set_xticks(np.arange(len(scenarios)), scenarios)
        ax.set_ylabel(label)
        ax.legend(fontsize=7)
        fig.tight_layout()
        path = out / f"bars-{key}.png"
        fig.savefig(path, dpi=130)
        plt.close(fig)
        files[f"bars_{key}"] = str(path)
    return files
