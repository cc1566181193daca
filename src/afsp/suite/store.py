"""A suite's folder: ``runs.jsonl`` (the journal, one row appended and flushed as each run finishes),
``runs.parquet`` (rebuilt from the journal, sorted by key) and ``suite.json`` (every invocation: command, spec,
engine, package version, counts).

Resume: the journal's keys are the runs already made; a rerun skips them. A journal cut off mid-line (the
process was killed while writing) loses only that line, which is run again. Merge: the union of several
folders' journals by key; two rows with one key and different deterministic fields are a conflict, reported,
and the first folder's row is kept.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from afsp.suite.spec import KEY_FIELDS, TIMING_FIELDS, RunKey

JOURNAL = "runs.jsonl"
TABLE = "runs.parquet"
MANIFEST = "suite.json"


def read_rows(folder: Path) -> list[dict[str, Any]]:
    """The journal's rows, last row per key (a complete line only)."""
    path = Path(folder) / JOURNAL
    if not path.exists():
        return []
    rows: dict[RunKey, dict] = {}
    with path.open(encoding="utf-8") as handle:
        for line in handle:
            if not line.endswith("\n"):
                break  # cut off mid-write: that run is made again
            try:
                row = json.loads(line)
                rows[RunKey.of(row)] = row
            except (ValueError, KeyError, TypeError):
                continue
    return list(rows.values())


def done_keys(folder: Path) -> set[RunKey]:
    return {RunKey.of(row) for row in read_rows(folder)}


class Journal:
    """Appends rows to ``runs.jsonl``, one flushed line each (a line is the unit that survives a kill)."""

    def __init__(self, folder: Path) -> None:
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / JOURNAL
        # A kill mid-write leaves a partial last line; start on a fresh line so the next row stays readable.
        needs_newline = path.exists() and path.stat().st_size > 0 and not path.read_bytes().endswith(b"\n")
        self.handle = path.open("a", encoding="utf-8")
        if needs_newline:
            self.handle.write("\n")

    def write(self, row: dict[str, Any]) -> None:
        self.handle.write(json.dumps(row, allow_nan=False, default=_plain) + "\n")
        self.handle.flush()
        os.fsync(self.handle.fileno())

    def close(self) -> None:
        self.handle.close()

    def __enter__(self) -> Journal:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _plain(value: Any) -> Any:
    if hasattr(value, "item"):
        return value.item()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def sorted_rows(rows: Iterable[dict]) -> list[dict]:
    return sorted(rows, key=lambda r: RunKey.of(r))


def write_table(folder: Path, rows: Sequence[dict] | None = None) -> Path:
    """``runs.parquet`` from the journal (or ``rows``), sorted by key; columns are the union of the rows'."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    rows = sorted_rows(read_rows(folder) if rows is None else rows)
    columns = list(KEY_FIELDS) + sorted({k for r in rows for k in r} - set(KEY_FIELDS))
    data = {c: [r.get(c) for r in rows] for c in columns}
    table = pa.table({c: _column(values) for c, values in data.items()}) if rows else pa.table(
        {c: pa.array([], pa.string()) for c in KEY_FIELDS})
    path = Path(folder) / TABLE
    pq.write_table(table, path)
    return path


def _column(values: list):
    import pyarrow as pa

    kinds = {type(v) for v in values if v is not None}
    if kinds <= {int, float} and float in kinds:  # ints and floats in one column (e.g. ftime 20 and 20.5)
        return pa.array([None if v is None else float(v) for v in values], pa.float64())
    if len(kinds) > 1:  # anything else mixed is stored as text rather than refused
        return pa.array([None if v is None else str(v) for v in values], pa.string())
    return pa.array(values)


def read_table(folder: Path) -> list[dict]:
    import pyarrow.parquet as pq

    return pq.read_table(Path(folder) / TABLE).to_pylist()


def deterministic(row: dict) -> dict:
    """A row without the fields that depend on the machine's speed (what must agree between engines)."""
    return {k: v for k, v in row.items() if k not in TIMING_FIELDS}


def merge(sources: Sequence[Path], out: Path) -> dict[str, Any]:
    """The union of the suites in ``sources`` into ``out`` (journal, table and manifest). Returns counts."""
    merged: dict[RunKey, dict] = {}
    conflicts: list[dict] = []
    per_source = {}
    invocations: list[dict] = []
    for source in sources:
        source = Path(source)
        if not (source / JOURNAL).exists():
            raise FileNotFoundError(f"SOURCES: {source} has no {JOURNAL}; expected a suite folder")
        rows = read_rows(source)
        per_source[str(source)] = len(rows)
        invocations.extend(read_manifest(source).get("invocations", []))
        for row in rows:
            key = RunKey.of(row)
            if key in merged:
                if deterministic(merged[key]) != deterministic(row):
                    conflicts.append({"key": list(key.as_tuple()), "source": str(source)})
                continue
            merged[key] = row
    out.mkdir(parents=True, exist_ok=True)
    existing = {RunKey.of(r) for r in read_rows(out)}
    with Journal(out) as journal:
        for key, row in merged.items():
            if key not in existing:
                journal.write(row)
    write_table(out)
    manifest = read_manifest(out)
    manifest.setdefault("invocations", [])
    seen = {json.dumps(i, sort_keys=True) for i in manifest["invocations"]}
    manifest["invocations"].extend(i for i in invocations if json.dumps(i, sort_keys=True) not in seen)
    manifest.setdefault("merges", []).append({"sources": per_source, "time": _now()})
    write_manifest(out, manifest)
    return {"rows": len(read_rows(out)), "sources": per_source, "conflicts": conflicts,
            "files": {"runs_jsonl": str(out / JOURNAL), "runs_parquet": str(out / TABLE)}}


def read_manifest(folder: Path) -> dict:
    path = Path(folder) / MANIFEST
    if not path.exists():
        return {}
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except ValueError:
        return {}


def write_manifest(folder: Path, manifest: dict) -> Path:
    path = Path(folder) / MANIFEST
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(manifest, indent=2) + "\n", encoding="utf-8")
    tmp.replace(path)
    return path


def _now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
