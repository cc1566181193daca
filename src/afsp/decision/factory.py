"""``make_decision_maker(name, **options)``: the one place that turns a decider name and options into a maker.

Names: ``rules`` (offline default), ``openai`` (any OpenAI-compatible server), ``replay`` (a cassette,
optionally recording an ``openai`` backend). Options, all optional:

* every maker: ``speeds`` (:class:`StyleSpeeds`);
* ``rules``: ``rules_config`` (:class:`RulesConfig`);
* ``openai`` and ``replay``: ``model``, ``base_url``, ``api_key_env``, ``timeout_s``, ``max_retries``,
  ``temperature``, ``max_tokens``, ``answer_format`` (``text`` | ``json``; ``json`` also asks for JSON mode),
  ``prompt_version`` (``auto`` (default): ``v1`` for static scenes, ``v3`` with moving objects; or a version),
  ``n_examples``, ``verify`` (bool), ``repair`` (bool), ``budget_s`` (real time one decision
  may wait in all, e.g. a runtime's job timeout);
* ``replay``: ``cassette`` (path, required), ``record`` (bool: wrap an ``openai`` backend and append its
  answers), ``on_miss`` (``error`` | ``fallback``).

Unknown names or options raise ``ValueError`` naming them.
"""

from __future__ import annotations

from typing import Any

from afsp.decision.backends import DEFAULT_MODEL, OpenAIChat, OpenAIConfig, ReplayChat
from afsp.decision.llm import LLMDecisionMaker
from afsp.decision.plan import StyleSpeeds
from afsp.decision.prompts import DEFAULT_PROMPT_VERSION, PromptBuilder
from afsp.decision.request import DecisionMaker
from afsp.decision.rules import RulesDecisionMaker

DECIDERS = ("rules", "openai", "replay")
_COMMON = {"speeds"}
_LLM = {"model", "base_url", "api_key_env", "timeout_s", "max_retries", "temperature", "max_tokens",
        "answer_format", "prompt_version", "n_examples", "verify", "repair", "budget_s"}
_ALLOWED = {"rules": _COMMON | {"rules_config"}, "openai": _COMMON | _LLM,
            "replay": _COMMON | _LLM | {"cassette", "record", "on_miss"}}


def make_decision_maker(name: str, **options: Any) -> DecisionMaker:
    """A decision maker by name (module docstring)."""
    if name not in DECIDERS:
        raise ValueError(f"decider: expected one of {', '.join(DECIDERS)}, got {name!r}")
    unknown = sorted(set(options) - _ALLOWED[name])
    if unknown:
        raise ValueError(f"decider {name}: unknown option(s) {', '.join(unknown)}; expected some of "
                         f"{', '.join(sorted(_ALLOWED[name]))}")
    speeds = options.get("speeds") or StyleSpeeds()
    if name == "rules":
        return RulesDecisionMaker(options.get("rules_config"), speeds)
    answer_format = options.get("answer_format", "text")
    config = OpenAIConfig(model=options.get("model") or DEFAULT_MODEL, base_url=options.get("base_url"),
                          api_key_env=options.get("api_key_env", "OPENAI_API_KEY"),
                          timeout_s=float(options.get("timeout_s", 30.0)),
                          max_retries=int(options.get("max_retries", 2)),
                          temperature=float(options.get("temperature", 0.0)),
                          max_tokens=int(options.get("max_tokens", 800)), json_mode=answer_format == "json")
    prompts = PromptBuilder(options.get("prompt_version", DEFAULT_PROMPT_VERSION), answer_format,
                            int(options.get("n_examples", 3)))
    llm_options = dict(prompts=prompts, speeds=speeds, verify=bool(options.get("verify", True)),
                       repair=bool(options.get("repair", True)), fallback=RulesDecisionMaker(speeds=speeds),
                       budget_s=options.get("budget_s"))
    if name == "openai":
        return LLMDecisionMaker(OpenAIChat(config), name="openai", **llm_options)
    cassette = options.get("cassette")
    if not cassette:
        raise ValueError("decider replay: expected a cassette path (--cassette FILE)")
    record = bool(options.get("record", False))
    chat = ReplayChat(cassette, mode="record" if record else "replay",
                      inner=OpenAIChat(config) if record else None, model=config.model,
                      on_miss=options.get("on_miss", "error"))
    return LLMDecisionMaker(chat, name="replay", **llm_options)
