"""``DIR/report.html``: one self-contained page (tables, and figures as embedded PNGs) for a suite's rows."""

from __future__ import annotations

import base64
import html
import io
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from afsp import __version__
from afsp.suite.families import FAMILIES
from afsp.suite.stats import METRICS, group_rows, stack_order, summary
from afsp.suite.store import read_manifest, read_rows

UNITS = {"ftime": "s", "tlen": "m", "avg_ld": "m", "svar": "m/s", "mlat": "m", "min_clearance": "m"}
LABELS = {"ftime": "FTime", "tlen": "TLen", "avg_ld": "AvgLD", "svar": "SVar", "mlat": "MLat",
          "min_clearance": "min clearance"}
DPI = 100
COLUMNS = 3
"""Panels per row of the per-metric figures: at this width a figure is shown at its own size on the page (max
1200 px), so its 9-pt labels stay readable; six panels in one row were scaled down to about 7 px text."""
COLORS = ("#4c72b0", "#dd8452", "#55a868", "#c44e52", "#8172b3", "#937860", "#da8bc3")


def _png(fig) -> str:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=DPI, bbox_inches="tight")
    import matplotlib.pyplot as plt

    plt.close(fig)
    return base64.b64encode(buffer.getvalue()).decode("ascii")


def _fmt(value: Any, digits: int = 2) -> str:
    if value is None:
        return "–"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return html.escape(str(value))


def _table(headers: Sequence[str], rows: Sequence[Sequence[Any]], cls: str = "") -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in headers)
    body = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in row) + "</tr>" for row in rows)
    return f'<table class="{cls}"><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>'


def _pct_ci(rate: float | None, ci: Sequence[float]) -> str:
    return "–" if rate is None else f"{100 * rate:.0f} % [{100 * ci[0]:.0f}, {100 * ci[1]:.0f}]"


def _panels(count: int, height: float):
    """A grid of ``count`` panels, ``COLUMNS`` per row, each ``height`` in tall; the unused ones hidden."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = -(-count // COLUMNS)
    fig, axes = plt.subplots(rows, COLUMNS, figsize=(3.5 * COLUMNS, height * rows), squeeze=False)
    flat = list(axes.flat)
    for ax in flat[count:]:
        ax.set_visible(False)
    return fig, flat[:count]


def distribution_figure(rows: Sequence[dict], family: str, metrics: Sequence[str] = METRICS) -> str:
    stacks = stack_order(rows)
    fig, axes = _panels(len(metrics), 2.7)
    for ax, metric in zip(axes, metrics, strict=True):
        data = [[float(r[metric]) for r in rows if r["stack"] == s and r.get(metric) is not None
                 and (metric != "ftime" or r.get("success"))] for s in stacks]
        shown = [(s, d) for s, d in zip(stacks, data, strict=True) if d]
        if shown:
            # Black medians: matplotlib's default orange vanished inside the second stack's orange box.
            parts = ax.boxplot([d for _, d in shown], patch_artist=True, widths=0.6,
                               medianprops={"color": "black", "linewidth": 1.5})
            for patch, (stack, _) in zip(parts["boxes"], shown, strict=True):
                patch.set_facecolor(COLORS[stacks.index(stack) % len(COLORS)])
                patch.set_alpha(0.7)
            ax.set_xticks(range(1, len(shown) + 1), [s for s, _ in shown], fontsize=9)
        ax.set_title(LABELS[metric], fontsize=10)
        ax.set_ylabel(UNITS[metric], fontsize=9)
        ax.tick_params(labelsize=9)
        ax.grid(axis="y", alpha=0.3)
    fig.suptitle(f"{family}: metric distributions per stack (FTime over successful runs)", fontsize=11)
    fig.tight_layout()
    return _png(fig)


def forest_figure(paired: Sequence[dict], family: str) -> str | None:
    items = [p for p in paired if p["family"] == family and p["mean_diff"] is not None]
    if not items:
        return None
    metrics = list(dict.fromkeys(p["metric"] for p in items))
    fig, axes = _panels(len(metrics), 1.3 + 0.45 * len({p["baseline"] for p in items}))
    for ax, metric in zip(axes, metrics, strict=True):
        sub = [p for p in items if p["metric"] == metric]
        for y, p in enumerate(sub):
            low = p["ci_low"] if p["ci_low"] is not None else p["mean_diff"]
            high = p["ci_high"] if p["ci_high"] is not None else p["mean_diff"]
            ax.errorbar(p["mean_diff"], y, xerr=[[p["mean_diff"] - low], [high - p["mean_diff"]]], fmt="o",
                        color=COLORS[y % len(COLORS)], capsize=3)
        ax.axvline(0.0, color="grey", lw=1, ls="--")
        ax.set_yticks(range(len(sub)), [f"vs {p['baseline']}" for p in sub], fontsize=9)
        ax.set_ylim(-0.6, len(sub) - 0.4)
        better = "higher" if metric == "min_clearance" else "lower"
        ax.set_title(f"Δ{LABELS[metric]} ({better} is better)", fontsize=10)
        ax.set_xlabel(f"Δ [{UNITS[metric]}]", fontsize=9)
        ax.tick_params(labelsize=9)
        ax.grid(axis="x", alpha=0.3)
    fig.suptitle(f"{family}: paired difference {items[0]['treatment']} − baseline, mean and 95 % bootstrap CI",
                 fontsize=11)
    fig.tight_layout()
    return _png(fig)


def level_figure(levels: Sequence[dict], family: str) -> str | None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [r for r in levels if r["family"] == family]
    if len({r["level"] for r in rows}) < 2:
        return None
    stacks = list(dict.fromkeys(r["stack"] for r in rows))
    fig, ax = plt.subplots(figsize=(5.6, 3.2))
    values = sorted({r["level"] for r in rows})
    # Stacks at one rate would hide each other: each is drawn a little to the side of the level.
    dodge = 0.06 * min(b - a for a, b in zip(values, values[1:], strict=False))
    for index, stack in enumerate(stacks):
        sub = sorted((r for r in rows if r["stack"] == stack), key=lambda r: r["level"])
        x = [r["level"] + (index - (len(stacks) - 1) / 2) * dodge for r in sub]
        y = [100 * r["success_rate"] for r in sub]
        err = [[100 * (r["success_rate"] - r["success_ci"][0]) for r in sub],
               [100 * (r["success_ci"][1] - r["success_rate"]) for r in sub]]
        ax.errorbar(x, y, yerr=err, marker="o", capsize=3, label=stack, color=COLORS[index % len(COLORS)],
                    alpha=0.85)
    unit = FAMILIES[family].unit if family in FAMILIES else ""
    ax.set_xticks(values)
    ax.set_xlabel(f"level [{unit}]")
    ax.set_ylabel("success [%] (Wilson 95 %)")
    ax.set_ylim(-5, 105)
    ax.set_title(f"{family}: success against level", fontsize=10)
    ax.grid(alpha=0.3)
    # Outside the axes: inside, the legend covered the points of whichever corner the rates fell in.
    ax.legend(fontsize=9, title="stack", title_fontsize=9, loc="upper left", bbox_to_anchor=(1.02, 1.0))
    fig.tight_layout()
    return _png(fig)


STYLE = """
body{font-family:system-ui,sans-serif;margin:2em;max-width:1200px;color:#222}
table{border-collapse:collapse;margin:0.6em 0 1.4em;font-size:13px}
th,td{border:1px solid #ccc;padding:3px 8px;text-align:right}th{background:#f0f0f0}
td:first-child,td:nth-child(2),table.paired td:nth-child(3),table.levels td:nth-child(3){text-align:left}
table.levels td:nth-child(2){text-align:right}
img{max-width:100%;display:block;margin:0.4em 0 1.2em}
code,pre{background:#f6f6f6;padding:2px 4px;font-size:12px}pre{padding:8px;overflow-x:auto;white-space:pre-wrap}
.good{color:#1a7f37}.bad{color:#b42318}
"""


def render_report(folder: Path, treatment: str = "afsp") -> str:
    rows = [r for r in read_rows(folder)]
    manifest = read_manifest(folder)
    stats = summary(rows, treatment)
    parts = [f"<!doctype html><html><head><meta charset='utf-8'><title>AFSP suite report</title>"
             f"<style>{STYLE}</style></head><body>",
             f"<h1>AFSP suite report</h1><p>{len(rows)} runs in <code>{html.escape(str(folder))}</code>; "
             f"afsp {html.escape(__version__)}. See docs/suite.md for how to read this page.</p>"]
    if not rows:
        parts.append("<p>No runs yet.</p></body></html>")
        return "".join(parts)
    parts.append("<h2>Family × stack</h2><p>Rates over all levels with Wilson 95 % intervals; metric means "
                 "(FTime over successful runs).</p>")
    parts.append(_table(
        ["family", "stack", "runs", "success", "collisions", "errors"] + [f"{LABELS[m]} {UNITS[m]}" for m in METRICS],
        [[_fmt(r["family"]), _fmt(r["stack"]), r["runs"], _pct_ci(r["success_rate"], r["success_ci"]),
          _pct_ci(r["collision_rate"], r["collision_ci"]), r["errors"], *[_fmt(r[m]) for m in METRICS]]
         for r in stats["families"]], "families"))
    if stats["paired"]:
        parts.append(f"<h2>Paired differences ({html.escape(treatment)} − baseline)</h2><p>Same scene, seed and "
                     "repeat; mean with 95 % bootstrap interval (BCa); win rate = share of pairs where "
                     f"{html.escape(treatment)} is better, ties half. Green: the interval excludes 0 in "
                     f"{html.escape(treatment)}'s favour; red: against it.</p>")
        cells = []
        for p in stats["paired"]:
            css = ""
            if p["ci_low"] is not None and p["ci_high"] is not None and (p["ci_low"] > 0 or p["ci_high"] < 0):
                favours = (p["ci_low"] > 0) == (p["metric"] == "min_clearance")
                css = "good" if favours else "bad"
            ci = "–" if p["ci_low"] is None else f"[{p['ci_low']:+.3f}, {p['ci_high']:+.3f}]"
            cells.append([_fmt(p["family"]), _fmt(p["baseline"]), f"{LABELS[p['metric']]} [{UNITS[p['metric']]}]",
                          p["pairs"], f"<span class='{css}'>{_fmt(p['mean_diff'], 3)}</span>",
                          f"<span class='{css}'>{ci}</span>", _fmt(p["win_rate"])])
        parts.append(_table(["family", "baseline", "metric", "pairs", "mean Δ", "95 % CI", "win rate"], cells,
                            "paired"))
    parts.append("<h2>By level</h2>")
    parts.append(_table(["family", "level", "stack", "runs", "success", "collisions", "FTime s", "MLat m"],
                        [[_fmt(r["family"]), f"{r['level']:g}", _fmt(r["stack"]), r["runs"],
                          _pct_ci(r["success_rate"], r["success_ci"]), _pct_ci(r["collision_rate"], r["collision_ci"]),
                          _fmt(r["ftime"]), _fmt(r["mlat"])] for r in stats["levels"]], "levels"))
    parts.append("<h2>Figures</h2>")
    for family, group in group_rows(rows, "family").items():
        name = family[0]
        parts.append(f"<h3>{html.escape(name)}</h3>")
        figures = [distribution_figure(group, name), forest_figure(stats["paired"], name),
                   level_figure(stats["levels"], name)]
        parts.extend(f"<img alt='{html.escape(name)}' src='data:image/png;base64,{png}'>" for png in figures if png)
    parts.append("<h2>Reproduce</h2>")
    invocations = manifest.get("invocations", [])
    if invocations:
        commands = "\n".join(" ".join(_quote(a) for a in i.get("command") or ["(library call)"]) for i in invocations)
        parts.append(f"<p>Commands that made these runs (in order):</p><pre>{html.escape(commands)}</pre>")
        last = invocations[-1]["spec"]
        versions = ", ".join(sorted({i.get("version", "?") for i in invocations}))
        fixed = last.get("settings", {}).get("scenarios")
        if fixed:  # afsp exp3 and its latency sweep: scene seed i is the i-th scenario, run seed the repeat
            scenes = ", ".join(f"{i}: {name}" for i, name in enumerate(fixed))
            seeding = f"Fixed scenarios (scene seed: scenario) {scenes}; run seed = repeat"
        else:
            seeds = f"{last['first_seed']}..{last['first_seed'] + last['scenes'] - 1}"
            seeding = f"Scene seeds {seeds}; run seed = SeedSequence([scene seed, repeat]) (afsp.suite.spec.run_seed)"
        parts.append(f"<p>{html.escape(seeding)}; afsp versions: {html.escape(versions)}.</p>")
        parts.append(f"<pre>{html.escape(json.dumps(last, indent=2))}</pre>")
    hashes = sorted({r["config_hash"] for r in rows})
    parts.append(f"<p>Config hashes in the rows: {html.escape(', '.join(hashes))}.</p></body></html>")
    return "".join(parts)


def _quote(arg: str) -> str:
    import shlex

    return shlex.quote(arg)


def write_report(folder: Path, treatment: str = "afsp") -> Path:
    path = Path(folder) / "report.html"
    path.write_text(render_report(folder, treatment), encoding="utf-8")
    return path
