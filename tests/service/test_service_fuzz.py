"""Bounded fuzzing of the service's request bodies over HTTP: every body gets 200 or a one-line 4xx naming the
problem — never a 500, a traceback or a stuck server (hypothesis's profile bounds the count)."""

from __future__ import annotations

import copy
import json

import httpx
import pytest
from hypothesis import given
from hypothesis import strategies as st

from afsp.decision import DecisionRequest
from afsp.scenario import load_scenario
from fuzzing import json_like, set_at

REQUEST = DecisionRequest.from_scenario(load_scenario("paper-s1")).model_dump(mode="json")
SCENARIO = load_scenario("paper-s1").model_dump(mode="json")
REQUEST_KEYS = [(k,) for k in REQUEST] + [("topology", "nodes"), ("topology", "nodes", 0, "distance"),
                                          ("topology", "nodes", 0, "box"), ("topology", "nodes", 0, "category"),
                                          ("topology", "nodes", 0, "orientation"), ("extra",)]
SCENARIO_KEYS = [("name",), ("road", "lanes"), ("road", "length"), ("ego", "x"), ("ego", "heading"), ("goal", "x"),
                 ("grid", "cell_length"), ("obstacles",), ("obstacles", 0, "x"), ("obstacles", 0, "speed"),
                 ("perturbation", "map_shift"), ("guide",)]

values = json_like(int_bound=10**30, max_size=5, max_leaves=15)


def _mutated(base: dict, changes) -> bytes:
    data = copy.deepcopy(base)
    for where, value in changes:
        set_at(data, where, value)
    return json.dumps(data).encode()  # NaN and Infinity as Python writes them: what a careless client sends


@pytest.fixture(scope="module")
def http(service):
    with httpx.Client(base_url=service.url, timeout=60, headers={"content-type": "application/json"}) as client:
        yield client


def _check(response: httpx.Response) -> None:
    assert response.status_code in (200, 408, 413, 422), response.text
    if response.status_code != 200:
        message = response.json()["error"]["message"]
        assert "\n" not in message and "Traceback" not in response.text


@given(st.lists(st.tuples(st.sampled_from(REQUEST_KEYS), values), min_size=1, max_size=3))
def test_fuzzed_decide_bodies(http, changes):
    _check(http.post("/v1/decide", content=_mutated(REQUEST, changes)))


@given(st.lists(st.tuples(st.sampled_from(REQUEST_KEYS), values), min_size=1, max_size=3))
def test_fuzzed_plan_bodies_from_a_topology(http, changes):
    _check(http.post("/v1/plan", content=_mutated({"request": REQUEST}, [(("request",) + w, v) for w, v in changes])))


@given(st.lists(st.tuples(st.sampled_from(SCENARIO_KEYS), values), min_size=1, max_size=3))
def test_fuzzed_plan_bodies_with_a_scenario(http, changes):
    _check(http.post("/v1/plan", content=_mutated({"scenario": SCENARIO},
                                                 [(("scenario",) + w, v) for w, v in changes])))


@given(st.binary(max_size=300))
def test_fuzzed_raw_bodies(http, body):
    _check(http.post("/v1/slow", content=body))


def test_the_service_is_healthy_after_the_fuzzing(http):
    assert http.get("/v1/health").status_code == 200
