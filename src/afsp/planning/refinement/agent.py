"""The ``llm`` refiner: a tool-calling agent loop over the OpenAI chat-completions API.

The model gets the scene, the guidance, the acceptance rule and the three tools, and calls them itself:
SelectRefHyperparams, then AStarPathGenerate trial after trial, then SaveScene. The loop is bounded by the
number of trials (``max_retries + 1``), a wall-clock budget and a cap on model rounds. It never crashes on the
model's behaviour: a malformed tool call (bad JSON, unknown tool or argument, out-of-range θ) is answered with
the error as the tool's result; a request that times out or fails is retried ``LLMConfig.max_retries`` times, then
the loop stops and reports what it has. Honours ``OPENAI_BASE_URL`` / ``OPENAI_API_KEY`` like the SDK.
"""

from __future__ import annotations

import json
import logging
import time
from dataclasses import dataclass
from typing import Any

from afsp.decision.backends import OpenAIEndpoint  # one endpoint configuration for every LLM user
from afsp.planning.refinement.acceptance import AcceptanceRule
from afsp.planning.refinement.refiners import (
    DEFAULT_MAX_RETRIES,
    RefinementOutcome,
    final_theta,
    traces_from,
)
from afsp.planning.refinement.tools import TOOL_SCHEMAS, ToolBox
from afsp.planning.semantic_astar import DEFAULT_COSTS, SemanticCosts

log = logging.getLogger(__name__)

SYSTEM_PROMPT = """\
You tune the semantic cost weights theta = [C_CORR, C_DELAY, C_WRONG, C_OVER] of a Semantic-Guided A* planner \
for one driving scene, the way an expert would, using three tools.
- C_CORR (< 0) rewards the move that realizes the current directive; C_DELAY prices each step a lateral directive \
waits; C_WRONG prices a lateral move against the current directive; C_OVER prices repeating a lateral move.
- Observed influences: premature triggers -> lower C_DELAY; missed or late directives -> raise |C_CORR| (or \
C_DELAY); contradictions -> raise C_WRONG; detours -> lower C_WRONG; oscillation (OVERACT) -> raise C_OVER. \
Change one weight at a time, by at most a factor of two.
Procedure: call SelectRefHyperparams once; call AStarPathGenerate with trial = 1, 2, ...; read its feedback and \
its "acceptable" verdict; when acceptable, call SaveScene with that theta and finish with a one-line summary. \
Before each new AStarPathGenerate call, say in one sentence which weight you change and why."""


@dataclass(frozen=True, kw_only=True)
class LLMConfig(OpenAIEndpoint):
    """The refinement agent's endpoint (the decision backend's, :class:`~afsp.decision.OpenAIEndpoint`) and its
    budget. Retries are the agent loop's own: ``max_retries`` further attempts after a failed request."""

    timeout_s: float = 60.0
    max_retries: int = 1
    time_budget_s: float = 300.0
    """Limit [s] on the whole refinement."""
    max_rounds: int = 0
    """Cap on model requests; 0: 2 · (max_retries of the refiner + 1) + 4."""


def scene_brief(toolbox: ToolBox, rule: AcceptanceRule, trials: int) -> str:
    """The user message: the scene as the planner believes it, the guidance and the rules of the game."""
    s = toolbox.scenario
    lines = [f"Scene {s.name!r}: {s.road.lanes} lanes of {s.road.lane_width:g} m (lane 0 rightmost, LEFT = higher "
             f"index); ego in lane {s.ego.lane} at x={s.ego.x:g} m; goal lane {s.goal.lane} at x={s.goal.x:g} m.",
             "Obstacles:"]
    for k, o in enumerate(s.obstacles):
        where = f"lane {o.lane}" if o.lane is not None else f"y={o.y:g} m"
        size = f"{o.length:g}x{o.width:g} m" if o.radius is None else f"radius {o.radius:g} m"
        lines.append(f"  #{k} {o.category} at x={o.x:g} m, {where}, {size}")
    lines += [
        f"Guidance: {[d.value for d in toolbox.guidance]}.",
        f"A trial is acceptable when every directive is realized in order; a pass triggers 0..{rule.pass_window:g} m "
        f"before its obstacle's rear; a return triggers at least {rule.return_margin:g} m past the front of the "
        f"obstacle it passed; path clearance >= {rule.min_clearance:g} m; OVERACT moves <= {rule.max_overacts}.",
        f"You may run at most {trials} trials.",
    ]
    return "\n".join(lines)


class LLMRefiner:
    """Refinement by a model that calls the tools (module docstring)."""

    name = "llm"

    def __init__(self, config: LLMConfig | None = None, client: Any | None = None) -> None:
        from afsp.decision.backends import LazyOpenAIClient

        self.config = config or LLMConfig()
        self._given_client = client
        # Retries are the agent loop's own (max_retries), so the SDK makes none.
        self._lazy_client = LazyOpenAIClient(self.config.base_url, self.config.api_key_env,
                                             self.config.timeout_s, 0, key_required_for_default_server=True)

    def client(self) -> Any:
        return self._given_client if self._given_client is not None else self._lazy_client.get()

    def refine(self, toolbox: ToolBox, max_retries: int = DEFAULT_MAX_RETRIES) -> RefinementOutcome:
        import openai

        if max_retries < 0:
            raise ValueError(f"max_retries: expected an integer >= 0, got {max_retries}")
        started = time.monotonic()
        cfg = self.config
        client = self.client()
        max_trials = max_retries + 1
        max_rounds = cfg.max_rounds or 2 * max_trials + 4
        messages: list[dict[str, Any]] = [
            {"role": "system", "content": SYSTEM_PROMPT},
            {"role": "user", "content": scene_brief(toolbox, toolbox.rule, max_trials)},
        ]
        tools = list(TOOL_SCHEMAS.values())
        first = len(toolbox.trials)
        events: list[str] = []
        reasons: dict[int, str] = {}
        warm: dict | None = None
        failures = rounds = 0
        stop = ""
        while True:
            elapsed = time.monotonic() - started
            if elapsed >= cfg.time_budget_s:
                stop = f"time budget of {cfg.time_budget_s:g} s spent"
                break
            if rounds >= max_rounds:
                stop = f"{max_rounds} model rounds used"
                break
            rounds += 1
            timeout = max(0.1, min(cfg.timeout_s, cfg.time_budget_s - elapsed))
            try:
                response = client.chat.completions.create(model=cfg.model, messages=messages, tools=tools,
                                                          tool_choice="auto", temperature=cfg.temperature,
                                                          timeout=timeout)
                choices = getattr(response, "choices", None)
                if not choices:
                    raise ValueError("answer without choices")
                message = choices[0].message
            except (openai.APIError, ValueError, AttributeError) as exc:
                kind = "timeout" if isinstance(exc, openai.APITimeoutError) else type(exc).__name__
                events.append(f"round {rounds}: model request failed ({kind}: {str(exc)[:160]})")
                log.warning("refinement model request failed: %s", kind)
                failures += 1
                if failures > cfg.max_retries:
                    stop = f"model request failed {failures} times in a row ({kind})"
                    break
                continue
            failures = 0
            calls = list(message.tool_calls or [])
            text = (message.content or "").strip()
            assistant: dict[str, Any] = {"role": "assistant", "content": text}
            if calls:
                assistant["tool_calls"] = [
                    {"id": c.id, "type": "function",
                     "function": {"name": c.function.name, "arguments": c.function.arguments or ""}}
                    for c in calls]
            messages.append(assistant)
            if not calls:
                stop = f"model finished: {text[:200]}" if text else "model finished without a tool call"
                break
            for call in calls:
                name, raw = call.function.name, call.function.arguments
                trials_done = len(toolbox.trials) - first
                if name == "AStarPathGenerate" and trials_done >= max_trials:
                    result: dict = {"error": f"trial budget spent ({max_trials} trials): call SaveScene with an "
                                             "acceptable theta or finish"}
                else:
                    result = toolbox.call(name, raw)
                if "error" in result:
                    events.append(f"round {rounds}: tool call {name} refused: {result['error']}")
                elif name == "AStarPathGenerate":
                    reasons[len(toolbox.trials) - first - 1] = text or "(the model gave no reason)"
                elif name == "SelectRefHyperparams" and warm is None:
                    warm = result
                messages.append({"role": "tool", "tool_call_id": call.id, "content": json.dumps(result)})
        records = toolbox.trials[first:]
        warm = warm or {"theta": list(DEFAULT_COSTS), "source": "default (model did not ask)", "neighbour": None}
        accepted, theta = final_theta(records, SemanticCosts(*warm["theta"]))
        saved_id = toolbox.saved[-1] if toolbox.saved else None
        return RefinementOutcome(
            scene=toolbox.scene, guidance=toolbox.guidance, refiner=self.name, accepted=accepted, theta=theta,
            saved=saved_id is not None, saved_id=saved_id,
            warm_start={"theta": warm["theta"], "source": warm["source"], "neighbour": warm.get("neighbour")},
            trials=traces_from(records, reasons), stop_reason=stop, events=events,
            time_s=time.monotonic() - started, artifacts=[r.feedback.artifact or "" for r in records],
            records=list(records))
