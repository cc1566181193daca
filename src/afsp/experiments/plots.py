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
from afsp.scenario.categories import ObjectKind, category_kind, is_category  # noqa: E402
from afsp.sim.view import VEHICLE_RGB, prop_style  # noqa: E402

VEHICLE_HEX = "#{:02x}{:02x}{:02x}".format(*VEHICLE_RGB)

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
    """True footprints over the planner's inflated outlines (dashed). A prop is a few decimetres wide, a dot at
    road scale: it also gets its family's marker (cone, barrier, sign, ...), each labelled once for a legend."""
    labelled: set[str] = set()

    def once(label: str) -> str | None:
        if label in labelled:
            return None
        labelled.add(label)
        return label

    for f in inflated:
        ax.add_patch(_footprint_patch(f, fill=False, edgecolor="0.4", linestyle="--", linewidth=0.8,
                                      label=once("planner's inflated outline")))
    for f in obstacles:
        vehicle = is_category(f.category) and category_kind(f.category) is ObjectKind.VEHICLE
        if vehicle:
            ax.add_patch(_footprint_patch(f, facecolor=VEHICLE_HEX, edgecolor="black", linewidth=0.6, zorder=3,
                                          label=once("vehicle")))
            continue
        style = prop_style(f.category)
        ax.add_patch(_footprint_patch(f, facecolor=style.hex, edgecolor="black", linewidth=0.6, zorder=3))
        ax.plot([f.x], [f.y], linestyle="none", marker=style.marker, markersize=7, markerfacecolor=style.hex,
                markeredgecolor="black", markeredgewidth=0.6, zorder=6, label=once(style.label))


def _road_extent(grid: LaneGrid) -> tuple[float, float]:
    """x range [m] of the drawn road: the planner's grid and 5 m either side."""
    half_x = 0.5 * grid.cell_length
    return grid.origin_x - half_x - 5.0, grid.cell_center(grid.rows - 1, 0)[0] + half_x + 5.0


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
    x0, x1 = _road_extent(grid)
    for j in range(lanes + 1):
        y = (j - 0.5) * grid.lane_width
        ax.plot([x0, x1], [y, y], color="0.2" if j in (0, lanes) else "0.6",
                linestyle="-" if j in (0, lanes) else (0, (6, 6)), linewidth=0.9, zorder=1)
    sx, sy = grid.cell_center(*grid.start)
    gx, gy = grid.cell_center(*grid.goal)
    ax.plot([sx], [sy], linestyle="none", marker="o", color="black", zorder=5, label="start")
    ax.plot([gx], [gy], linestyle="none", marker="*", markersize=12, color="gold", markeredgecolor="black",
            zorder=5, label="goal")


PLAN_LINESTYLES = ("-", (0, (5, 2)), (0, (3, 1, 1, 1)), (0, (1, 1.2)), (0, (8, 2, 1, 2)), (0, (2, 2)))


def draw_plan(ax: Axes, grid: LaneGrid, drawing: PlanDrawing, offset: float = 0.0, style: int = 0,
              x_max: float = math.inf) -> None:
    """One plan: grid path (dotted, cell centres), reference (up to ``x_max``), realization markers (◆ with the
    directive's letter). ``offset`` [m] shifts the drawing across the road, so that equal plans stay visible."""
    if drawing.result.cells:
        xs, ys = zip(*(grid.cell_center(i, j) for i, j in drawing.result.cells), strict=True)
        ax.plot(xs, np.asarray(ys) + offset, color=drawing.color, linewidth=0.8, linestyle=":", marker=".",
                markersize=3, zorder=4)
    if drawing.reference is not None:
        keep = np.asarray(drawing.reference.x) <= x_max  # the reference runs 30 m past the goal, off the road
        ax.plot(np.asarray(drawing.reference.x)[keep], np.asarray(drawing.reference.y)[keep] + offset,
                color=drawing.color, linewidth=1.8, linestyle=PLAN_LINESTYLES[style % len(PLAN_LINESTYLES)],
                label=drawing.label, zorder=4)
    for r in drawing.result.realized:
        ax.plot([r.xy[0]], [r.xy[1] + offset], marker="D", markersize=6, color=drawing.color,
                markeredgecolor="black", zorder=6)
        ax.annotate(r.directive.value[0].upper(), (r.xy[0], r.xy[1] + offset), textcoords="offset points",
                    xytext=(3, 4), fontsize=7, color=drawing.color)


PLAN_SPREAD = 0.12
"""Across-road distance between drawn plans, as a share of the lane width (0.36 m for 3 m lanes)."""


def plan_axes(ax: Axes, grid: LaneGrid, drawings: Sequence[PlanDrawing], title: str = "",
              road_lanes: int | None = None) -> str:
    """Draw grid, obstacles and plans; returns a note for the caption when plans were spread apart."""
    draw_grid(ax, grid, road_lanes)
    draw_obstacles(ax, grid.obstacles, grid.inflated)
    x0, x1 = _road_extent(grid)
    spread = PLAN_SPREAD * grid.lane_width if len(drawings) > 1 else 0.0
    for n, drawing in enumerate(drawings):
        draw_plan(ax, grid, drawing, offset=(n - (len(drawings) - 1) / 2) * spread, style=n, x_max=x1)
    ax.set_aspect("equal")
    ax.set_xlim(x0, x1)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    if title:
        ax.set_title(title, fontsize=9)
    ax.autoscale_view(scalex=False)
    return f"plans drawn {spread:.2f} m apart across the road so that equal ones stay visible" if spread else ""


def plan_legend(fig, ax: Axes, note: str = "") -> None:
    """One legend for the figure, under the axes (inside them it covered paths or obstacles)."""
    handles, labels = ax.get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=min(len(labels), 6), fontsize=7, frameon=False,
               title=note or None, title_fontsize=7)


def _plan_axes_height(grid: LaneGrid, width: float, road_lanes: int | None) -> float:
    x0, x1 = _road_extent(grid)
    lanes = max(road_lanes or grid.lanes, grid.lanes)
    return width * (lanes * grid.lane_width + 3.0) / (x1 - x0)


def save_plan_figure(path: Path, grid: LaneGrid, drawings: Sequence[PlanDrawing], title: str = "",
                     road_lanes: int | None = None) -> Path:
    width = max(8.0, min(20.0, grid.rows * grid.cell_length / 8.0))
    fig = plt.figure(figsize=(width, _plan_axes_height(grid, width - 0.8, road_lanes) + 1.6), layout="constrained")
    ax = fig.add_subplot()
    note = plan_axes(ax, grid, drawings, title, road_lanes)
    plan_legend(fig, ax, note)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path


METHOD_COLORS = {"mpc": "#d62728", "astar": "#1f77b4", "afsp": "#2ca02c"}
METHOD_NAMES = {"mpc": "MPC", "astar": "A*-MPC", "afsp": "AFSP"}
# Where stacks drive the same path, one line would hide another: A*-MPC is a wide translucent band, AFSP a
# dashed line on top of it, MPC a plain line; their markers are staggered along x so each stays visible.
METHOD_STYLES = {
    "mpc": {"linewidth": 1.8, "linestyle": "-", "marker": "s", "zorder": 4},
    "astar": {"linewidth": 5.0, "linestyle": "-", "alpha": 0.4, "marker": "o", "zorder": 3,
              "solid_capstyle": "butt"},
    "afsp": {"linewidth": 1.6, "linestyle": (0, (5, 2)), "marker": "^", "zorder": 5},
}
# The two cloud references often coincide too: A*'s wide, translucent dots under AFSP's thin dashes.
REFERENCE_STYLES = {"astar": {"linewidth": 2.6, "linestyle": (0, (1, 1.5)), "alpha": 0.55},
                    "afsp": {"linewidth": 1.0, "linestyle": (0, (4, 3))}}
MARKER_SPACING_M = 10.0


def _markevery(x: np.ndarray, offset: float) -> list[int]:
    """Indices of the first sample at or past each of offset, offset + 10 m, ... along x."""
    targets = np.arange(x[0] + offset, x.max(), MARKER_SPACING_M)
    return sorted({int(i) for i in np.searchsorted(x, targets) if i < len(x)})


def draw_road(ax: Axes, road, x0: float, x1: float) -> None:
    for j in range(road.lanes + 1):
        y = (j - 0.5) * road.lane_width
        edge = j in (0, road.lanes)
        ax.plot([x0, x1], [y, y], color="0.2" if edge else "0.6", linestyle="-" if edge else (0, (6, 6)),
                linewidth=0.9, zorder=1)


def save_trajectory_figure(path: Path, scenario, runs: Sequence[dict]) -> Path:
    """The driven paths of the stacks over the true obstacles and lanes (like the paper's scenario figure)."""
    from afsp.planning.grid import build_grid

    grid = build_grid(scenario)
    road = scenario.road
    x0, x1 = -5.0, scenario.goal.x + 10.0
    y0, y1 = -0.5 * road.lane_width - 1.0, (road.lanes - 0.5) * road.lane_width + 1.0
    # Size the canvas to the road (equal aspect), with room below it for the legend, so nothing is empty.
    axes_width = 11.0
    fig = plt.figure(figsize=(axes_width + 1.0, axes_width * (y1 - y0) / (x1 - x0) + 1.5), layout="constrained")
    ax = fig.add_subplot()
    draw_road(ax, road, x0, x1)
    draw_obstacles(ax, grid.obstacles, grid.inflated)
    for n, run in enumerate(runs):
        xy = np.asarray(run["trajectory"])
        method = run["method"]
        color = METHOD_COLORS.get(method, "black")
        style = METHOD_STYLES.get(method, {"linewidth": 1.5, "marker": "x", "zorder": 4})
        if run.get("reference_xy"):
            ref = np.asarray(run["reference_xy"])
            ax.plot(ref[:, 0], ref[:, 1], color=color, zorder=2,
                    label=f"{METHOD_NAMES.get(method, method)} cloud reference",
                    **REFERENCE_STYLES.get(method, {"linewidth": 0.9, "linestyle": ":"}))
        every = _markevery(xy[:, 0], 2.0 + 3.0 * n)
        line, = ax.plot(xy[:, 0], xy[:, 1], color=color, markevery=every, markersize=5, markeredgecolor="black",
                        markeredgewidth=0.4, label=f"{METHOD_NAMES.get(method, method)} driven", **style)
        if style.get("alpha"):  # a translucent band: its markers again, opaque, so they do not fade into it
            ax.plot(xy[every, 0], xy[every, 1], linestyle="none", marker=style["marker"], markersize=5,
                    color=color, markeredgecolor="black", markeredgewidth=0.4, zorder=style["zorder"] + 3)
            line.set_markevery([])
    ax.axvline(scenario.goal.x, color="goldenrod", linewidth=1.4, label=f"goal x = {scenario.goal.x:g} m")
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_xlabel("x along the road [m]")
    ax.set_ylabel("y [m]")
    seeds = sorted({run["seed"] for run in runs})
    ax.set_title(f"{scenario.name}: driven paths and cloud references (seed {', '.join(map(str, seeds))})",
                 fontsize=10)
    fig.legend(loc="outside lower center", ncol=6, fontsize=8, frameon=False)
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
        fig, ax = plt.subplots(figsize=(7, 3.6), layout="constrained")
        width = 0.8 / max(len(methods), 1)
        for n, method in enumerate(methods):
            rows = [next((r for r in summary if r["scenario"] == s and r["method"] == method), None)
                    for s in scenarios]
            means = [r[key] if r and r[key] is not None else np.nan for r in rows]
            stds = [r[f"{key}_std"] if r and r[f"{key}_std"] is not None else 0.0 for r in rows]
            paper = [r["paper"][key] if r and r.get("paper") else np.nan for r in rows]
            xs = np.arange(len(scenarios)) + (n - (len(methods) - 1) / 2) * width
            ax.bar(xs, means, width * 0.9, yerr=stds, color=METHOD_COLORS[method],
                   label=f"{METHOD_NAMES[method]} (ours, highway-env)", capsize=3)
            ax.scatter(xs, paper, marker="_", s=250, linewidths=2.5, color="black", zorder=5,
                       label="paper (CARLA)" if n == 0 else None)
        ax.set_xticks(np.arange(len(scenarios)), scenarios)
        ax.set_xlabel("scenario")
        ax.set_ylabel(label)
        ax.set_title(f"{label.split()[0]}: mean ± std over runs, the paper's value as a black bar", fontsize=9)
        ax.grid(axis="y", alpha=0.3)
        # Outside the axes: inside, the legend covered a paper marker.
        fig.legend(loc="outside lower center", ncol=len(methods) + 1, fontsize=7, frameon=False)
        path = out / f"bars-{key}.png"
        fig.savefig(path, dpi=130)
        plt.close(fig)
        files[f"bars_{key}"] = str(path)
    return files
