"""``run_suite``: the runs of a :class:`SuiteSpec` not yet in the folder, on an engine, journalled as they end."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from afsp import __version__
from afsp.suite.engine import DEFAULT_RETRIES, run_engine
from afsp.suite.spec import RunTask, SuiteSpec, run_task
from afsp.suite.store import Journal, done_keys, read_manifest, write_manifest, write_table


@dataclass
class SuiteResult:
    total: int
    new: int
    skipped: int
    wall_s: float
    engine: str
    failures: dict[str, int] = field(default_factory=dict)
    worker_retries: int = 0
    files: dict[str, str] = field(default_factory=dict)

    @property
    def runs_per_s(self) -> float | None:
        return self.new / self.wall_s if self.new and self.wall_s > 0 else None

    def to_json(self) -> dict[str, Any]:
        return {"total": self.total, "new": self.new, "skipped": self.skipped, "wall_s": self.wall_s,
                "runs_per_s": self.runs_per_s, "engine": self.engine, "failures": self.failures,
                "worker_retries": self.worker_retries, "files": self.files}


def run_suite(spec: SuiteSpec, out: Path, *, engine: str = "local", workers: int | None = None,
              address: str | None = None, retries: int = DEFAULT_RETRIES, command: Sequence[str] = (),
              progress: Callable[[int, int], None] | None = None, limit: int | None = None,
              worker: Callable[[RunTask], dict] = run_task) -> SuiteResult:
    """Make the runs of ``spec`` missing from ``out`` (all of them the first time) and rebuild the table.

    ``limit`` stops after that many new runs (a partial suite, e.g. to test resuming)."""
    spec.check_components()
    keys = spec.keys()
    done = done_keys(out)
    todo = [RunTask(key, spec.settings) for key in keys if key not in done]
    if limit is not None:
        todo = todo[:limit]
    skipped = len(keys) - len([k for k in keys if k not in done])
    manifest = read_manifest(out)
    invocation = {"command": list(command), "spec": spec.to_json(), "engine": engine, "workers": workers,
                  "address": address, "version": __version__, "started": _now(), "runs_planned": len(todo)}
    started = time.perf_counter()
    failures: dict[str, int] = {}
    retried = 0
    new = 0
    out.mkdir(parents=True, exist_ok=True)
    try:
        with Journal(out) as journal:
            if progress:
                progress(skipped, len(keys))
            if todo:
                for row in run_engine(engine, todo, workers=workers, address=address, retries=retries,
                                      worker=worker):
                    journal.write(row)
                    new += 1
                    retried += row.get("attempts", 1) - 1
                    if row.get("failure"):
                        failures[row["failure"]] = failures.get(row["failure"], 0) + 1
                    if progress:
                        progress(skipped + new, len(keys))
    finally:
        wall = time.perf_counter() - started
        table = write_table(out)
        invocation.update(finished=_now(), runs_new=new, wall_s=wall)
        manifest.setdefault("invocations", []).append(invocation)
        write_manifest(out, manifest)
    return SuiteResult(len(keys), new, skipped, wall, engine, failures, retried,
                       {"runs_jsonl": str(out / "runs.jsonl"), "runs_parquet": str(table),
                        "manifest": str(out / "suite.json")})


def _now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
