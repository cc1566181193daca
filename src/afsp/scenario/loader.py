"""Loading scenarios from YAML files or the built-in set, with one-line errors that name the key."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import yaml
from pydantic import ValidationError

from afsp.scenario.model import Scenario

_DATA = "afsp.scenario.data"


class ScenarioError(ValueError):
    """A scenario could not be loaded; the message is one line naming the file and the offending key."""


def builtin_names() -> list[str]:
    """Names of the scenarios shipped with the package."""
    files = resources.files(_DATA).iterdir()
    return sorted(f.name[:-5] for f in files if f.name.endswith(".yaml"))


def builtin_yaml(name: str) -> str:
    """The YAML text of a built-in scenario."""
    if name not in builtin_names():
        raise ScenarioError(f"unknown built-in scenario {name!r}; expected one of {', '.join(builtin_names())}")
    return resources.files(_DATA).joinpath(f"{name}.yaml").read_text(encoding="utf-8")


def _location(loc: tuple[object, ...]) -> str:
    text = ""
    for part in loc:
        if isinstance(part, int):
            text += f"[{part}]"
        else:
            text += ("." if text else "") + str(part)
    return text or "(top level)"


def _describe(error: dict) -> str:
    message = error["msg"].removeprefix("Value error, ")
    loc = tuple(p for p in error["loc"] if not (isinstance(p, str) and p.startswith(("function-", "tagged-"))))
    if error["type"] == "extra_forbidden":
        return f"{_location(loc)}: unknown key"
    if error["type"] == "missing":
        return f"{_location(loc)}: missing required key"
    if message.split(":", 1)[0] in {"ego.lane", "goal.lane", "goal.x", "guide"} or message.startswith("obstacles["):
        return message
    got = error.get("input")
    suffix = "" if isinstance(got, dict | list) or got is None else f", got {got!r}"
    return f"{_location(loc)}: {message}{suffix}"


def parse_scenario(data: object, source: str = "<scenario>") -> Scenario:
    """Validate a mapping (already parsed YAML) as a scenario."""
    if not isinstance(data, dict):
        raise ScenarioError(f"{source}: expected a mapping of scenario keys at the top level")
    try:
        return Scenario.model_validate(data)
    except ValidationError as exc:
        raise ScenarioError(f"{source}: {_describe(exc.errors()[0])}") from None


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a built-in scenario by name or a YAML file by path."""
    text_name = str(name_or_path)
    path = Path(text_name)
    # A directory that happens to share a built-in's name (say ./exp2 holding its outputs) is not a scenario.
    if path.suffix in {".yaml", ".yml"} or path.is_file():
        if not path.is_file():
            raise ScenarioError(f"{text_name}: no such scenario file")
        text, source = path.read_text(encoding="utf-8"), text_name
    else:
        text, source = builtin_yaml(text_name), text_name
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" (line {mark.line + 1})" if mark is not None else ""
        raise ScenarioError(f"{source}: not valid YAML{where}") from None
    return parse_scenario(data, source)
