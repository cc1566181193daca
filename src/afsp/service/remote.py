"""A stack whose slow work runs on an ``afsp serve`` service (``afsp run --cloud URL``).

The vehicle observes as the local stack would (the planner's scene and, for AFSP without a fixed guide, the
topology request from its detector) and sends both in one ``/v1/slow`` round trip; the service runs the same
slow pipeline (:mod:`afsp.stacks.pipeline`) and sends the plan down. The round trip is one stage, ``cloud``,
charged like the decision for AFSP and like planning for A*: under the ``zero`` latency model (the paper's
setting) the answer is usable at once, under ``measured`` after the real round trip, under ``paper`` after its
modelled LLM latency. A failed call raises a :class:`~afsp.service.client.CloudError`, which the runtime counts
as the fault it names (timeout, drop, garbage); the vehicle keeps the reference it has.
"""

from __future__ import annotations

import os
import time

from afsp.decision import DecisionRequest
from afsp.planning import SemanticCosts, reference_speed
from afsp.service.client import TOKEN_ENV, CloudClient
from afsp.stacks import (
    BUILTIN_STACKS,
    NULL_SINK,
    AFSPStack,
    AStarStack,
    BaseStack,
    Observation,
    RunSetup,
    StackConfig,
    StackResult,
    StageSink,
    make_stack,
)
from afsp.stacks.builtin import ObservingStack
from afsp.stacks.pipeline import DecisionOutcome


class RemoteStack(BaseStack):
    """The built-in stack ``config`` names (``astar`` or ``afsp``), its slow work on the service at ``url``: it
    observes as that stack does and sends what that stack would plan from. The service's token, when it has
    one, comes from ``$AFSP_SERVICE_TOKEN``."""

    def __init__(self, config: StackConfig, url: str, *, timeout_s: float = 12.0, token: str | None = None) -> None:
        if not url.startswith(("http://", "https://")):
            raise ValueError(f"--cloud: expected the service's URL, e.g. http://127.0.0.1:8765, got {url!r}")
        local = make_stack(config) if config.name in BUILTIN_STACKS else None
        if not isinstance(local, AStarStack | AFSPStack):
            raise ValueError(f"--cloud: expected --method astar or afsp (the built-in stacks with slow work), "
                             f"got {config.name!r}")
        self.local: AStarStack | AFSPStack = local
        self.name, self.label, self.config, self.url = local.name, local.label, config, url
        self.timeout_s, self._token = timeout_s, token
        self.client: CloudClient | None = None

    def __repr__(self) -> str:  # the token stays out of reprs and logs
        return f"RemoteStack({self.name!r}, {self.url!r})"

    def setup(self, run: RunSetup) -> None:
        super().setup(run)
        ObservingStack.setup(self.local, run)  # observing only: its decider and refiner run on the service
        token = self._token if self._token is not None else (os.environ.get(TOKEN_ENV) or None)
        self.client = CloudClient(self.url, token, timeout_s=self.timeout_s)

    def plan(self, observation: Observation, *, job: int = 0, sink: StageSink = NULL_SINK) -> StackResult:
        assert self.client is not None, "RemoteStack.plan before setup"
        local = self.local
        afsp = isinstance(local, AFSPStack)
        scene = self.scene(observation)
        guide = request = None
        if afsp and not local.asks_decider:
            guide = local.guide if local.guide is not None else tuple(self.world.guide or ())
        elif afsp:
            request = DecisionRequest.from_state(self.world, list(observation.objects), observation.ego,
                                                 local.detector(job))
        config = self.config
        started = time.perf_counter()
        reply = self.client.slow(request=request, scenario=scene, guide=guide, theta=config.theta,
                                 refine=config.refine.enabled and config.theta is None,
                                 max_retries=config.refine.max_retries, vanilla=not afsp,
                                 planner_moves=config.planner_moves, astar_heuristic=config.astar_heuristic,
                                 tracking=observation.tracking)
        sink.end("cloud", reply.stats.rtt_s or time.perf_counter() - started, like="decision" if afsp else "planning")
        value = reply.value
        result = StackResult(uplink_bytes=reply.stats.uplink_bytes, downlink_bytes=reply.stats.downlink_bytes)
        if afsp:
            decided = value.decision
            if decided is not None:
                result.decision = DecisionOutcome.of(decided, f"cloud:{decided.source}", result.uplink_bytes)
                result.invalid_answers = decided.invalid_answers
            else:
                result.decision = DecisionOutcome(tuple(value.directives), "cloud:guide",
                                                  uplink_bytes=result.uplink_bytes)
        result.theta = SemanticCosts(*value.theta) if value.theta is not None else None
        result.speed = reference_speed(result.decision.speed if result.decision else None, scene)
        result.plan = value.plan.to_scenario_plan(scene)
        if result.plan.reference is None:
            result.error = f"no path: {result.plan.result.reason}"
        else:
            result.reference = result.plan.reference.stamped(source=self.name)
        return result

    def stats(self) -> dict:
        return self.local.stats()

    def close(self) -> None:
        self.local.close()
        if self.client is not None:
            self.client.close()
            self.client = None
