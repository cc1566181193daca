"""The fast-slow runtime: the 10 Hz closed loop, the asynchronous slow layer, clocks, latency models, switching
and fault injection. It knows driving stacks only through :mod:`afsp.stacks`."""

from afsp.runtime.closed_loop import (
    CONTROL_BUDGET_MS,
    NoiseModel,
    RunConfig,
    RunTrace,
    check_components,
    run_closed_loop,
)
from afsp.runtime.config import CLOCKS, RuntimeConfig, SwitchingConfig, TriggerConfig
from afsp.runtime.faults import FaultPlan
from afsp.runtime.latency import LATENCY_NAMES, PAPER_LLM_LATENCY_S, LatencyModel, NetworkModel, StageLatency
from afsp.runtime.orchestrator import SlowLayer, SlowReport
from afsp.runtime.slow import JobRunner, SlowJob, SlowOutcome, StageTiming
from afsp.runtime.switching import CloudReference, Status, ZSwitch

__all__ = [
    "CLOCKS", "CONTROL_BUDGET_MS", "LATENCY_NAMES", "PAPER_LLM_LATENCY_S", "CloudReference", "FaultPlan",
    "JobRunner", "LatencyModel", "NetworkModel", "NoiseModel", "RunConfig", "RunTrace", "RuntimeConfig", "SlowJob",
    "SlowLayer", "SlowOutcome", "SlowReport", "StageLatency", "StageTiming", "Status", "SwitchingConfig",
    "TriggerConfig", "ZSwitch", "check_components", "run_closed_loop",
]
