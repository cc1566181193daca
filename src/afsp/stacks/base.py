"""The :class:`Stack` protocol: what the closed loop, the experiments and the service know of a driving stack.

A stack is set up once per run (:meth:`Stack.setup` with the run's world and seed), turns observations into
references in its slow work (:meth:`Stack.plan`, called in each slow job, possibly in a worker thread), and is
closed when the run ends. The fast layer is the same for every stack: the MPC tracks the stack's reference once
it is usable and the lane-keeping reference otherwise, so a stack *is* the reference it produces. A stack
without slow work (``slow = False``, pure MPC) is never asked to plan.

``plan`` returns a :class:`~afsp.stacks.pipeline.StackResult`, a bare :class:`~afsp.scenario.Reference`, or
None (no reference this time). It reports its stages to ``sink`` (the runtime charges their latencies; see
:mod:`afsp.stacks.pipeline`) and may raise :class:`~afsp.stacks.faults.StackFault` for a fault of its own.
A stack that reports no stages costs only the runtime's fixed delay. This is the model of nuPlan's
``AbstractPlanner``: a name, an initialisation, one planning call; the loop knows planners only through it.

A user's stack is any class with these members, named on the command line as ``module:ClassName`` (built with
no arguments). :class:`BaseStack` supplies the defaults: subclass it and write ``plan``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

from afsp.scenario import Reference, Scenario
from afsp.stacks.observation import Observation, planner_view
from afsp.stacks.pipeline import NULL_SINK, StackResult, StageSink


@dataclass(frozen=True, kw_only=True)
class RunSetup:
    """What a stack learns about its run before the first observation."""

    world: Scenario
    """The scenario as the run drives it (the ego's start jittered); its perturbation is the planner's belief."""
    seed: int
    move_threshold_m: float = 1.0
    """An object that moved more than this [m] from its predicted place counts as moved (planner view)."""
    job_timeout_s: float = math.inf
    """How long the runtime waits for one slow job [s]: the budget of a stack's real waits (a model call)."""


@runtime_checkable
class Stack(Protocol):
    """A driving stack (module docstring)."""

    name: str
    """The stack's name in records and tables (``mpc``, ``astar``, ``afsp``, or the user's)."""
    slow: bool
    """Whether the stack has slow work; False: the MPC follows its lane (pure MPC)."""

    def setup(self, run: RunSetup) -> None: ...

    def plan(self, observation: Observation, *, job: int = 0, sink: StageSink = NULL_SINK
             ) -> StackResult | Reference | None: ...

    def close(self) -> None: ...


class BaseStack:
    """Defaults for a stack: keeps the run's setup, closes nothing, adds nothing to the run record."""

    name = "stack"
    label = ""
    """How tables and figures name it (default: the name)."""
    slow = True

    def setup(self, run: RunSetup) -> None:
        self.run = run

    @property
    def world(self) -> Scenario:
        return self.run.world

    def scene(self, observation: Observation) -> Scenario:
        """The scene to plan on for ``observation``: the planner's map with the ego and every new or moved
        object where they were seen (:func:`afsp.stacks.observation.planner_view`)."""
        return planner_view(self.run.world, observation, self.run.move_threshold_m)

    def plan(self, observation: Observation, *, job: int = 0, sink: StageSink = NULL_SINK
             ) -> StackResult | Reference | None:
        raise NotImplementedError(f"{type(self).__name__}.plan: a stack with slow work must plan")

    def stats(self) -> dict:
        """Extra fields for the run record."""
        return {}

    def close(self) -> None:
        return None


def as_result(planned: StackResult | Reference | None) -> StackResult:
    """What a stack's ``plan`` returned, as a :class:`StackResult`."""
    if isinstance(planned, StackResult):
        return planned
    if isinstance(planned, Reference):
        return StackResult(reference=planned)
    if planned is None:
        return StackResult(error="no path: the stack returned no reference")
    raise TypeError(f"stack plan: expected a StackResult, a Reference or None, got {type(planned).__name__}")
