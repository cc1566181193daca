"""Loading scenarios from YAML files or the built-in set, with one-line errors that name every bad key.

A file is read defensively (limits in :mod:`afsp.scenario.limits`): at most ``MAX_FILE_BYTES``; libyaml's
parser where PyYAML has it (the pure-Python one takes seconds per MB); nesting, aliases and the size of the
document once its aliases are expanded are bounded before anything is built from it, so an alias bomb or a
deeply nested file is refused in milliseconds. Booleans are YAML 1.2's ``true``/``false`` only: ``name: off``
or ``name: no`` stays the string it looks like (YAML 1.1 read them as booleans).

Every error of the file is reported, ``; ``-separated on one line: every key that fails its own check, and the
checks across keys (lanes, goal, obstacles on the road) for the parts that passed theirs.
"""

from __future__ import annotations

import copy
import re
from importlib import resources
from pathlib import Path

import yaml
from pydantic import ValidationError

from afsp.scenario import limits as L
from afsp.scenario.model import Scenario

_DATA = "afsp.scenario.data"
_BOOL_TAG = "tag:yaml.org,2002:bool"
MAX_REPORTED_ERRORS = 10
"""Errors listed for one file; the rest are counted."""


class ScenarioError(ValueError):
    """A scenario could not be loaded; the message is one line naming the file and the offending keys."""


_Base = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


class _Loader(_Base):  # type: ignore[misc, valid-type]
    """The safe loader (libyaml's when available) with YAML 1.2 booleans (module docstring)."""


_Loader.yaml_implicit_resolvers = {
    first: [(tag, regexp) for tag, regexp in resolvers if tag != _BOOL_TAG]
    for first, resolvers in _Base.yaml_implicit_resolvers.items()}
_Loader.add_implicit_resolver(_BOOL_TAG, re.compile(r"^(?:true|True|TRUE|false|False|FALSE)$"), list("tTfF"))
# YAML 1.2 floats that YAML 1.1 reads as strings (``1e9``, ``1.5e3``: an exponent without a sign), so they are
# checked as the numbers they are ("road.length: expected <= 10000, got 1e9", not a quoted string).
_Loader.add_implicit_resolver("tag:yaml.org,2002:float",
                              re.compile(r"^[-+]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)[eE][0-9]+$"), list("-+0123456789."))


def builtin_names() -> list[str]:
    """Names of the scenarios shipped with the package."""
    files = resources.files(_DATA).iterdir()
    return sorted(f.name[:-5] for f in files if f.name.endswith(".yaml"))


def builtin_yaml(name: str) -> str:
    """The YAML text of a built-in scenario."""
    if name not in builtin_names():
        raise ScenarioError(f"unknown built-in scenario {name!r}; expected one of {', '.join(builtin_names())}")
    return resources.files(_DATA).joinpath(f"{name}.yaml").read_text(encoding="utf-8")


# ---- YAML with bounds --------------------------------------------------------------------------------------------

def _check_events(text: str, source: str) -> None:
    """Refuse deep nesting and many aliases from the event stream (libyaml's parser keeps no recursion)."""
    depth = aliases = 0
    for event in yaml.parse(text, Loader=_Loader):
        if isinstance(event, yaml.CollectionStartEvent):
            depth += 1
            if depth > L.MAX_YAML_DEPTH:
                raise ScenarioError(f"{source}: expected at most {L.MAX_YAML_DEPTH} levels of nesting")
        elif isinstance(event, yaml.CollectionEndEvent):
            depth -= 1
        elif isinstance(event, yaml.AliasEvent):
            aliases += 1
            if aliases > L.MAX_YAML_ALIASES:
                raise ScenarioError(f"{source}: expected at most {L.MAX_YAML_ALIASES} aliases (*name)")


def _children(node: yaml.Node) -> list[yaml.Node]:
    if isinstance(node, yaml.SequenceNode):
        return list(node.value)
    if isinstance(node, yaml.MappingNode):
        return [part for pair in node.value for part in pair]
    return []


def _check_expanded_size(root: yaml.Node, source: str) -> None:
    """Count the nodes the document would have with every alias expanded, without expanding anything: an alias
    is the same node object as its anchor, so each distinct node is sized once."""
    sizes: dict[int, int] = {}
    open_nodes: set[int] = set()
    stack: list[tuple[yaml.Node, bool]] = [(root, False)]
    while stack:
        node, children_done = stack.pop()
        key = id(node)
        if children_done:
            open_nodes.discard(key)
            sizes[key] = 1 + sum(sizes[id(c)] for c in _children(node))
            if sizes[key] > L.MAX_YAML_NODES:
                raise ScenarioError(f"{source}: expected at most {L.MAX_YAML_NODES} values once aliases are "
                                    "expanded")
            continue
        if key in sizes:
            continue
        open_nodes.add(key)
        stack.append((node, True))
        for child in _children(node):
            if id(child) in open_nodes:
                raise ScenarioError(f"{source}: an alias refers to a mapping or list that contains it")
            if id(child) not in sizes:
                stack.append((child, False))


def read_yaml(text: str, source: str) -> object:
    """Parse one YAML document within the limits (module docstring)."""
    if len(text) > L.MAX_FILE_BYTES:
        raise ScenarioError(f"{source}: expected at most {L.MAX_FILE_BYTES} bytes, got {len(text)}")
    try:
        _check_events(text, source)
        loader = _Loader(text)
        try:
            node = loader.get_single_node()
            if node is None:
                return None
            _check_expanded_size(node, source)
            return loader.construct_document(node)
        finally:
            loader.dispose()
    except ScenarioError:
        raise
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" (line {mark.line + 1})" if mark is not None else ""
        problem = getattr(exc, "problem", None)
        raise ScenarioError(f"{source}: not valid YAML{where}{': ' + problem if problem else ''}") from None
    except ValueError as exc:  # e.g. an integer of thousands of digits (Python refuses to convert it)
        why = "a number of more than 4300 digits" if "digits" in str(exc) else str(exc).splitlines()[0][:120]
        raise ScenarioError(f"{source}: not a usable YAML value ({why})") from None


# ---- validation with every error -----------------------------------------------------------------------------------

def _location(loc: tuple[object, ...]) -> str:
    text = ""
    for part in loc:
        if isinstance(part, int):
            text += f"[{part}]"
        else:
            text += ("." if text else "") + str(part)
    return text or "(top level)"


def _clean_loc(loc: tuple[object, ...]) -> tuple[object, ...]:
    return tuple(p for p in loc if not (isinstance(p, str) and p.startswith(("function-", "tagged-"))))


def _describe(error: dict) -> str:
    message = error["msg"].removeprefix("Value error, ")
    loc = _clean_loc(error["loc"])
    if error["type"] == "extra_forbidden":
        return f"{_location(loc)}: unknown key"
    if error["type"] == "missing":
        return f"{_location(loc)}: missing required key"
    if not loc:  # the scenario's cross-field checks name their keys already
        return message
    got = error.get("input")
    # A validator that quotes the input already says what it got.
    quoted = "got " in message or isinstance(got, dict | list) or got is None
    shown = repr(got) if len(repr(got)) <= 40 else repr(got)[:40] + "…"
    return f"{_location(loc)}: {message}{'' if quoted else f', got {shown}'}"


_STAND_IN_OBSTACLE = {"category": "vehicle", "x": 0.0, "lane": 0, "radius": 1.0}
"""Put where a bad obstacle was for the second pass: valid on any road, so the other obstacles keep their
indices and their own cross-field checks still run."""


def _take_out(data: dict, loc: tuple[object, ...]) -> tuple[object, ...] | None:
    """Take the bad value at ``loc`` out of ``data`` (a bad obstacle is swapped for the stand-in, anything else
    deleted); the location taken out, or None when there was nothing to take."""
    if len(loc) >= 2 and loc[0] == "obstacles" and isinstance(loc[1], int):
        obstacles = data.get("obstacles")
        if isinstance(obstacles, list) and 0 <= loc[1] < len(obstacles):
            obstacles[loc[1]] = dict(_STAND_IN_OBSTACLE)
            return loc[:2]
        return None
    node: object = data
    for part in loc[:-1]:
        try:
            node = node[part]  # type: ignore[index]
        except (KeyError, IndexError, TypeError):
            return None
    if isinstance(node, dict) and loc and loc[-1] in node:
        del node[loc[-1]]
        return loc
    return None


def _caused_by(key: str, removed: set[str]) -> bool:
    """Whether a problem with ``key`` comes from taking out a bad value: the key or one of its parts was."""
    return any(key == r or key.startswith((r + ".", r + "[")) or r.startswith((key + ".", key + "["))
               for r in removed)


def scenario_errors(data: dict) -> list[str]:
    """Every error of a scenario mapping (empty: it is valid).

    Cross-field checks run only once every key passed its own check, so the bad values are taken out and the
    rest validated once more; what that second pass finds in the parts still there is added."""
    try:
        Scenario.model_validate(data)
        return []
    except ValidationError as exc:
        errors = exc.errors()
    messages = [_describe(e) for e in errors]
    trimmed = copy.deepcopy(data)
    taken = [_take_out(trimmed, loc) for loc in (_clean_loc(e["loc"]) for e in errors) if loc]
    removed = {_location(loc) for loc in taken if loc}
    if not removed:
        return messages
    try:
        Scenario.model_validate(trimmed)
    except ValidationError as again:
        for error in again.errors():
            problems = _describe(error).split("; ")
            messages += [m for m in problems if not _caused_by(m.split(":", 1)[0], removed) and m not in messages]
    return messages


def parse_scenario(data: object, source: str = "<scenario>") -> Scenario:
    """Validate a mapping (already parsed YAML) as a scenario."""
    if not isinstance(data, dict):
        raise ScenarioError(f"{source}: expected a mapping of scenario keys at the top level")
    try:
        return Scenario.model_validate(data)
    except ValidationError:
        pass
    messages = scenario_errors(data)
    shown = "; ".join(messages[:MAX_REPORTED_ERRORS])
    more = len(messages) - MAX_REPORTED_ERRORS
    raise ScenarioError(f"{source}: {shown}{f'; and {more} more' if more > 0 else ''}") from None


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load a built-in scenario by name or a YAML file by path."""
    text_name = str(name_or_path)
    path = Path(text_name)
    # A directory that happens to share a built-in's name (say ./exp2 holding its outputs) is not a scenario.
    if path.suffix in {".yaml", ".yml"} or path.is_file():
        if not path.is_file():
            raise ScenarioError(f"{text_name}: no such scenario file")
        text, source = _read_text(path, text_name), text_name
    else:
        text, source = builtin_yaml(text_name), text_name
    return parse_scenario(read_yaml(text, source), source)


def _read_text(path: Path, source: str) -> str:
    try:
        with open(path, "rb") as handle:
            raw = handle.read(L.MAX_FILE_BYTES + 1)  # never more than the limit, however large the file
    except OSError as exc:
        raise ScenarioError(f"{source}: cannot read ({exc.strerror})") from None
    if len(raw) > L.MAX_FILE_BYTES:
        raise ScenarioError(f"{source}: expected at most {L.MAX_FILE_BYTES} bytes (a scenario file)")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{source}: not UTF-8 text (byte {exc.start})") from None
