"""The load test: bounded, loopback only, and able to notice lost, failed and mismatched answers."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from afsp.cli.main import app as cli
from afsp.decision import DrivePlan, Style
from afsp.scenario import Directive
from afsp.service import Engine, ServiceConfig, ServiceThread, create_app
from afsp.service.loadtest import run_load


def test_small_load_has_no_lost_or_mismatched_answers(service):
    result = run_load(service.url, clients=8, requests=10)
    assert (result["ok"], result["lost"], result["errors"], result["mismatched"]) == (80, 0, 0, 0)
    assert result["p99_ms"] >= result["p50_ms"] > 0 and result["throughput_rps"] > 0


def test_wrong_answers_are_counted_as_mismatched():
    class AlwaysKeep(Engine):
        def decide(self, request):
            result = super().decide(request)
            plan = DrivePlan.make([Directive.KEEP], Style.NORMAL, request.target_speed)
            return result.model_copy(update={"plan": plan})

    config = ServiceConfig()
    with ServiceThread(config, app=create_app(config, engine=AlwaysKeep())) as running:
        result = run_load(running.url, clients=3, requests=4)
    # Some scenes really are a single KEEP; every other answer must be caught.
    assert result["mismatched"] > 0 and result["ok"] + result["mismatched"] == 12


def test_errors_and_lost_answers_are_counted():
    config = ServiceConfig(token="load-test-token-0123456789")
    with ServiceThread(config) as running:
        refused = run_load(running.url, clients=2, requests=3)
    assert refused["errors"] == 6 and refused["ok"] == 0
    gone = run_load(running.url, clients=2, requests=3, timeout_s=1.0)  # the server is stopped now
    assert gone["lost"] == 6


@pytest.mark.parametrize("url", ["http://10.1.2.3:8765", "https://127.0.0.1:8765", "http://example.com"])
def test_only_loopback_services_are_load_tested(url):
    with pytest.raises(ValueError, match="loopback"):
        run_load(url, 1, 1)


def test_bench_serve_command_prints_the_figures(service):
    result = CliRunner().invoke(cli, ["bench", "serve", "--url", service.url, "--clients", "4", "--requests", "5",
                                      "--json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    assert {"p50_ms", "p99_ms", "throughput_rps", "lost", "errors"} <= set(data)
    assert data["lost"] == data["errors"] == 0
    bad = CliRunner().invoke(cli, ["bench", "serve", "--url", service.url, "--clients", "100000"])
    assert bad.exit_code == 2 and "--clients" in bad.output
