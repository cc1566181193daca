"""Dataset builder: rendered front-camera frames paired with their ground-truth topology as chat conversations.

Layout of a dataset directory::

    manifest.json    options, camera, layouts, counts (version DATASET_VERSION)
    images/          one PNG per frame (f000000.png, ...)
    frames.jsonl     every finished frame, appended as it is written (what a resumed build reads back)
    train.jsonl      the training split  } same records as frames.jsonl, written when the build finishes
    test.jsonl       the test split      }

Each record (:class:`FrameRecord`) holds ``messages`` in the transformers chat-template form of Qwen2-VL /
InternVL — user: ``[{"type": "image", "image": "images/f000000.png"}, {"type": "text", "text": QUESTION}]``,
assistant: ``[{"type": "text", "text": <topology text>}]`` — and, for evaluation, the topology as JSON, the
ego state and the ground-truth objects (so the oracle detector can be scored on the same frames).

Frames. Layouts are drawn round-robin, so they are balanced: every built-in scenario and a random
scenario (:func:`afsp.scenario.generate.random_scenario`) of 2, 3 and 4 lanes. A frame puts the ego at a
random point of the route (x between the start and the goal, any lane, ±0.3 m lateral and ±3° heading
jitter) and is kept only when at least one object is visible; the ground truth is the noiseless oracle
detector with the same camera that renders the frame. Each frame is a function of (seed, index) alone, which
is what makes a build resumable and its result independent of interruptions.
"""

from __future__ import annotations

import json
import logging
import math
import os
from collections.abc import Callable, Iterator
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from afsp.perception.camera import Camera
from afsp.perception.detector import NoiseModel, OracleDetector, objects_from_scenario
from afsp.perception.topology import TopologyGraph
from afsp.perception.vlm.prompts import conversation
from afsp.scenario import Road, Scenario, load_scenario
from afsp.scenario.generate import random_scenario
from afsp.scenario.state import ObjectState, VehicleState

log = logging.getLogger(__name__)

DATASET_VERSION = 1
RANDOM_LANES = (2, 3, 4)
"""Lane counts of the random layouts."""
LATERAL_JITTER = 0.3
"""Half range of the ego's lateral offset from its lane centre [m]."""
HEADING_JITTER_DEG = 3.0
"""Half range of the ego's heading jitter [deg]."""
MAX_ATTEMPTS = 200
"""Draws per frame before giving up on finding a pose with a visible object."""
SPLITS = ("train", "test")


class DatasetError(ValueError):
    """A dataset directory or its options are not what was expected (message names which)."""


class DatasetOptions(BaseModel):
    """What determines a dataset's content; a resumed build must be given the same."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    frames: int = Field(ge=1, description="number of informative frames")
    seed: int = 0
    test_fraction: float = Field(0.1, ge=0.0, lt=1.0, description="share of frames in the test split")
    width: int = Field(800, ge=16, description="image width [px]")
    height: int = Field(600, ge=16, description="image height [px]")
    fov_deg: float = Field(90.0, gt=0.0, lt=180.0, description="horizontal field of view [deg]")
    renderer: str = Field("auto", description="auto, panda3d or schematic")

    def camera(self) -> Camera:
        return Camera(width=self.width, height=self.height, fov_deg=self.fov_deg)


class FrameRecord(BaseModel):
    """One frame of the dataset (one line of the JSON-lines files)."""

    model_config = ConfigDict(extra="forbid")

    version: int = DATASET_VERSION
    id: str
    image: str = Field(description="image path relative to the dataset directory")
    split: str
    layout: str
    scenario: str
    road: Road
    ego: dict[str, float] = Field(description="VehicleState fields x, y [m], psi [rad], v [m/s]")
    objects: list[dict[str, Any]] = Field(description="ground-truth ObjectState fields (world frame)")
    topology: TopologyGraph
    messages: list[dict[str, Any]]

    def ego_state(self) -> VehicleState:
        return VehicleState(**self.ego)

    def object_states(self) -> list[ObjectState]:
        return [ObjectState(**obj) for obj in self.objects]

    def answer(self) -> str:
        return self.topology.to_text()


DATASET_WORLDS = ("exp2", "paper-s1", "paper-s2", "paper-s3", "refine-case")
"""The built-in scenarios the dataset lays frames out from (fixed, so that adding a scenario to the library does
not change a dataset built from the same seed)."""


def layouts() -> list[str]:
    """The layout names, in round-robin order."""
    return [f"builtin:{name}" for name in DATASET_WORLDS] + [f"random:{n}-lane" for n in RANDOM_LANES]


def _layout_scenario(layout: str, rng: np.random.Generator) -> Scenario:
    source, name = layout.split(":", 1)
    if source == "builtin":
        return load_scenario(name)
    lanes = int(name.split("-")[0])
    return random_scenario(int(rng.integers(2**31)), lanes=lanes, n_obstacles=int(rng.integers(3, 10)),
                           length=float(rng.choice([80.0, 100.0, 140.0])))


def _pose(scenario: Scenario, rng: np.random.Generator) -> VehicleState:
    x = float(rng.uniform(scenario.ego.x, scenario.goal.x))
    lane = int(rng.integers(scenario.road.lanes))
    y = scenario.road.lane_center(lane) + float(rng.uniform(-LATERAL_JITTER, LATERAL_JITTER))
    psi = math.radians(float(rng.uniform(-HEADING_JITTER_DEG, HEADING_JITTER_DEG)))
    return VehicleState(x, y, psi, scenario.target_speed)


def plan_frame(options: DatasetOptions, index: int) -> tuple[str, Scenario, VehicleState, TopologyGraph]:
    """The layout, scene, ego pose and ground truth of frame ``index`` — a function of (seed, index) only."""
    names = layouts()
    layout = names[index % len(names)]
    camera = options.camera()
    oracle = OracleDetector(camera, NoiseModel.none())
    for attempt in range(MAX_ATTEMPTS):
        rng = np.random.default_rng([options.seed, index, attempt])
        scenario = _layout_scenario(layout, rng)
        ego = _pose(scenario, rng)
        graph = oracle.detect(objects_from_scenario(scenario), ego)
        if graph.nodes:
            return layout, scenario, ego, graph
    raise DatasetError(f"frame {index}: no pose with a visible object in {MAX_ATTEMPTS} draws of {layout}")


def frame_split(options: DatasetOptions, index: int) -> str:
    """Train or test, drawn per frame so that the split is balanced over layouts in expectation."""
    rng = np.random.default_rng([options.seed, index, 1_000_003])
    return "test" if rng.random() < options.test_fraction else "train"


def _read_records(path: Path) -> Iterator[FrameRecord]:
    if not path.exists():
        return
    with path.open(encoding="utf-8") as handle:
        for number, line in enumerate(handle, start=1):
            if not line.strip():
                continue
            try:
                yield FrameRecord.model_validate_json(line)
            except ValueError as exc:
                # A build killed mid-write leaves at most one torn last line; it is rebuilt.
                log.warning("%s line %d unreadable, ignored: %s", path, number, str(exc).splitlines()[0])


def load_records(data_dir: str | Path, split: str = "test") -> list[FrameRecord]:
    """The records of one split (``train``, ``test`` or ``all``) of a finished dataset."""
    root = Path(data_dir)
    if split not in (*SPLITS, "all"):
        raise DatasetError(f"split: expected train, test or all, got {split!r}")
    path = root / ("frames.jsonl" if split == "all" else f"{split}.jsonl")
    if not path.exists():
        raise DatasetError(f"dataset {root}: no {path.name} (build it with: afsp dataset build --out {root})")
    return list(_read_records(path))


def load_manifest(data_dir: str | Path) -> dict[str, Any]:
    path = Path(data_dir) / "manifest.json"
    if not path.exists():
        raise DatasetError(f"dataset {data_dir}: no manifest.json (not a dataset directory)")
    return json.loads(path.read_text(encoding="utf-8"))


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)


def build_dataset(out: str | Path, options: DatasetOptions,
                  progress: Callable[[int, int], None] | None = None) -> dict[str, Any]:
    """Build (or resume building) a dataset in ``out``; returns the manifest. ``progress(done, total)``."""
    from afsp.perception.vlm.renderer import make_renderer

    root = Path(out)
    (root / "images").mkdir(parents=True, exist_ok=True)
    manifest_path = root / "manifest.json"
    previous: dict[str, Any] = {}
    if manifest_path.exists():
        previous = json.loads(manifest_path.read_text(encoding="utf-8"))
        if previous.get("options") != options.model_dump():
            raise DatasetError(f"--out {root}: holds a dataset built with other options {previous.get('options')}"
                               "; use the same options to resume, or another directory")
    frames_path = root / "frames.jsonl"
    done = {r.id: r for r in _read_records(frames_path)}
    # Rewrite the progress file without a torn last line before appending to it.
    _write_atomic(frames_path, "".join(r.model_dump_json() + "\n" for r in done.values()))
    manifest: dict[str, Any] = {"version": DATASET_VERSION, "options": options.model_dump(),
                                "layouts": layouts(), "complete": False}
    _write_atomic(manifest_path, json.dumps(manifest, indent=2) + "\n")
    todo = [i for i in range(options.frames) if f"f{i:06d}" not in done]
    if todo:
        log.info("dataset %s: %d frames done, %d to build", root, len(done), len(todo))
    renderer = make_renderer(options.renderer, options.camera()) if todo else None
    if progress:
        progress(len(done), options.frames)
    try:
        with frames_path.open("a", encoding="utf-8") as handle:
            for index in todo:
                frame_id = f"f{index:06d}"
                layout, scenario, ego, graph = plan_frame(options, index)
                objects = objects_from_scenario(scenario)
                image_rel = f"images/{frame_id}.png"
                assert renderer is not None
                image = renderer.render(objects, ego, scenario.road)
                tmp = root / f"images/{frame_id}.tmp.png"
                image.save(tmp)
                os.replace(tmp, root / image_rel)  # the record is written only once its image is complete
                record = FrameRecord(id=frame_id, image=image_rel, split=frame_split(options, index),
                                     layout=layout, scenario=scenario.name, road=scenario.road,
                                     ego=asdict(ego), objects=[asdict(o) for o in objects], topology=graph,
                                     messages=conversation(image_rel, graph.to_text()))
                handle.write(record.model_dump_json() + "\n")
                handle.flush()
                done[frame_id] = record
                if progress:
                    progress(len(done), options.frames)
    finally:
        if renderer is not None:
            renderer.close()
    records = [done[f"f{i:06d}"] for i in range(options.frames)]
    counts: dict[str, Any] = {"frames": len(records), "objects": sum(len(r.topology.nodes) for r in records)}
    for split in SPLITS:
        chosen = [r for r in records if r.split == split]
        _write_atomic(root / f"{split}.jsonl", "".join(r.model_dump_json() + "\n" for r in chosen))
        counts[split] = len(chosen)
    counts["layouts"] = {name: sum(r.layout == name for r in records) for name in layouts()}
    manifest.update({"complete": True, "counts": counts,
                     "renderer": renderer.display if renderer is not None else previous.get("renderer")})
    _write_atomic(manifest_path, json.dumps(manifest, indent=2) + "\n")
    return manifest
