"""Options of the fast-slow runtime: clock, latency, faults, triggers and switching.

All of them are frozen dataclasses, so a run's configuration is hashable and travels to worker processes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from afsp.runtime.faults import FaultPlan
from afsp.runtime.latency import LatencyModel

Clock = Literal["sim", "wall"]
CLOCKS: tuple[str, ...] = ("sim", "wall")


@dataclass(frozen=True, kw_only=True)
class TriggerConfig:
    """When the fast loop asks the slow layer for a new reference (besides at the start)."""

    on_change: bool = True
    """Re-plan when the topology changes materially: a new object, or one that moved."""
    move_threshold_m: float = 1.0
    """An object has moved when it is this far [m] from where the last request's observation (at its speed
    and heading) put it now."""
    period_s: float | None = None
    """Re-plan at this period [s] as well. None (the default): every ``moving_period_s`` when anything in the
    scene moves, else never; 0: never."""
    moving_period_s: float = 1.0
    """The re-planning period [s] of a scene where something moves and ``period_s`` is None: a reference
    planned around moving traffic goes out of date even when every car drives as predicted."""
    on_predicted: bool = True
    """Re-plan when a moving object, predicted at constant velocity, will be on the reference in use at the time
    the ego gets there (within the switching look-ahead); the reference stays in use until the new one comes."""
    max_in_flight: int = 1
    """At most this many slow jobs outstanding at once."""
    job_timeout_s: float = 12.0
    """A job without an answer after this long [s] counts as timed out (or dropped, if it was)."""
    retry_backoff_s: float = 1.0
    """Wait [s] before retrying a failed job; doubles with each consecutive failure up to ``retry_max_s``."""
    retry_max_s: float = 8.0
    """Longest retry back-off [s]."""
    goal_margin_m: float = 6.0
    """No new request when the ego is this close [m] to the goal x (nothing left to plan)."""

    def effective_period(self, moving: bool) -> float | None:
        """The period [s] the slow layer re-plans at (None: never) in a scene that does or does not move."""
        if self.period_s is None:
            return self.moving_period_s if moving else None
        return self.period_s or None

    def __post_init__(self) -> None:
        checks = {"move_threshold_m": self.move_threshold_m, "job_timeout_s": self.job_timeout_s,
                  "retry_backoff_s": self.retry_backoff_s, "retry_max_s": self.retry_max_s}
        for name, value in checks.items():
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"TriggerConfig.{name}: expected a finite value > 0, got {value!r}")
        if self.period_s is not None and not (math.isfinite(self.period_s) and self.period_s >= 0):
            raise ValueError(f"--replan-period: expected a period > 0 s (0: never), got {self.period_s!r}")
        if not (math.isfinite(self.moving_period_s) and self.moving_period_s > 0):
            raise ValueError(f"TriggerConfig.moving_period_s: expected a period > 0 s, got {self.moving_period_s!r}")
        if self.max_in_flight < 1:
            raise ValueError(f"--max-in-flight: expected at least 1 slow job in flight, got {self.max_in_flight}")
        if not (math.isfinite(self.goal_margin_m) and self.goal_margin_m >= 0):
            raise ValueError(f"TriggerConfig.goal_margin_m: expected a distance >= 0 m, got {self.goal_margin_m!r}")


@dataclass(frozen=True, kw_only=True)
class SwitchingConfig:
    """The cloud-guided switching rule z_t (see :mod:`afsp.runtime.switching`)."""

    blend_in_s: float = 1.0
    """z ramps 0 → 1 linearly over this window [s] when a cloud reference becomes usable mid-run."""
    blend_out_s: float = 1.0
    """z ramps 1 → 0 over this window [s] when the reference merely went stale."""
    max_age_s: float = 30.0
    """A reference whose observation is older than this [s] is stale."""
    max_offset_lanes: float = 1.5
    """The ego is lost from a reference that is more than this many lane widths away laterally."""
    block_margin_m: float = 0.3
    """A newly seen or moved object blocks a reference that passes within its size + the ego half-width + this
    margin [m]."""
    lookahead_m: float = 30.0
    """How far ahead of the ego [m] a reference is checked for blocking objects."""
    stall_s: float = 3.0
    """A followed reference on which the ego has stood still this long [s] is stalled (dropped)."""
    stall_speed: float = 0.3
    """Speed [m/s] below which the ego counts as standing still."""

    def __post_init__(self) -> None:
        for name in ("blend_in_s", "blend_out_s", "max_age_s", "max_offset_lanes", "lookahead_m", "stall_s",
                     "stall_speed"):
            value = getattr(self, name)
            if not (value > 0 and not math.isnan(value)):
                raise ValueError(f"SwitchingConfig.{name}: expected a value > 0, got {value!r}")
        if not (math.isfinite(self.block_margin_m) and self.block_margin_m >= 0):
            raise ValueError(f"SwitchingConfig.block_margin_m: expected a margin >= 0 m, got {self.block_margin_m!r}")


@dataclass(frozen=True, kw_only=True)
class RuntimeConfig:
    """How the slow layer runs against the fast loop."""

    clock: Clock = "sim"
    """``sim``: deterministic simulated time; ``wall``: real threads, the fast loop keeps a 100 ms period."""
    latency: LatencyModel = field(default_factory=LatencyModel.zero)
    faults: FaultPlan = field(default_factory=FaultPlan)
    triggers: TriggerConfig = field(default_factory=TriggerConfig)
    switching: SwitchingConfig = field(default_factory=SwitchingConfig)
    jpeg_compare: bool = True
    """Render the front camera frame of each decision's observation and record its JPEG size next to the
    topology text's bytes (the bandwidth comparison)."""
    jpeg_quality: int = 90

    def __post_init__(self) -> None:
        if self.clock not in CLOCKS:
            raise ValueError(f"--clock: expected one of {', '.join(CLOCKS)}, got {self.clock!r}")
        if not 1 <= self.jpeg_quality <= 95:
            raise ValueError(f"jpeg_quality: expected 1..95, got {self.jpeg_quality}")
