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

Versions (:data:`PROMPT_VERSIONS`): ``v1`` is the paper's prompt. ``v2`` adds moving traffic — the request
states the ego's speed and explains the topology's relative speeds, the chain of thought asks to overtake or
follow by the lead's speed and the front/rear time gaps at the predicted times, and its examples come from
moving traffic; it inherits the parts it does not redefine (role, formats, repair) from ``v1``. ``v3`` adds the
rules decider's speed incentive to ``v2``'s chain of thought (follow in a neighbouring lane whose traffic
ahead moves at least 1 m/s faster, ``RulesConfig.faster_lane_gain``) and an example of it; the rest is
``v2``'s. The default, ``auto``, asks with ``v1`` — exactly the paper's prompt, byte for byte as before —
unless some object in the request moves, and with the newest motion version (``v3``) then; any version can be
named instead, so a prompt recorded with ``v2`` is asked again unchanged. An example row may replace the
scenario's obstacles (``obstacles``) to show moving traffic on a built-in road.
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
"""The paper's prompt."""
MOTION_PROMPT_VERSION = "v3"
"""The prompt with speeds, examples from moving traffic and the follow decision's speed incentive."""
AUTO_PROMPT_VERSION = "auto"
"""Pick per request: v1 for a static scene, the motion version when an object moves."""
DEFAULT_PROMPT_VERSION = AUTO_PROMPT_VERSION
PROMPT_VERSIONS: dict[str, str | None] = {"v1": None, "v2": "v1", "v3": "v2"}
"""Every registered version and the version whose template files it falls back to for parts it lacks."""
AnswerFormat = Literal["text", "json"]
Message = dict[str, str]


@lru_cache(maxsize=64)
def template_text(version: str, part: str) -> str:
    """The text of one template file; raises ValueError naming the file when it does not exist."""
    name = f"{version}_{part}"
    path = resources.files("afsp.decision").joinpath("prompts", name)
    if not path.is_file():
        base = PROMPT_VERSIONS.get(version)
        if base is not None:
            return template_text(base, part)
        raise ValueError(f"prompt version {version!r}: no template file prompts/{name}")
    return path.read_text(encoding="utf-8")


def resolve_version(version: str, request: DecisionRequest) -> str:
    """The concrete version a request is asked with (``auto``: v3 when an object moves, else v1)."""
    if version != AUTO_PROMPT_VERSION:
        return version
    moving = any(node.moving for node in request.topology.nodes)
    return MOTION_PROMPT_VERSION if moving else PROMPT_VERSION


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
        if "obstacles" in row:
            scenario = scenario.with_changes(obstacles=row["obstacles"])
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

    def __init__(self, version: str = DEFAULT_PROMPT_VERSION, answer_format: AnswerFormat = "text",
                 n_examples: int = 3) -> None:
        if answer_format not in ("text", "json"):
            raise ValueError(f"answer format: expected 'text' or 'json', got {answer_format!r}")
        if n_examples < 0:
            raise ValueError(f"examples: expected a non-negative count, got {n_examples}")
        self.version = version
        self.answer_format: AnswerFormat = answer_format
        self.n_examples = n_examples
        for concrete in (PROMPT_VERSION, MOTION_PROMPT_VERSION) if version == AUTO_PROMPT_VERSION else (version,):
            template_text(concrete, "role.txt")  # fail early on an unknown version

    def system_text(self, version: str | None = None) -> str:
        version = version or self._static_version()
        parts = [template_text(version, "role.txt"), template_text(version, "cot.txt"),
                 template_text(version, f"format_{self.answer_format}.txt")]
        return "\n".join(p.strip() for p in parts) + "\n"

    def request_text(self, request: DecisionRequest, version: str | None = None) -> str:
        version = version or resolve_version(self.version, request)
        topology = request.topology_text or "(no objects detected)"
        return Template(template_text(version, "request.txt")).substitute(
            lanes=request.lanes, lane_width=f"{request.lane_width:g}", top_lane=request.lanes - 1,
            ego_lane=request.ego_lane, goal_lane=request.goal_lane,
            goal_distance=f"{request.goal_distance:.1f}",
            target_speed=f"{request.target_speed:g}", ego_speed=f"{request.ego_speed:.1f}", topology=topology)

    def _static_version(self) -> str:
        return PROMPT_VERSION if self.version == AUTO_PROMPT_VERSION else self.version

    def build(self, request: DecisionRequest) -> Prompt:
        version = resolve_version(self.version, request)
        messages: list[Message] = [{"role": "system", "content": self.system_text(version)}]
        for example in load_examples(version)[: self.n_examples]:
            messages.append({"role": "user", "content": self.request_text(example.request, version)})
            messages.append({"role": "assistant", "content": format_answer(example.plan, self.answer_format)})
        messages.append({"role": "user", "content": self.request_text(request, version)})
        return Prompt(version, self.answer_format, tuple(messages))

    def repair(self, prompt: Prompt, answer: str, error: str) -> Prompt:
        """The prompt extended by the bad answer and a request to answer again, quoting the error."""
        text = Template(template_text(prompt.version, "repair.txt")).substitute(error=error)
        messages = (*prompt.messages, {"role": "assistant", "content": answer},
                    {"role": "user", "content": text})
        return Prompt(prompt.version, prompt.answer_format, messages)
