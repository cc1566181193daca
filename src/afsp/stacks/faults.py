"""What can go wrong in a stack's slow work, as the runtime counts it.

A stack reports a fault of its own (a cloud call that timed out, a dropped connection, an answer that is not
what was asked for) by raising :class:`StackFault` from ``plan``; the runtime counts it exactly like an injected
fault of the same kind (``afsp.runtime.faults``) and keeps the reference it has.
"""

from __future__ import annotations

from enum import StrEnum


class FaultKind(StrEnum):
    TIMEOUT = "timeout"
    DROP = "drop"
    GARBAGE = "garbage"
    PLANNER_FAIL = "planner-fail"


FAULT_KINDS: tuple[str, ...] = tuple(k.value for k in FaultKind)


class StackFault(RuntimeError):
    """A fault of a stack's slow work; ``fault`` says how the runtime counts it."""

    fault: FaultKind = FaultKind.DROP
