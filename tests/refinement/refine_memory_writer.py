"""Child-process body for the concurrent-writers test (importable by spawned processes)."""

from __future__ import annotations

from pathlib import Path


def write_rows(path: str, tag: str, count: int) -> None:
    from afsp.planning.refinement.memory import Memory, MemoryRow

    memory = Memory.open(Path(path))
    for n in range(count):
        memory.add(MemoryRow(scene=f"{tag}-{n}", features={"lanes": 3.0, "n": float(n)}, guidance="right,left",
                             theta=(-5.0, 1.0, 5.0, 0.8), accepted=True, source=tag))


def open_at(path: str, start) -> str:
    """Wait for ``start`` (a barrier shared by the racing processes), open the memory, say how it went."""
    from afsp.planning.refinement.memory import Memory, MemoryStoreError

    start.wait()
    try:
        Memory.open(Path(path))
        return "ok"
    except MemoryStoreError as exc:
        return str(exc)
