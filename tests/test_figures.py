"""The figures show every series (#18 item 5): nothing drawn exactly under another, legends outside the data,
count axes in whole numbers, shared histogram bins, GIF frames that say what they show, and a warning when
the front camera sits inside an obstacle."""

import json

import imageio.v3 as iio
import matplotlib
import numpy as np
import pytest
from typer.testing import CliRunner

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from afsp.cli.main import app  # noqa: E402
from afsp.experiments import plots  # noqa: E402
from afsp.planning import plan_scenario  # noqa: E402
from afsp.scenario import load_scenario  # noqa: E402


@pytest.fixture
def kept_figures(monkeypatch):
    """The figures the plotting functions close after saving, kept open for inspection."""
    kept = []
    close = plt.close
    monkeypatch.setattr(plt, "close", lambda fig=None: kept.append(fig))
    yield kept
    for fig in kept:
        close(fig)


def _overlaps(a, b) -> bool:
    return not (a.x1 <= b.x0 or b.x1 <= a.x0 or a.y1 <= b.y0 or b.y1 <= a.y0)


def test_equal_plans_are_drawn_apart_and_the_reference_stops_at_the_road(tmp_path, kept_figures):
    scenario = load_scenario("paper-s1")
    planned = plan_scenario(scenario)
    same = [plots.PlanDrawing(f"trial {n}", planned.result, planned.reference, plots.COLORS[n]) for n in (0, 1)]
    plots.save_plan_figure(tmp_path / "p.png", planned.grid, same, road_lanes=scenario.road.lanes)
    (fig,) = kept_figures
    ax = fig.axes[0]
    refs = [line for line in ax.get_lines() if line.get_label().startswith("trial")]
    assert len(refs) == 2
    assert not np.array_equal(refs[0].get_ydata(), refs[1].get_ydata())
    assert refs[0].get_linestyle() != refs[1].get_linestyle()
    x_road_end = ax.get_xlim()[1]
    assert max(max(line.get_xdata()) for line in refs) <= x_road_end
    legend = fig.legends[0]
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    assert not _overlaps(legend.get_window_extent(renderer), ax.get_window_extent(renderer))


def test_trajectory_figure_keeps_coinciding_stacks_visible_and_the_legend_off_the_road(tmp_path, kept_figures):
    scenario = load_scenario("paper-s1")
    path = [[x, 3.0] for x in np.linspace(0.0, 85.0, 200)]
    runs = [{"method": m, "seed": 0, "trajectory": path} for m in ("mpc", "astar", "afsp")]
    plots.save_trajectory_figure(tmp_path / "t.png", scenario, runs)
    (fig,) = kept_figures
    ax = fig.axes[0]
    driven = {line.get_label(): line for line in ax.get_lines() if line.get_label().endswith("driven")}
    assert len(driven) == 3
    styles = {(line.get_linestyle(), line.get_linewidth(), line.get_marker()) for line in driven.values()}
    assert len(styles) == 3  # identical paths, three distinguishable lines
    markers = [tuple(line.get_markevery()) for line in driven.values() if line.get_markevery()]
    assert len(set(markers)) == len(markers)  # staggered, not on top of each other
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    assert not _overlaps(fig.legends[0].get_window_extent(renderer), ax.get_window_extent(renderer))
    props = {line.get_marker() for line in ax.get_lines() if line.get_linestyle() == "None"}
    assert {"^", "s", "D"} <= props  # cones, the barrier and the warning sign look different


def test_latency_sweep_counts_collisions_in_whole_runs(tmp_path, kept_figures):
    from afsp.experiments.timeline import save_latency_sweep_plot

    rows = [{"latency_s": L, "method": m, "ftime": 20.0, "ftime_std": 0.1, "mlat": 3.1, "mlat_std": 0.0,
             "collisions": 0} for L in (0.0, 2.0) for m in ("mpc", "astar", "afsp")]
    save_latency_sweep_plot(tmp_path / "s.png", rows)
    (fig,) = kept_figures
    collisions = fig.axes[2]
    ticks = [t for t in collisions.get_yticks() if collisions.get_ylim()[0] <= t <= collisions.get_ylim()[1]]
    assert ticks and all(float(t).is_integer() for t in ticks)
    assert collisions.get_ylim()[1] >= 1.0
    lines = collisions.get_lines()
    assert len({tuple(line.get_xdata()) for line in lines}) == 3  # equal counts, side by side


def test_exp1_histograms_share_their_bins(tmp_path, monkeypatch):
    from matplotlib.figure import Figure

    from afsp.experiments import exp1

    seen = {}
    original = Figure.savefig

    def keep(self, *args, **kwargs):
        seen["fig"] = self
        return original(self, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", keep)
    exp1._histogram(tmp_path / "h.png", {"A": [1e-4, 2e-4, 3e-4], "B": [1e-4, 2e-4, 2.0]}, "latency [s]", 10)
    ax = seen["fig"].axes[0]
    assert ax.get_xscale() == "log"  # four decades
    a, b = (c.patches for c in ax.containers)
    assert len(a) == len(b) == 10
    assert all(pa.get_x() < pb.get_x() for pa, pb in zip(a, b, strict=True))  # side by side in each bin


def test_a_run_gif_says_which_stack_and_when(tmp_path):
    from afsp.experiments.video import HEADER_PX, write_run_gif
    from afsp.runtime import RunConfig, run_closed_loop

    trace = run_closed_loop(load_scenario("paper-s1"), RunConfig().with_stack("mpc", simulator="kinematic",
                                                                              max_time=1.0, record_frames=True))
    path = write_run_gif(trace, tmp_path / "run.gif")
    frames = iio.imread(path, index=None)
    assert frames.shape[1] == trace.frames[0].shape[0] + HEADER_PX
    header = frames[:, :HEADER_PX]
    assert (header == 255).mean() > 0.8 and (header < 128).any()  # a white strip with text on it
    assert not np.array_equal(frames[0, :HEADER_PX], frames[1, :HEADER_PX])  # the time changes


def test_render_warns_when_the_camera_is_inside_an_obstacle(tmp_path):
    runner = CliRunner()
    inside = runner.invoke(app, ["render", "-s", "paper-s1", "--x", "20", "--renderer", "schematic", "--width", "80",
                                 "--height", "60", "--out", str(tmp_path / "in.png"), "--json"])
    assert inside.exit_code == 0, inside.output
    assert "warning:" in inside.stderr and "vehicle #0" in inside.stderr and "--x 16.25" in inside.stderr
    assert json.loads(inside.stdout)["camera_inside"] == 0
    clear = runner.invoke(app, ["render", "-s", "paper-s1", "--x", "12", "--renderer", "schematic", "--width", "80",
                                "--height", "60", "--out", str(tmp_path / "ok.png"), "--json"])
    assert clear.exit_code == 0 and "warning" not in clear.stderr
    assert json.loads(clear.stdout)["camera_inside"] is None
