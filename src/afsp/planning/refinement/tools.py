"""The three refinement tools of the paper, as plain functions with JSON schemas.

* ``SelectRefHyperparams(scene, guidance)`` → a warm-start θ: that of the nearest accepted scene in memory with
  the same guidance, else θ0 = (−5, 1, 5, 0.8);
* ``AStarPathGenerate(guidance, theta, trial)`` → the structured feedback of :mod:`.feedback` plus the verdict of
  :mod:`.acceptance` — not the path; the full plan is stored as an artifact and referenced by id;
* ``SaveScene(scene, guidance, theta)`` → stores θ* with the scene's features in memory.

A :class:`ToolBox` binds the tools to one scene (the scenario being refined), a memory and an artifact store.
:meth:`ToolBox.call` is the entry point for agents: it takes the tool name and raw JSON arguments and always
returns a JSON-able dict — bad arguments give ``{"error": "..."}``, never an exception.
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from afsp.planning.grid import LaneGrid, build_grid
from afsp.planning.refinement.acceptance import DEFAULT_RULE, AcceptanceRule, Verdict, judge
from afsp.planning.refinement.features import SceneFeatures, scene_features
from afsp.planning.refinement.feedback import TrialFeedback, build_feedback
from afsp.planning.refinement.memory import Memory, MemoryRow
from afsp.planning.scenario_plan import ScenarioPlan, plan_scenario
from afsp.planning.semantic_astar import DEFAULT_COSTS, PlannerParams, SemanticCosts
from afsp.safe_names import SAFE_STEM, short_hash, slug
from afsp.scenario.model import Directive, Scenario

log = logging.getLogger(__name__)

THETA_BOUNDS = ((-20.0, -0.05), (0.0, 20.0), (0.0, 20.0), (0.0, 20.0))
"""Allowed range of each of C_CORR, C_DELAY, C_WRONG, C_OVER (C_CORR must stay a reward)."""
THETA_NAMES = ("C_CORR", "C_DELAY", "C_WRONG", "C_OVER")
TOOL_NAMES = ("SelectRefHyperparams", "AStarPathGenerate", "SaveScene")


class ToolError(ValueError):
    """A tool was called with arguments it cannot use; the message names the argument and the expected form."""


_GUIDANCE_SCHEMA = {"type": "array", "items": {"type": "string", "enum": ["left", "keep", "right"]},
                    "minItems": 1, "maxItems": 10,
                    "description": "The directive sequence, e.g. [\"right\", \"keep\", \"left\"]."}
_THETA_SCHEMA = {"type": "array", "items": {"type": "number"}, "minItems": 4, "maxItems": 4,
                 "description": "theta = [C_CORR, C_DELAY, C_WRONG, C_OVER]; C_CORR < 0 rewards realizing a "
                                "directive, C_DELAY prices each step a lateral directive waits, C_WRONG a lateral "
                                "move against the current directive, C_OVER a repeated lateral move."}
_SCENE_SCHEMA = {"type": "string", "description": "Name of the scene being refined (optional)."}

TOOL_SCHEMAS: dict[str, dict] = {
    "SelectRefHyperparams": {
        "type": "function",
        "function": {
            "name": "SelectRefHyperparams",
            "description": "Warm-start theta for the scene: the theta of the most similar scene in memory that "
                           "was accepted with the same guidance, else the default (-5, 1, 5, 0.8).",
            "parameters": {"type": "object", "properties": {"scene": _SCENE_SCHEMA, "guidance": _GUIDANCE_SCHEMA},
                           "additionalProperties": False},
        },
    },
    "AStarPathGenerate": {
        "type": "function",
        "function": {
            "name": "AStarPathGenerate",
            "description": "Run the Semantic-Guided A* with this guidance and theta. Returns structured feedback, "
                           "not the path: for each directive where its cost triggered, the obstacle it relates to "
                           "and the distance to it; completeness, clearance, OVERACT count; and whether the trial "
                           "is acceptable with the violations.",
            "parameters": {"type": "object",
                           "properties": {"guidance": _GUIDANCE_SCHEMA, "theta": _THETA_SCHEMA,
                                          "trial": {"type": "integer", "minimum": 1,
                                                    "description": "1-based trial number."}},
                           "required": ["guidance", "theta", "trial"], "additionalProperties": False},
        },
    },
    "SaveScene": {
        "type": "function",
        "function": {
            "name": "SaveScene",
            "description": "Store the scene with its guidance and the final theta in memory, so similar scenes "
                           "warm-start from it. Call it once, with a theta whose trial was acceptable.",
            "parameters": {"type": "object",
                           "properties": {"scene": _SCENE_SCHEMA, "guidance": _GUIDANCE_SCHEMA,
                                          "theta": _THETA_SCHEMA},
                           "required": ["guidance", "theta"], "additionalProperties": False},
        },
    },
}


def parse_theta_argument(value: object, name: str = "theta") -> SemanticCosts:
    """Validate a θ given as a list of four numbers within :data:`THETA_BOUNDS`."""
    if isinstance(value, str):
        try:
            return parse_theta_argument(SemanticCosts.parse(value), name)
        except ValueError as exc:
            raise ToolError(str(exc)) from None
    if not isinstance(value, list | tuple) or len(value) != 4:
        raise ToolError(f"{name}: expected four numbers [C_CORR, C_DELAY, C_WRONG, C_OVER], got {value!r}")
    numbers = []
    for label, v, (low, high) in zip(THETA_NAMES, value, THETA_BOUNDS, strict=True):
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise ToolError(f"{name}: {label} must be a finite number, got {v!r}")
        if not low <= v <= high:
            raise ToolError(f"{name}: {label} must be in [{low:g}, {high:g}], got {v:g}")
        numbers.append(float(v))
    return SemanticCosts(*numbers)


def parse_guidance_argument(value: object) -> tuple[Directive, ...]:
    if isinstance(value, str):
        value = [p for p in value.split(",") if p.strip()]
    if not isinstance(value, list | tuple) or not 1 <= len(value) <= 10:
        raise ToolError(f"guidance: expected a list of 1 to 10 directives (left, keep, right), got {value!r}")
    try:
        return tuple(Directive.parse(str(v)) for v in value)
    except ValueError as exc:
        raise ToolError(f"guidance: {exc}") from None


class ArtifactStore:
    """Full plans of trials, by id: JSON files in ``directory``, or kept in memory when it is None."""

    def __init__(self, directory: Path | None = None) -> None:
        self.directory = directory
        self._kept: dict[str, dict] = {}

    def put(self, prefix: str, data: dict, key: object = None) -> str:
        """Store ``data``; the id is a safe slug of ``prefix`` plus a hash of ``prefix`` and ``key`` (default:
        of ``data``), so the same trial gets the same id on every run. ``prefix`` carries the scenario's name,
        which is user text: it never becomes a path (``../../x`` is slugged to ``x``)."""
        text = json.dumps(data, sort_keys=True)
        identity = json.dumps([prefix, key if key is not None else data], sort_keys=True)
        artifact = f"{slug(prefix) or 'trial'}-{short_hash(identity, 12)}"
        if self.directory is None:
            self._kept[artifact] = data
        else:
            self.directory.mkdir(parents=True, exist_ok=True)
            (self.directory / f"{artifact}.json").write_text(text, encoding="utf-8")
        return artifact

    def get(self, artifact: str) -> dict:
        if not SAFE_STEM.fullmatch(artifact):
            raise KeyError(f"artifact {artifact[:60]!r}: not an artifact id")
        if self.directory is None:
            if artifact not in self._kept:
                raise KeyError(f"artifact {artifact!r}: not stored")
            return self._kept[artifact]
        path = self.directory / f"{artifact}.json"
        if not path.is_file():
            raise KeyError(f"artifact {artifact!r}: no file {path}")
        return json.loads(path.read_text(encoding="utf-8"))

    def path(self, artifact: str) -> Path | None:
        return None if self.directory is None else self.directory / f"{artifact}.json"


@dataclass
class TrialRecord:
    """One evaluated trial, as the tool produced it."""

    feedback: TrialFeedback
    verdict: Verdict
    plan: ScenarioPlan


@dataclass
class ToolBox:
    """The three tools bound to one scene (module docstring)."""

    scenario: Scenario
    guidance: tuple[Directive, ...]
    memory: Memory | None = None
    artifacts: ArtifactStore = field(default_factory=ArtifactStore)
    rule: AcceptanceRule = DEFAULT_RULE
    source: str = "rules"
    max_distance: float = math.inf
    """Memory neighbours farther than this (scaled feature distance) are not used for warm starts."""
    planner: PlannerParams = PlannerParams()
    """The planner the trials run (the stack's move set), so that θ is refined for the path that is driven."""
    trials: list[TrialRecord] = field(default_factory=list)
    saved: list[int] = field(default_factory=list)
    grid: LaneGrid = field(init=False)
    features: SceneFeatures = field(init=False)

    def __post_init__(self) -> None:
        self.grid = build_grid(self.scenario)
        self.features = scene_features(self.scenario, self.grid)

    @property
    def scene(self) -> str:
        return self.scenario.name

    def _check_scene(self, scene: object) -> None:
        if scene is not None and scene != self.scene:
            raise ToolError(f"scene: expected {self.scene!r} (the scene of this session), got {scene!r}")

    # ---- the tools ---------------------------------------------------------------------------------------------

    def select_ref_hyperparams(self, scene: str | None = None,
                               guidance: Sequence[str] | Sequence[Directive] | None = None) -> dict:
        """SelectRefHyperparams: θ of the nearest accepted scene with the same guidance, else θ0."""
        self._check_scene(scene)
        directives = parse_guidance_argument(guidance) if guidance is not None else self.guidance
        found = self.memory.nearest(self.features, directives, self.max_distance) if self.memory else None
        if found is None:
            return {"theta": list(DEFAULT_COSTS), "source": "default", "neighbour": None,
                    "features": self.features.to_json()}
        row, distance = found
        return {"theta": list(row.theta), "source": "memory",
                "neighbour": {"id": row.id, "scene": row.scene, "distance": round(distance, 4),
                              "source": row.source},
                "features": self.features.to_json()}

    def astar_path_generate(self, guidance: Sequence[str] | Sequence[Directive], theta: Sequence[float],
                            trial: int) -> dict:
        """AStarPathGenerate: plan, store the full plan as an artifact, return feedback and verdict."""
        directives = parse_guidance_argument(guidance)
        costs = parse_theta_argument(theta)
        if isinstance(trial, bool) or not isinstance(trial, int) or trial < 1:
            raise ToolError(f"trial: expected an integer >= 1, got {trial!r}")
        planned = plan_scenario(self.scenario, directives, costs, grid=self.grid, params=self.planner)
        data = planned.to_json()
        # Timings differ between runs; the id depends only on what determines the path.
        key = {"guidance": [d.value for d in directives], "theta": list(costs), "cells": data["cells"]}
        artifact = self.artifacts.put(f"{self.scene}-t{trial}", data, key)
        feedback = build_feedback(self.grid, planned.result, trial, artifact, planned.reference)
        verdict = judge(feedback, self.rule)
        self.trials.append(TrialRecord(feedback, verdict, planned))
        log.info("trial %d theta %s acceptable %s", trial, list(costs), verdict.acceptable)
        return {**feedback.to_json(), "acceptable": verdict.acceptable,
                "violations": [v.to_json() for v in verdict.violations]}

    def save_scene(self, guidance: Sequence[str] | Sequence[Directive], theta: Sequence[float],
                   scene: str | None = None) -> dict:
        """SaveScene: store θ* for this scene and guidance. The row's ``accepted`` flag is the verdict of the
        latest trial with that guidance and θ (evaluated now when there was none)."""
        self._check_scene(scene)
        directives = parse_guidance_argument(guidance)
        costs = parse_theta_argument(theta)
        if self.memory is None:
            raise ToolError("SaveScene: this session has no memory to save into")
        record = next((t for t in reversed(self.trials)
                       if t.feedback.guidance == directives and tuple(t.feedback.theta) == tuple(costs)), None)
        if record is None:
            self.astar_path_generate(list(directives), list(costs), len(self.trials) + 1)
            record = self.trials[-1]
        f = record.feedback
        metrics = {"trials": len(self.trials), "complete": f.complete, "min_clearance": f.min_clearance,
                   "overacts": f.overacts, "cost": f.cost, "violations": [v.kind for v in record.verdict.violations]}
        row = MemoryRow(scene=self.scene, features=self.features.to_json(), guidance=directives,
                        theta=tuple(costs), metrics=metrics, accepted=record.verdict.acceptable,
                        source=self.source)
        # Refining a scene the memory already holds (warm start at distance 0, accepted at once) must not add
        # the same row again on every run.
        existing = self.memory.identical(row)
        row_id = existing.id if existing is not None else self.memory.add(row)
        if record.verdict.acceptable:
            self.saved.append(row_id)
        return {"saved": True, "id": row_id, "accepted": record.verdict.acceptable, "scene": self.scene,
                "existing": existing is not None}

    # ---- the agent's entry point -------------------------------------------------------------------------------

    def call(self, name: str, arguments: str | dict | None) -> dict:
        """Run a tool by name on raw JSON arguments; errors come back as ``{"error": ...}``."""
        try:
            if isinstance(arguments, str):
                try:
                    args = json.loads(arguments) if arguments.strip() else {}
                except json.JSONDecodeError as exc:
                    raise ToolError(f"arguments: not valid JSON ({exc.msg} at column {exc.colno})") from None
            else:
                args = dict(arguments or {})
            if not isinstance(args, dict):
                raise ToolError(f"arguments: expected a JSON object, got {type(args).__name__}")
            return self._dispatch(name, args)
        except ToolError as exc:
            log.info("tool %s refused: %s", name, exc)
            return {"error": str(exc)}

    def _dispatch(self, name: str, args: dict[str, Any]) -> dict:
        allowed = TOOL_SCHEMAS.get(name, {}).get("function", {}).get("parameters", {})
        if not allowed:
            raise ToolError(f"tool: expected one of {', '.join(TOOL_NAMES)}, got {name!r}")
        unknown = sorted(set(args) - set(allowed["properties"]))
        if unknown:
            raise ToolError(f"{name}: unknown argument(s) {', '.join(unknown)}")
        missing = [k for k in allowed.get("required", []) if k not in args]
        if missing:
            raise ToolError(f"{name}: missing argument(s) {', '.join(missing)}")
        if name == "SelectRefHyperparams":
            return self.select_ref_hyperparams(args.get("scene"), args.get("guidance"))
        if name == "AStarPathGenerate":
            return self.astar_path_generate(args["guidance"], args["theta"], args["trial"])
        return self.save_scene(args["guidance"], args["theta"], args.get("scene"))
