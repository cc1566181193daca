"""Experiment 1, decision part: how consistent two decision makers are, how long they take, and how many
bytes the topology text needs against a JPEG of the same scene.

Scenes: the start scenes of the built-in scenarios (deduplicated: the paper's three share one world) and
random scenarios (:func:`afsp.scenario.generate.random_scenario`, seeds from ``seed`` on), keeping only the
*decision-worthy* ones — a perceived object occupies the ego lane before the goal, so the ego must decide how
to pass. Each scene is perceived once by the oracle detector (seeded Table-I noise unless switched off).

Per scene, maker A is asked M times and maker B N times (``sample`` = 0..M−1 / 0..N−1, so a replay cassette
holds each sample separately and a sampling LLM may answer differently). The scene's consistency score is the
paper's: Hungarian assignment over the M × N matrix of plan similarities (1 − normalised Levenshtein distance
over directive tokens), divided by min(M, N). Latency is each decision's ``latency_s``. Bytes: the topology
text in UTF-8 against a JPEG of the schematic camera frame of :mod:`afsp.perception.render` (800 × 600,
quality 90), which understates a real camera frame's size.
"""

from __future__ import annotations

import csv
import json
import logging
import statistics
from collections import Counter
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from afsp.decision.consistency import consistency_score
from afsp.decision.request import DecisionMaker, DecisionRequest, DecisionResult
from afsp.decision.scene import LaneModel
from afsp.perception.detector import NoiseModel, OracleDetector, ego_from_scenario, objects_from_scenario
from afsp.perception.render import jpeg_bytes, render_frame
from afsp.scenario.generate import random_scenario
from afsp.scenario.loader import load_scenario
from afsp.scenario.model import Scenario

log = logging.getLogger(__name__)

EXP1_WORLDS = ("exp2", "paper-s1", "paper-s2", "paper-s3", "refine-case")
"""The built-in scenarios Experiment 1 takes its hand-made scenes from (fixed, so that adding a scenario to the
library does not change the experiment)."""

EXP1_VERSION = 1


@dataclass(frozen=True)
class Exp1Config:
    a: str = "rules"
    b: str = "rules"
    samples: tuple[int, int] = (5, 5)
    """M samples of maker A and N of maker B per scene."""
    scenes: int = 20
    """Number of decision-worthy random scenes (in addition to the built-in ones)."""
    seed: int = 0
    """First random-scenario seed; also seeds the detector noise."""
    builtins: bool = True
    noise: bool = True
    jpeg_quality: int = 90

    def __post_init__(self) -> None:
        m, n = self.samples
        if m < 1 or n < 1:
            raise ValueError(f"samples: expected M,N >= 1, got {m},{n}")
        if self.scenes < 0:
            raise ValueError(f"scenes: expected a non-negative count, got {self.scenes}")


@dataclass
class Scene:
    name: str
    scenario: Scenario
    request: DecisionRequest
    jpeg: bytes


@dataclass
class SceneResult:
    name: str
    score: float
    plans_a: list[list[str]]
    plans_b: list[list[str]]
    latency_a_s: list[float]
    latency_b_s: list[float]
    text_bytes: int
    json_bytes: int
    jpeg_bytes: int
    objects: int
    fallbacks_b: int = 0
    invalid_b: int = 0
    backend_errors_b: int = 0
    verification_b: dict[str, int] = field(default_factory=dict)


def is_decision_worthy(request: DecisionRequest) -> bool:
    """Whether a perceived object occupies the ego lane between the ego and the goal."""
    model = LaneModel(request.topology, request.road())
    return any(request.ego_lane in o.lanes and 0.0 <= o.s <= request.goal_distance for o in model.objects)


def _scene(name: str, scenario: Scenario, detector: OracleDetector, quality: int) -> Scene:
    objects, ego = objects_from_scenario(scenario), ego_from_scenario(scenario)
    request = DecisionRequest.from_state(scenario, objects, ego, detector).model_copy(update={"scene": name})
    image = render_frame(objects, ego, scenario.road, detector.camera)
    return Scene(name, scenario, request, jpeg_bytes(image, quality))


def collect_scenes(config: Exp1Config) -> list[Scene]:
    """The decision-worthy scenes of the experiment (module docstring)."""
    noise = NoiseModel() if config.noise else NoiseModel.none()
    scenes: list[Scene] = []
    seen: set[tuple] = set()

    def add(name: str, scenario: Scenario, detector_seed: int) -> bool:
        # Deduplicate on what the world looks like (noise-free), judge worthiness on that too.
        exact = DecisionRequest.from_scenario(scenario)
        key = (exact.topology_text, exact.ego_lane, exact.lanes, exact.goal_lane, round(exact.goal_distance, 1))
        if key in seen or not is_decision_worthy(exact):
            return False
        seen.add(key)
        scenes.append(_scene(name, scenario, OracleDetector(noise=noise, seed=detector_seed), config.jpeg_quality))
        return True

    if config.builtins:
        for index, name in enumerate(EXP1_WORLDS):
            add(name, load_scenario(name), config.seed + index)
    found, seed = 0, config.seed
    while found < config.scenes and seed < config.seed + 20 * max(config.scenes, 1):
        if add(f"random-{seed}", random_scenario(seed), 10_000 + seed):
            found += 1
        seed += 1
    return scenes


def _plans(maker: DecisionMaker, request: DecisionRequest, count: int) -> list[DecisionResult]:
    return [maker.decide(request.model_copy(update={"sample": k})) for k in range(count)]


def run_exp1(config: Exp1Config, maker_a: DecisionMaker, maker_b: DecisionMaker,
             scenes: list[Scene] | None = None) -> dict:
    """Run the experiment; returns the JSON-ready record (``summary`` and ``scenes``)."""
    scenes = collect_scenes(config) if scenes is None else scenes
    m, n = config.samples
    rows: list[SceneResult] = []
    for scene in scenes:
        results_a = _plans(maker_a, scene.request, m)
        results_b = _plans(maker_b, scene.request, n)
        plans_a = [[d.value.upper() for d in r.plan.directives] for r in results_a]
        plans_b = [[d.value.upper() for d in r.plan.directives] for r in results_b]
        rows.append(SceneResult(
            name=scene.name, score=consistency_score(plans_a, plans_b), plans_a=plans_a, plans_b=plans_b,
            latency_a_s=[r.latency_s for r in results_a], latency_b_s=[r.latency_s for r in results_b],
            text_bytes=scene.request.topology.text_bytes, json_bytes=scene.request.topology.json_bytes,
            jpeg_bytes=len(scene.jpeg), objects=len(scene.request.topology.nodes),
            fallbacks_b=sum(r.fallback_used for r in results_b),
            invalid_b=sum(r.invalid_answers for r in results_b),
            backend_errors_b=sum(r.backend_errors for r in results_b),
            verification_b=dict(Counter(r.verification.status.value for r in results_b))))
        log.info("exp1 scene %s: score %.3f", scene.name, rows[-1].score)
    return {"version": EXP1_VERSION, "config": {**asdict(config), "samples": list(config.samples)},
            "summary": summarise(rows, maker_a.name, maker_b.name), "scenes": [asdict(r) for r in rows]}


def _stats(values: list[float]) -> dict[str, float | None]:
    if not values:
        return {"mean": None, "median": None, "p90": None, "max": None, "n": 0}
    return {"mean": statistics.fmean(values), "median": statistics.median(values),
            "p90": float(np.percentile(values, 90)), "max": max(values), "n": len(values)}


def summarise(rows: list[SceneResult], name_a: str, name_b: str) -> dict:
    scores = [r.score for r in rows]
    text = [r.text_bytes for r in rows]
    jpeg = [r.jpeg_bytes for r in rows]
    verification: Counter[str] = Counter()
    for r in rows:
        verification.update(r.verification_b)
    return {
        "a": name_a, "b": name_b, "scenes": len(rows),
        "score": _stats(scores),
        "latency_a_s": _stats([x for r in rows for x in r.latency_a_s]),
        "latency_b_s": _stats([x for r in rows for x in r.latency_b_s]),
        "text_bytes_mean": statistics.fmean(text) if text else None,
        "json_bytes_mean": statistics.fmean([r.json_bytes for r in rows]) if rows else None,
        "jpeg_bytes_mean": statistics.fmean(jpeg) if jpeg else None,
        "jpeg_to_text_ratio": (statistics.fmean(jpeg) / statistics.fmean(text)) if text else None,
        "fallbacks_b": sum(r.fallbacks_b for r in rows), "invalid_answers_b": sum(r.invalid_b for r in rows),
        "backend_errors_b": sum(r.backend_errors_b for r in rows), "verification_b": dict(verification),
    }


def _histogram(path: Path, series: dict[str, list[float]], xlabel: str, bins: int | np.ndarray) -> None:
    """Every series over the same bins, side by side within each bin: overlaid, one series hid another
    (A and B of equal deciders coincide exactly), and separately binned they could not be compared."""
    fig = Figure(figsize=(6.4, 4.0), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    shown = {label: np.asarray(values, dtype=float) for label, values in series.items() if len(values)}
    if isinstance(bins, int) and shown:
        every = np.concatenate(list(shown.values()))
        low, high = float(every.min()), float(every.max())
        if low > 0 and high / low > 50:  # latencies span decades: log-spaced bins on a log axis
            bins = np.geomspace(low, high * (1 + 1e-9), bins + 1)
            ax.set_xscale("log")
        else:
            bins = np.linspace(low, high if high > low else low + 1.0, bins + 1)
    if shown:
        ax.hist(list(shown.values()), bins=bins, label=list(shown), color=["#1f77b4", "#ff7f0e"][:len(shown)]
                if len(shown) <= 2 else None, edgecolor="black", linewidth=0.3)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("count")
    ax.legend()
    fig.savefig(path)


def write_outputs(record: dict, out: Path, scenes: list[Scene] | None = None) -> list[Path]:
    """exp1.json, exp1_scenes.csv, score and latency histograms (PNG) and one example frame (JPEG)."""
    out.mkdir(parents=True, exist_ok=True)
    written = []
    path = out / "exp1.json"
    path.write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")
    written.append(path)
    path = out / "exp1_scenes.csv"
    with path.open("w", newline="", encoding="utf-8") as handle:
        writer = csv.writer(handle)
        writer.writerow(["scene", "score", "objects", "text_bytes", "json_bytes", "jpeg_bytes",
                         "latency_a_median_s", "latency_b_median_s", "fallbacks_b", "invalid_b"])
        for row in record["scenes"]:
            writer.writerow([row["name"], f"{row['score']:.4f}", row["objects"], row["text_bytes"],
                             row["json_bytes"], row["jpeg_bytes"], f"{statistics.median(row['latency_a_s']):.6f}",
                             f"{statistics.median(row['latency_b_s']):.6f}", row["fallbacks_b"], row["invalid_b"]])
    written.append(path)
    rows = record["scenes"]
    path = out / "exp1_score_hist.png"
    _histogram(path, {"consistency score": [r["score"] for r in rows]}, "consistency score per scene",
               np.linspace(0.0, 1.0, 21))
    written.append(path)
    path = out / "exp1_latency_hist.png"
    summary = record["summary"]
    _histogram(path, {f"A ({summary['a']})": [x for r in rows for x in r["latency_a_s"]],
                      f"B ({summary['b']})": [x for r in rows for x in r["latency_b_s"]]},
               "decision latency [s]", 30)
    written.append(path)
    if scenes:
        path = out / "exp1_frame_example.jpg"
        path.write_bytes(scenes[0].jpeg)
        written.append(path)
    return written
