"""The LangChain adapters: a LangChain chat model (ChatOpenAI) bound to the tools, talking to the local
scripted server, calls AStarPathGenerate and SaveScene through them. Skipped without the [langchain] extra."""

from __future__ import annotations

import json

import pytest
from refine_llm_server import Reply, ScriptedServer

from afsp.planning.refinement import Memory, ToolBox
from afsp.planning.refinement.langchain_tools import langchain_tools
from afsp.scenario import load_scenario
from afsp.scenario.model import Directive

pytest.importorskip("langchain_core")
langchain_openai = pytest.importorskip("langchain_openai")
from langchain_core.messages import HumanMessage, ToolMessage  # noqa: E402

GUIDE = ["right", "keep", "left"]


def test_structured_tools_carry_the_contracts():
    tools = langchain_tools(ToolBox(load_scenario("refine-case"), tuple(Directive(g) for g in GUIDE)))
    assert [t.name for t in tools] == ["SelectRefHyperparams", "AStarPathGenerate", "SaveScene"]
    generate = tools[1]
    assert set(generate.args) == {"guidance", "theta", "trial"}
    out = generate.invoke({"guidance": GUIDE, "theta": [-5, 0.3, 5, 0.8], "trial": 1})
    assert out["acceptable"] is True
    assert "error" in generate.invoke({"guidance": GUIDE, "theta": [5, 0.3, 5, 0.8], "trial": 1})


def test_a_langchain_chat_model_drives_the_tools(tmp_path):
    memory = Memory.open(tmp_path / "m.sqlite")
    toolbox = ToolBox(load_scenario("refine-case"), tuple(Directive(g) for g in GUIDE), memory=memory,
                      source="langchain")
    tools = {t.name: t for t in langchain_tools(toolbox)}
    script = [
        Reply(calls=[("AStarPathGenerate", json.dumps({"guidance": GUIDE, "theta": [-5, 0.3, 5, 0.8],
                                                       "trial": 1}))]),
        Reply(calls=[("SaveScene", json.dumps({"guidance": GUIDE, "theta": [-5, 0.3, 5, 0.8]}))]),
        Reply(text="done"),
    ]
    with ScriptedServer(script) as server:
        model = langchain_openai.ChatOpenAI(model="scripted", base_url=server.url, api_key="test", max_retries=0,
                                            timeout=5).bind_tools(list(tools.values()))
        messages = [HumanMessage("Refine theta for refine-case.")]
        for _ in range(4):
            reply = model.invoke(messages)
            messages.append(reply)
            if not reply.tool_calls:
                break
            for call in reply.tool_calls:
                result = tools[call["name"]].invoke(call["args"])
                messages.append(ToolMessage(json.dumps(result), tool_call_id=call["id"]))
        sent_tools = {t["function"]["name"] for t in server.requests[0]["tools"]}
        second_request_tool_answer = json.loads(server.tool_messages(1)[-1]["content"])
    assert sent_tools == {"SelectRefHyperparams", "AStarPathGenerate", "SaveScene"}
    assert second_request_tool_answer["acceptable"] is True
    assert reply.content == "done"
    assert len(toolbox.trials) == 1
    rows = memory.rows(accepted=True)
    assert len(rows) == 1 and rows[0].source == "langchain" and rows[0].theta == (-5.0, 0.3, 5.0, 0.8)
