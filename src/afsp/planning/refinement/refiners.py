"""Refiners: warm-start θ, run the planner, judge the feedback, adjust θ, retry, save what worked.

Both refiners drive the same :class:`~afsp.planning.refinement.tools.ToolBox` and produce the same trace: per
trial its θ, feedback, verdict, the next θ and why. ``rules`` (this module) is offline and deterministic;
``llm`` (:mod:`.agent`) lets a model call the tools.

The ``rules`` refiner makes one adjustment per trial, like a careful human tuner, taken from the first violated
condition in the order no path, missed/out of order, premature, late, OVERACT, clearance, then the path's
contradictions and detours:

| diagnosis | adjustment (first untried one) |
| --- | --- |
| missed or out-of-order directive | raise abs(C_CORR), else raise C_DELAY |
| premature trigger | lower C_DELAY |
| late pass | raise C_DELAY, else raise abs(C_CORR) |
| OVERACT | raise C_OVER |
| clearance too low | raise C_WRONG when the path has contradictions, else lower C_WRONG |
| contradictions (WRONG before the last directive) | raise C_WRONG |
| detours (lateral moves after the last directive) | lower C_WRONG |

A step moves a cost's magnitude one rung along the ladder ``LADDER`` = 0.05, 0.1, 0.2, 0.3, 0.5, 1, 2, 3, 5,
8, 10, 15, 20 (so no step more than doubles or halves a cost; C_DELAY 1 → 0.5 → 0.3 is the paper's case study),
within ``RULE_BOUNDS``. A θ already tried is never proposed again; when no adjustment is left, or no path exists
(θ cannot move an obstacle), the refiner stops and says why.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Literal, Protocol

from afsp.planning.refinement.acceptance import DEFAULT_RULE, AcceptanceRule, Verdict
from afsp.planning.refinement.feedback import TrialFeedback
from afsp.planning.refinement.memory import Memory
from afsp.planning.refinement.tools import THETA_NAMES, ArtifactStore, ToolBox, TrialRecord
from afsp.planning.semantic_astar import PlannerParams, SemanticCosts
from afsp.scenario.model import Directive, Scenario

if TYPE_CHECKING:  # the agent imports this module
    from afsp.planning.refinement.agent import LLMConfig

log = logging.getLogger(__name__)

OUTCOME_VERSION = 1
DEFAULT_MAX_RETRIES = 5
"""Re-plans after the first trial: at most ``max_retries + 1`` trials."""
LADDER = (0.05, 0.1, 0.2, 0.3, 0.5, 1.0, 2.0, 3.0, 5.0, 8.0, 10.0, 15.0, 20.0)
RULE_BOUNDS = ((0.5, 20.0), (0.05, 5.0), (0.5, 20.0), (0.1, 10.0))
"""Range of the magnitude of C_CORR, C_DELAY, C_WRONG, C_OVER that the rules refiner stays in."""
Knob = Literal[0, 1, 2, 3]


@dataclass
class TrialTrace:
    """One trial of a refinement: θ, the feedback, the verdict, the θ tried next and why."""

    trial: int
    theta: SemanticCosts
    acceptable: bool
    feedback: dict
    violations: list[dict]
    next_theta: SemanticCosts | None = None
    why: str = ""

    def to_json(self) -> dict:
        return {"trial": self.trial, "theta": list(self.theta), "acceptable": self.acceptable,
                "feedback": self.feedback, "violations": self.violations,
                "next_theta": list(self.next_theta) if self.next_theta is not None else None, "why": self.why}


@dataclass
class RefinementOutcome:
    """The result of refining θ on one scene."""

    scene: str
    guidance: tuple[Directive, ...]
    refiner: str
    accepted: bool
    theta: SemanticCosts
    """The final θ: that of the accepted trial, else of the trial with the fewest violations, else the
    warm start."""
    saved: bool
    """Whether an accepted θ was stored in memory."""
    warm_start: dict
    trials: list[TrialTrace] = field(default_factory=list)
    stop_reason: str = ""
    events: list[str] = field(default_factory=list)
    """What went wrong on the way without stopping the refiner (timeouts, refused tool calls)."""
    saved_id: int | None = None
    time_s: float = 0.0
    artifacts: list[str] = field(default_factory=list)
    records: list[TrialRecord] = field(default_factory=list, repr=False)
    """The tool's records (with the plans), for drawing; not serialised."""

    def to_json(self) -> dict:
        return {"version": OUTCOME_VERSION, "scene": self.scene, "guidance": [d.value for d in self.guidance],
                "refiner": self.refiner, "accepted": self.accepted, "theta": list(self.theta),
                "saved": self.saved, "saved_id": self.saved_id, "warm_start": self.warm_start,
                "trials": [t.to_json() for t in self.trials], "stop_reason": self.stop_reason,
                "events": list(self.events), "time_s": round(self.time_s, 4)}


class Refiner(Protocol):
    """Refines θ for the scene of a tool box within ``max_retries`` re-plans."""

    name: str

    def refine(self, toolbox: ToolBox, max_retries: int = DEFAULT_MAX_RETRIES) -> RefinementOutcome: ...


def traces_from(records: list[TrialRecord], reasons: dict[int, str]) -> list[TrialTrace]:
    """The trace of evaluated trials; ``reasons[n]`` says why trial n's θ was chosen (from trial n − 1)."""
    traces = []
    for n, record in enumerate(records):
        f, v = record.feedback, record.verdict
        nxt = records[n + 1].feedback.theta if n + 1 < len(records) else None
        traces.append(TrialTrace(f.trial, f.theta, v.acceptable, f.to_json(), [x.to_json() for x in v.violations],
                                 nxt, reasons.get(n + 1, "")))
    return traces


def final_theta(records: list[TrialRecord], warm: SemanticCosts) -> tuple[bool, SemanticCosts]:
    accepted = [r for r in records if r.verdict.acceptable]
    if accepted:
        return True, accepted[-1].feedback.theta
    if records:
        best = min(records, key=lambda r: len(r.verdict.violations))
        return False, best.feedback.theta
    return False, warm


def _rung(value: float, up: bool, bounds: tuple[float, float]) -> float | None:
    """The next ladder magnitude above (below) |value| within bounds; None at the bound."""
    magnitude = abs(value)
    if up:
        options = [v for v in LADDER if v > magnitude * (1 + 1e-9) and v <= bounds[1]]
        return min(options) if options else None
    options = [v for v in LADDER if v < magnitude * (1 - 1e-9) and v >= bounds[0]]
    return max(options) if options else None


def _candidates(feedback: TrialFeedback, verdict: Verdict) -> list[tuple[str, int, bool]]:
    """(diagnosis, knob, raise?) in the order the refiner tries them (module docstring)."""
    kinds = verdict.kinds()
    out: list[tuple[str, int, bool]] = []
    if "missed" in kinds or "order" in kinds:
        # Named after the violation present, so that the reason quotes its message (not "missed in the path").
        label = "missed" if "missed" in kinds else "order"
        out += [(label, 0, True), (label, 1, True)]
    if "premature" in kinds:
        out += [("premature", 1, False)]
    if "late" in kinds:
        out += [("late", 1, True), ("late", 0, True)]
    if "overact" in kinds:
        out += [("overact", 3, True)]
    if "clearance" in kinds:
        out += [("clearance", 2, feedback.contradictions > 0)]
    if feedback.contradictions:
        out += [("contradiction", 2, True)]
    if feedback.detours:
        out += [("detour", 2, False)]
    return out


def propose(feedback: TrialFeedback, verdict: Verdict, tried: set[tuple[float, ...]]
            ) -> tuple[SemanticCosts | None, str]:
    """The next θ after an unacceptable trial and why; (None, why not) when there is none."""
    theta = feedback.theta
    if "no_path" in verdict.kinds():
        return None, "no collision-free path: no theta can change the blocked cells"
    first = {v.kind: v for v in reversed(verdict.violations)}
    for diagnosis, knob, up in _candidates(feedback, verdict):
        new = _rung(theta[knob], up, RULE_BOUNDS[knob])
        if new is None:
            continue
        value = -new if knob == 0 else new
        values = list(theta)
        values[knob] = value
        candidate = SemanticCosts(*values)
        if tuple(candidate) in tried:
            continue
        cause = first[diagnosis].message if diagnosis in first else f"{diagnosis} in the path"
        verb = "raise" if up else "lower"
        if knob == 0:
            verb = "raise |C_CORR|" if up else "lower |C_CORR|"
            change = f"{verb} {theta[0]:g} -> {value:g}"
        else:
            change = f"{verb} {THETA_NAMES[knob]} {theta[knob]:g} -> {value:g}"
        return candidate, f"{diagnosis}: {cause}; {change}"
    return None, "no untried adjustment left within the rule bounds"


class RulesRefiner:
    """Offline, deterministic refinement by the paper's observed influences (module docstring)."""

    name = "rules"

    def refine(self, toolbox: ToolBox, max_retries: int = DEFAULT_MAX_RETRIES) -> RefinementOutcome:
        if max_retries < 0:
            raise ValueError(f"max_retries: expected an integer >= 0, got {max_retries}")
        started = time.perf_counter()
        guidance = [d.value for d in toolbox.guidance]
        warm = toolbox.select_ref_hyperparams(guidance=guidance)
        theta = SemanticCosts(*warm["theta"])
        tried: set[tuple[float, ...]] = set()
        reasons: dict[int, str] = {0: f"warm start from {warm['source']}"}
        stop, saved_id = "", None
        first = len(toolbox.trials)
        for trial in range(1, max_retries + 2):
            tried.add(tuple(theta))
            toolbox.astar_path_generate(guidance, list(theta), trial)
            record = toolbox.trials[-1]
            if record.verdict.acceptable:
                if toolbox.memory is not None:
                    reply = toolbox.save_scene(guidance, list(theta))
                    saved_id = reply["id"]
                    where = "already in memory as row" if reply["existing"] else "saved as memory row"
                    stop = f"accepted on trial {trial}; {where} {saved_id}"
                else:
                    stop = f"accepted on trial {trial}; no memory to save into"
                break
            if trial == max_retries + 1:
                stop = f"not accepted within {max_retries} retries"
                break
            nxt, why = propose(record.feedback, record.verdict, tried)
            if nxt is None:
                stop = f"stopped after trial {trial}: {why}"
                break
            log.info("trial %d: %s", trial, why)
            reasons[len(toolbox.trials) - first] = why
            theta = nxt
        records = toolbox.trials[first:]
        accepted, final = final_theta(records, SemanticCosts(*warm["theta"]))
        return RefinementOutcome(
            scene=toolbox.scene, guidance=toolbox.guidance, refiner=self.name, accepted=accepted, theta=final,
            saved=saved_id is not None, saved_id=saved_id, warm_start=_warm_json(warm),
            trials=traces_from(records, reasons), stop_reason=stop, time_s=time.perf_counter() - started,
            artifacts=[r.feedback.artifact or "" for r in records], records=list(records))


def _warm_json(warm: dict) -> dict:
    return {"theta": warm["theta"], "source": warm["source"], "neighbour": warm["neighbour"]}


def make_refiner(name: str, llm: LLMConfig | None = None) -> Refiner:
    """``rules`` or ``llm`` (``llm`` takes an :class:`~afsp.planning.refinement.agent.LLMConfig`)."""
    if name == "rules":
        return RulesRefiner()
    if name == "llm":
        from afsp.planning.refinement.agent import LLMConfig, LLMRefiner

        return LLMRefiner(llm if isinstance(llm, LLMConfig) else LLMConfig())
    raise ValueError(f"refiner: expected rules or llm, got {name!r}")


def refine_theta(scenario: Scenario, guide: tuple[Directive, ...] | list[Directive] | None = None,
                 refiner: str | Refiner = "rules", memory: Memory | None = None,
                 max_retries: int = DEFAULT_MAX_RETRIES, *, rule: AcceptanceRule = DEFAULT_RULE,
                 artifacts: Path | ArtifactStore | None = None, llm: LLMConfig | None = None,
                 planner: PlannerParams = PlannerParams()) -> RefinementOutcome:
    """Refine θ for a scenario (the closed loop's slow-layer entry point).

    ``guide``: the directives (default: the scenario's guide). ``memory``: warm start and save (None: start
    from θ0 and save nothing). ``artifacts``: a directory (or store) for the trials' full plans (default: kept
    in memory). Raises ValueError when there is no guidance to refine for."""
    directives = tuple(guide) if guide is not None else tuple(scenario.guide or ())
    if not directives:
        raise ValueError("guide: expected directives to refine theta for (the scenario has no guide)")
    store = artifacts if isinstance(artifacts, ArtifactStore) else ArtifactStore(artifacts)
    chosen = make_refiner(refiner, llm) if isinstance(refiner, str) else refiner
    toolbox = ToolBox(scenario, directives, memory=memory, artifacts=store, rule=rule, source=chosen.name,
                      planner=planner)
    return chosen.refine(toolbox, max_retries)

