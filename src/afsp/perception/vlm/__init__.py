"""The VLM topology detector pipeline: front-camera renderer (``[render]`` extra: panda3d), dataset builder,
two-stage fine-tuning, evaluation with the paper's metrics, and the inference detector (``[vlm]`` extra:
torch, transformers; peft for ``--lora``).

Importing this package needs neither extra; the modules that do import torch, transformers or panda3d
lazily and fail with a one-line message naming the extra.
"""

from afsp.perception.vlm.metrics import (
    DISTANCE_THRESHOLD,
    DetectorMetrics,
    FrameMatch,
    MetricsAccumulator,
    NodeMatch,
    box_iou,
    match_nodes,
)
from afsp.perception.vlm.prompts import QUESTION

__all__ = [
    "DISTANCE_THRESHOLD", "DetectorMetrics", "FrameMatch", "MetricsAccumulator", "NodeMatch", "QUESTION",
    "box_iou", "make_detector", "match_nodes",
]


def make_detector(spec: str, **options):  # noqa: ANN003, ANN201 - see inference.make_detector
    """``oracle`` or ``vlm:PATH`` → a detector with ``detect(objects, ego)``; see
    :func:`afsp.perception.vlm.inference.make_detector`."""
    from afsp.perception.vlm.inference import make_detector as _make

    return _make(spec, **options)
