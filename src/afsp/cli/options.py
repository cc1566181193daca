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


def decision_source(guide: str | None, decider: str) -> dict:
    """RunConfig fields for where the AFSP stack's directives come from."""
    if guide:
        return {"guide": parse_guide(guide)}
    if decider == "guide":
        return {}
    raise ValueError(f"--decider: expected guide, got {decider!r}")
