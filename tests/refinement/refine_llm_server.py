"""A scripted OpenAI-compatible chat-completions server on 127.0.0.1 for the refinement tests.

Each POST to /v1/chat/completions consumes one scripted :class:`Reply`: tool calls (name, raw JSON arguments)
and/or text, optionally after a delay (to make the client time out). Requests are recorded for assertions.
"""

from __future__ import annotations

import json
import threading
import time
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer


@dataclass
class Reply:
    calls: list[tuple[str, str]] = field(default_factory=list)
    text: str = ""
    delay_s: float = 0.0


def completion(reply: Reply, number: int) -> dict:
    message: dict = {"role": "assistant", "content": reply.text or None}
    if reply.calls:
        message["tool_calls"] = [{"id": f"call_{number}_{k}", "type": "function",
                                  "function": {"name": name, "arguments": arguments}}
                                 for k, (name, arguments) in enumerate(reply.calls)]
    return {"id": f"chatcmpl-{number}", "object": "chat.completion", "created": 0, "model": "scripted",
            "choices": [{"index": 0, "message": message,
                         "finish_reason": "tool_calls" if reply.calls else "stop"}],
            "usage": {"prompt_tokens": 1, "completion_tokens": 1, "total_tokens": 2}}


class ScriptedServer:
    def __init__(self, script: list[Reply]) -> None:
        self.script = list(script)
        self.requests: list[dict] = []
        self._lock = threading.Lock()
        owner = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, *args: object) -> None:
                pass

            def do_POST(self) -> None:  # noqa: N802 (http.server API)
                length = int(self.headers.get("Content-Length", 0))
                payload = json.loads(self.rfile.read(length) or b"{}")
                with owner._lock:
                    owner.requests.append(payload)
                    number = len(owner.requests)
                    reply = owner.script.pop(0) if owner.script else Reply(text="script exhausted")
                if reply.delay_s:
                    time.sleep(reply.delay_s)
                body = json.dumps(completion(reply, number)).encode()
                try:
                    self.send_response(200)
                    self.send_header("Content-Type", "application/json")
                    self.send_header("Content-Length", str(len(body)))
                    self.end_headers()
                    self.wfile.write(body)
                except OSError:  # the client gave up (timeout test)
                    pass

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.httpd.daemon_threads = True
        self.httpd.block_on_close = False
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.httpd.server_address[1]}/v1"

    def __enter__(self) -> ScriptedServer:
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()

    def tool_messages(self, request: int) -> list[dict]:
        return [m for m in self.requests[request]["messages"] if m.get("role") == "tool"]
