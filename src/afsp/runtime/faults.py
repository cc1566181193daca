"""Fault injection on the slow layer: what can go wrong between the vehicle and the cloud.

Kinds (``--fault KIND[:P][,KIND[:P]…]``, P = probability per slow job, default 1 = every job):

- ``timeout``: the cloud call hangs; the vehicle gives up at request time + the job timeout;
- ``drop``: the cloud computes the answer but the response never arrives; noticed at the same deadline;
- ``garbage``: the decision maker's answer is malformed; it fails the answer parser on its way to the planner
  and the job yields no reference (counted as an invalid LLM answer too);
- ``planner-fail``: the planning stage fails and returns no reference.

Each job draws at most one fault (kinds in the order given, from the run's seeded fault stream), so a run's
faults are reproducible per seed. Under every fault the vehicle keeps its last valid reference or, without
one, the local lane-keeping reference (z = 0); the job is retried after a back-off.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from afsp.stacks.faults import FAULT_KINDS, FaultKind

GARBAGE_ANSWERS = (
    "#### ???",
    "I think the car should maybe go somewhere safe.",
    '{"directives": ["UPWARDS", 7], "style": null',
    "Final answer: [LFET, KEPP] ####",
)
"""Malformed answers of the ``garbage`` fault: none of them parses as a DrivePlan."""


@dataclass(frozen=True)
class FaultPlan:
    """Which faults to inject and with what probability per slow job."""

    rates: tuple[tuple[FaultKind, float], ...] = ()

    def __post_init__(self) -> None:
        for kind, rate in self.rates:
            if not (math.isfinite(rate) and 0.0 < rate <= 1.0):
                raise ValueError(f"--fault {kind.value}: expected a probability in (0, 1], got {rate!r}")

    @classmethod
    def parse(cls, text: str | None) -> FaultPlan:
        """``timeout,drop:0.5``: kinds with an optional probability per job (default 1)."""
        if not text or not text.strip():
            return cls()
        rates: list[tuple[FaultKind, float]] = []
        for part in (p.strip() for p in text.split(",")):
            if not part:
                continue
            name, _, prob = part.partition(":")
            try:
                kind = FaultKind(name.strip().lower())
            except ValueError:
                raise ValueError(f"--fault: expected kinds among {', '.join(FAULT_KINDS)} (optionally KIND:P), "
                                 f"got {name.strip()!r}") from None
            try:
                rate = float(prob) if prob else 1.0
            except ValueError:
                raise ValueError(f"--fault {kind.value}: expected a probability such as {kind.value}:0.5, "
                                 f"got {part!r}") from None
            if any(k is kind for k, _ in rates):
                raise ValueError(f"--fault: {kind.value} given twice")
            rates.append((kind, rate))
        return cls(tuple(rates))

    @property
    def kinds(self) -> tuple[str, ...]:
        return tuple(k.value for k, _ in self.rates)

    def draw(self, rng: np.random.Generator) -> FaultKind | None:
        """The fault of the next job, or None. Always draws one number per kind, so the stream is stable."""
        chosen: FaultKind | None = None
        for kind, rate in self.rates:
            if rng.random() < rate and chosen is None:
                chosen = kind
        return chosen

    def to_json(self) -> dict[str, float]:
        return {k.value: r for k, r in self.rates}
