"""Pieces of a scripted OpenAI-compatible chat-completions server (the fixture is in conftest.py)."""

from __future__ import annotations

from dataclasses import dataclass, field


def completion(content: str | None, model: str = "test-model") -> dict:
    return {"id": "chatcmpl-test", "object": "chat.completion", "created": 0, "model": model,
            "choices": [{"index": 0, "message": {"role": "assistant", "content": content},
                         "finish_reason": "stop"}],
            "usage": {"prompt_tokens": 120, "completion_tokens": 30, "total_tokens": 150}}


@dataclass
class Step:
    """One scripted reply: HTTP status, JSON body (or raw text), headers, and a delay before answering."""

    status: int = 200
    body: dict | str | None = None
    headers: dict[str, str] = field(default_factory=dict)
    delay_s: float = 0.0


@dataclass
class FakeServer:
    base_url: str
    script: list[Step]
    requests: list[dict] = field(default_factory=list)
    auth_headers: list[str] = field(default_factory=list)

    def answer(self, *contents: str | None) -> None:
        self.script.extend(Step(body=completion(c)) for c in contents)


