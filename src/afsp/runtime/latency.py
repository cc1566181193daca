"""Latency models of the slow layer: how long each slow stage takes, in simulated (or enforced wall) time.

A slow job runs the stages topology → uplink → decision → planning (+ refinement) → downlink. Each stage's
latency comes from a :class:`StageLatency` (a fixed value, a lognormal sample around a mean, or the measured
wall time of the real computation); the network stages follow :class:`NetworkModel` (bytes / bandwidth + RTT).
A job's result becomes usable at request time + the sum of its stage latencies + ``LatencyModel.fixed_s``.

Named models (``LatencyModel.parse``):

- ``zero``: every stage takes 0 s, the reference is ready at the request (the paper's Experiment-3 setting);
- ``paper``: the LLM decision takes a lognormal latency with the paper's Experiment-1 mean of 4.13 s (CV 0.25,
  our assumption: the paper reports only the mean), planning + refinement a fixed 0.05 s, and the network has
  a 50 ms RTT, 1 Mbit/s up and 10 Mbit/s down; deterministic per seed;
- ``measured``: every stage takes the wall time its real computation took (for a replayed LLM the recorded call
  time); not reproducible bit for bit;
- a number ``L``: a fixed slow-layer latency of ``L`` seconds per job, all stages free (the latency sweep).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

PAPER_LLM_LATENCY_S = 4.13
"""Mean LLM decision latency from topology text in the paper's Experiment 1 [s]."""
PAPER_LLM_LATENCY_CV = 0.25
"""Coefficient of variation of the ``paper`` model's decision latency (assumed; the paper gives only the mean)."""
PAPER_PLANNING_S = 0.05
"""Planning + refinement latency of the ``paper`` model [s] (a generous round-up of the measured ~10-30 ms)."""
PAPER_RTT_S = 0.05
"""Round-trip time of the ``paper`` model's vehicle-cloud link [s]."""
PAPER_UPLINK_BPS = 1e6
"""Uplink bandwidth of the ``paper`` model [bit/s]."""
PAPER_DOWNLINK_BPS = 1e7
"""Downlink bandwidth of the ``paper`` model [bit/s]."""

LATENCY_NAMES = ("zero", "paper", "measured")


@dataclass(frozen=True)
class StageLatency:
    """The latency [s] of one slow stage: ``fixed`` (``mean_s``), ``lognormal`` (mean ``mean_s``, coefficient of
    variation ``cv``) or ``measured`` (the wall time of the real computation)."""

    kind: Literal["fixed", "lognormal", "measured"] = "fixed"
    mean_s: float = 0.0
    """Fixed value or mean of the distribution [s]."""
    cv: float = 0.0
    """Standard deviation / mean of the lognormal distribution."""

    def __post_init__(self) -> None:
        if self.kind not in ("fixed", "lognormal", "measured"):
            raise ValueError(f"StageLatency.kind: expected fixed, lognormal or measured, got {self.kind!r}")
        if not (math.isfinite(self.mean_s) and self.mean_s >= 0):
            raise ValueError(f"StageLatency.mean_s: expected a finite latency >= 0 s, got {self.mean_s!r}")
        if not (math.isfinite(self.cv) and self.cv >= 0):
            raise ValueError(f"StageLatency.cv: expected a finite coefficient of variation >= 0, got {self.cv!r}")

    def latency(self, measured_s: float, rng: np.random.Generator) -> float:
        """This stage's latency [s] given the measured wall time of its computation."""
        if self.kind == "measured":
            return max(float(measured_s), 0.0)
        if self.kind == "lognormal" and self.cv > 0 and self.mean_s > 0:
            sigma2 = math.log1p(self.cv**2)
            return float(rng.lognormal(math.log(self.mean_s) - 0.5 * sigma2, math.sqrt(sigma2)))
        return self.mean_s


@dataclass(frozen=True)
class NetworkModel:
    """The vehicle-cloud link. Uplink latency = uplink bytes · 8 / ``uplink_bps`` + ``rtt_s`` (request out, answer
    back); downlink latency = reference bytes · 8 / ``downlink_bps`` (the RTT already covers the way back)."""

    uplink_bps: float = math.inf
    """Uplink bandwidth [bit/s]."""
    downlink_bps: float = math.inf
    """Downlink bandwidth [bit/s]."""
    rtt_s: float = 0.0
    """Round-trip time [s]."""

    def __post_init__(self) -> None:
        for name in ("uplink_bps", "downlink_bps"):
            value = getattr(self, name)
            if not value > 0:
                raise ValueError(f"NetworkModel.{name}: expected a bandwidth > 0 bit/s, got {value!r}")
        if not (math.isfinite(self.rtt_s) and self.rtt_s >= 0):
            raise ValueError(f"NetworkModel.rtt_s: expected a finite round-trip time >= 0 s, got {self.rtt_s!r}")

    def uplink_s(self, n_bytes: int) -> float:
        return 8.0 * n_bytes / self.uplink_bps + self.rtt_s

    def downlink_s(self, n_bytes: int) -> float:
        return 8.0 * n_bytes / self.downlink_bps


@dataclass(frozen=True)
class LatencyModel:
    """Stage latencies of a slow job (module docstring)."""

    name: str = "zero"
    topology: StageLatency = StageLatency()
    decision: StageLatency = StageLatency()
    planning: StageLatency = StageLatency()
    network: NetworkModel = NetworkModel()
    fixed_s: float = 0.0
    """A fixed extra latency of every slow job [s]: the sweep's L plus ``--slow-delay``. In wall-clock mode it
    is a real sleep inside the slow worker."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.fixed_s) and self.fixed_s >= 0):
            raise ValueError(f"latency: expected a finite fixed latency >= 0 s, got {self.fixed_s!r}")

    @classmethod
    def zero(cls) -> LatencyModel:
        return cls("zero")

    @classmethod
    def paper(cls) -> LatencyModel:
        return cls("paper", decision=StageLatency("lognormal", PAPER_LLM_LATENCY_S, PAPER_LLM_LATENCY_CV),
                   planning=StageLatency("fixed", PAPER_PLANNING_S),
                   network=NetworkModel(PAPER_UPLINK_BPS, PAPER_DOWNLINK_BPS, PAPER_RTT_S))

    @classmethod
    def measured(cls) -> LatencyModel:
        measured = StageLatency("measured")
        return cls("measured", topology=measured, decision=measured, planning=measured)

    @classmethod
    def fixed(cls, seconds: float) -> LatencyModel:
        return cls(f"fixed:{seconds:g}", fixed_s=float(seconds))

    @classmethod
    def parse(cls, text: str) -> LatencyModel:
        """``zero``, ``paper``, ``measured`` or a fixed latency in seconds."""
        key = text.strip().lower()
        if key in LATENCY_NAMES:
            return getattr(cls, key)()
        try:
            seconds = float(key)
        except ValueError:
            raise ValueError(f"--latency: expected zero, paper, measured or a latency in seconds, got {text!r}") \
                from None
        if not (math.isfinite(seconds) and seconds >= 0):
            raise ValueError(f"--latency: expected a latency >= 0 s, got {text!r}")
        return cls.fixed(seconds)

    def with_delay(self, seconds: float) -> LatencyModel:
        """This model plus ``seconds`` of extra delay on every slow job (``--slow-delay``)."""
        if not (math.isfinite(seconds) and seconds >= 0):
            raise ValueError(f"--slow-delay: expected a delay >= 0 s, got {seconds!r}")
        return replace(self, fixed_s=self.fixed_s + seconds) if seconds else self

    def with_network(self, uplink_kbps: float | None = None, rtt_ms: float | None = None) -> LatencyModel:
        """This model with the uplink bandwidth [kbit/s] and/or round-trip time [ms] replaced."""
        network = self.network
        if uplink_kbps is not None:
            if not (math.isfinite(uplink_kbps) and uplink_kbps > 0):
                raise ValueError(f"--uplink-kbps: expected a bandwidth > 0 kbit/s, got {uplink_kbps!r}")
            network = replace(network, uplink_bps=uplink_kbps * 1e3)
        if rtt_ms is not None:
            if not (math.isfinite(rtt_ms) and rtt_ms >= 0):
                raise ValueError(f"--rtt-ms: expected a round-trip time >= 0 ms, got {rtt_ms!r}")
            network = replace(network, rtt_s=rtt_ms * 1e-3)
        return replace(self, network=network)

    @property
    def deterministic(self) -> bool:
        """Whether the latencies depend only on the seed (not on measured wall times)."""
        return all(s.kind != "measured" for s in (self.topology, self.decision, self.planning))
