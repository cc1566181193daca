"""Replays the attacks of issue #17 against this checkout and prints what each one gets (JSON on stdout).

    PYTHONPATH=src python benchmarks/probe_hostile.py

Everything runs on 127.0.0.1 (a real ``afsp serve`` in a child process) and in temporary folders.
"""

from __future__ import annotations

import json
import socket
import tempfile
import time
from pathlib import Path

import httpx
import yaml

from afsp.decision import DecisionRequest
from afsp.scenario import ScenarioError, builtin_yaml, load_scenario
from afsp.service import ServiceProcess

REQUEST = DecisionRequest.from_scenario(load_scenario("paper-s1")).model_dump(mode="json")


def _timed(func):
    started = time.perf_counter()
    value = func()
    return value, round(1e3 * (time.perf_counter() - started), 1)


def service_probes(service: ServiceProcess) -> dict:
    out: dict = {}
    client = httpx.Client(base_url=service.url, timeout=60)
    for label, content in [("lanes=1e6", json.dumps({**REQUEST, "lanes": 10**6})),
                           ("lanes=1e9", json.dumps({**REQUEST, "lanes": 10**9})),
                           ("lanes=4400 digits", json.dumps(REQUEST).replace('"lanes": 3', '"lanes": ' + "9" * 4400)),
                           ("plan goal_distance=1e6", json.dumps({"request": {**REQUEST, "goal_distance": 1e6}}))]:
        path = "/v1/plan" if label.startswith("plan") else "/v1/decide"
        response, ms = _timed(lambda: client.post(path, content=content,  # noqa: B023
                                                  headers={"content-type": "application/json"}))
        health, health_ms = _timed(lambda: client.get("/v1/health"))
        out[label] = {"status": response.status_code, "ms": ms, "message": response.json()["error"]["message"],
                      "health_after": health.status_code, "health_ms": health_ms}
    slow = []
    for _ in range(70):
        sock = socket.create_connection(("127.0.0.1", service.port), timeout=60)
        sock.sendall(b"POST /v1/decide HTTP/1.1\r\nHost: x\r\nContent-Type: application/json\r\n"
                     b"Content-Length: 100000\r\n\r\n" + b'{"lanes": 3')
        slow.append(sock)
    other = httpx.Client(base_url=service.url, timeout=60, transport=httpx.HTTPTransport(local_address="127.0.0.2"))
    health, health_ms = _timed(lambda: other.get("/v1/health"))
    decided, decide_ms = _timed(lambda: other.post("/v1/decide", json=REQUEST))
    statuses = []
    for sock in slow:
        data = b""
        while b"\r\n" not in data:
            chunk = sock.recv(4096)
            if not chunk:
                break
            data += chunk
        statuses.append(int(data.split()[1]) if data else 0)
        sock.close()
    out["70 slow uploads"] = {"other_client_health": health.status_code, "health_ms": health_ms,
                              "other_client_decide": decided.status_code, "decide_ms": decide_ms,
                              "slow_answers": {str(s): statuses.count(s) for s in sorted(set(statuses))}}
    return out


def loader_probes(folder: Path) -> dict:
    out: dict = {}
    bomb = "a0: &a0 [" + ", ".join(["lol"] * 9) + "]\n" + "".join(
        f"a{n}: &a{n} [" + ", ".join([f"*a{n - 1}"] * 9) + "]\n" for n in range(1, 9))
    base = builtin_yaml("paper-s1")
    cases = {f"alias bomb ({len(bomb)} bytes)": bomb, "nesting 5000": "a: " + "[" * 5000 + "]" * 5000,
             "ego.heading NaN": base.replace("ego: {lane: 1, x: 0.0", "ego: {lane: 1, heading: .nan, x: 0.0"),
             "road.length 1e9": base.replace("length: 110.0", "length: 1e9"),
             "cell_length 0.001": base.replace("cell_length: 3.0", "cell_length: 0.001"),
             "5000-digit goal.x": base.replace("x: 85.0", "x: " + "9" * 5000)}
    for label, text in cases.items():
        path = folder / "probe.yaml"
        path.write_text(text, encoding="utf-8")
        try:
            _, ms = _timed(lambda: load_scenario(path))  # noqa: B023
            out[label] = {"loaded": True, "ms": ms}
        except ScenarioError as exc:
            out[label] = {"loaded": False, "message": str(exc).split(": ", 1)[1][:100]}
    data = yaml.safe_load(base)
    data["obstacles"] = [dict(data["obstacles"][n % 7], x=float(n % 100)) for n in range(180)]
    text = yaml.safe_dump(data) + "# " + "x" * 60 + "\n"
    big = (text * (600_000 // len(text) + 1))[:600_000]
    for name, loader in (("libyaml", yaml.CSafeLoader), ("pure Python", yaml.SafeLoader)):
        _, ms = _timed(lambda: list(yaml.parse(big, Loader=loader)))  # noqa: B023
        out[f"parse 0.6 MB ({name})"] = {"ms": ms}
    return out


def main() -> None:
    with tempfile.TemporaryDirectory(prefix="afsp-probe-") as tmp:
        with ServiceProcess(memory=Path(tmp) / "m.sqlite", max_concurrency=64) as service:
            result = {"service": service_probes(service)}
        result["loader"] = loader_probes(Path(tmp))
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
