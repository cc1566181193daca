"""Driving stacks: the :class:`Stack` protocol, the built-ins (MPC, A*-MPC, AFSP), one factory, and the one slow
pipeline decide → θ → plan with named stages. The runtime, the service, the experiments and the demo know
stacks only through this package."""

from afsp.stacks.base import BaseStack, RunSetup, Stack, as_result
from afsp.stacks.builtin import AFSPStack, AStarStack, MPCStack, RefineConfig
from afsp.stacks.factory import BUILTIN_STACKS, StackConfig, check_stack, has_slow_work, make_stack, stack_label
from afsp.stacks.faults import FAULT_KINDS, FaultKind, StackFault
from afsp.stacks.observation import Observation, planner_view
from afsp.stacks.pipeline import (
    NULL_SINK,
    STAGES,
    DecisionOutcome,
    FixedTheta,
    JobEnded,
    RefinedTheta,
    SlowPipeline,
    StackResult,
    StageSink,
    ThetaPolicy,
)

__all__ = [
    "BUILTIN_STACKS", "FAULT_KINDS", "NULL_SINK", "STAGES", "AFSPStack", "AStarStack", "BaseStack",
    "DecisionOutcome", "FaultKind", "FixedTheta", "JobEnded", "MPCStack", "Observation", "RefineConfig",
    "RefinedTheta", "RunSetup", "SlowPipeline", "Stack", "StackConfig", "StackFault", "StackResult", "StageSink",
    "ThetaPolicy", "as_result", "check_stack", "has_slow_work", "make_stack", "planner_view", "stack_label",
]
