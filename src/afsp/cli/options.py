"""Option parsing shared by the closed-loop commands."""

from __future__ import annotations

import math

from afsp.planning import SemanticCosts, parse_guide
from afsp.runtime import (
    CLOCKS,
    METHODS,
    FaultPlan,
    LatencyModel,
    RefineConfig,
    RuntimeConfig,
    TriggerConfig,
)


def parse_method(text: str) -> str:
    if text not in METHODS:
        raise ValueError(f"--method: expected one of {', '.join(METHODS)}, got {text!r}")
    return text


def parse_methods(text: str) -> tuple[str, ...]:
    return tuple(parse_method(part.strip()) for part in text.split(",") if part.strip())


def parse_theta(text: str | None) -> SemanticCosts | None:
    """θ from ``--theta C_CORR,C_DELAY,C_WRONG,C_OVER``; None when not given (θ0, refined by the AFSP stack)."""
    return SemanticCosts.parse(text, "--theta") if text else None


def parse_latencies(text: str) -> tuple[float, ...]:
    """``0,1,2,4,8`` → latencies [s] for ``--latency-sweep``."""
    values = []
    for part in (p.strip() for p in text.split(",")):
        if not part:
            continue
        try:
            value = float(part)
        except ValueError:
            raise ValueError(f"--latency-sweep: expected comma-separated latencies in seconds such as 0,1,2,4,8, "
                             f"got {part!r}") from None
        if not (math.isfinite(value) and value >= 0):
            raise ValueError(f"--latency-sweep: expected latencies >= 0 s, got {part!r}")
        values.append(value)
    if not values:
        raise ValueError("--latency-sweep: expected at least one latency in seconds, e.g. 0,1,2,4,8")
    return tuple(dict.fromkeys(values))


def runtime_config(clock: str = "sim", latency: str = "zero", slow_delay: float = 0.0, fault: str | None = None,
                   uplink_kbps: float | None = None, rtt_ms: float | None = None,
                   replan_period: float | None = None, refine: bool = True, job_timeout: float | None = None,
                   jpeg_compare: bool = True, cloud: str | None = None, detector: str = "oracle") -> RuntimeConfig:
    """The RuntimeConfig of the runtime options of ``afsp run`` / ``afsp exp3``."""
    if clock not in CLOCKS:
        raise ValueError(f"--clock: expected one of {', '.join(CLOCKS)}, got {clock!r}")
    if job_timeout is not None and not (math.isfinite(job_timeout) and job_timeout > 0):
        raise ValueError(f"--job-timeout: expected a timeout > 0 s, got {job_timeout!r}")
    model = LatencyModel.parse(latency).with_delay(slow_delay).with_network(uplink_kbps, rtt_ms)
    triggers = TriggerConfig(period_s=replan_period,
                             **({"job_timeout_s": job_timeout} if job_timeout is not None else {}))
    if cloud is not None and not cloud.startswith(("http://", "https://")):
        raise ValueError(f"--cloud: expected the service's URL, e.g. http://127.0.0.1:8765, got {cloud!r}")
    return RuntimeConfig(clock=clock, latency=model, faults=FaultPlan.parse(fault), triggers=triggers,
                         refine=RefineConfig(enabled=refine), jpeg_compare=jpeg_compare, cloud_url=cloud,
                         detector=detector)


DECIDER_CHOICES = ("rules", "scenario", "openai", "replay")


def decision_source(guide: str | None, decider: str, base_url: str | None = None, model: str | None = None,
                    cassette: str | None = None) -> dict:
    """RunConfig fields for where the AFSP stack's directives come from."""
    if guide:
        return {"guide": parse_guide(guide)}
    options = decider_options(decider, base_url, model, cassette)
    return {"decider": decider, "decider_options": tuple(sorted(options.items()))}


def decider_options(decider: str, base_url: str | None, model: str | None, cassette: str | None,
                    choices: tuple[str, ...] = DECIDER_CHOICES) -> dict[str, object]:
    """The ``make_decision_maker`` options of the --decider/--base-url/--model/--cassette options."""
    if decider not in choices:
        raise ValueError(f"--decider: expected one of {', '.join(choices)}, got {decider!r}")
    options: dict[str, object] = {}
    if decider in ("openai", "replay"):
        options.update({k: v for k, v in (("base_url", base_url), ("model", model)) if v})
    if decider == "replay":
        if not cassette:
            raise ValueError("--cassette: the replay decider needs a cassette file (JSON lines)")
        options["cassette"] = cassette
    return options
