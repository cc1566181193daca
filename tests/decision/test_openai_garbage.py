"""Replies that are not chat completions at all, and servers slower than the decision's budget: rules answer."""

from __future__ import annotations

import json

import pytest
from fake_openai_server import Step, completion
from typer.testing import CliRunner

from afsp.cli.main import app as cli
from afsp.decision import DecisionRequest, make_decision_maker
from afsp.scenario import load_scenario

KEY_ENV = "AFSP_TEST_KEY"


@pytest.fixture(autouse=True)
def _key(monkeypatch):
    monkeypatch.setenv(KEY_ENV, "sk-test-garbage")
    monkeypatch.delenv("OPENAI_BASE_URL", raising=False)


def _maker(server, **options):
    settings = {"base_url": server.base_url, "model": "test-model", "api_key_env": KEY_ENV, "timeout_s": 5.0,
                "max_retries": 0} | options
    return make_decision_maker("openai", **settings)


def _request() -> DecisionRequest:
    return DecisionRequest.from_scenario(load_scenario("paper-s1"))


@pytest.mark.parametrize("step", [
    Step(body="<html><body>502 Bad Gateway</body></html>"),  # said to be JSON, is not
    Step(body="<html>maintenance</html>", headers={"Content-Type": "text/html"}),
    Step(body="", headers={"Content-Type": "text/plain"}),
    Step(body={"unexpected": "shape"}),
], ids=["not-json", "html", "empty-text", "other-json"])
def test_a_reply_that_is_not_a_completion_is_garbage_and_the_rules_answer(fake_server, step):
    fake_server.script.extend([step, step])
    result = _maker(fake_server).decide(_request())
    assert result.source == "rules-fallback" and result.fallback_used
    assert result.invalid_answers >= 1
    assert result.plan.directives  # the rules' plan


def test_decide_on_the_cli_falls_back_instead_of_failing(fake_server):
    fake_server.script.extend([Step(body="not json at all")] * 2)
    result = CliRunner().invoke(cli, ["decide", "-s", "paper-s1", "--decider", "openai", "--base-url",
                                      fake_server.base_url, "--model", "m", "--api-key-env", KEY_ENV,
                                      "--retries", "0", "--json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.output[result.output.index("{"):])
    assert data["source"] == "rules-fallback" and data["fallback_used"]


def test_the_budget_bounds_the_real_wait_of_a_slow_server(fake_server):
    fake_server.script.extend([Step(body=completion("Drive Plan: [KEEP]\\nDrive Style: Normal"), delay_s=5.0)])
    result = _maker(fake_server, timeout_s=30.0, max_retries=3, budget_s=0.5).decide(_request())
    assert result.source == "rules-fallback" and result.backend_errors == 1
    assert any("deadline" in error for error in result.errors), result.errors
    assert len(fake_server.requests) == 1  # no retries past the budget


def test_a_budget_must_be_positive_seconds(fake_server):
    with pytest.raises(ValueError, match="budget"):
        _maker(fake_server, budget_s=0.0)
