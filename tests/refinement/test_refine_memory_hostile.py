"""The memory file under races and damage: creation is race-free, a damaged file is refused (or reset)."""

from __future__ import annotations

import multiprocessing
import random
import sqlite3

import pytest
from refine_memory_writer import open_at
from typer.testing import CliRunner

from afsp.cli.main import app as cli
from afsp.planning.refinement import Memory, MemoryRow, MemoryStoreError

ROUNDS, PROCESSES = 6, 8


def test_processes_opening_a_fresh_memory_at_once_all_succeed(tmp_path):
    context = multiprocessing.get_context("spawn")
    results = []
    with context.Manager() as manager, context.Pool(PROCESSES) as pool:
        for n in range(ROUNDS):
            start = manager.Barrier(PROCESSES)
            path = str(tmp_path / f"fresh-{n}.sqlite")
            results += pool.starmap(open_at, [(path, start)] * PROCESSES, chunksize=1)
    assert results == ["ok"] * (ROUNDS * PROCESSES)
    assert not [p.name for p in tmp_path.iterdir() if p.name.startswith(".")]  # no staging file left behind


def _damaged(path) -> None:
    memory = Memory.open(path)
    memory.add_many(MemoryRow(scene=f"s{n}", features={"n": float(n)}, guidance="right,left",
                              theta=(-5.0, 1.0, 5.0, 0.8), accepted=True, source="test") for n in range(300))
    size = path.stat().st_size
    noise = random.Random(17).randbytes(4096)
    with open(path, "r+b") as handle:  # the middle of the file: pages of the table, not the header
        handle.seek(size // 2 // 4096 * 4096)
        handle.write(noise)
    conn = sqlite3.connect(path)
    try:
        verdict = conn.execute("PRAGMA integrity_check").fetchone()[0]
    except sqlite3.DatabaseError as exc:
        verdict = str(exc)
    finally:
        conn.close()
    assert verdict != "ok"  # the damage is real, as SQLite itself sees it


def test_a_damaged_memory_is_refused_on_open_and_left_as_it_is(tmp_path):
    path = tmp_path / "m.sqlite"
    _damaged(path)
    before = path.read_bytes()
    with pytest.raises(MemoryStoreError, match="damaged|unreadable"):
        Memory.open(path)
    assert path.read_bytes() == before


def test_refine_on_a_damaged_memory_exits_2_in_one_line_and_reset_replaces_it(tmp_path):
    path = tmp_path / "m.sqlite"
    _damaged(path)
    refused = CliRunner().invoke(cli, ["refine", "-s", "paper-s1", "--memory", str(path), "--json"])
    assert refused.exit_code == 2
    lines = [line for line in refused.output.splitlines() if line.strip()]
    assert len(lines) == 1 and "--reset-memory" in lines[0] and "Traceback" not in refused.output
    reset = CliRunner().invoke(cli, ["refine", "-s", "paper-s1", "--memory", str(path), "--reset-memory", "--json"])
    assert reset.exit_code == 0, reset.output
    conn = sqlite3.connect(path)
    try:
        assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    finally:
        conn.close()
