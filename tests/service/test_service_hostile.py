"""Hostile load on the service: sizes that would be minutes of work, work that never ends, slow and oversized
uploads — against the app in a thread and against a real ``afsp serve`` over raw sockets on 127.0.0.1."""

from __future__ import annotations

import json
import socket
import threading
import time

import httpx
import pytest

from afsp.decision import DecisionRequest
from afsp.scenario import load_scenario
from afsp.service import Engine, ServiceConfig, ServiceProcess, ServiceThread, create_app

REQUEST = DecisionRequest.from_scenario(load_scenario("paper-s1")).model_dump(mode="json")
SCENARIO = load_scenario("paper-s1").model_dump(mode="json")
HOLD_S = 20.0
"""Longest a blocked engine call waits for its release (only reached when a test fails)."""
OTHER_CLIENT = "127.0.0.2"
"""A second client address: every 127/8 address reaches the loopback service."""


def _post(url: str, body: object, timeout: float = 30.0) -> httpx.Response:
    return httpx.post(url, json=body, timeout=timeout)


def _error(response: httpx.Response, status: int, *words: str) -> str:
    assert response.status_code == status, response.text
    message = response.json()["error"]["message"]
    assert "\n" not in message and "Traceback" not in response.text
    for word in words:
        assert word in message, message
    return message


class Held(Engine):
    """An engine whose decisions and plans wait until the test releases them."""

    def __init__(self) -> None:
        super().__init__()
        self.entered, self.release = threading.Event(), threading.Event()
        self.calls = 0

    def _hold(self) -> None:
        self.calls += 1
        self.entered.set()
        self.release.wait(HOLD_S)

    def decide(self, request):
        self._hold()
        return super().decide(request)

    def plan_body(self, body):
        self._hold()
        return super().plan_body(body)


def _in_background(func) -> tuple[threading.Thread, dict]:
    box: dict = {}
    thread = threading.Thread(target=lambda: box.setdefault("result", func()), daemon=True)
    thread.start()
    return thread, box


# ---- item 1: sizes, the event loop, the budget ---------------------------------------------------------------------

@pytest.mark.parametrize("field, value", [
    ("lanes", 10**6), ("lanes", 10**9), ("lanes", 0), ("ego_lane", 40), ("goal_lane", -1),
    ("lane_width", 1e6), ("lane_width", 0.01), ("goal_distance", 1e6), ("target_speed", 1e5),
    ("ego_offset", 1e9), ("ego_heading", 1e300), ("ego_length", 1e4), ("ego_width", 0.0), ("sample", 10**12),
    ("scene", "x" * 65),
])
def test_every_size_of_a_decision_request_is_bounded(service, field, value):
    _error(_post(f"{service.url}/v1/decide", {**REQUEST, field: value}), 422, field)


def test_a_number_of_thousands_of_digits_is_a_clean_error(service):
    content = json.dumps(REQUEST).replace('"lanes": 3', '"lanes": ' + "9" * 4400)
    response = httpx.post(f"{service.url}/v1/decide", content=content, headers={"content-type": "application/json"},
                          timeout=30)
    _error(response, 422, "JSON")
    assert httpx.get(f"{service.url}/v1/health", timeout=30).status_code == 200


@pytest.mark.parametrize("path, body", [
    ("/v1/plan", {"request": {**REQUEST, "goal_distance": 1e6}}),
    ("/v1/refine", {"request": {**REQUEST, "goal_distance": 1e6}}),
    ("/v1/slow", {"request": {**REQUEST, "goal_distance": 1e6}}),
    ("/v1/plan", {"scenario": {**SCENARIO, "road": {**SCENARIO["road"], "length": 9000.0},
                               "goal": {**SCENARIO["goal"], "x": 8000.0}}}),
])
def test_the_row_limit_holds_on_every_planning_path(service, path, body):
    _error(_post(f"{service.url}{path}", body), 422, "6000" if "request" in body else "2000 planner rows")


def test_too_many_objects_are_refused(service):
    nodes = [REQUEST["topology"]["nodes"][0]] * 201
    _error(_post(f"{service.url}/v1/decide", {**REQUEST, "topology": {"version": 1, "nodes": nodes}}), 422,
           "at most 200")


def test_the_event_loop_answers_while_every_worker_is_busy():
    engine = Held()
    config = ServiceConfig(compute_workers=1)
    with ServiceThread(config, app=create_app(config, engine=engine)) as running:
        worker, box = _in_background(lambda: _post(f"{running.url}/v1/decide", REQUEST))
        assert engine.entered.wait(HOLD_S)
        # Were the decision on the event loop, this would wait for it (and time out).
        health = httpx.get(f"{running.url}/v1/health", timeout=10)
        engine.release.set()
        worker.join(HOLD_S)
    assert health.status_code == 200
    assert box["result"].status_code == 200


def test_work_over_the_budget_is_a_503_and_a_queued_job_never_runs():
    engine = Held()
    config = ServiceConfig(compute_workers=1, compute_budget_s=0.5)
    with ServiceThread(config, app=create_app(config, engine=engine)) as running:
        first, first_box = _in_background(lambda: _post(f"{running.url}/v1/plan", {"scenario": SCENARIO}))
        assert engine.entered.wait(HOLD_S)
        queued = _post(f"{running.url}/v1/plan", {"scenario": SCENARIO})  # waits for the one worker
        first.join(HOLD_S)  # its budget ends while it is held
        engine.release.set()
        health = httpx.get(f"{running.url}/v1/health", timeout=10)
        after = _post(f"{running.url}/v1/decide", REQUEST)
    _error(first_box["result"], 503, "over_budget", "0.5 s")
    _error(queued, 503, "over_budget")
    assert first_box["result"].headers["retry-after"] == "1"
    assert health.status_code == 200 and after.status_code == 200
    assert engine.calls == 2  # the held plan and the decision after it; the queued plan was cancelled


# ---- items 2 and 11: slow and oversized uploads against a real afsp serve ------------------------------------------

MAX_CONCURRENCY, MAX_PER_CLIENT, BODY_TIMEOUT_S = 4, 8, 1.0


@pytest.fixture(scope="module")
def real_service(tmp_path_factory):
    with ServiceProcess(memory=tmp_path_factory.mktemp("memory") / "m.sqlite", max_concurrency=MAX_CONCURRENCY,
                        max_per_client=MAX_PER_CLIENT, body_timeout_s=BODY_TIMEOUT_S) as running:
        yield running


def _slow_upload(port: int, declared: int = 100_000, sent: bytes = b'{"lanes": 3') -> socket.socket:
    """Headers that promise ``declared`` bytes of body, then only ``sent`` of them."""
    sock = socket.create_connection(("127.0.0.1", port), timeout=30)
    sock.sendall(f"POST /v1/decide HTTP/1.1\r\nHost: 127.0.0.1\r\nContent-Type: application/json\r\n"
                 f"Content-Length: {declared}\r\n\r\n".encode() + sent)
    return sock


def _answer(sock: socket.socket) -> tuple[int, dict, bool]:
    """Status, JSON body and whether the server closed the connection afterwards."""
    data = b""
    while b"\r\n\r\n" not in data:
        chunk = sock.recv(65536)
        if not chunk:
            raise AssertionError(f"connection closed without an answer: {data!r}")
        data += chunk
    head, _, rest = data.partition(b"\r\n\r\n")
    length = int(next(line.split(b":")[1] for line in head.split(b"\r\n") if line.lower().startswith(
        b"content-length")))
    while len(rest) < length:
        rest += sock.recv(65536)
    closed = False
    try:
        closed = sock.recv(1) == b""
    except TimeoutError:
        pass
    sock.close()
    return int(head.split()[1]), json.loads(rest[:length]), closed


def _other_client() -> httpx.Client:
    return httpx.Client(transport=httpx.HTTPTransport(local_address=OTHER_CLIENT), timeout=30)


def test_slow_uploads_hold_no_in_flight_slot_and_are_cut_off(real_service):
    # More slow uploads than requests may be in flight, all within the per-client bound.
    slow = [_slow_upload(real_service.port) for _ in range(MAX_CONCURRENCY + 2)]
    with httpx.Client(timeout=30) as same_client:
        decided = same_client.post(f"{real_service.url}/v1/decide", json=REQUEST)
        health = same_client.get(f"{real_service.url}/v1/health")
    answers = [_answer(sock) for sock in slow]
    assert decided.status_code == 200 and health.status_code == 200
    assert {status for status, _, _ in answers} == {408}
    assert all(body["error"]["code"] == "body_timeout" for _, body, _ in answers)
    assert all(closed for _, _, closed in answers)


def test_seventy_slow_uploads_of_one_client_lock_nobody_else_out(real_service):
    slow = [_slow_upload(real_service.port) for _ in range(70)]
    with _other_client() as other:
        health = other.get(f"{real_service.url}/v1/health")
        decided = other.post(f"{real_service.url}/v1/decide", json=REQUEST)
    statuses = [_answer(sock)[0] for sock in slow]
    assert health.status_code == 200 and decided.status_code == 200
    assert set(statuses) <= {408, 429}
    # The first ones are read until the body timeout; the rest are over the per-client bound.
    assert statuses.count(408) >= MAX_PER_CLIENT and statuses.count(429) >= 1
    metrics = httpx.get(f"{real_service.url}/v1/metrics", timeout=30).json()["http"]
    assert metrics["rejected"]["too_many"] == statuses.count(429)


def test_an_oversized_declared_body_is_refused_before_it_is_sent(real_service):
    sock = _slow_upload(real_service.port, declared=10**9, sent=b"")
    status, body, closed = _answer(sock)
    assert status == 413 and body["error"]["code"] == "too_large" and closed


def test_an_oversized_streamed_body_is_refused(real_service):
    def chunks():
        for _ in range(100):
            yield b" " * 10_000

    response = httpx.post(f"{real_service.url}/v1/plan", content=chunks(),
                          headers={"content-type": "application/json"}, timeout=30)
    _error(response, 413, "262144 bytes")
    assert httpx.get(f"{real_service.url}/v1/health", timeout=30).status_code == 200


def test_access_log_logs_request_lines_without_the_token(tmp_path):
    token = "access-log-token-0123456789abcdef"
    with ServiceProcess(memory=tmp_path / "m.sqlite", token=token, access_log=True) as running:
        httpx.get(f"{running.url}/v1/metrics", headers={"authorization": f"Bearer {token}"}, timeout=30)
        for _ in range(100):  # the line is written just after the answer is sent
            log = running.log_text()
            if "/v1/metrics" in log:
                break
            time.sleep(0.1)
    assert '"GET /v1/metrics HTTP/1.1" 200' in log
    assert token not in log
