"""A scripted OpenAI-compatible chat-completions server on 127.0.0.1 for the backend tests."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import pytest
from fake_openai_server import FakeServer, Step


@pytest.fixture
def fake_server() -> Iterator[FakeServer]:
    holder: dict[str, FakeServer] = {}
    lock = threading.Lock()

    class Handler(BaseHTTPRequestHandler):
        def log_message(self, *args: object) -> None:  # keep test output quiet
            pass

        def do_POST(self) -> None:  # noqa: N802 (http.server API)
            server = holder["server"]
            length = int(self.headers.get("Content-Length", 0))
            payload = json.loads(self.rfile.read(length) or b"{}")
            with lock:
                server.requests.append(payload)
                server.auth_headers.append(self.headers.get("Authorization", ""))
                step = server.script.pop(0) if server.script else Step(status=500, body={"error": {
                    "message": "script exhausted", "type": "server_error"}})
            if self.path != "/v1/chat/completions":
                step = Step(status=404, body={"error": {"message": f"no route {self.path}"}})
            if step.delay_s:
                time.sleep(step.delay_s)
            data = (step.body if isinstance(step.body, str) else json.dumps(step.body)).encode()
            try:
                self.send_response(step.status)
                self.send_header("Content-Type", "application/json")
                self.send_header("Content-Length", str(len(data)))
                for key, value in step.headers.items():
                    self.send_header(key, value)
                self.end_headers()
                self.wfile.write(data)
            except (BrokenPipeError, ConnectionResetError):
                pass  # the client gave up (timeout test)

    httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    httpd.daemon_threads = True
    thread = threading.Thread(target=httpd.serve_forever, kwargs={"poll_interval": 0.02}, daemon=True)
    thread.start()
    holder["server"] = FakeServer(f"http://127.0.0.1:{httpd.server_address[1]}/v1", [])
    try:
        yield holder["server"]
    finally:
        httpd.shutdown()
        httpd.server_close()
