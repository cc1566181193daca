"""The memory: round trip, nearest-neighbour retrieval, refusing corrupt or foreign files, concurrent writers."""

from __future__ import annotations

import json
import multiprocessing
import sqlite3

import pytest
from refine_memory_writer import write_rows

from afsp.planning.refinement import Memory, MemoryRow, MemoryStoreError, SceneFeatures
from afsp.planning.refinement.memory import APPLICATION_ID, default_memory_path
from afsp.scenario.model import Directive

GUIDE = (Directive.RIGHT, Directive.KEEP, Directive.LEFT)


def row(scene: str, features: dict, theta=(-5.0, 0.3, 5.0, 0.8), accepted=True, guidance=GUIDE) -> MemoryRow:
    return MemoryRow(scene=scene, features=features, guidance=guidance, theta=theta,
                     metrics={"overacts": 0, "min_clearance": 2.0}, accepted=accepted, source="test")


def test_rows_round_trip_through_sqlite_and_json_lines(tmp_path):
    memory = Memory.open(tmp_path / "m.sqlite")
    first = memory.add(row("a", {"lanes": 3.0, "first_gap": 18.0}))
    second = memory.add(row("b", {"lanes": 2.0}, theta=(-4.0, 1.0, 6.0, 0.5), accepted=False))
    assert (first, second) == (1, 2)
    stored = memory.rows()
    assert [r.scene for r in stored] == ["a", "b"]
    assert stored[0].guidance == GUIDE and stored[0].theta == (-5.0, 0.3, 5.0, 0.8)
    assert stored[1].accepted is False and stored[1].metrics["min_clearance"] == 2.0
    # Reopening the file sees the same rows (nothing kept only in the object).
    assert [r.theta for r in Memory.open(tmp_path / "m.sqlite").rows()] == [r.theta for r in stored]

    out = tmp_path / "export.jsonl"
    assert memory.export_jsonl(out) == 2
    lines = [json.loads(line) for line in out.read_text().splitlines()]
    assert lines[1]["theta"] == [-4.0, 1.0, 6.0, 0.5] and lines[1]["guidance"] == ["right", "keep", "left"]
    other = Memory.open(tmp_path / "other.sqlite")
    assert other.import_jsonl(out) == 2
    imported = other.rows()
    assert [(r.scene, r.theta, r.accepted, r.features) for r in imported] == \
        [(r.scene, r.theta, r.accepted, r.features) for r in stored]


def test_import_rejects_a_malformed_line_and_adds_nothing(tmp_path):
    memory = Memory.open(tmp_path / "m.sqlite")
    bad = tmp_path / "bad.jsonl"
    good = row("a", {"lanes": 3.0}).to_json()
    broken = dict(good, theta=[-5, 1])
    bad.write_text(json.dumps(good) + "\n" + json.dumps(broken) + "\n")
    with pytest.raises(MemoryStoreError, match=r"bad.jsonl:2: theta"):
        memory.import_jsonl(bad)
    assert len(memory) == 0


def test_nearest_accepted_row_with_the_same_guidance_is_retrieved(tmp_path):
    memory = Memory.open(tmp_path / "m.sqlite")
    memory.add(row("near", {"lanes": 3.0, "n_+0_0": 1.0, "first_gap": 20.0}, theta=(-5.0, 0.3, 5.0, 0.8)))
    memory.add(row("far", {"lanes": 3.0, "n_+0_0": 4.0, "first_gap": 60.0}, theta=(-6.0, 2.0, 5.0, 0.8)))
    memory.add(row("nearest-but-rejected", {"lanes": 3.0, "n_+0_0": 1.0, "first_gap": 18.0}, accepted=False,
                   theta=(-1.0, 1.0, 1.0, 1.0)))
    memory.add(row("nearest-other-guidance", {"lanes": 3.0, "n_+0_0": 1.0, "first_gap": 18.0},
                   guidance=(Directive.LEFT,), theta=(-2.0, 2.0, 2.0, 2.0)))
    query = SceneFeatures({"lanes": 3.0, "n_+0_0": 1.0, "first_gap": 18.0})
    found, distance = memory.nearest(query, GUIDE)
    assert found.scene == "near"
    assert distance == pytest.approx(0.2)  # 2 m of gap at 10 m per unit
    assert memory.nearest(query, (Directive.KEEP,)) is None
    assert memory.nearest(query, GUIDE, max_distance=0.1) is None
    found_other, _ = memory.nearest(query, (Directive.LEFT,))
    assert found_other.theta == (-2.0, 2.0, 2.0, 2.0)


def test_a_corrupt_file_is_refused_and_left_untouched(tmp_path):
    path = tmp_path / "m.sqlite"
    content = b"this is my thesis, not a database\n" * 50
    path.write_bytes(content)
    with pytest.raises(MemoryStoreError, match="not an SQLite database.*--reset-memory") as info:
        Memory.open(path)
    assert "\n" not in str(info.value)
    assert path.read_bytes() == content
    assert not (tmp_path / "m.sqlite-wal").exists()
    memory = Memory.open(path, reset=True)
    assert len(memory) == 0


def test_a_foreign_sqlite_database_is_refused_and_left_untouched(tmp_path):
    path = tmp_path / "other.db"
    conn = sqlite3.connect(path)
    conn.execute("CREATE TABLE invoices (id INTEGER, amount REAL)")
    conn.execute("INSERT INTO invoices VALUES (1, 9.5)")
    conn.commit()
    conn.close()
    before = path.read_bytes()
    with pytest.raises(MemoryStoreError, match="not an AFSP memory.*invoices"):
        Memory.open(path)
    assert path.read_bytes() == before
    conn = sqlite3.connect(path)
    assert conn.execute("SELECT amount FROM invoices").fetchall() == [(9.5,)]
    conn.close()


def test_a_new_memory_is_marked_as_ours_and_uses_wal(tmp_path):
    path = tmp_path / "deep" / "dir" / "m.sqlite"
    Memory.open(path)
    conn = sqlite3.connect(path)
    assert conn.execute("PRAGMA application_id").fetchone()[0] == APPLICATION_ID
    assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert dict(conn.execute("SELECT key, value FROM meta")) == {"schema": "afsp-refine-memory", "version": "1"}
    conn.close()


def test_default_path_honours_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("AFSP_MEMORY", str(tmp_path / "x.sqlite"))
    assert default_memory_path() == tmp_path / "x.sqlite"
    monkeypatch.delenv("AFSP_MEMORY")
    assert default_memory_path().parts[-3:] == (".cache", "afsp", "memory.sqlite")


def test_two_processes_writing_at_once_lose_nothing(tmp_path):
    path = tmp_path / "m.sqlite"
    Memory.open(path)
    context = multiprocessing.get_context("spawn")
    workers = [context.Process(target=write_rows, args=(str(path), tag, 60)) for tag in ("p1", "p2")]
    for w in workers:
        w.start()
    for w in workers:
        w.join(60)
        assert w.exitcode == 0
    rows = Memory.open(path).rows()
    assert len(rows) == 120
    for tag in ("p1", "p2"):
        assert sorted(r.scene for r in rows if r.source == tag) == sorted(f"{tag}-{n}" for n in range(60))
