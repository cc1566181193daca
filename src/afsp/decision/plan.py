"""The DrivePlan S: reasoning text, 1–6 lateral directives and a driving style mapped to a reference speed.

Answers from a language model are parsed by :func:`parse_answer`, which accepts either a JSON object or the
paper's text schema::

    Reasoning: <free text, may span lines>
    Drive Plan: [RIGHT, KEEP, LEFT]
    Drive Style: Normal

Both are read tolerantly — field names and values in any case, markdown emphasis and bullets, code fences,
prose before and after — and everything else is rejected with a one-line reason (:class:`PlanParseError`).
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from enum import StrEnum
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from afsp.scenario.model import Directive

PLAN_VERSION = 1
MAX_DIRECTIVES = 6
"""The most directives a plan may carry (the paper's plans have 1 to 6)."""


class Style(StrEnum):
    """Driving style; it sets the reference speed through :class:`StyleSpeeds`."""

    CONSERVATIVE = "conservative"
    NORMAL = "normal"
    AGGRESSIVE = "aggressive"


@dataclass(frozen=True)
class StyleSpeeds:
    """Reference speed of each style as a factor of the scenario's target speed (dimensionless)."""

    conservative: float = 0.75
    normal: float = 1.0
    aggressive: float = 1.25

    def __post_init__(self) -> None:
        if not 0.0 < self.conservative <= self.normal <= self.aggressive:
            raise ValueError("style speeds: expected 0 < conservative <= normal <= aggressive, got "
                             f"{self.conservative}, {self.normal}, {self.aggressive}")

    def factor(self, style: Style) -> float:
        return {Style.CONSERVATIVE: self.conservative, Style.NORMAL: self.normal,
                Style.AGGRESSIVE: self.aggressive}[style]

    def speed(self, style: Style, target_speed: float) -> float:
        """Reference speed [m/s] of a style for a target speed [m/s]."""
        return self.factor(style) * target_speed

    @classmethod
    def parse(cls, text: str) -> StyleSpeeds:
        """From ``"c,n,a"`` (three factors)."""
        parts = [p for p in text.split(",") if p.strip()]
        try:
            values = [float(p) for p in parts]
        except ValueError:
            values = []
        if len(values) != 3:
            raise ValueError("style speeds: expected three factors 'conservative,normal,aggressive', "
                             f"got {text!r}")
        return cls(*values)


class DrivePlan(BaseModel):
    """A decision: what the cloud sends to the planner."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    version: Literal[1] = PLAN_VERSION
    reasoning: str = ""
    directives: Annotated[tuple[Directive, ...], Field(min_length=1, max_length=MAX_DIRECTIVES)]
    style: Style = Style.NORMAL
    reference_speed: float = Field(gt=0.0, description="reference speed for the style [m/s]")

    @classmethod
    def make(cls, directives: tuple[Directive, ...] | list[Directive], style: Style, target_speed: float,
             speeds: StyleSpeeds | None = None, reasoning: str = "") -> DrivePlan:
        """A plan whose reference speed follows from the style."""
        speeds = speeds or StyleSpeeds()
        return cls(reasoning=reasoning, directives=tuple(directives), style=style,
                   reference_speed=speeds.speed(style, target_speed))

    def tokens(self) -> list[str]:
        return [d.value.upper() for d in self.directives]


class PlanParseError(ValueError):
    """An answer is not a usable plan; the message says why in one line."""


# ---- answer formatting (used for the in-context examples and the rules maker's text) ----

def format_answer(plan: DrivePlan, answer_format: Literal["text", "json"] = "text") -> str:
    """The plan in the answer format the prompt asks for."""
    if answer_format == "json":
        return json.dumps({"reasoning": plan.reasoning, "drive_plan": plan.tokens(),
                           "drive_style": plan.style.value.capitalize()}, ensure_ascii=False)
    return (f"Reasoning: {plan.reasoning}\nDrive Plan: [{', '.join(plan.tokens())}]\n"
            f"Drive Style: {plan.style.value.capitalize()}")


# ---- parsing ----

_FILLER_WORDS = {"lane", "change", "to", "the", "go", "move", "shift", "turn", "stay", "in", "a", "one"}
_FENCE = re.compile(r"```[a-zA-Z]*\s*\n?(.*?)```", re.DOTALL)
_FIELD = re.compile(
    r"^[ \t>*#_\-•]*(?:\d+[.)][ \t]*)?[*_]*[ \t]*(?P<name>reasoning|drive[ \t_\-]*plan|drive[ \t_\-]*style)"
    r"[ \t]*[*_]*[ \t]*[:=：\-–][ \t]*[*_]*(?P<value>.*)$",
    re.IGNORECASE | re.MULTILINE,
)


@dataclass(frozen=True)
class ParsedAnswer:
    reasoning: str
    directives: tuple[Directive, ...]
    style: Style


def _norm_key(key: str) -> str:
    return re.sub(r"[^a-z]", "", key.lower())


def _directive_tokens(value: Any, field: str) -> tuple[Directive, ...]:
    if isinstance(value, list | tuple):
        items = [str(v) for v in value]
    elif isinstance(value, str):
        text = value.strip().strip("[](){}")
        items = re.split(r"\s*(?:,|;|->|=>|→|>|\|)\s*|\s+then\s+", text, flags=re.IGNORECASE)
    else:
        raise PlanParseError(f"{field}: expected a list of LEFT/KEEP/RIGHT, got {type(value).__name__}")
    items = [i for i in items if i.strip().strip("'\"[]()`*")]
    if not items:
        raise PlanParseError(f"{field}: expected 1 to {MAX_DIRECTIVES} directives of LEFT/KEEP/RIGHT, "
                             "got none")
    directives = []
    for item in items:
        words = re.findall(r"[a-z]+", item.lower())
        named = [w for w in words if w in ("left", "keep", "right")]
        others = [w for w in words if w not in ("left", "keep", "right") and w not in _FILLER_WORDS]
        if len(named) != 1 or others:
            raise PlanParseError(f"{field}: token {item.strip()!r} is not one of LEFT, KEEP, RIGHT")
        directives.append(Directive(named[0]))
    if len(directives) > MAX_DIRECTIVES:
        raise PlanParseError(f"{field}: expected 1 to {MAX_DIRECTIVES} directives, got {len(directives)}")
    return tuple(directives)


def _style(value: Any, field: str) -> Style:
    if not isinstance(value, str):
        raise PlanParseError(f"{field}: expected one of Conservative, Normal, Aggressive, got {value!r}")
    words = re.findall(r"[a-z]+", value.lower())
    named = [w for w in words if w in {s.value for s in Style}]
    if len(named) != 1 or len(words) > 2:
        raise PlanParseError(f"{field}: expected one of Conservative, Normal, Aggressive, "
                             f"got {value.strip()!r}")
    return Style(named[0])


def _json_objects(text: str) -> list[dict]:
    decoder = json.JSONDecoder()
    found = []
    for start in [m.start() for m in re.finditer(r"\{", text)]:
        try:
            value, _ = decoder.raw_decode(text, start)
        except json.JSONDecodeError:
            continue
        if isinstance(value, dict):
            found.append(value)
    return found


def _from_json(obj: dict) -> ParsedAnswer:
    keys = {_norm_key(k): v for k, v in obj.items()}
    plan_key = next((k for k in ("driveplan", "plan", "directives") if k in keys), None)
    if plan_key is None:
        raise PlanParseError("JSON answer: missing key 'drive_plan' (a list of LEFT/KEEP/RIGHT)")
    style_key = next((k for k in ("drivestyle", "style") if k in keys), None)
    if style_key is None:
        raise PlanParseError("JSON answer: missing key 'drive_style' (Conservative, Normal or Aggressive)")
    reasoning = keys.get("reasoning", "")
    if not isinstance(reasoning, str):
        reasoning = json.dumps(reasoning, ensure_ascii=False)
    return ParsedAnswer(reasoning.strip(), _directive_tokens(keys[plan_key], "drive_plan"),
                        _style(keys[style_key], "drive_style"))


def _from_text(text: str) -> ParsedAnswer:
    matches = list(_FIELD.finditer(text))
    fields: dict[str, str] = {}
    for index, match in enumerate(matches):
        name = _norm_key(match["name"])
        if name in fields:
            continue  # the first occurrence wins; later ones are usually echoes in prose
        if name == "reasoning":
            end = matches[index + 1].start() if index + 1 < len(matches) else len(text)
            value = match["value"] + text[match.end():end]
        else:
            value = match["value"]
        fields[name] = value.strip().strip("*_`").strip()
    if "driveplan" not in fields:
        raise PlanParseError("answer: no 'Drive Plan:' field and no JSON object with 'drive_plan'")
    if "drivestyle" not in fields:
        raise PlanParseError("answer: no 'Drive Style:' field (Conservative, Normal or Aggressive)")
    return ParsedAnswer(fields.get("reasoning", ""), _directive_tokens(fields["driveplan"], "Drive Plan"),
                        _style(fields["drivestyle"], "Drive Style"))


def parse_plan_text(text: str | None) -> ParsedAnswer:
    """Parse an answer into its fields (see the module docstring); raises :class:`PlanParseError`."""
    if text is None or not text.strip():
        raise PlanParseError("answer: empty")
    candidates = [m.group(1) for m in _FENCE.finditer(text)] + [text]
    json_error: PlanParseError | None = None
    for candidate in candidates:
        for obj in _json_objects(candidate):
            try:
                return _from_json(obj)
            except PlanParseError as exc:
                json_error = json_error or exc
    if _FIELD.search(text) is None and json_error is not None:
        raise json_error
    return _from_text(text)


def parse_answer(text: str | None, target_speed: float, speeds: StyleSpeeds | None = None) -> DrivePlan:
    """A DrivePlan from a model's answer; the reference speed follows from the style."""
    parsed = parse_plan_text(text)
    return DrivePlan.make(parsed.directives, parsed.style, target_speed, speeds, parsed.reasoning)
