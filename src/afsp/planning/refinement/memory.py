"""The refinement memory: an SQLite store of scenes and the θ that worked on them.

One row per stored outcome: scene name, scene features (:mod:`.features`), guidance, θ, feedback metrics,
whether θ was accepted, who stored it (``rules``, ``llm``, ``import`` …) and when. SelectRefHyperparams looks
up the nearest *accepted* row with the same guidance.

File. Default path ``$AFSP_MEMORY``, else ``~/.cache/afsp/memory.sqlite``. The database carries
``PRAGMA application_id = 0x41465350`` ("AFSP") and a ``meta`` table with ``schema = afsp-refine-memory`` and
``version = 1``; a file that is not SQLite, or an SQLite database of something else, is refused with a one-line
error and never touched unless the caller asks for ``reset=True`` (``--reset-memory``). So is a damaged one:
every open runs SQLite's ``PRAGMA integrity_check`` first (milliseconds for a memory of thousands of rows).

Creation is atomic: a new memory is built and initialised under a temporary name in the same folder and then
hard-linked into place, which fails if another process got there first (that one's file is then used). No
process ever sees a half-initialised file, however many open a fresh path at once.

Concurrency. WAL journal, a busy timeout, and every write in its own ``BEGIN IMMEDIATE`` transaction: several
processes may write at once and every row lands.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import os
import sqlite3
import time
import uuid
from collections.abc import Iterable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from afsp.planning.refinement.features import SceneFeatures
from afsp.scenario.model import Directive

log = logging.getLogger(__name__)

SCHEMA_NAME = "afsp-refine-memory"
SCHEMA_VERSION = 1
APPLICATION_ID = 0x41465350
"""``PRAGMA application_id`` of a memory file: the bytes of "AFSP"."""
BUSY_TIMEOUT_S = 30.0
"""How long [s] a writer waits for another writer's lock before giving up."""

_DDL = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS scenes (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    scene TEXT NOT NULL,
    features TEXT NOT NULL,
    guidance TEXT NOT NULL,
    theta TEXT NOT NULL,
    metrics TEXT NOT NULL,
    accepted INTEGER NOT NULL,
    source TEXT NOT NULL,
    created REAL NOT NULL
);
CREATE INDEX IF NOT EXISTS scenes_guidance ON scenes (guidance, accepted);
"""


class MemoryStoreError(ValueError):
    """The memory file cannot be used (corrupt, foreign, newer schema) or an imported row is malformed."""


def default_memory_path() -> Path:
    """``$AFSP_MEMORY``, else ``~/.cache/afsp/memory.sqlite``."""
    env = os.environ.get("AFSP_MEMORY")
    return Path(env).expanduser() if env else Path.home() / ".cache" / "afsp" / "memory.sqlite"


def guidance_key(guidance: Sequence[Directive]) -> str:
    return ",".join(Directive(d).value for d in guidance)


class MemoryRow(BaseModel):
    """One stored outcome; also the form of a JSON-lines export line."""

    model_config = ConfigDict(extra="forbid")

    version: int = SCHEMA_VERSION
    id: int | None = Field(None, description="row id in the database (ignored on import)")
    scene: str
    features: dict[str, float]
    guidance: tuple[Directive, ...]
    theta: tuple[float, float, float, float]
    metrics: dict[str, Any] = Field(default_factory=dict)
    accepted: bool
    source: str = "unknown"
    created: float = Field(default_factory=time.time, description="unix time [s]")

    @field_validator("guidance", mode="before")
    @classmethod
    def _guidance(cls, value: object) -> object:
        if isinstance(value, str):
            value = [p for p in value.split(",") if p.strip()]
        if isinstance(value, list | tuple):
            return tuple(Directive.parse(str(v)) if not isinstance(v, Directive) else v for v in value)
        return value

    @field_validator("theta")
    @classmethod
    def _finite(cls, value: tuple[float, ...]) -> tuple[float, ...]:
        if not all(math.isfinite(v) for v in value):
            raise ValueError("expected four finite numbers C_CORR,C_DELAY,C_WRONG,C_OVER")
        return value

    @property
    def scene_features(self) -> SceneFeatures:
        values = dict(self.features)
        version = int(values.pop("version", 1))
        return SceneFeatures(values, version)

    def to_json(self) -> dict:
        return self.model_dump(mode="json")


class Memory:
    """An open memory file (module docstring). Use :meth:`open`; a connection per call keeps it process-safe."""

    def __init__(self, path: Path) -> None:
        self.path = path

    @classmethod
    def open(cls, path: str | Path | None = None, *, reset: bool = False) -> Memory:
        """Open (creating when absent) the memory at ``path`` (default :func:`default_memory_path`).

        ``reset=True`` deletes an existing file first, whatever it holds. Without it, a file that is not an
        AFSP memory raises :class:`MemoryStoreError` and is left as it is."""
        path = Path(path).expanduser() if path is not None else default_memory_path()
        if reset:
            for suffix in ("", "-wal", "-shm"):
                Path(str(path) + suffix).unlink(missing_ok=True)
            log.info("memory reset", extra={"path": str(path)})
        memory = cls(path)
        if not path.exists():
            memory._create()
        if path.stat().st_size > 0:
            memory._check_existing()
        memory._initialise()
        return memory

    def _create(self) -> None:
        """Create the file atomically (module docstring); a file another process created meanwhile is kept."""
        folder = self.path.parent
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise MemoryStoreError(f"memory {self.path}: cannot create its folder: {exc.strerror}") from None
        staging = folder / f".{self.path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.new"
        try:
            Memory(staging)._initialise()
            try:
                os.link(staging, self.path)
            except FileExistsError:
                pass  # another process created it first: use theirs
            except OSError:
                # No hard links here (some network or FUSE file systems): an empty file is initialised in place.
                with contextlib.suppress(FileExistsError):
                    self.path.touch(exist_ok=False)
        except OSError as exc:
            raise MemoryStoreError(f"memory {self.path}: cannot create: {exc.strerror}") from None
        finally:
            for suffix in ("", "-wal", "-shm", "-journal"):
                Path(str(staging) + suffix).unlink(missing_ok=True)

    def _refuse(self, why: str) -> MemoryStoreError:
        return MemoryStoreError(f"memory {self.path}: {why}; pass --reset-memory (reset=True) to replace it")

    def _check_existing(self) -> None:
        """Validate a non-empty file read-only, before anything could write to it."""
        try:
            with open(self.path, "rb") as handle:
                header = handle.read(16)
        except OSError as exc:
            raise MemoryStoreError(f"memory {self.path}: cannot read: {exc.strerror}") from None
        if header != b"SQLite format 3\x00":
            raise self._refuse("not an SQLite database (corrupt or another kind of file)")
        try:
            conn = sqlite3.connect(f"file:{self.path}?mode=ro", uri=True, timeout=BUSY_TIMEOUT_S)
            try:
                app_id = conn.execute("PRAGMA application_id").fetchone()[0]
                tables = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
                meta = dict(conn.execute("SELECT key, value FROM meta").fetchall()) if "meta" in tables else {}
                damage = conn.execute("PRAGMA integrity_check(1)").fetchone()[0]
            finally:
                conn.close()
        except sqlite3.DatabaseError as exc:
            raise self._refuse(f"unreadable SQLite database ({exc})") from None
        if damage != "ok":
            raise self._refuse(f"damaged SQLite database (integrity check: {str(damage).splitlines()[0][:120]})")
        if app_id != APPLICATION_ID or meta.get("schema") != SCHEMA_NAME:
            raise self._refuse(f"an SQLite database that is not an AFSP memory (tables: "
                               f"{', '.join(sorted(tables)) or 'none'})")
        version = int(meta.get("version", "0"))
        if version > SCHEMA_VERSION:
            raise MemoryStoreError(f"memory {self.path}: schema version {version} is newer than this afsp "
                                   f"understands ({SCHEMA_VERSION})")

    def _initialise(self) -> None:
        with self._connect() as conn:
            conn.execute("PRAGMA journal_mode = WAL")
            # One transaction: a reader sees no tables or all of them with their meta rows, never a part.
            conn.executescript(f"BEGIN IMMEDIATE; PRAGMA application_id = {APPLICATION_ID}; {_DDL}"
                               f"INSERT OR IGNORE INTO meta VALUES ('schema', '{SCHEMA_NAME}');"
                               f"INSERT OR IGNORE INTO meta VALUES ('version', '{SCHEMA_VERSION}'); COMMIT;")

    @contextmanager
    def _connect(self) -> Iterator[sqlite3.Connection]:
        conn = sqlite3.connect(self.path, timeout=BUSY_TIMEOUT_S, isolation_level=None)
        try:
            conn.execute(f"PRAGMA busy_timeout = {int(BUSY_TIMEOUT_S * 1000)}")
            yield conn
        except sqlite3.DatabaseError as exc:
            raise MemoryStoreError(f"memory {self.path}: {exc}") from None
        finally:
            conn.close()

    # ---- writing -----------------------------------------------------------------------------------------------

    def add(self, row: MemoryRow) -> int:
        """Store a row; returns its id."""
        return self.add_many([row])[0]

    def add_many(self, rows: Iterable[MemoryRow]) -> list[int]:
        """Store rows in one transaction; returns their ids."""
        ids = []
        with self._connect() as conn:
            conn.execute("BEGIN IMMEDIATE")
            try:
                for row in rows:
                    cursor = conn.execute(
                        "INSERT INTO scenes (scene, features, guidance, theta, metrics, accepted, source, created) "
                        "VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                        (row.scene, json.dumps(row.features, sort_keys=True), guidance_key(row.guidance),
                         json.dumps(list(row.theta)), json.dumps(row.metrics, sort_keys=True, default=str),
                         int(row.accepted), row.source, row.created))
                    ids.append(int(cursor.lastrowid))  # type: ignore[arg-type]
                conn.execute("COMMIT")
            except BaseException:
                conn.execute("ROLLBACK")
                raise
        return ids

    # ---- reading -----------------------------------------------------------------------------------------------

    def rows(self, *, guidance: Sequence[Directive] | None = None, accepted: bool | None = None) -> list[MemoryRow]:
        query, args = "SELECT id, scene, features, guidance, theta, metrics, accepted, source, created FROM scenes", []
        where = []
        if guidance is not None:
            where.append("guidance = ?")
            args.append(guidance_key(guidance))
        if accepted is not None:
            where.append("accepted = ?")
            args.append(int(accepted))
        if where:
            query += " WHERE " + " AND ".join(where)
        with self._connect() as conn:
            records = conn.execute(query + " ORDER BY id", args).fetchall()
        return [MemoryRow(id=r[0], scene=r[1], features=json.loads(r[2]), guidance=r[3], theta=json.loads(r[4]),
                          metrics=json.loads(r[5]), accepted=bool(r[6]), source=r[7], created=r[8])
                for r in records]

    def __len__(self) -> int:
        with self._connect() as conn:
            return int(conn.execute("SELECT COUNT(*) FROM scenes").fetchone()[0])

    def identical(self, row: MemoryRow) -> MemoryRow | None:
        """A stored row with the same scene, features, guidance, θ and verdict as ``row``, if any."""
        for stored in self.rows(guidance=row.guidance, accepted=row.accepted):
            if (stored.scene, stored.features, tuple(stored.theta)) == (row.scene, row.features, tuple(row.theta)):
                return stored
        return None

    def nearest(self, features: SceneFeatures, guidance: Sequence[Directive],
                max_distance: float = math.inf) -> tuple[MemoryRow, float] | None:
        """The accepted row with the same guidance whose features are nearest (ties: the newest), with its
        distance; None when there is none within ``max_distance``."""
        best: tuple[float, float, MemoryRow] | None = None
        for row in self.rows(guidance=guidance, accepted=True):
            distance = features.distance(row.scene_features)
            key = (distance, -(row.id or 0))
            if distance <= max_distance and (best is None or key < best[:2]):
                best = (key[0], key[1], row)
        return (best[2], best[0]) if best is not None else None

    # ---- JSON lines --------------------------------------------------------------------------------------------

    def export_jsonl(self, path: Path) -> int:
        """Write every row as one JSON line; returns the count."""
        rows = self.rows()
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "w", encoding="utf-8") as handle:
            for row in rows:
                handle.write(json.dumps(row.to_json(), sort_keys=True) + "\n")
        return len(rows)

    def import_jsonl(self, path: Path, source: str | None = None) -> int:
        """Add every line of a JSON-lines export (all or nothing); returns the count. ``source`` overrides
        the rows' own source."""
        rows = []
        with open(path, encoding="utf-8") as handle:
            for number, line in enumerate(handle, start=1):
                if not line.strip():
                    continue
                try:
                    data = json.loads(line)
                    row = MemoryRow.model_validate(data)
                except json.JSONDecodeError as exc:
                    raise MemoryStoreError(f"{path}:{number}: not JSON ({exc.msg})") from None
                except ValidationError as exc:
                    error = exc.errors()[0]
                    where = ".".join(str(p) for p in error["loc"]) or "(line)"
                    raise MemoryStoreError(f"{path}:{number}: {where}: {error['msg']}") from None
                if row.version > SCHEMA_VERSION:
                    raise MemoryStoreError(f"{path}:{number}: version: expected <= {SCHEMA_VERSION}, "
                                           f"got {row.version}")
                update = {"id": None}
                if source is not None:
                    update["source"] = source  # type: ignore[assignment]
                rows.append(row.model_copy(update=update))
        self.add_many(rows)
        return len(rows)
