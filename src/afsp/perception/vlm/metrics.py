"""Detector metrics of the paper's Table I, computed by matching predicted to true topology nodes.

Per frame, predicted and true nodes are paired by the Hungarian algorithm on the cost 1 − IoU of their
normalised image boxes; a pair counts as a match only when its IoU exceeds ``min_iou`` (default 0: boxes
must overlap). Over matched pairs:

* BBox IoU — mean IoU of the matched boxes;
* category error — share of matched pairs whose categories differ;
* distance error — mean |d_pred − d_true| [m]; orientation error — mean wrapped |θ_pred − θ_true| [deg];
* distance-error rate — share of matched pairs with |d_pred − d_true| > ``distance_threshold`` [m].

Unmatched true nodes are misses (recall), unmatched predictions false positives (precision), and the lines of
model output that did not parse are counted as parse errors.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment

from afsp.perception.topology import TopologyGraph, TopologyNode

DISTANCE_THRESHOLD = 1.0
"""Default distance error [m] above which a matched object counts as a distance error."""


def box_iou(a: Sequence[float], b: Sequence[float]) -> float:
    """Intersection over union of two boxes [x1, y1, x2, y2]; 0 when either has no area."""
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return inter / union if union > 0.0 else 0.0


def angle_error(a_deg: float, b_deg: float) -> float:
    """|a − b| wrapped to [0, 180] degrees."""
    diff = (a_deg - b_deg + 180.0) % 360.0 - 180.0
    return abs(diff)


@dataclass(frozen=True)
class NodeMatch:
    """One matched pair: indices into the predicted and true node lists and their errors."""

    predicted: int
    true: int
    iou: float
    category_ok: bool
    distance_error: float
    """|d_pred − d_true| [m]."""
    orientation_error: float
    """Wrapped |θ_pred − θ_true| [deg]."""


@dataclass(frozen=True)
class FrameMatch:
    matches: tuple[NodeMatch, ...]
    missed: tuple[int, ...]
    """Indices of true nodes no prediction matched."""
    false_positives: tuple[int, ...]
    """Indices of predicted nodes that matched no true node."""


def match_nodes(predicted: Sequence[TopologyNode], true: Sequence[TopologyNode],
                min_iou: float = 0.0) -> FrameMatch:
    """Hungarian matching on 1 − IoU; pairs with IoU <= ``min_iou`` are left unmatched."""
    if not predicted or not true:
        return FrameMatch((), tuple(range(len(true))), tuple(range(len(predicted))))
    iou = np.array([[box_iou(p.box, t.box) for t in true] for p in predicted])
    rows, cols = linear_sum_assignment(1.0 - iou)
    matches = []
    for r, c in zip(rows, cols, strict=True):
        if iou[r, c] <= min_iou:
            continue
        p, t = predicted[r], true[c]
        matches.append(NodeMatch(int(r), int(c), float(iou[r, c]), p.category == t.category,
                                 abs(p.distance - t.distance), angle_error(p.orientation, t.orientation)))
    matched_p = {m.predicted for m in matches}
    matched_t = {m.true for m in matches}
    return FrameMatch(tuple(matches), tuple(i for i in range(len(true)) if i not in matched_t),
                      tuple(i for i in range(len(predicted)) if i not in matched_p))


@dataclass
class DetectorMetrics:
    """Aggregated metrics of a detector over frames (module docstring); NaN where nothing was matched."""

    frames: int = 0
    true_objects: int = 0
    predicted_objects: int = 0
    matched: int = 0
    bbox_iou: float = math.nan
    category_error: float = math.nan
    distance_error: float = math.nan
    """Mean absolute distance error [m]."""
    orientation_error: float = math.nan
    """Mean absolute orientation error [deg]."""
    distance_error_rate: float = math.nan
    recall: float = math.nan
    precision: float = math.nan
    parse_errors: int = 0
    """Output lines that did not parse (each such line is a missed object at best)."""
    frames_with_parse_errors: int = 0
    distance_threshold: float = DISTANCE_THRESHOLD
    """Threshold [m] of the distance-error rate."""

    def to_dict(self) -> dict:
        return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in asdict(self).items()}


@dataclass
class MetricsAccumulator:
    """Adds frames one by one; :meth:`result` gives the :class:`DetectorMetrics`."""

    distance_threshold: float = DISTANCE_THRESHOLD
    min_iou: float = 0.0
    _matches: list[NodeMatch] = field(default_factory=list)
    _frames: int = 0
    _true: int = 0
    _pred: int = 0
    _parse_errors: int = 0
    _bad_frames: int = 0

    def add(self, predicted: TopologyGraph, true: TopologyGraph, parse_errors: int = 0) -> FrameMatch:
        frame = match_nodes(predicted.nodes, true.nodes, self.min_iou)
        self._matches.extend(frame.matches)
        self._frames += 1
        self._true += len(true.nodes)
        self._pred += len(predicted.nodes)
        self._parse_errors += parse_errors
        self._bad_frames += parse_errors > 0
        return frame

    def result(self) -> DetectorMetrics:
        m = self._matches
        n = len(m)

        def mean(values: list[float]) -> float:
            return float(np.mean(values)) if values else math.nan

        return DetectorMetrics(
            frames=self._frames, true_objects=self._true, predicted_objects=self._pred, matched=n,
            bbox_iou=mean([x.iou for x in m]),
            category_error=mean([0.0 if x.category_ok else 1.0 for x in m]),
            distance_error=mean([x.distance_error for x in m]),
            orientation_error=mean([x.orientation_error for x in m]),
            distance_error_rate=mean([1.0 if x.distance_error > self.distance_threshold else 0.0 for x in m]),
            recall=n / self._true if self._true else math.nan,
            precision=n / self._pred if self._pred else math.nan,
            parse_errors=self._parse_errors, frames_with_parse_errors=self._bad_frames,
            distance_threshold=self.distance_threshold,
        )
