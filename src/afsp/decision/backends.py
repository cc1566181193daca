"""Chat backends: an OpenAI-compatible server through the OpenAI Python SDK, and a record/replay cassette.

A backend only moves messages and answers; prompting, parsing, repair and fallback live in
:mod:`afsp.decision.llm`. Transport failures surface as :class:`BackendError` with a one-line message that
never contains the API key.

Configuration of the OpenAI backend: ``base_url`` (else ``$OPENAI_BASE_URL``, else the SDK's default),
``model``, ``api_key_env`` (the name of the environment variable holding the key, default
``OPENAI_API_KEY``), ``timeout_s``, ``max_retries`` (the SDK retries timeouts, 429 and 5xx with backoff),
``json_mode`` (``response_format={"type": "json_object"}``; switched off for the rest of the session when the
server rejects it).

The cassette is a JSON-lines file; each line is one answer keyed by the SHA-256 of model, messages, JSON mode
and sample index. Record mode wraps another backend and appends what it answers; replay mode answers from the
file only and raises :class:`CassetteMiss` (or, with ``on_miss="fallback"``, a :class:`BackendError`, which
makes the decision maker fall back to the rules) when a prompt is not in it.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Protocol

from afsp.decision.request import TokenUsage

log = logging.getLogger(__name__)

DEFAULT_MODEL = "deepseek-chat"
"""The model asked when none is configured: DeepSeek-V3 through DeepSeek's OpenAI-compatible API, as in the
paper (set ``--base-url https://api.deepseek.com``)."""
CASSETTE_VERSION = 1

Message = dict[str, str]


class BackendError(RuntimeError):
    """The model could not be asked or did not answer (timeout, connection, HTTP error after retries)."""


class MalformedReply(BackendError):
    """The server answered, but not with a chat completion (a body that is not JSON, an HTML error page from a
    proxy, JSON of another shape): garbage, to be counted as an invalid answer."""


class CassetteMiss(ValueError):
    """A replay cassette has no answer for this prompt."""


@dataclass(frozen=True)
class ChatReply:
    text: str
    usage: TokenUsage = field(default_factory=TokenUsage)
    latency_s: float = 0.0
    """Time the model took [s]: measured live, or as recorded for a replayed answer."""
    model: str = ""
    replayed: bool = False


class ChatBackend(Protocol):
    name: str
    model: str

    def complete(self, messages: list[Message], *, json_mode: bool = False, sample: int = 0,
                 timeout_s: float | None = None) -> ChatReply:
        """``timeout_s``: the most this one call may wait in all (retries included); None: the backend's own."""
        ...


def resolve_base_url(base_url: str | None) -> str | None:
    """The server to talk to: the given URL, else ``$OPENAI_BASE_URL`` (as the SDK reads it), else the SDK's."""
    return base_url or os.environ.get("OPENAI_BASE_URL") or None


def openai_client(base_url: str | None, api_key_env: str, timeout_s: float, max_retries: int,
                  *, key_required_for_default_server: bool = False) -> tuple[Any, str]:
    """An OpenAI SDK client for any compatible server, and the key it uses (for scrubbing it from errors).

    The key comes from the environment variable ``api_key_env`` only. Local servers (vLLM, llama.cpp, Ollama)
    accept any key but the SDK insists on one, so a placeholder is sent when the variable is unset; with
    ``key_required_for_default_server`` that is refused when no base URL points at such a server.
    """
    import openai

    url = resolve_base_url(base_url)
    key = os.environ.get(api_key_env)
    if not key:
        if key_required_for_default_server and url is None:
            raise ValueError(f"{api_key_env}: not set; set it or pass --base-url for a local OpenAI-compatible "
                             "server")
        log.warning("no API key in $%s; sending a placeholder", api_key_env)
        key = "not-set"
    return openai.OpenAI(base_url=url, api_key=key, timeout=timeout_s, max_retries=max_retries), key


class LazyOpenAIClient:
    """An :func:`openai_client` made on first use, once: the service calls one decider from several worker
    threads, and racing first calls would otherwise each build a client. The SDK client itself is safe to
    share between threads."""

    def __init__(self, base_url: str | None, api_key_env: str, timeout_s: float, max_retries: int,
                 *, key_required_for_default_server: bool = False) -> None:
        self._make = lambda: openai_client(base_url, api_key_env, timeout_s, max_retries,
                                           key_required_for_default_server=key_required_for_default_server)
        self._lock = threading.Lock()
        self._client: Any = None
        self.key: str | None = None
        """The key in use once the client exists (for scrubbing it from error messages)."""

    def get(self) -> Any:
        with self._lock:
            if self._client is None:
                self._client, self.key = self._make()
            return self._client


@dataclass(frozen=True, kw_only=True)
class OpenAIEndpoint:
    """How to reach an OpenAI-compatible chat-completions server: what the decision backend and the refinement
    agent share (the key itself comes from the environment variable ``api_key_env``, never from here)."""

    model: str = DEFAULT_MODEL
    base_url: str | None = None
    """None: ``$OPENAI_BASE_URL``, else the SDK default (api.openai.com)."""
    api_key_env: str = "OPENAI_API_KEY"
    timeout_s: float = 30.0
    """Limit on one request [s]."""
    max_retries: int = 2
    """Further attempts after a failed or timed-out request."""
    temperature: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.timeout_s) and self.timeout_s > 0):
            raise ValueError(f"timeout: expected a positive number of seconds, got {self.timeout_s}")
        if not 0 <= self.max_retries <= 10:
            raise ValueError(f"retries: expected 0..10, got {self.max_retries}")
        if not self.model:
            raise ValueError("model: expected a model name, got an empty string")
        if not (math.isfinite(self.temperature) and 0.0 <= self.temperature <= 2.0):
            raise ValueError(f"temperature: expected 0..2, got {self.temperature}")

    def resolved_base_url(self) -> str | None:
        return resolve_base_url(self.base_url)


@dataclass(frozen=True, kw_only=True)
class OpenAIConfig(OpenAIEndpoint):
    """The decision backend's endpoint: the SDK retries ``max_retries`` times (timeouts, 429, 5xx)."""

    max_tokens: int = 800
    json_mode: bool = False


def _scrub(text: str, secret: str | None) -> str:
    text = " ".join(str(text).split())
    if secret:
        text = text.replace(secret, "***")
    return text[:300]


class OpenAIChat:
    """Chat completions through the OpenAI SDK against any compatible server (DeepSeek, vLLM, Ollama, ...)."""

    name = "openai"

    def __init__(self, config: OpenAIConfig | None = None) -> None:
        self.config = config or OpenAIConfig()
        self.model = self.config.model
        self._json_supported = True
        self._client = LazyOpenAIClient(self.config.base_url, self.config.api_key_env, self.config.timeout_s,
                                        self.config.max_retries)

    @property
    def base_url(self) -> str | None:
        return resolve_base_url(self.config.base_url)

    @property
    def _key(self) -> str | None:
        return self._client.key

    def complete(self, messages: list[Message], *, json_mode: bool = False, sample: int = 0,
                 timeout_s: float | None = None) -> ChatReply:
        import openai

        client = self._client.get()
        limit = self.config.timeout_s
        if timeout_s is not None:
            # A caller's deadline: one try that ends in time (the SDK's retries would each wait the full timeout).
            limit = max(min(limit, timeout_s), 1e-3)
            client = client.with_options(timeout=limit, max_retries=0)
        use_json = (json_mode or self.config.json_mode) and self._json_supported
        kwargs: dict[str, Any] = {"model": self.model, "messages": messages,
                                  "temperature": self.config.temperature,
                                  "max_tokens": self.config.max_tokens}
        if use_json:
            kwargs["response_format"] = {"type": "json_object"}
        started = time.perf_counter()
        try:
            try:
                response = client.chat.completions.create(**kwargs)
            except openai.BadRequestError as exc:
                if not use_json or "response_format" not in str(exc):
                    raise
                log.warning("server rejected JSON mode; asking without it from now on")
                self._json_supported = False
                kwargs.pop("response_format")
                response = client.chat.completions.create(**kwargs)
        except openai.APITimeoutError:
            why = ("the caller's deadline, no retries" if timeout_s is not None else
                   f"after {self.config.max_retries} retries")
            raise BackendError(f"model {self.model}: no answer within {limit:.3g} s ({why})") from None
        except openai.APIConnectionError as exc:
            raise BackendError(f"model {self.model}: connection failed: {_scrub(exc, self._key)}") from None
        except openai.APIStatusError as exc:
            raise BackendError(f"model {self.model}: HTTP {exc.status_code}: "
                               f"{_scrub(exc.message, self._key)}") from None
        except openai.APIResponseValidationError as exc:
            raise MalformedReply(f"model {self.model}: not a chat completion: {_scrub(exc, self._key)}") from None
        except openai.OpenAIError as exc:
            raise BackendError(f"model {self.model}: {type(exc).__name__}: "
                               f"{_scrub(exc, self._key)}") from None
        except ValueError as exc:  # the SDK decodes a 200 body that is not JSON with json.loads
            raise MalformedReply(f"model {self.model}: the answer is not JSON ({_scrub(exc, self._key)})") from None
        if isinstance(response, str | bytes) or not hasattr(response, "choices"):
            # A 200 whose content type is not JSON: the SDK hands back the body as it came.
            body = response if isinstance(response, str | bytes) else type(response).__name__
            raise MalformedReply(f"model {self.model}: not a chat completion: {_scrub(str(body)[:80], self._key)}")
        latency = time.perf_counter() - started
        text = ""
        choices = getattr(response, "choices", None) or []
        if choices and getattr(choices[0], "message", None) is not None:
            text = choices[0].message.content or ""
        usage = getattr(response, "usage", None)
        tokens = TokenUsage(prompt_tokens=getattr(usage, "prompt_tokens", 0) or 0,
                            completion_tokens=getattr(usage, "completion_tokens", 0) or 0,
                            total_tokens=getattr(usage, "total_tokens", 0) or 0) if usage else TokenUsage()
        return ChatReply(text=text, usage=tokens, latency_s=latency,
                         model=getattr(response, "model", None) or self.model)


def cassette_key(model: str, messages: list[Message], json_mode: bool, sample: int) -> str:
    """SHA-256 of what determines an answer: model, messages, JSON mode and the sample index."""
    payload = json.dumps({"model": model, "messages": messages, "json_mode": bool(json_mode),
                          "sample": sample}, ensure_ascii=False, sort_keys=True)
    return hashlib.sha256(payload.encode("utf-8")).hexdigest()


class ReplayChat:
    """Record answers of another backend into a JSON-lines cassette, or replay them offline."""

    name = "replay"

    def __init__(self, path: str | Path, *, mode: Literal["replay", "record"] = "replay",
                 inner: ChatBackend | None = None, model: str | None = None,
                 on_miss: Literal["error", "fallback"] = "error") -> None:
        if mode not in ("replay", "record"):
            raise ValueError(f"replay mode: expected 'replay' or 'record', got {mode!r}")
        if on_miss not in ("error", "fallback"):
            raise ValueError(f"on_miss: expected 'error' or 'fallback', got {on_miss!r}")
        if mode == "record" and inner is None:
            raise ValueError("replay record mode: needs a backend to record (e.g. openai)")
        self.path = Path(path)
        self.mode = mode
        self.inner = inner
        self.model = model or (inner.model if inner is not None else DEFAULT_MODEL)
        self.on_miss = on_miss
        self.entries: dict[str, dict] = {}
        # Recording appends from the service's worker threads; a line must never interleave with another.
        self._record_lock = threading.Lock()
        if self.path.exists():
            self._load()
        elif mode == "replay":
            raise FileNotFoundError(f"cassette {self.path}: no such file (record one with --record)")

    def _load(self) -> None:
        for number, line in enumerate(self.path.read_text(encoding="utf-8").splitlines(), start=1):
            if not line.strip():
                continue
            try:
                entry = json.loads(line)
                self.entries[entry["key"]] = entry
            except (json.JSONDecodeError, KeyError, TypeError):
                raise ValueError(f"cassette {self.path} line {number}: expected a JSON object "
                                 "with a 'key'") from None

    def complete(self, messages: list[Message], *, json_mode: bool = False, sample: int = 0,
                 timeout_s: float | None = None) -> ChatReply:
        key = cassette_key(self.model, messages, json_mode, sample)
        entry = self.entries.get(key)
        if entry is not None:
            return ChatReply(text=entry.get("answer", ""), usage=TokenUsage(**entry.get("usage", {})),
                             latency_s=float(entry.get("latency_s", 0.0)),
                             model=entry.get("model", self.model), replayed=True)
        if self.mode == "replay":
            message = (f"cassette {self.path}: no answer for model {self.model!r}, sample {sample}, "
                       f"prompt key {key[:12]} (record it with --record)")
            if self.on_miss == "fallback":
                raise BackendError(message)
            raise CassetteMiss(message)
        assert self.inner is not None
        reply = self.inner.complete(messages, json_mode=json_mode, sample=sample,
                                    **({"timeout_s": timeout_s} if timeout_s is not None else {}))
        entry = {"version": CASSETTE_VERSION, "key": key, "model": self.model, "sample": sample,
                 "json_mode": bool(json_mode), "answer": reply.text, "usage": reply.usage.model_dump(),
                 "latency_s": round(reply.latency_s, 6)}
        line = json.dumps(entry, ensure_ascii=False) + "\n"
        with self._record_lock:
            self.entries[key] = entry
            self.path.parent.mkdir(parents=True, exist_ok=True)
            with self.path.open("a", encoding="utf-8") as handle:
                handle.write(line)
        return reply
