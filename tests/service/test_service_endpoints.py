"""Round trips of every endpoint against a service on 127.0.0.1: the answers equal the library's own."""

from __future__ import annotations

import json
from importlib import resources

import httpx
import numpy as np
import pytest

from afsp.decision import DecisionRequest, make_decision_maker
from afsp.planning import PlannerParams, SemanticCosts, plan_scenario
from afsp.planning.refinement import MemoryRow, refine_theta
from afsp.planning.scenario_plan import Tracking
from afsp.scenario import Directive, load_scenario
from afsp.service.client import CloudClient
from afsp.service.models import PlanReply


def test_health_says_what_runs(client):
    reply = client.health()
    assert reply.value.status == "ok"
    assert (reply.value.decider, reply.value.memory, reply.value.auth) == ("rules", False, False)


@pytest.mark.parametrize("name", ["paper-s1", "paper-s2", "exp2"])
def test_decide_equals_the_offline_decider(client, name):
    request = DecisionRequest.from_scenario(load_scenario(name))
    local = make_decision_maker("rules").decide(request)
    remote = client.decide(request)
    assert remote.value.plan == local.plan
    assert remote.value.source == "rules"
    assert remote.stats.uplink_bytes == len(json.dumps(request.model_dump(mode="json"), separators=(",", ":")))
    assert remote.stats.downlink_bytes > 0 and remote.stats.rtt_s > 0


def test_decide_accepts_the_topology_text_form(client):
    request = DecisionRequest.from_scenario(load_scenario("paper-s1"))
    as_json, as_text = client.decide(request), client.decide(request, topology_as_text=True)
    assert as_text.value.plan == as_json.value.plan
    assert as_text.stats.uplink_bytes != as_json.stats.uplink_bytes  # the text really went up


def test_plan_reference_is_bit_identical_to_plan_scenario(client):
    scenario = load_scenario("paper-s2")
    guide = (Directive.RIGHT, Directive.KEEP, Directive.LEFT)
    theta = SemanticCosts(-5.0, 0.5, 5.0, 0.8)
    local = plan_scenario(scenario, guide, theta, speed=3.7)
    reply = client.plan(scenario, guide, theta, speed=3.7).value
    assert np.array_equal(reply.reference_samples(), local.reference.as_array())
    assert reply.cells == [tuple(c) for c in local.result.cells]
    assert [c.value for c in reply.categories] == [c.value for c in local.result.categories]
    assert reply.params.theta == tuple(theta)
    rebuilt = reply.to_scenario_plan(scenario)
    assert rebuilt.result.cost == pytest.approx(local.result.cost, abs=0.0)
    assert rebuilt.result.realized == local.result.realized
    assert rebuilt.result.params == local.result.params  # the lane-change span the search used included


def test_plan_replies_carry_the_drivable_speed_and_the_change_under_way(client):
    """The two fields of the `afsp plan --json` form a vehicle needs to drive a plan as the library made it:
    paper-s2's lane change is drivable only below its 4.2 m/s target, and a slow job whose reference in use
    already steers right continues that change."""
    scenario = load_scenario("paper-s2")
    local = plan_scenario(scenario)
    assert local.result.speed < scenario.target_speed  # the case this test is about
    reply = client.plan(scenario).value
    assert reply.speed == local.result.speed
    assert reply.to_scenario_plan(scenario).result.speed == local.result.speed

    scenario, tracking = load_scenario("paper-s1"), Tracking(-0.1, -0.01)
    local = plan_scenario(scenario, scenario.guide, SemanticCosts(), tracking=tracking)
    assert 0.0 < local.result.under_way < 0.5  # the change is under way
    plan = client.slow(scenario=scenario, guide=scenario.guide, theta=SemanticCosts(), tracking=tracking).value.plan
    assert plan.under_way == local.result.under_way
    assert plan.to_scenario_plan(scenario).result.under_way == local.result.under_way
    assert np.array_equal(plan.reference_samples(), local.reference.as_array())


def test_plan_vanilla_has_no_semantic_costs(client):
    """Vanilla plans are the A* baseline's: the distance heuristic alone by default (w_rep = 0, as the local
    stack's --astar-heuristic plain), the planner's repulsive potential on request."""
    scenario = load_scenario("paper-s1")
    reply = client.plan(scenario, vanilla=True).value
    local = plan_scenario(scenario, vanilla=True, params=PlannerParams(w_rep=0.0))
    assert reply.params.theta is None and reply.directives == [] and reply.params.w_rep == 0.0
    assert np.array_equal(reply.reference_samples(), local.reference.as_array())
    potential = client.plan(scenario, vanilla=True, astar_heuristic="potential").value
    assert potential.params.w_rep == PlannerParams().w_rep > 0
    assert np.array_equal(potential.reference_samples(), plan_scenario(scenario, vanilla=True).reference.as_array())


def test_plan_from_a_topology_alone_rebuilds_the_scene(service):
    request = DecisionRequest.from_scenario(load_scenario("paper-s1"))
    body = {"request": request.model_dump(mode="json"), "directives": ["right", "keep", "left"]}
    response = httpx.post(f"{service.url}/v1/plan", json=body, timeout=10)
    assert response.status_code == 200, response.text
    reply = PlanReply.model_validate_json(response.content)
    assert reply.found and reply.complete
    # The ego lane is blocked ahead (the paper's scene), so the rebuilt grid must block cells of lane 1.
    assert any(j == 1 for _, j in reply.grid.blocked)


def test_plan_and_refine_take_a_built_in_scenario_by_name(service):
    # What the docs' first curl example sends: {"scenario": "paper-s1"}.
    response = httpx.post(f"{service.url}/v1/plan", json={"scenario": "paper-s1"}, timeout=10)
    assert response.status_code == 200, response.text
    reply = PlanReply.model_validate_json(response.content)
    local = plan_scenario(load_scenario("paper-s1"))
    assert np.array_equal(reply.reference_samples(), local.reference.as_array())
    refined = httpx.post(f"{service.url}/v1/refine", json={"scenario": "refine-case"}, timeout=30)
    assert refined.status_code == 200, refined.text


@pytest.mark.parametrize("name", ["unicorn", "/etc/passwd", "src/afsp/scenario/data/paper-s1.yaml"])
def test_a_scenario_name_that_is_not_built_in_is_refused(service, name):
    response = httpx.post(f"{service.url}/v1/plan", json={"scenario": name}, timeout=10)
    assert response.status_code == 422
    message = response.json()["error"]["message"]
    assert "built-in scenario name" in message and "paper-s1" in message


def test_refine_equals_in_process_refinement(client):
    scenario = load_scenario("refine-case")
    local = refine_theta(scenario, None, "rules", None, 5)
    reply = client.refine(scenario).value
    assert reply.outcome.theta == tuple(local.theta)
    assert [t.theta for t in reply.outcome.trials] == [tuple(t.theta) for t in local.trials]
    assert all("directives" in t.feedback for t in reply.outcome.trials)
    assert reply.outcome.saved is False  # this service has no memory
    assert reply.plan.params.theta == tuple(local.theta)


def test_slow_job_decides_refines_and_plans(client):
    scenario = load_scenario("paper-s1")
    request = DecisionRequest.from_scenario(scenario)
    reply = client.slow(request=request, scenario=scenario).value
    decision = make_decision_maker("rules").decide(request)
    assert tuple(reply.directives) == decision.plan.directives
    assert reply.refine is not None and reply.theta == reply.refine.theta
    assert reply.plan.found and reply.timing.total_ms >= reply.timing.plan_ms


def test_memory_endpoints_round_trip(memory_service):
    with CloudClient(memory_service.url) as c:
        saved = c.refine(load_scenario("refine-case")).value.outcome
    assert saved.saved
    rows = httpx.get(f"{memory_service.url}/v1/memory", params={"accepted": "true"}, timeout=10).json()
    assert rows["count"] == 1 and rows["rows"][0]["id"] == saved.saved_id
    export = httpx.get(f"{memory_service.url}/v1/memory/export", timeout=10)
    assert export.headers["content-type"].startswith("application/x-ndjson")
    lines = [MemoryRow.model_validate_json(line) for line in export.text.splitlines()]
    assert [r.id for r in lines] == [saved.saved_id]
    nearest = httpx.post(f"{memory_service.url}/v1/memory/nearest", timeout=10,
                         json={"scenario": load_scenario("refine-case").model_dump(mode="json"),
                               "guidance": [d.value for d in saved.guidance]}).json()
    assert nearest["found"] and nearest["row"]["id"] == saved.saved_id and nearest["distance"] == 0.0


def test_memory_endpoints_say_when_there_is_no_memory(service):
    response = httpx.get(f"{service.url}/v1/memory", timeout=10)
    assert response.status_code == 404
    assert "--memory" in response.json()["error"]["message"]


def test_metrics_count_requests_and_decisions(service, client):
    before = client.metrics()
    client.decide(DecisionRequest.from_scenario(load_scenario("paper-s3")))
    httpx.post(f"{service.url}/v1/decide", content=b"{", headers={"content-type": "application/json"})
    after = client.metrics()
    assert after["engine"]["decisions"] == before["engine"]["decisions"] + 1
    assert after["engine"]["llm_fallbacks"] == 0
    route = after["http"]["routes"]["/v1/decide"]
    old = before["http"]["routes"].get("/v1/decide", {"count": 0, "status": {}})
    assert route["count"] == old["count"] + 2
    assert route["status"].get("422", 0) == old["status"].get("422", 0) + 1
    assert route["p99_ms"] >= route["p50_ms"] > 0


def test_served_openapi_schema_equals_the_committed_file(service):
    served = httpx.get(f"{service.url}/v1/openapi.json", timeout=10).json()
    committed = json.loads(resources.files("afsp.service").joinpath("openapi.json").read_text(encoding="utf-8"))
    assert served == committed, "regenerate with: afsp serve --openapi > src/afsp/service/openapi.json"
    assert {"/v1/decide", "/v1/plan", "/v1/refine", "/v1/slow", "/v1/memory", "/v1/health",
            "/v1/metrics"} <= set(served["paths"])
