"""The fast-slow runtime: the closed loop that runs a stack against a simulator."""

from afsp.runtime.closed_loop import (
    CONTROL_BUDGET_MS,
    METHODS,
    DecisionOutcome,
    NoiseModel,
    RunConfig,
    RunTrace,
    run_closed_loop,
)

__all__ = ["CONTROL_BUDGET_MS", "METHODS", "DecisionOutcome", "NoiseModel", "RunConfig", "RunTrace",
           "run_closed_loop"]
