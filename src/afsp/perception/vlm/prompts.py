"""The one question the topology detector is asked, and the chat messages built around it.

Messages follow the transformers chat-template convention of Qwen2-VL, Qwen2.5-VL and InternVL (``-hf``):
a list of ``{"role", "content"}`` with content parts ``{"type": "image"}`` and ``{"type": "text", "text"}``.
"""

from __future__ import annotations

from typing import Any

QUESTION = (
    "List every object visible in this front-camera image, one per line, as "
    "<ref>category</ref><box>[[x1, y1, x2, y2]]</box> distance: D.D m, orientation: A.A deg "
    "(box in 0-1000 image coordinates; distance and bearing of the object centre from the ego centre, "
    "bearing positive to the left). Write nothing else; write an empty answer when there is no object."
)
"""The user turn's text; the assistant's answer is the topology text form of :mod:`afsp.perception.topology`."""


def user_message(image: str | None = None) -> dict[str, Any]:
    """The user turn: the image (optionally named by a path relative to the dataset) and the question."""
    image_part: dict[str, Any] = {"type": "image"}
    if image is not None:
        image_part["image"] = image
    return {"role": "user", "content": [image_part, {"type": "text", "text": QUESTION}]}


def assistant_message(answer: str) -> dict[str, Any]:
    return {"role": "assistant", "content": [{"type": "text", "text": answer}]}


def conversation(image: str | None, answer: str) -> list[dict[str, Any]]:
    """A training conversation: user (image + question), assistant (the serialised topology)."""
    return [user_message(image), assistant_message(answer)]


def strip_image_paths(messages: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The messages with image parts reduced to ``{"type": "image"}`` (images go to the processor separately)."""
    out = []
    for message in messages:
        content = message["content"]
        if isinstance(content, list):
            content = [{"type": "image"} if part.get("type") == "image" else part for part in content]
        out.append({"role": message["role"], "content": content})
    return out
