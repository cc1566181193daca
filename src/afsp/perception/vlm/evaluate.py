"""Evaluation of detectors on a dataset split with the paper's metrics (:mod:`afsp.perception.vlm.metrics`).

Rows: the VLM (a checkpoint, reading the rendered frames) and, as the reference, the oracle detector with its
noise model (reading the frames' ground-truth objects) — both scored by the same matching code against the
noiseless ground truth stored in the dataset.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from PIL import Image

from afsp.perception.detector import NoiseModel, OracleDetector
from afsp.perception.vlm.dataset import DatasetOptions, FrameRecord, load_manifest, load_records
from afsp.perception.vlm.metrics import DISTANCE_THRESHOLD, DetectorMetrics, MetricsAccumulator

log = logging.getLogger(__name__)


@dataclass
class EvalReport:
    """Metrics per detector row, on the same frames."""

    data: str
    split: str
    frames: int
    rows: dict[str, DetectorMetrics] = field(default_factory=dict)
    samples: list[dict[str, Any]] = field(default_factory=list)
    """A few (frame id, raw output, parse errors) of the VLM, for inspection."""

    def to_dict(self) -> dict[str, Any]:
        return {"data": self.data, "split": self.split, "frames": self.frames,
                "rows": {name: m.to_dict() for name, m in self.rows.items()}, "samples": self.samples}


def evaluate_vlm_records(detector: Any, records: list[FrameRecord], root: Path, *, batch_size: int = 4,
                         distance_threshold: float = DISTANCE_THRESHOLD, keep_samples: int = 3,
                         progress: Callable[[int, int], None] | None = None
                         ) -> tuple[DetectorMetrics, list[dict[str, Any]]]:
    """Score a :class:`~afsp.perception.vlm.inference.VlmDetector` on records (images under ``root``)."""
    acc = MetricsAccumulator(distance_threshold=distance_threshold)
    samples: list[dict[str, Any]] = []
    for start in range(0, len(records), batch_size):
        chunk = records[start:start + batch_size]
        images = []
        for record in chunk:
            with Image.open(root / record.image) as image:
                images.append(image.convert("RGB"))
        for record, detection in zip(chunk, detector.detect_images(images), strict=True):
            acc.add(detection.graph, record.topology, parse_errors=len(detection.parse_errors))
            if len(samples) < keep_samples:
                samples.append({"id": record.id, "output": detection.text[:500],
                                "parse_errors": list(detection.parse_errors[:3])})
        if progress:
            progress(min(start + batch_size, len(records)), len(records))
    return acc.result(), samples


def evaluate_oracle_records(records: list[FrameRecord], options: DatasetOptions, *, seed: int = 0,
                            noise: NoiseModel | None = None,
                            distance_threshold: float = DISTANCE_THRESHOLD) -> DetectorMetrics:
    """Score the oracle detector (default noise model of the paper's Table I) on the records' ground truth."""
    oracle = OracleDetector(options.camera(), noise if noise is not None else NoiseModel(), seed)
    acc = MetricsAccumulator(distance_threshold=distance_threshold)
    for record in records:
        acc.add(oracle.detect(record.object_states(), record.ego_state()), record.topology)
    return acc.result()


def evaluate_dataset(data_dir: str | Path, *, model: Any = None, split: str = "test", limit: int | None = None,
                     batch_size: int = 4, oracle: bool = True, oracle_seed: int = 0,
                     distance_threshold: float = DISTANCE_THRESHOLD, max_new_tokens: int | None = None,
                     trust_remote_code: bool = False, allow_download: bool = False,
                     progress: Callable[[int, int], None] | None = None) -> EvalReport:
    """Evaluate a checkpoint (path, hub id or loaded model; None for the oracle row only) on a split."""
    root = Path(data_dir)
    options = DatasetOptions.model_validate(load_manifest(root)["options"])
    records = load_records(root, split)
    if limit is not None:
        records = records[:limit]
    report = EvalReport(data=str(root), split=split, frames=len(records))
    if model is not None:
        from afsp.perception.vlm.inference import MAX_NEW_TOKENS, VlmDetector

        detector = VlmDetector(model, camera=options.camera(), trust_remote_code=trust_remote_code,
                               allow_download=allow_download, max_new_tokens=max_new_tokens or MAX_NEW_TOKENS)
        metrics, report.samples = evaluate_vlm_records(detector, records, root, batch_size=batch_size,
                                                       distance_threshold=distance_threshold, progress=progress)
        report.rows["vlm"] = metrics
    if oracle:
        report.rows["oracle"] = evaluate_oracle_records(records, options, seed=oracle_seed,
                                                        distance_threshold=distance_threshold)
    return report
