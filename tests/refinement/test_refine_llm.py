"""The llm refiner against a scripted OpenAI-compatible server on 127.0.0.1 that this test starts.

The script plays a model that calls the tools itself: a warm start, a malformed call, three trials (one
request of which times out and is retried), SaveScene and a final answer.
"""

from __future__ import annotations

import json

from refine_llm_server import Reply, ScriptedServer

from afsp.planning.refinement import Memory, ToolBox, refine_theta
from afsp.planning.refinement.agent import LLMConfig, LLMRefiner
from afsp.planning.semantic_astar import PlannerParams, SemanticCosts
from afsp.scenario import load_scenario
from afsp.scenario.model import Directive

GUIDE = ["right", "keep", "left"]
PAPER_SEARCH = PlannerParams(legacy=True)
"""The search the paper's case study (C_DELAY 1 -> 0.5 -> 0.3) that the scripted model plays is stated for."""


def generate(theta: list[float], trial: int) -> tuple[str, str]:
    return "AStarPathGenerate", json.dumps({"guidance": GUIDE, "theta": theta, "trial": trial})


def config(server: ScriptedServer, **changes) -> LLMConfig:
    return LLMConfig(**{"model": "scripted", "base_url": server.url, "timeout_s": 0.5,
                        "time_budget_s": 20.0, "max_retries": 1, **changes})


def test_the_model_drives_the_tools_through_a_bad_call_and_a_timeout(tmp_path, monkeypatch):
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    memory = Memory.open(tmp_path / "m.sqlite")
    script = [
        Reply(calls=[("SelectRefHyperparams", json.dumps({"scene": "refine-case", "guidance": GUIDE}))]),
        Reply(calls=[("AStarPathGenerate", '{"guidance": ["right", "keep", "left"], "theta": [-5, 1,')],
              text="Trying the warm start."),
        Reply(calls=[generate([-5, 1, 5, 0.8], 1)], text="Fixing my arguments."),
        Reply(delay_s=1.5, text="too late"),  # the client gives up after 0.5 s and asks again
        Reply(calls=[generate([-5, 0.5, 5, 0.8], 2)], text="The return is premature: lower C_DELAY to 0.5."),
        Reply(calls=[generate([-5, 0.3, 5, 0.8], 3)], text="Still premature: lower C_DELAY to 0.3."),
        Reply(calls=[("SaveScene", json.dumps({"scene": "refine-case", "guidance": GUIDE,
                                               "theta": [-5, 0.3, 5, 0.8]}))]),
        Reply(text="Accepted with C_DELAY = 0.3 and saved."),
    ]
    with ScriptedServer(script) as server:
        outcome = refine_theta(load_scenario("refine-case"), refiner="llm", memory=memory,
                               llm=config(server), planner=PAPER_SEARCH)
        requests = server.requests
        # The malformed call was answered with the error, as the tool's result of that call.
        bad_answer = server.tool_messages(2)[-1]
        assert bad_answer["tool_call_id"] == "call_2_0"
        assert "not valid JSON" in json.loads(bad_answer["content"])["error"]
    assert len(requests) == 8
    names = {t["function"]["name"] for t in requests[0]["tools"]}
    assert names == {"SelectRefHyperparams", "AStarPathGenerate", "SaveScene"}
    assert requests[0]["model"] == "scripted"
    assert "refine-case" in requests[0]["messages"][1]["content"]
    # The retried request after the timeout is the same conversation.
    assert requests[4]["messages"] == requests[3]["messages"]

    assert [t.theta.c_delay for t in outcome.trials] == [1.0, 0.5, 0.3]
    assert [t.acceptable for t in outcome.trials] == [False, False, True]
    assert outcome.trials[0].why == "The return is premature: lower C_DELAY to 0.5."
    assert outcome.trials[0].next_theta == SemanticCosts(-5.0, 0.5, 5.0, 0.8)
    assert outcome.accepted and outcome.saved and outcome.theta == SemanticCosts(-5.0, 0.3, 5.0, 0.8)
    assert outcome.warm_start["source"] == "default"
    assert any("timeout" in e for e in outcome.events)
    assert any("refused" in e and "not valid JSON" in e for e in outcome.events)
    assert "Accepted with C_DELAY = 0.3" in outcome.stop_reason
    assert memory.rows(accepted=True)[0].source == "llm"
    assert outcome.to_json()["trials"][2]["acceptable"] is True


def test_trials_beyond_max_retries_are_refused_and_the_best_theta_kept():
    script = [Reply(calls=[generate([-5, 1, 5, 0.8], 1)]), Reply(calls=[generate([-5, 0.5, 5, 0.8], 2)]),
              Reply(calls=[generate([-5, 0.3, 5, 0.8], 3)]), Reply(text="I give up.")]
    with ScriptedServer(script) as server:
        toolbox = ToolBox(load_scenario("refine-case"), (Directive.RIGHT, Directive.KEEP, Directive.LEFT),
                          planner=PAPER_SEARCH)
        outcome = LLMRefiner(config(server)).refine(toolbox, max_retries=1)
        refusal = json.loads(server.tool_messages(3)[-1]["content"])
    assert "trial budget spent" in refusal["error"]
    assert len(outcome.trials) == 2 and not outcome.accepted and not outcome.saved
    assert outcome.theta in {t.theta for t in outcome.trials}


def test_a_model_that_never_answers_in_time_stops_the_loop_cleanly():
    script = [Reply(delay_s=1.0), Reply(delay_s=1.0), Reply(delay_s=1.0)]
    with ScriptedServer(script) as server:
        toolbox = ToolBox(load_scenario("refine-case"), (Directive.RIGHT, Directive.KEEP, Directive.LEFT),
                          planner=PAPER_SEARCH)
        outcome = LLMRefiner(config(server, timeout_s=0.3, max_retries=1)).refine(toolbox)
    assert outcome.trials == [] and not outcome.accepted
    assert "failed 2 times" in outcome.stop_reason and len(outcome.events) == 2
    assert outcome.theta == SemanticCosts()


def test_the_time_budget_bounds_the_loop():
    script = [Reply(calls=[generate([-5, 1, 5, 0.8], 1)], delay_s=0.2)] * 1 + \
             [Reply(calls=[generate([-5, 0.5, 5, 0.8], 2)], delay_s=0.2) for _ in range(5)]
    with ScriptedServer(script) as server:
        toolbox = ToolBox(load_scenario("refine-case"), (Directive.RIGHT, Directive.KEEP, Directive.LEFT),
                          planner=PAPER_SEARCH)
        outcome = LLMRefiner(config(server, time_budget_s=0.3, timeout_s=1.0)).refine(toolbox)
    assert "time budget" in outcome.stop_reason
    assert len(server.requests) <= 2
