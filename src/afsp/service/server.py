"""Running the service: in the foreground (``afsp serve``), in a background thread (tests, ``afsp bench serve``)
or in a child process (the load test, so the load generator does not share the service's interpreter)."""

from __future__ import annotations

import json
import logging
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import IO

import uvicorn

from afsp.service.app import create_app
from afsp.service.config import TOKEN_ENV, ServiceConfig


def bind(host: str, port: int) -> socket.socket:
    """A listening TCP socket on ``host:port`` (port 0: a free one)."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
    except OSError as exc:
        sock.close()
        raise ValueError(f"--port {port}: cannot listen on {host}:{port} ({exc.strerror})") from None
    sock.listen(1024)
    sock.set_inheritable(True)
    return sock


KEEP_ALIVE_S = 5
"""An idle keep-alive connection is closed after this long [s]."""
GRACEFUL_SHUTDOWN_S = 5
"""On shutdown, requests still open after this long [s] are cut off: a stuck client cannot hold the exit."""
MAX_HEADER_BYTES = 64 * 1024
"""Largest request head (request line and headers) the h11 parser buffers [bytes]."""


def _uvicorn_config(config: ServiceConfig, app: object | None = None) -> uvicorn.Config:
    # log_config=None: uvicorn's records go through the afsp/root logging set up by the CLI (stderr, one format)
    # instead of uvicorn's own stdout handlers.
    settings = uvicorn.Config(app or create_app(config), log_level="warning", log_config=None,
                              access_log=config.access_log, timeout_keep_alive=KEEP_ALIVE_S,
                              timeout_graceful_shutdown=GRACEFUL_SHUTDOWN_S,
                              h11_max_incomplete_event_size=MAX_HEADER_BYTES, backlog=1024, lifespan="on")
    # No limit_concurrency: uvicorn would count connections still sending their body and answer 503 to
    # everyone once slow senders fill it — the lock-out the gate's per-client bound and body timeout prevent.
    if config.access_log:
        # uvicorn logs request lines at INFO; the service's warning level would drop every one of them.
        logging.getLogger("uvicorn.access").setLevel(logging.INFO)
    return settings


def serve(config: ServiceConfig) -> None:
    """Serve in the foreground until interrupted."""
    config.check()
    sock = bind(config.host, config.port)
    host, port = sock.getsockname()[:2]
    # The start-up line is what the user waits for, not a warning: stderr, whatever the log level.
    print(f"afsp service on http://{host}:{port}/v1 (auth {'on' if config.token else 'off'}, memory "
          f"{config.memory or 'none'}, decider {config.decider})", file=sys.stderr, flush=True)
    uvicorn.Server(_uvicorn_config(config)).run(sockets=[sock])


class ServiceThread:
    """The service in a background thread on ``127.0.0.1`` and a free port; use as a context manager."""

    def __init__(self, config: ServiceConfig | None = None, app: object | None = None) -> None:
        config = config or ServiceConfig()
        self.config = ServiceConfig(**{**config.__dict__, "port": 0}) if config.port != 0 else config
        self.config.check()
        self._sock = bind(self.config.host, 0)
        self.port = int(self._sock.getsockname()[1])
        self.app = app or create_app(self.config)
        self._server = uvicorn.Server(_uvicorn_config(self.config, self.app))
        self._thread = threading.Thread(target=self._server.run, kwargs={"sockets": [self._sock]},
                                        name="afsp-service", daemon=True)

    @property
    def url(self) -> str:
        return f"http://{self.config.host}:{self.port}"

    def start(self, timeout_s: float = 10.0) -> ServiceThread:
        self._thread.start()
        deadline = time.monotonic() + timeout_s
        while not self._server.started:
            if not self._thread.is_alive() or time.monotonic() > deadline:
                raise RuntimeError("the service did not start")
            time.sleep(0.01)
        return self

    def stop(self) -> None:
        self._server.should_exit = True
        self._thread.join(timeout=10.0)
        self._sock.close()

    def __enter__(self) -> ServiceThread:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


class ServiceProcess:
    """The service in a child process (``python -m afsp.service``) on ``127.0.0.1`` and a free port; use as a
    context manager."""

    def __init__(self, memory: Path | None = None, token: str | None = None, decider: str = "rules",
                 max_concurrency: int | None = None, max_per_client: int | None = None, **settings: object) -> None:
        """``settings``: more :class:`ServiceConfig` fields (e.g. ``body_timeout_s``, ``access_log``)."""
        probe = bind("127.0.0.1", 0)
        self.port = int(probe.getsockname()[1])
        probe.close()
        fields: dict = {"host": "127.0.0.1", "port": self.port, "decider": decider,
                        "memory": str(memory) if memory is not None else None}
        if max_concurrency is not None:
            fields["max_concurrency"] = max_concurrency
        if max_per_client is not None:
            fields["max_per_client"] = max_per_client
        fields.update(settings)
        args = [sys.executable, "-m", "afsp.service"]
        env = dict(os.environ)
        env["AFSP_SERVICE_CONFIG"] = json.dumps(fields)
        env.pop(TOKEN_ENV, None)
        if token:
            env[TOKEN_ENV] = token  # the environment, not argv: argv is visible to every user
        self._args, self._env = args, env
        self._proc: subprocess.Popen | None = None
        self._log: IO[bytes] | None = None

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def start(self, timeout_s: float = 30.0) -> ServiceProcess:
        import httpx

        # A file, not a pipe: nobody reads the child's log while it runs, and a full pipe would stop it.
        self._log = tempfile.TemporaryFile()
        self._proc = subprocess.Popen(self._args, env=self._env, stdout=subprocess.DEVNULL, stderr=self._log)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self._proc.poll() is not None:
                self._log.seek(0)
                err = self._log.read().decode(errors="replace").strip()
                raise RuntimeError(f"the service exited at start: {err.splitlines()[-1] if err else '?'}")
            try:
                if httpx.get(f"{self.url}/v1/health", timeout=1.0).status_code == 200:
                    return self
            except httpx.HTTPError:
                pass
            time.sleep(0.1)
        self.stop()
        raise RuntimeError(f"the service did not answer on {self.url} within {timeout_s:g} s")

    def log_text(self) -> str:
        """What the service has logged so far (its stderr)."""
        if self._log is None:
            return ""
        self._log.flush()
        self._log.seek(0)
        return self._log.read().decode(errors="replace")

    def stop(self) -> None:
        if self._proc is not None and self._proc.poll() is None:
            self._proc.terminate()
            try:
                self._proc.wait(timeout=10.0)
            except subprocess.TimeoutExpired:
                self._proc.kill()
                self._proc.wait()
        if self._log is not None:
            self._log.close()
            self._log = None

    def __enter__(self) -> ServiceProcess:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
