"""The VLM topology detector: camera frame → generated text → topology graph through the shared parser.

Malformed output never raises: every line that :func:`~afsp.perception.topology.parse_line` rejects is
dropped (the object it meant is missed) and counted as a parse error; the well-formed lines are kept.

:func:`afsp.perception.detector.make_detector` chooses a detector from a spec string (``vlm:PATH`` builds a
:class:`VlmDetector`). All kinds answer ``detect(objects, ego) -> TopologyGraph``; the VLM one renders the
ego's camera frame from the scene first (the simulator's ground truth is used only to draw the frame).
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from PIL import Image

from afsp.perception.camera import Camera
from afsp.perception.topology import TopologyGraph, TopologyParseError, parse_line
from afsp.perception.vlm.model_io import LoadedModel, load_checkpoint
from afsp.perception.vlm.prompts import QUESTION, user_message
from afsp.scenario.model import Road
from afsp.scenario.state import ObjectState, VehicleState

log = logging.getLogger(__name__)

MAX_NEW_TOKENS = 512
"""Generation budget [tokens]: a line is about 30 tokens, so room for about 15 objects."""
REMOTE_IMAGE_SIZE = 448
"""Input size [px] of the original InternVL2 vision tower (one tile, no dynamic tiling)."""
_IMAGENET_MEAN = (0.485, 0.456, 0.406)
_IMAGENET_STD = (0.229, 0.224, 0.225)


def parse_lenient(text: str) -> tuple[TopologyGraph, list[str]]:
    """The graph of the well-formed lines of ``text`` and the reasons the other lines were rejected.

    Blank lines and surrounding whitespace are ignored; an empty answer is a valid graph with no objects.
    """
    nodes, errors = [], []
    lines = [line.strip() for line in text.strip().split("\n")]
    for number, line in enumerate(lines, start=1):
        if not line:
            continue
        try:
            nodes.append(parse_line(line, number))
        except (TopologyParseError, ValueError) as exc:
            errors.append(str(exc).splitlines()[0])
    return TopologyGraph(nodes=tuple(nodes)), errors


@dataclass(frozen=True)
class VlmDetection:
    """What one frame gave: the graph, the raw text, the rejected lines and the generation time [s]."""

    graph: TopologyGraph
    text: str
    parse_errors: tuple[str, ...]
    latency_s: float


class VlmDetector:
    """A fine-tuned VLM as topology detector (module docstring). Counts frames and parse errors."""

    def __init__(self, model: str | Path | LoadedModel, *, camera: Camera | None = None, road: Road | None = None,
                 renderer: str = "auto", max_new_tokens: int = MAX_NEW_TOKENS, trust_remote_code: bool = False,
                 allow_download: bool = False, device: str | None = None) -> None:
        self.loaded = model if isinstance(model, LoadedModel) else load_checkpoint(
            model, trust_remote_code=trust_remote_code, allow_download=allow_download, device=device)
        self.camera = camera or Camera()
        self.road = road
        self.renderer_kind = renderer
        self.max_new_tokens = max_new_tokens
        self._renderer: Any = None
        self.frames = 0
        self.parse_errors = 0
        """Total rejected output lines so far."""
        self.frames_with_parse_errors = 0

    @property
    def device(self) -> Any:
        return next(self.loaded.model.parameters()).device

    def set_road(self, road: Road | None) -> None:
        """The road drawn under the objects in the frames that :meth:`detect` renders."""
        self.road = road

    def generate(self, images: Sequence[Image.Image]) -> list[str]:
        """The model's answers (decoded, special tokens removed) to the detector question, one per image."""
        import torch

        if self.loaded.remote_code:
            return [self._generate_remote(image) for image in images]
        processor = self.loaded.processor
        processor.tokenizer.padding_side = "left"  # generation continues every row from its last token
        prompt = processor.apply_chat_template([user_message()], add_generation_prompt=True, tokenize=False)
        inputs = processor(text=[prompt] * len(images), images=[im.convert("RGB") for im in images],
                           return_tensors="pt", padding=True).to(self.device)
        model = self.loaded.model
        with torch.inference_mode():
            output = model.generate(**inputs, max_new_tokens=self.max_new_tokens, do_sample=False,
                                    pad_token_id=processor.tokenizer.pad_token_id)
        new_tokens = output[:, inputs["input_ids"].shape[1]:]
        return processor.tokenizer.batch_decode(new_tokens, skip_special_tokens=True)

    def _generate_remote(self, image: Image.Image) -> str:
        """The original InternVL2 ``chat`` API, one 448 × 448 tile, bicubic and ImageNet-normalised as its own
        preprocessing does (tested against a stand-in with that API; the real remote code is not run here)."""
        import numpy as np
        import torch

        model = self.loaded.model
        tile = image.convert("RGB").resize((REMOTE_IMAGE_SIZE, REMOTE_IMAGE_SIZE), Image.Resampling.BICUBIC)
        pixels = np.asarray(tile, dtype=np.float32)
        pixels = (pixels / 255.0 - np.array(_IMAGENET_MEAN)) / np.array(_IMAGENET_STD)
        tensor = torch.from_numpy(pixels.transpose(2, 0, 1)).unsqueeze(0).to(self.device, model.dtype)
        config = {"max_new_tokens": self.max_new_tokens, "do_sample": False}
        return str(model.chat(self.loaded.tokenizer, tensor, "<image>\n" + QUESTION, config))

    def detect_images(self, images: Sequence[Image.Image]) -> list[VlmDetection]:
        """Detections of a batch of frames (one generate call)."""
        start = time.perf_counter()
        texts = self.generate(images)
        latency = (time.perf_counter() - start) / max(1, len(images))
        results = []
        for text in texts:
            graph, errors = parse_lenient(text)
            self.frames += 1
            self.parse_errors += len(errors)
            self.frames_with_parse_errors += bool(errors)
            if errors:
                log.debug("VLM output: %d malformed line(s), first: %s", len(errors), errors[0])
            results.append(VlmDetection(graph, text, tuple(errors), latency))
        return results

    def detect_image(self, image: Image.Image) -> VlmDetection:
        return self.detect_images([image])[0]

    def render(self, objects: Sequence[ObjectState], ego: VehicleState) -> Image.Image:
        """The camera frame of a scene, with the renderer chosen at construction (opened on first use)."""
        if self._renderer is None:
            from afsp.perception.vlm.renderer import make_renderer

            self._renderer = make_renderer(self.renderer_kind, self.camera)
        return self._renderer.render(objects, ego, self.road)

    def detect(self, objects: Sequence[ObjectState], ego: VehicleState) -> TopologyGraph:
        """The :class:`~afsp.perception.detector.Detector` interface: render the frame, then read it."""
        return self.detect_image(self.render(objects, ego)).graph

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
