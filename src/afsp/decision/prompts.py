"""The prompt builder: versioned templates (package data under ``decision/prompts/``), not strings in code.

A prompt has the paper's three elements plus the scene:

* the role (``<version>_role.txt``) fixing the model as a driving planner;
* in-context examples (``<version>_examples.json``): scenes of the built-in scenarios (scenario, ego lane,
  ego x) with their correct plans. Their topologies are computed from the scenario with the noise-free oracle
  detector, and their reasoning is the rule-based maker's, so the examples always match the current
  scenario data and demonstrate the requested chain of thought;
* the chain-of-thought instruction (``<version>_cot.txt``) and the answer format (``_format_text`` for the
  paper's text schema, ``_format_json`` for JSON mode);
* the request (``_request.txt``) with the serialised topology and the goal; ``_repair.txt`` asks again after
  a malformed answer, quoting the parse error.

Templates use ``string.Template`` placeholders (``$name``), so JSON braces need no escaping.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from string import Template
from typing import Literal

from afsp.decision.plan import DrivePlan, Style, StyleSpeeds, format_answer
from afsp.decision.request import DecisionRequest
from afsp.scenario.model import Directive

PROMPT_VERSION = "v1"
AnswerFormat = Literal["text", "json"]
Message = dict[str, str]


@lru_cache(maxsize=64)
def template_text(version: str, part: str) -> str:
    """The text of one template file; raises ValueError naming the file when it does not exist."""
    name = f"{version}_{part}"
    path = resources.files("afsp.decision").joinpath("prompts", name)
    if not path.is_file():
        raise ValueError(f"prompt version {version!r}: no template file prompts/{name}")
    return path.read_text(encoding="utf-8")


@dataclass(frozen=True)
class Example:
    request: DecisionRequest
    plan: DrivePlan
    note: str


@lru_cache(maxsize=8)
def load_examples(version: str = PROMPT_VERSION) -> tuple[Example, ...]:
    """The in-context examples of a prompt version (see the module docstring)."""
    from afsp.decision.rules import RulesDecisionMaker
    from afsp.scenario.loader import load_scenario

    rows = json.loads(template_text(version, "examples.json"))
    rules = RulesDecisionMaker()
    examples = []
    for row in rows:
        scenario = load_scenario(row["scenario"])
        request = DecisionRequest.from_scenario(scenario, ego_x=float(row["ego_x"]),
                                                ego_lane=int(row["ego_lane"]))
        directives = tuple(Directive.parse(d) for d in row["directives"])
        style = Style(row["style"].lower())
        reasoning = rules.plan(request).reasoning
        examples.append(Example(request, DrivePlan.make(directives, style, request.target_speed,
                                                        StyleSpeeds(), reasoning), row.get("note", "")))
    return tuple(examples)


@dataclass(frozen=True)
class Prompt:
    version: str
    answer_format: AnswerFormat
    messages: tuple[Message, ...]

    def as_list(self) -> list[Message]:
        return [dict(m) for m in self.messages]

    @property
    def sha256(self) -> str:
        return hashlib.sha256(json.dumps(self.messages, ensure_ascii=False).encode("utf-8")).hexdigest()

    @property
    def chars(self) -> int:
        return sum(len(m["content"]) for m in self.messages)


class PromptBuilder:
    """Builds chat messages for a request from the templates of one version."""

    def __init__(self, version: str = PROMPT_VERSION, answer_format: AnswerFormat = "text",
                 n_examples: int = 3) -> None:
        if answer_format not in ("text", "json"):
            raise ValueError(f"answer format: expected 'text' or 'json', got {answer_format!r}")
        if n_examples < 0:
            raise ValueError(f"examples: expected a non-negative count, got {n_examples}")
        self.version = version
        self.answer_format: AnswerFormat = answer_format
        self.n_examples = n_examples
        template_text(version, "role.txt")  # fail early on an unknown version

    def system_text(self) -> str:
        parts = [template_text(self.version, "role.txt"), template_text(self.version, "cot.txt"),
                 template_text(self.version, f"format_{self.answer_format}.txt")]
        return "\n".join(p.strip() for p in parts) + "\n"

    def request_text(self, request: DecisionRequest) -> str:
        topology = request.topology_text or "(no objects detected)"
        return Template(template_text(self.version, "request.txt")).substitute(
            lanes=request.lanes, lane_width=f"{request.lane_width:g}", top_lane=request.lanes - 1,
            ego_lane=request.ego_lane, goal_lane=request.goal_lane,
            goal_distance=f"{request.goal_distance:.1f}",
            target_speed=f"{request.target_speed:g}", topology=topology)

    def build(self, request: DecisionRequest) -> Prompt:
        messages: list[Message] = [{"role": "system", "content": self.system_text()}]
        for example in load_examples(self.version)[: self.n_examples]:
            messages.append({"role": "user", "content": self.request_text(example.request)})
            messages.append({"role": "assistant", "content": format_answer(example.plan, self.answer_format)})
        messages.append({"role": "user", "content": self.request_text(request)})
        return Prompt(self.version, self.answer_format, tuple(messages))

    def repair(self, prompt: Prompt, answer: str, error: str) -> Prompt:
        """The prompt extended by the bad answer and a request to answer again, quoting the error."""
        text = Template(template_text(self.version, "repair.txt")).substitute(error=error)
        messages = (*prompt.messages, {"role": "assistant", "content": answer},
                    {"role": "user", "content": text})
        return Prompt(prompt.version, prompt.answer_format, messages)
