"""The LLM decision maker: prompt → chat backend → parse → (one repair) → verify, with the rules as fallback.

Flow of :meth:`LLMDecisionMaker.decide`:

1. build the prompt (:class:`~afsp.decision.prompts.PromptBuilder`) and ask the backend;
2. parse the answer (:func:`~afsp.decision.plan.parse_answer`); a malformed answer is counted as invalid and
   gets **one** repair request that quotes the parse error; a second malformed answer is counted too;
3. verify the plan (:func:`~afsp.decision.verify.verify_plan`): verified or repaired plans are used;
4. otherwise — backend failure (timeout, HTTP error after the SDK's retries), two invalid answers or a
   rejected plan — fall back to the rule-based maker; ``fallback_used`` and the reason are recorded.

A reply that is not a chat completion at all (an HTTP 200 whose body is not JSON, a proxy's HTML page) is
garbage like a malformed answer: counted as invalid, then the rules. With ``budget_s`` every wait of one
decision — the first request, the repair — ends within that many seconds of real time in all (a runtime passes
its job timeout), whatever the backend's own timeout and retries; past it the rules answer.

It never raises for a model or network fault. The one exception it lets through is
:class:`~afsp.decision.backends.CassetteMiss` (a replay cassette without this prompt), a user error.
"""

from __future__ import annotations

import logging
import math
import time

from afsp.decision.backends import BackendError, ChatBackend, ChatReply, MalformedReply
from afsp.decision.plan import DrivePlan, PlanParseError, StyleSpeeds, parse_answer
from afsp.decision.prompts import PromptBuilder
from afsp.decision.request import (
    DecisionMaker,
    DecisionRequest,
    DecisionResult,
    TokenUsage,
    VerificationReport,
    VerificationStatus,
)
from afsp.decision.rules import RulesDecisionMaker
from afsp.decision.verify import VerifyConfig, verify_plan

log = logging.getLogger(__name__)


class LLMDecisionMaker:
    """A language model behind the DecisionMaker protocol (module docstring)."""

    def __init__(self, chat: ChatBackend, *, prompts: PromptBuilder | None = None,
                 fallback: DecisionMaker | None = None, speeds: StyleSpeeds | None = None,
                 verify: bool = True, repair: bool = True, verify_config: VerifyConfig | None = None,
                 name: str | None = None, budget_s: float | None = None) -> None:
        if budget_s is not None and not (math.isfinite(budget_s) and budget_s > 0):
            raise ValueError(f"budget: expected a positive number of seconds, got {budget_s!r}")
        self.chat = chat
        self.prompts = prompts or PromptBuilder()
        self.speeds = speeds or StyleSpeeds()
        self.fallback = fallback or RulesDecisionMaker(speeds=self.speeds)
        self.verify = verify
        self.repair = repair
        self.verify_config = verify_config or VerifyConfig()
        self.name = name or chat.name
        self.budget_s = budget_s

    def decide(self, request: DecisionRequest) -> DecisionResult:
        started = time.perf_counter()
        model_latency = 0.0
        usage = TokenUsage()
        errors: list[str] = []
        invalid = repairs = backend_errors = 0
        json_mode = self.prompts.answer_format == "json"
        prompt = self.prompts.build(request)
        answer: str | None = None
        plan: DrivePlan | None = None
        deadline = started + self.budget_s if self.budget_s is not None else None
        malformed = 0

        def ask(messages: list[dict[str, str]]) -> ChatReply | None:
            nonlocal model_latency, usage, backend_errors, malformed
            limit: dict[str, float] = {}
            if deadline is not None:
                remaining = deadline - time.perf_counter()
                if remaining <= 0.0:
                    backend_errors += 1
                    errors.append(f"timeout: the decision's budget of {self.budget_s:g} s is spent")
                    return None
                limit["timeout_s"] = remaining
            try:
                reply = self.chat.complete(messages, json_mode=json_mode, sample=request.sample, **limit)
            except MalformedReply as exc:
                malformed += 1
                errors.append(str(exc))
                log.warning("decision backend answered garbage: %s", exc)
                return None
            except BackendError as exc:
                backend_errors += 1
                errors.append(str(exc))
                log.warning("decision backend failed: %s", exc)
                return None
            model_latency += reply.latency_s if reply.replayed else 0.0
            usage = usage + reply.usage
            return reply

        reply = ask(prompt.as_list())
        if reply is not None:
            answer = reply.text
            try:
                plan = parse_answer(answer, request.target_speed, self.speeds)
            except PlanParseError as exc:
                invalid += 1
                errors.append(str(exc))
                if self.repair:
                    repairs += 1
                    second = ask(self.prompts.repair(prompt, answer, str(exc)).as_list())
                    if second is not None:
                        answer = second.text
                        try:
                            plan = parse_answer(answer, request.target_speed, self.speeds)
                        except PlanParseError as exc2:
                            invalid += 1
                            errors.append(str(exc2))

        verification = VerificationReport(status=VerificationStatus.SKIPPED)
        fallback_reason: str | None = None
        if plan is not None and self.verify:
            checked = verify_plan(plan, request.topology, request.road(), request.target_speed, self.speeds,
                                  self.verify_config)
            verification = checked.report
            if checked.rejected:
                fallback_reason = "plan rejected by verification: " + "; ".join(checked.report.reasons)
                plan = None
            else:
                plan = checked.plan
        elif plan is None:
            fallback_reason = ("backend error" if reply is None and backend_errors else
                               "no valid answer after repair" if repairs else "invalid answer")
        invalid += malformed

        model = getattr(self.chat, "model", None)
        common = dict(backend=self.name, model=model, prompt_version=prompt.version, invalid_answers=invalid,
                      repair_attempts=repairs, backend_errors=backend_errors, usage=usage,
                      errors=tuple(errors), raw_answer=answer)
        if plan is None:
            log.info("falling back to rules: %s", fallback_reason)
            fallback = self.fallback.decide(request)
            local = time.perf_counter() - started
            return DecisionResult(plan=fallback.plan, source="rules-fallback",
                                  latency_s=local + model_latency, fallback_used=True,
                                  fallback_reason=fallback_reason,
                                  verification=fallback.verification, **common)
        local = time.perf_counter() - started
        return DecisionResult(plan=plan, source="llm", latency_s=local + model_latency,
                              verification=verification, **common)
