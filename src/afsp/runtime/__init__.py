"""The fast-slow runtime: the 10 Hz closed loop, the asynchronous slow layer, clocks, latency models, switching
and fault injection."""

from afsp.runtime.closed_loop import (
    CONTROL_BUDGET_MS,
    METHODS,
    NoiseModel,
    RunConfig,
    RunTrace,
    check_components,
    run_closed_loop,
)
from afsp.runtime.config import CLOCKS, RefineConfig, RuntimeConfig, SwitchingConfig, TriggerConfig
from afsp.runtime.faults import FAULT_KINDS, FaultKind, FaultPlan
from afsp.runtime.latency import LATENCY_NAMES, PAPER_LLM_LATENCY_S, LatencyModel, NetworkModel, StageLatency
from afsp.runtime.observation import Observation
from afsp.runtime.orchestrator import SlowLayer, SlowReport
from afsp.runtime.slow import DecisionOutcome, SlowJob, SlowOutcome, StageTiming
from afsp.runtime.switching import CloudReference, Status, ZSwitch

__all__ = [
    "CLOCKS", "CONTROL_BUDGET_MS", "FAULT_KINDS", "LATENCY_NAMES", "METHODS", "PAPER_LLM_LATENCY_S",
    "CloudReference", "DecisionOutcome", "FaultKind", "FaultPlan", "LatencyModel", "NetworkModel", "NoiseModel",
    "Observation", "RefineConfig", "RunConfig", "RunTrace", "RuntimeConfig", "SlowJob", "SlowLayer", "SlowOutcome",
    "SlowReport", "StageLatency", "StageTiming", "Status", "SwitchingConfig", "TriggerConfig", "ZSwitch",
    "check_components", "run_closed_loop",
]
