"""The VLM topology detector pipeline: front-camera renderer (``[render]`` extra: panda3d), dataset builder,
two-stage fine-tuning, evaluation with the paper's metrics, and the inference detector (``[vlm]`` extra:
torch, transformers; peft for ``--lora``).

Importing this package needs neither extra; the modules that do import torch, transformers or panda3d
lazily and fail with a one-line message naming the extra.
"""

from afsp.perception.detector import make_detector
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



