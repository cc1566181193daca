"""Prompt builder, decision-maker factory and the record/replay cassette."""

from __future__ import annotations

import json

import pytest

from afsp.decision import (
    DEFAULT_MODEL,
    CassetteMiss,
    ChatReply,
    DecisionRequest,
    LLMDecisionMaker,
    PromptBuilder,
    ReplayChat,
    TokenUsage,
    make_decision_maker,
)
from afsp.scenario import Directive, load_scenario

ANSWERS = ["Reasoning: a\nDrive Plan: [RIGHT, KEEP, LEFT]\nDrive Style: Normal",
           "Reasoning: b\nDrive Plan: [RIGHT, LEFT]\nDrive Style: Conservative"]


class ScriptedChat:
    """A test double of a chat backend: answers in turn, counting calls."""

    name = "scripted"

    def __init__(self, answers: list[str], model: str = DEFAULT_MODEL) -> None:
        self.answers = list(answers)
        self.model = model
        self.calls = 0

    def complete(self, messages, *, json_mode=False, sample=0) -> ChatReply:
        self.calls += 1
        return ChatReply(text=self.answers[(self.calls - 1) % len(self.answers)],
                         usage=TokenUsage(prompt_tokens=10, completion_tokens=5, total_tokens=15),
                         latency_s=2.5, model=self.model)


@pytest.fixture(scope="module")
def request_s1() -> DecisionRequest:
    return DecisionRequest.from_scenario(load_scenario("paper-s1"))


def test_prompt_has_role_examples_chain_of_thought_topology_and_goal(request_s1):
    prompt = PromptBuilder().build(request_s1)
    system = prompt.messages[0]["content"]
    assert prompt.messages[0]["role"] == "system" and "driving planner" in system
    assert "step by step" in system and "risk level" in system and "Drive Plan:" in system
    examples = [m for m in prompt.messages[1:-1] if m["role"] == "assistant"]
    assert len(examples) >= 3 and all("Drive Plan: [" in m["content"] for m in examples)
    last = prompt.messages[-1]["content"]
    assert request_s1.topology_text in last and "Goal: lane 1, 85.0 m ahead" in last
    assert prompt.version == "v1"


def test_json_prompt_asks_for_json_and_examples_answer_in_json(request_s1):
    prompt = PromptBuilder(answer_format="json").build(request_s1)
    assert "JSON object" in prompt.messages[0]["content"]
    assert json.loads(prompt.messages[2]["content"])["drive_plan"] == ["RIGHT", "KEEP", "LEFT"]


def test_unknown_prompt_version_and_format_are_rejected():
    with pytest.raises(ValueError, match="no template file prompts/v9_role.txt"):
        PromptBuilder(version="v9")
    with pytest.raises(ValueError, match="answer format"):
        PromptBuilder(answer_format="xml")  # type: ignore[arg-type]


def test_factory_rejects_unknown_names_and_options():
    with pytest.raises(ValueError, match="expected one of rules, openai, replay"):
        make_decision_maker("oracle")
    with pytest.raises(ValueError, match="unknown option"):
        make_decision_maker("rules", model="x")
    with pytest.raises(ValueError, match="cassette"):
        make_decision_maker("replay")
    assert make_decision_maker("rules").name == "rules"


def test_cassette_records_and_replays_offline(tmp_path, request_s1):
    path = tmp_path / "run.jsonl"
    inner = ScriptedChat(ANSWERS)
    recorder = LLMDecisionMaker(ReplayChat(path, mode="record", inner=inner), name="replay")
    recorded = [recorder.decide(request_s1.model_copy(update={"sample": k})) for k in range(2)]
    assert inner.calls == 2
    lines = [json.loads(line) for line in path.read_text().splitlines()]
    assert len(lines) == 2 and {line["sample"] for line in lines} == {0, 1}
    assert all(len(line["key"]) == 64 and line["model"] == DEFAULT_MODEL for line in lines)

    player = make_decision_maker("replay", cassette=str(path))
    replayed = [player.decide(request_s1.model_copy(update={"sample": k})) for k in range(2)]
    assert [r.plan.directives for r in replayed] == [r.plan.directives for r in recorded]
    assert replayed[1].plan.directives == (Directive.RIGHT, Directive.LEFT)
    assert replayed[0].latency_s >= 2.5  # the recorded model latency, not the lookup time
    assert replayed[0].usage.total_tokens == 15


def test_a_cassette_miss_is_a_clear_error_or_a_counted_fallback(tmp_path, request_s1):
    path = tmp_path / "run.jsonl"
    LLMDecisionMaker(ReplayChat(path, mode="record", inner=ScriptedChat(ANSWERS))).decide(request_s1)
    other = request_s1.model_copy(update={"sample": 5})
    with pytest.raises(CassetteMiss, match="no answer for model"):
        make_decision_maker("replay", cassette=str(path)).decide(other)
    result = make_decision_maker("replay", cassette=str(path), on_miss="fallback").decide(other)
    assert result.fallback_used and result.backend_errors == 1
    # A different model is a different key.
    with pytest.raises(CassetteMiss):
        make_decision_maker("replay", cassette=str(path), model="another-model").decide(request_s1)


def test_a_broken_cassette_line_names_the_line(tmp_path):
    path = tmp_path / "bad.jsonl"
    path.write_text('{"key": "a", "answer": "x"}\nnot json\n')
    with pytest.raises(ValueError, match="line 2"):
        ReplayChat(path)
    with pytest.raises(FileNotFoundError, match="no such file"):
        ReplayChat(tmp_path / "missing.jsonl")


def test_recording_from_many_threads_keeps_every_answer_on_its_own_line(tmp_path, request_s1):
    """The service calls one decider from several worker threads."""
    from concurrent.futures import ThreadPoolExecutor

    path = tmp_path / "threads.jsonl"
    recorder = LLMDecisionMaker(ReplayChat(path, mode="record", inner=ScriptedChat(ANSWERS)), name="replay")
    with ThreadPoolExecutor(max_workers=8) as pool:
        list(pool.map(lambda k: recorder.decide(request_s1.model_copy(update={"sample": k})), range(32)))
    lines = [json.loads(line) for line in path.read_text().splitlines()]
    assert sorted(line["sample"] for line in lines) == list(range(32))
    assert len(ReplayChat(path).entries) == 32
