"""The openai backend against a local scripted server: every failure mode ends in a plan, counted."""

from __future__ import annotations

import json

import pytest
from fake_openai_server import Step, completion

from afsp.decision import DecisionRequest, make_decision_maker
from afsp.scenario import Directive, load_scenario

R, K, L = Directive.RIGHT, Directive.KEEP, Directive.LEFT
SECRET = "sk-test-9f8e7d6c5b4a"
JSON_ANSWER = json.dumps({"reasoning": "vehicle ahead in lane 1; lane 0 is free", "drive_plan": ["RIGHT", "KEEP",
                          "LEFT"], "drive_style": "Normal"})
TEXT_ANSWER = ("Sure. Here is my plan.\n**Reasoning:** the ego lane is blocked, lane 0 is free.\n"
               "**Drive Plan:** [RIGHT, KEEP, LEFT]\n**Drive Style:** conservative\nDrive safely!")


@pytest.fixture
def request_s1() -> DecisionRequest:
    return DecisionRequest.from_scenario(load_scenario("paper-s1"))


@pytest.fixture(autouse=True)
def _key(monkeypatch):
    monkeypatch.setenv("AFSP_TEST_KEY", SECRET)
    monkeypatch.delenv("OPENAI_BASE_URL", raising=False)


def maker(server, **options):
    settings = {"base_url": server.base_url, "model": "test-model", "api_key_env": "AFSP_TEST_KEY",
                "timeout_s": 2.0, "max_retries": 0}
    settings.update(options)
    return make_decision_maker("openai", **settings)


def assert_no_secret(result) -> None:
    assert SECRET not in result.model_dump_json()


def test_correct_json_answer_in_json_mode(fake_server, request_s1):
    fake_server.answer(JSON_ANSWER)
    result = maker(fake_server, answer_format="json").decide(request_s1)
    assert result.source == "llm" and not result.fallback_used
    assert result.plan.directives == (R, K, L)
    assert result.usage.total_tokens == 150 and result.invalid_answers == 0
    assert result.verification.status.value == "verified"
    sent = fake_server.requests[0]
    assert sent["response_format"] == {"type": "json_object"} and sent["model"] == "test-model"
    assert fake_server.auth_headers[0] == f"Bearer {SECRET}"
    assert "topology" in sent["messages"][-1]["content"].lower()
    assert_no_secret(result)


def test_text_schema_answer_with_prose_and_markdown(fake_server, request_s1):
    fake_server.answer(TEXT_ANSWER)
    result = maker(fake_server).decide(request_s1)
    assert result.source == "llm" and result.plan.directives == (R, K, L)
    assert result.plan.style.value == "conservative"
    assert result.plan.reference_speed == pytest.approx(0.75 * 4.2)
    assert "response_format" not in fake_server.requests[0]


def test_garbage_gets_one_repair_quoting_the_error_then_falls_back(fake_server, request_s1):
    fake_server.answer("I cannot help with driving.", "Still no.")
    result = maker(fake_server).decide(request_s1)
    assert result.fallback_used and result.source == "rules-fallback"
    assert result.invalid_answers == 2 and result.repair_attempts == 1
    assert len(fake_server.requests) == 2
    repair_messages = fake_server.requests[1]["messages"]
    assert repair_messages[-2] == {"role": "assistant", "content": "I cannot help with driving."}
    assert "Drive Plan" in repair_messages[-1]["content"]  # the quoted parse error
    assert result.plan.directives == (R, K, L)  # the rules' plan


def test_a_repaired_answer_is_used(fake_server, request_s1):
    fake_server.answer("Drive Plan: [RIGHT, ACCELERATE]\nDrive Style: Normal", TEXT_ANSWER)
    result = maker(fake_server).decide(request_s1)
    assert result.source == "llm" and result.invalid_answers == 1 and result.repair_attempts == 1
    assert "ACCELERATE" in fake_server.requests[1]["messages"][-1]["content"]


def test_empty_answer_counts_as_invalid(fake_server, request_s1):
    fake_server.answer("", None)
    result = maker(fake_server).decide(request_s1)
    assert result.fallback_used and result.invalid_answers == 2
    assert "empty" in result.errors[0]


def test_timeout_falls_back_without_crashing(fake_server, request_s1):
    fake_server.script.append(Step(body=completion(JSON_ANSWER), delay_s=1.5))
    result = maker(fake_server, timeout_s=0.3).decide(request_s1)
    assert result.fallback_used and result.backend_errors == 1 and result.invalid_answers == 0
    assert "no answer within 0.3 s" in result.errors[0]
    assert result.fallback_reason == "backend error"


def test_rate_limit_then_success_is_retried(fake_server, request_s1):
    fake_server.script.append(Step(status=429, body={"error": {"message": "slow down"}},
                                   headers={"retry-after-ms": "10"}))
    fake_server.answer(JSON_ANSWER)
    result = maker(fake_server, max_retries=1).decide(request_s1)
    assert result.source == "llm" and result.backend_errors == 0
    assert len(fake_server.requests) == 2


def test_server_error_after_retries_falls_back(fake_server, request_s1):
    for _ in range(2):
        fake_server.script.append(Step(status=500, body={"error": {"message": f"boom, key {SECRET}"}},
                                       headers={"retry-after-ms": "10"}))
    result = maker(fake_server, max_retries=1).decide(request_s1)
    assert result.fallback_used and result.backend_errors == 1
    assert "HTTP 500" in result.errors[0]
    assert len(fake_server.requests) == 2
    assert_no_secret(result)


def test_unsafe_plan_is_rejected_by_verification_and_falls_back(fake_server, request_s1):
    fake_server.answer("Reasoning: go left\nDrive Plan: [LEFT, LEFT, LEFT]\nDrive Style: Aggressive")
    result = maker(fake_server).decide(request_s1)
    assert result.fallback_used and "rejected by verification" in result.fallback_reason
    assert result.plan.directives == (R, K, L)


def test_server_without_json_mode_is_asked_again_without_it(fake_server, request_s1):
    fake_server.script.append(Step(status=400, body={"error": {"message": "response_format is not supported"}}))
    fake_server.answer(JSON_ANSWER)
    decider = maker(fake_server, answer_format="json")
    result = decider.decide(request_s1)
    assert result.source == "llm"
    assert "response_format" in fake_server.requests[0] and "response_format" not in fake_server.requests[1]


def test_base_url_comes_from_the_environment(fake_server, request_s1, monkeypatch):
    monkeypatch.setenv("OPENAI_BASE_URL", fake_server.base_url)
    fake_server.answer(JSON_ANSWER)
    result = make_decision_maker("openai", model="test-model", api_key_env="AFSP_TEST_KEY",
                                 max_retries=0).decide(request_s1)
    assert result.source == "llm" and len(fake_server.requests) == 1


def test_threads_asking_at_once_share_one_client(monkeypatch):
    import threading
    import time

    from afsp.decision import backends

    made = []

    def slow_factory(*args, **kwargs):
        time.sleep(0.05)  # wide enough a window for racing first calls
        made.append(object())
        return made[-1], SECRET

    monkeypatch.setattr(backends, "openai_client", slow_factory)
    lazy = backends.LazyOpenAIClient(None, "AFSP_TEST_KEY", 1.0, 0)
    start = threading.Barrier(8)
    seen = []

    def ask():
        start.wait()
        seen.append(lazy.get())

    threads = [threading.Thread(target=ask) for _ in range(8)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert len(made) == 1 and len(seen) == 8 and all(client is made[0] for client in seen)
    assert lazy.key == SECRET


def test_decisions_from_many_threads_all_reach_the_server(fake_server, request_s1):
    from concurrent.futures import ThreadPoolExecutor

    fake_server.answer(*[JSON_ANSWER] * 12)
    shared = maker(fake_server, answer_format="json")
    with ThreadPoolExecutor(max_workers=6) as pool:
        results = list(pool.map(lambda _: shared.decide(request_s1), range(12)))
    assert all(r.source == "llm" and r.plan.directives == (R, K, L) for r in results)
    assert len(fake_server.requests) == 12
