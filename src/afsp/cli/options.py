"""Option parsing shared by the closed-loop commands."""

from __future__ import annotations

import math

from afsp.control import MPCConfig
from afsp.planning import SemanticCosts, parse_guide
from afsp.runtime import CLOCKS, FaultPlan, LatencyModel, RuntimeConfig, TriggerConfig
from afsp.stacks import RefineConfig, StackConfig


def parse_method(text: str) -> str:
    """A stack name: ``mpc``, ``astar``, ``afsp`` or a user's ``module:ClassName`` (checked before any run)."""
    return StackConfig(text.strip()).name


def parse_methods(text: str) -> tuple[str, ...]:
    return tuple(parse_method(part) for part in text.split(",") if part.strip())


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


def runtime_config(*, clock: str = "sim", latency: str = "zero", slow_delay: float = 0.0, fault: str | None = None,
                   uplink_kbps: float | None = None, rtt_ms: float | None = None,
                   replan_period: float | None = None, job_timeout: float | None = None,
                   jpeg_compare: bool = True) -> RuntimeConfig:
    """The RuntimeConfig of the runtime options of ``afsp run`` / ``afsp exp3``."""
    if clock not in CLOCKS:
        raise ValueError(f"--clock: expected one of {', '.join(CLOCKS)}, got {clock!r}")
    if job_timeout is not None and not (math.isfinite(job_timeout) and job_timeout > 0):
        raise ValueError(f"--job-timeout: expected a timeout > 0 s, got {job_timeout!r}")
    model = LatencyModel.parse(latency).with_delay(slow_delay).with_network(uplink_kbps, rtt_ms)
    triggers = TriggerConfig(period_s=replan_period,
                             **({"job_timeout_s": job_timeout} if job_timeout is not None else {}))
    return RuntimeConfig(clock=clock, latency=model, faults=FaultPlan.parse(fault), triggers=triggers,
                         jpeg_compare=jpeg_compare)


DECIDER_CHOICES = ("rules", "scenario", "openai", "replay")


MPC_SIDE_HELP = ("How the MPC picks the side to pass a stopped obstacle on: reference (default: the side the "
                 "reference passes on, else the cheaper of two solves; the paper's baselines), commit (the "
                 "look-ahead rule, free room and obstacle clusters) or local (plain local avoidance).")
MPC_SOLVER_HELP = ("The MPC's QP solver: osqp (default, first-order ADMM) or piqp (interior point, the optional "
                   "afsp[piqp] extra: the steps OSQP needs thousands of iterations for, in 12-25).")
ASTAR_HEURISTIC_HELP = ("The A* stack's heuristic: plain (default: distance only, the classical A*) or potential "
                        "(plus the repulsive field the Semantic-Guided A* keeps).")
PLANNER_MOVES_HELP = ("The planners' move set: drivable (default: a lane change spans the rows its smooth reference "
                      "needs, docs/planner.md) or legacy (the original one-row moves and Phi's table alone).")


def stack_config(method: str = "afsp", *, theta: str | None = None, guide: str | None = None,
                 decider: str = "rules", base_url: str | None = None, model: str | None = None,
                 cassette: str | None = None, refine: bool = True, detector: str = "oracle",
                 astar_heuristic: str = "plain", planner_moves: str = "drivable") -> StackConfig:
    """The StackConfig of the stack options of ``afsp run`` / ``afsp exp3`` / ``afsp demo``."""
    if guide:
        source: dict = {"guide": parse_guide(guide)}
    else:
        options = decider_options(decider, base_url, model, cassette)
        source = {"decider": decider, "decider_options": tuple(sorted(options.items()))}
    return StackConfig(parse_method(method), theta=parse_theta(theta), refine=RefineConfig(enabled=refine),
                       detector=detector, astar_heuristic=astar_heuristic, planner_moves=planner_moves, **source)


def mpc_config(side: str = "reference") -> MPCConfig:
    """The MPCConfig of ``--mpc-side``."""
    return MPCConfig(side_rule=side)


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
