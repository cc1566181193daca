"""The vehicle-side client: typed faults for every way a call can fail, measured bytes and round trips, and the
cloud's slow job equal to the in-process one."""

from __future__ import annotations

import socket
import threading

import httpx
import numpy as np
import pytest
from typer.testing import CliRunner

from afsp.decision import DecisionRequest
from afsp.perception import OracleDetector
from afsp.perception.detector import ego_from_scenario, objects_from_scenario
from afsp.scenario import load_scenario
from afsp.service import Engine, ServiceConfig, ServiceThread, create_app
from afsp.service.client import CloudBadAnswer, CloudClient, CloudTimeout, CloudUnavailable
from afsp.stacks import FaultKind, RefineConfig

REQUEST = DecisionRequest.from_scenario(load_scenario("paper-s1"))


def _mock(handler) -> CloudClient:
    return CloudClient("http://127.0.0.1:9", transport=httpx.MockTransport(handler))


def test_connection_refused_is_a_drop():
    probe = socket.socket()
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()  # nothing listens there now
    with CloudClient(f"http://127.0.0.1:{port}", connect_timeout_s=1.0) as c, pytest.raises(CloudUnavailable) as err:
        c.decide(REQUEST)
    assert err.value.fault is FaultKind.DROP and err.value.uplink_bytes > 0


def test_a_slow_cloud_is_a_timeout():
    release = threading.Event()

    class Stuck(Engine):
        def plan_body(self, body):
            release.wait(5)
            return super().plan_body(body)

    config = ServiceConfig()
    with ServiceThread(config, app=create_app(config, engine=Stuck())) as running:
        with CloudClient(running.url, timeout_s=0.3) as c, pytest.raises(CloudTimeout) as err:
            c.plan(load_scenario("paper-s1"))
        release.set()
    assert err.value.fault is FaultKind.TIMEOUT and err.value.rtt_s >= 0.25


@pytest.mark.parametrize("response", [
    httpx.Response(200, content=b"<html>proxy error</html>"),
    httpx.Response(200, json={"version": 1, "plan": {"directives": ["UPWARDS"]}}),
])
def test_an_answer_that_is_not_a_decision_is_garbage(response):
    with _mock(lambda request: response) as c, pytest.raises(CloudBadAnswer) as err:
        c.decide(REQUEST)
    assert err.value.fault is FaultKind.GARBAGE


def test_an_answer_for_another_request_is_garbage(service):
    with CloudClient(service.url) as real:
        good = real.decide(REQUEST)
    body = good.value.model_dump_json().encode()
    with _mock(lambda request: httpx.Response(200, content=body, headers={"x-request-id": "someone-else"})) as c:
        with pytest.raises(CloudBadAnswer, match="someone-else"):
            c.decide(REQUEST)


def test_saturated_or_failing_server_is_a_drop():
    with _mock(lambda r: httpx.Response(503, json={"error": {"code": "saturated", "message": "saturated"}})) as c:
        with pytest.raises(CloudUnavailable, match="503: saturated") as err:
            c.decide(REQUEST)
    assert err.value.status == 503 and err.value.fault is FaultKind.DROP


def test_bytes_and_round_trip_are_measured(client):
    reply = client.decide(REQUEST)
    sent = httpx.Request("POST", "http://x", content=REQUEST.model_dump_json()).content
    assert reply.stats.uplink_bytes == len(sent)
    assert reply.stats.downlink_bytes == len(reply.value.model_dump_json())
    assert 0 < reply.stats.rtt_s < 5


def test_bad_url_is_refused():
    with pytest.raises(ValueError, match="--cloud"):
        CloudClient("127.0.0.1:8765")


# ---- the cloud's slow job is the in-process one ------------------------------------------------------------------

def _in_process(world, method, **options):
    from afsp.stacks import Observation, RunSetup, StackConfig, make_stack

    stack = make_stack(StackConfig(method, **options))
    stack.setup(RunSetup(world=world, seed=0))
    obs = Observation(0.0, 0, ego_from_scenario(world), tuple(objects_from_scenario(world)))
    try:
        return obs, stack.plan(obs, job=0)
    finally:
        stack.close()


@pytest.mark.parametrize("name", ["paper-s1", "paper-s2", "paper-s3"])
def test_cloud_slow_job_equals_the_in_process_one(client, name):
    from afsp.stacks.observation import planner_view

    world = load_scenario(name)
    obs, local = _in_process(world, "afsp")
    request = DecisionRequest.from_state(world, list(obs.objects), obs.ego, OracleDetector(seed=0))
    scene = planner_view(world, obs, 1.0)
    reply = client.slow(request=request, scenario=scene).value
    assert local.error is None and reply.plan.found
    assert tuple(reply.directives) == local.decision.directives
    assert reply.theta == tuple(local.theta)
    assert np.array_equal(reply.plan.reference_samples(), local.reference.as_array())
    assert reply.plan.to_scenario_plan(scene).result.cells == local.plan.result.cells


def test_cloud_vanilla_job_equals_the_in_process_astar_stack(client):
    from afsp.stacks.observation import planner_view

    world = load_scenario("paper-s2")
    obs, local = _in_process(world, "astar")
    reply = client.slow(scenario=planner_view(world, obs, 1.0), vanilla=True).value
    assert reply.decision is None and reply.theta is None
    assert np.array_equal(reply.plan.reference_samples(), local.reference.as_array())


@pytest.mark.parametrize(("name", "method", "options"), [
    ("paper-s1", "astar", {"astar_heuristic": "potential"}), ("paper-s2", "astar", {"planner_moves": "legacy"}),
    ("paper-s1", "afsp", {"planner_moves": "legacy", "refine": RefineConfig(enabled=False)})])
def test_the_remote_stack_plans_with_the_local_stacks_planner_options(service, name, method, options):
    """The service plans with the stack's --astar-heuristic and --planner-moves, not its own defaults: each
    option changes the local plan on its scene, and the remote plan changes with it."""
    from afsp.service.remote import RemoteStack
    from afsp.stacks import RunSetup, StackConfig

    world = load_scenario(name)
    obs, default = _in_process(world, method, **{k: v for k, v in options.items() if k == "refine"})
    _, local = _in_process(world, method, **options)
    assert not np.array_equal(default.reference.as_array(), local.reference.as_array()), "option has no effect"
    remote = RemoteStack(StackConfig(method, **options), service.url)
    remote.setup(RunSetup(world=world, seed=0))
    try:
        planned = remote.plan(obs, job=0)
    finally:
        remote.close()
    assert planned.error is None
    assert np.array_equal(planned.reference.as_array(), local.reference.as_array())
    assert planned.plan.result.cells == local.plan.result.cells


def test_closed_loop_through_the_service_equals_in_process(service):
    import json

    from afsp.cli.main import app

    args = ["run", "--scenario", "paper-s1", "--method", "afsp", "--sim", "kinematic", "--max-time", "30", "--json"]
    local = json.loads(CliRunner().invoke(app, args).output)
    remote_run = CliRunner().invoke(app, [*args, "--cloud", service.url])
    assert remote_run.exit_code == 0, remote_run.output
    remote = json.loads(remote_run.output)
    for key in ("success", "collisions", "ftime", "tlen", "avg_ld", "svar", "mlat", "directives", "theta", "steps"):
        assert remote[key] == local[key], key


def test_an_unreachable_cloud_is_counted_and_the_vehicle_drives_on_its_local_reference():
    import json

    from afsp.cli.main import app

    result = CliRunner().invoke(app, ["run", "--scenario", "paper-s1", "--method", "afsp", "--sim", "kinematic",
                                      "--max-time", "30", "--json", "--cloud", "http://127.0.0.1:9"])
    assert result.exit_code == 0, result.output
    record = json.loads(result.output)
    assert record["collisions"] == 0 and record["success"]
    assert record["faults"].get("drop", 0) >= 1 and record["z_mean"] == 0.0


def test_the_remote_stack_sends_where_the_reference_in_use_is(service):
    """A lane change the reference in use has begun is continued by the cloud's plan as by the local one
    (``Observation.tracking`` travels in the slow job's body)."""
    from dataclasses import replace

    from afsp.planning.scenario_plan import Tracking
    from afsp.scenario import Directive
    from afsp.service.remote import RemoteStack
    from afsp.stacks import RunSetup, StackConfig, make_stack

    world = load_scenario("paper-s1")
    config = StackConfig("afsp", guide=(Directive.LEFT,), refine=RefineConfig(enabled=False))
    obs, _ = _in_process(world, "afsp")
    tracked = replace(obs, tracking=Tracking(0.3, 0.05))  # the reference 0.3 m to the left, heading left

    def plan(stack, observation):
        stack.setup(RunSetup(world=world, seed=0))
        try:
            return stack.plan(observation, job=0)
        finally:
            stack.close()

    local, fresh = plan(make_stack(config), tracked), plan(make_stack(config), obs)
    assert local.plan.result.under_way > 0.0 and fresh.plan.result.under_way == 0.0
    remote = plan(RemoteStack(config, service.url), tracked)
    assert remote.error is None
    assert np.array_equal(remote.reference.as_array(), local.reference.as_array())
    assert not np.array_equal(remote.reference.as_array(), fresh.reference.as_array())


@pytest.mark.parametrize("tracking", [[0.1], [0.1, 7.0], [1e4, 0.0], "left"])
def test_a_bad_tracking_is_refused(client, tracking):
    from afsp.service.models import SlowBody

    with pytest.raises(ValueError, match="tracking"):
        SlowBody.model_validate({"scenario": "paper-s1", "vanilla": True, "tracking": tracking})
