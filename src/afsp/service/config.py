"""The service's configuration and its safety rules.

A bearer token is optional on a loopback host and required on any other (:meth:`ServiceConfig.check`), so a
service that other machines can reach never answers unauthenticated. The token is read from an environment
variable or a file — never from a command-line value, which other users can read in the process list — and it
is kept out of ``repr`` and out of every log line.
"""

from __future__ import annotations

import ipaddress
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

DEFAULT_PORT = 8765
TOKEN_ENV = "AFSP_SERVICE_TOKEN"
"""Environment variable that holds the bearer token (``afsp serve`` and the vehicle-side client)."""
MIN_TOKEN_CHARS = 16
DEFAULT_MAX_BODY_BYTES = 256 * 1024
"""Largest request body [bytes]; a topology of 200 objects is about 20 KB of JSON."""
DEFAULT_MAX_CONCURRENCY = 64
"""Requests served at once; one more is answered 503 at once instead of queueing without bound."""
DEFAULT_MAX_PER_CLIENT = 32
"""Requests one client address may have open at once (sending its body or in flight); more: 429 at once. Half
the global bound, so one address can never take every slot."""
DEFAULT_BODY_TIMEOUT_S = 10.0
"""Time a client has to send its whole body once the headers are in [s]; later: 408 and the connection closes.
A vehicle's largest body (a topology of 200 objects, ~20 KB) takes milliseconds even on a slow link."""
DEFAULT_COMPUTE_WORKERS = 4
"""Threads that run decisions, plans and refinements; requests beyond them wait (inside their budget)."""
DEFAULT_COMPUTE_BUDGET_S = 20.0
"""Wall time one request may take from admission to its answer, waiting for a worker included [s]; over it:
503 ``over_budget``. The size limits of :mod:`afsp.service.models` keep honest requests far below it (a
2000-row plan takes well under a second)."""


def is_loopback(host: str) -> bool:
    """Whether ``host`` names this machine only (127.0.0.0/8, ::1 or localhost)."""
    if host.strip().lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def read_token(token_file: Path | None = None, env: str = TOKEN_ENV) -> str | None:
    """The token from ``token_file`` (first line), else from ``$env``; None when neither is set."""
    if token_file is not None:
        try:
            text = token_file.read_text(encoding="utf-8").strip()
        except OSError as exc:
            raise ValueError(f"--token-file: cannot read {token_file}: {exc.strerror}") from None
        if not text:
            raise ValueError(f"--token-file: {token_file} is empty; expected the bearer token on its first line")
        return text.splitlines()[0].strip()
    value = os.environ.get(env, "").strip()
    return value or None


@dataclass(frozen=True)
class ServiceConfig:
    """How one service process runs (see ``afsp serve --help``)."""

    host: str = "127.0.0.1"
    port: int = DEFAULT_PORT
    token: str | None = field(default=None, repr=False)
    """Bearer token; None: no authentication (loopback only)."""
    memory: Path | None = None
    """Shared refinement memory (SQLite); None: refine without memory (nothing saved)."""
    decider: str = "rules"
    decider_options: dict = field(default_factory=dict, hash=False)
    refiner: str = "rules"
    max_body_bytes: int = DEFAULT_MAX_BODY_BYTES
    max_concurrency: int = DEFAULT_MAX_CONCURRENCY
    max_per_client: int = DEFAULT_MAX_PER_CLIENT
    body_timeout_s: float = DEFAULT_BODY_TIMEOUT_S
    compute_workers: int = DEFAULT_COMPUTE_WORKERS
    compute_budget_s: float = DEFAULT_COMPUTE_BUDGET_S
    access_log: bool = False

    def check(self) -> ServiceConfig:
        """Refuse unsafe or impossible settings with a one-line error naming the option."""
        if not is_loopback(self.host) and not self.token:
            raise ValueError(f"--host {self.host}: a host other than loopback needs a bearer token; set "
                             f"${TOKEN_ENV} or pass --token-file FILE")
        if self.token is not None and len(self.token) < MIN_TOKEN_CHARS:
            raise ValueError(f"token: expected at least {MIN_TOKEN_CHARS} characters (e.g. from "
                             "'python -c \"import secrets; print(secrets.token_urlsafe(32))\"')")
        if self.token is not None and any(c.isspace() for c in self.token):
            raise ValueError("token: expected no whitespace")
        if not 0 <= self.port <= 65535:
            raise ValueError(f"--port: expected 0..65535, got {self.port}")
        if self.max_body_bytes < 1024:
            raise ValueError(f"--max-body: expected at least 1024 bytes, got {self.max_body_bytes}")
        if self.max_concurrency < 1:
            raise ValueError(f"--max-concurrency: expected at least 1, got {self.max_concurrency}")
        if self.max_per_client < 1:
            raise ValueError(f"--max-per-client: expected at least 1, got {self.max_per_client}")
        for option, value in (("--body-timeout", self.body_timeout_s), ("--compute-budget", self.compute_budget_s)):
            if not (math.isfinite(value) and 0.0 < value <= 3600.0):
                raise ValueError(f"{option}: expected seconds in (0, 3600], got {value:g}")
        if not 1 <= self.compute_workers <= 256:
            raise ValueError(f"--compute-workers: expected 1..256, got {self.compute_workers}")
        if self.refiner not in ("rules", "llm"):
            raise ValueError(f"--refiner: expected rules or llm, got {self.refiner!r}")
        return self
