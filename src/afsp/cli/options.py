"""Option parsing shared by the closed-loop commands."""

from __future__ import annotations

from afsp.planning import SemanticCosts, parse_guide
from afsp.runtime import METHODS


def parse_method(text: str) -> str:
    if text not in METHODS:
        raise ValueError(f"--method: expected one of {', '.join(METHODS)}, got {text!r}")
    return text


def parse_methods(text: str) -> tuple[str, ...]:
    return tuple(parse_method(part.strip()) for part in text.split(",") if part.strip())


def parse_theta(text: str | None) -> SemanticCosts:
    return SemanticCosts.parse(text) if text else SemanticCosts()


DECIDER_CHOICES = ("rules", "scenario", "openai", "replay")


def decision_source(guide: str | None, decider: str, base_url: str | None = None, model: str | None = None,
                    cassette: str | None = None) -> dict:
    """RunConfig fields for where the AFSP stack's directives come from."""
    if guide:
        return {"guide": parse_guide(guide)}
    if decider not in DECIDER_CHOICES:
        raise ValueError(f"--decider: expected one of {', '.join(DECIDER_CHOICES)}, got {decider!r}")
    options: dict[str, object] = {}
    if decider in ("openai", "replay"):
        options.update({k: v for k, v in (("base_url", base_url), ("model", model)) if v})
    if decider == "replay":
        if not cassette:
            raise ValueError("--cassette: the replay decider needs a cassette file (JSON lines)")
        options["cassette"] = cassette
    return {"decider": decider, "decider_options": tuple(sorted(options.items()))}
