"""Suites run as a user runs them from Python: rows, resume, dead workers, merge, the report and Ray."""

import json
import os
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from afsp.suite import RunKey, merge, run_seed, run_suite
from afsp.suite.engine import MissingExtra, ray_module
from afsp.suite.families import rules_directives, wrong_directives
from afsp.suite.report import write_report
from afsp.suite.spec import KEY_FIELDS, flat_row
from afsp.suite.store import deterministic, read_rows, sorted_rows


def journal_lines(folder: Path) -> list[dict]:
    return [json.loads(line) for line in (folder / "runs.jsonl").read_text().splitlines() if line.strip()]


@pytest.mark.slow
def test_local_rows_are_keyed_paired_and_tabled(tiny_suite, tiny_settings):
    folder, _, second, _ = tiny_suite
    rows = read_rows(folder)
    assert len(rows) == 4 and second.total == 4
    keys = {RunKey.of(r) for r in rows}
    assert {(k.stack, k.scene_seed) for k in keys} == {(s, n) for s in ("mpc", "afsp") for n in (0, 1)}
    for row in rows:
        assert row["error"] is None and row["attempts"] == 1 and row["engine"] == "local"
        assert row["run_seed"] == run_seed(row["scene_seed"], row["repeat"])  # the same for both stacks
        assert row["stack"] == row["method"] and row["simulator"] == "kinematic"
        assert row["config_hash"] == tiny_settings.config_hash()
    table = pq.read_table(folder / "runs.parquet").to_pylist()
    assert [RunKey.of(r) for r in table] == sorted(keys)  # sorted by key
    for in_table, in_journal in zip(table, sorted_rows(rows), strict=True):
        # A column some rows lack (the MPC stack has no detector) is null in theirs.
        assert {k: v for k, v in deterministic(in_table).items() if k in in_journal} == deterministic(in_journal)
        assert all(v is None for k, v in in_table.items() if k not in in_journal)


@pytest.mark.slow
def test_resume_neither_redoes_nor_loses_runs(tiny_suite, tiny_spec):
    folder, first, second, journal_after_first = tiny_suite
    assert (first.new, first.skipped) == (2, 0)
    assert (second.new, second.skipped) == (2, 2)
    lines = journal_lines(folder)
    assert len(lines) == 4 and len({RunKey.of(r) for r in lines}) == 4  # nothing run twice
    # The first two rows are still the ones the interrupted run wrote (wall times differ between runs).
    assert (folder / "runs.jsonl").read_text().startswith(journal_after_first)
    third = run_suite(tiny_spec(), folder, workers=2)
    assert third.new == 0 and third.skipped == 4
    invocations = json.loads((folder / "suite.json").read_text())["invocations"]
    assert [i["runs_new"] for i in invocations] == [2, 2, 0]


def fake_run(task):
    """A stand-in for a closed-loop run: a row from the key alone (the resume and merge logic, not driving)."""
    key = task.key
    return flat_row(key, {"success": True, "failure": None, "collisions": 0, "ftime": 10.0 + key.scene_seed,
                          "mlat": 1.0 if key.stack == "afsp" else 2.0})


def dies_once(task):
    """Kills its worker process the first time each run is tried (a marker file remembers across processes)."""
    marker = Path(os.environ["AFSP_TEST_MARKERS"]) / f"{task.key.stack}-{task.key.scene_seed}"
    if not marker.exists():
        marker.touch()
        os._exit(1)
    return fake_run(task)


def test_a_cut_off_journal_line_is_run_again(tmp_path, tiny_spec):
    run_suite(tiny_spec(scenes=3), tmp_path, workers=1, worker=fake_run)
    text = (tmp_path / "runs.jsonl").read_text()
    (tmp_path / "runs.jsonl").write_text(text[: len(text) - 20])  # killed while writing the last row
    again = run_suite(tiny_spec(scenes=3), tmp_path, workers=1, worker=fake_run)
    assert again.new == 1
    assert len(read_rows(tmp_path)) == 6 and len(journal_lines_lenient(tmp_path)) == 6


def journal_lines_lenient(folder: Path) -> list[dict]:
    rows = []
    for line in (folder / "runs.jsonl").read_text().splitlines():
        try:
            rows.append(json.loads(line))
        except ValueError:
            continue
    return rows


def test_a_dead_worker_is_retried_and_recorded(tmp_path, monkeypatch, tiny_spec):
    markers = tmp_path / "markers"
    markers.mkdir()
    monkeypatch.setenv("AFSP_TEST_MARKERS", str(markers))
    result = run_suite(tiny_spec(scenes=2), tmp_path / "suite", workers=2, worker=dies_once)
    rows = read_rows(tmp_path / "suite")
    assert len(rows) == 4 and all(r["failure"] is None for r in rows)  # nothing lost
    assert all(r["attempts"] >= 2 and "worker died" in r["errors"] for r in rows)  # each died once
    assert result.worker_retries == sum(r["attempts"] - 1 for r in rows)


def test_a_run_that_dies_every_time_is_a_failed_row(tmp_path, monkeypatch, tiny_spec):
    monkeypatch.setenv("AFSP_TEST_MARKERS", str(tmp_path / "missing"))  # touch fails → exception, not a death
    rows = list(run_suite(tiny_spec(scenes=1, stacks=("mpc",)), tmp_path / "s", workers=2, retries=1,
                          worker=always_dies).failures.items())
    assert rows == [("worker-died", 1)]
    row = read_rows(tmp_path / "s")[0]
    assert row["attempts"] == 2 and row["errors"].count("worker died") == 2


def always_dies(task):
    os._exit(3)


def test_merge_is_the_union_by_key_and_reports_conflicts(tmp_path, tiny_spec):
    a, b, out = tmp_path / "a", tmp_path / "b", tmp_path / "merged"
    run_suite(tiny_spec(scenes=2), a, workers=1, worker=fake_run)  # scenes 0, 1
    run_suite(tiny_spec(scenes=2, first_seed=1), b, workers=1, worker=fake_run)  # scenes 1, 2: one overlaps
    result = merge([a, b], out)
    assert result["rows"] == 6 and result["conflicts"] == []
    assert {(r["stack"], r["scene_seed"]) for r in read_rows(out)} == {(s, n) for s in ("mpc", "afsp")
                                                                        for n in (0, 1, 2)}
    assert len(pq.read_table(out / "runs.parquet")) == 6
    # A row of b that disagrees with a's on a deterministic field is a conflict; a's row is kept.
    rows = journal_lines(b)
    rows[0]["ftime"] = 99.0
    (b / "runs.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    again = merge([a, b], tmp_path / "merged2")
    overlap = RunKey.of(rows[0]).scene_seed == 1
    assert len(again["conflicts"]) == (1 if overlap else 0)
    assert merge([a, b], out)["rows"] == 6  # merging again adds nothing


@pytest.mark.slow
def test_report_has_the_tables_figures_and_command(tiny_suite, tiny_settings):
    folder = tiny_suite[0]
    path = write_report(folder)
    text = path.read_text()
    for part in ("Family × stack", "Paired differences", "By level", "Reproduce", "data:image/png;base64,",
                 tiny_settings.config_hash(), "afsp 0.1.0"):
        assert part in text
    assert text.count("<img") >= 2  # distributions and the forest plot (one level: no level plot)
    assert "src=\"http" not in text and "src='http" not in text  # self-contained


def test_wrong_directives_mirror_the_share_asked_for():
    import numpy as np

    from afsp.scenario import Directive as D

    base = (D.LEFT, D.KEEP, D.RIGHT, D.LEFT)
    assert wrong_directives(base, 0.0, np.random.default_rng(0)) == base
    assert wrong_directives(base, 1.0, np.random.default_rng(0)) == (D.RIGHT, D.KEEP, D.LEFT, D.RIGHT)
    half = wrong_directives(base, 0.5, np.random.default_rng(0))
    assert sum(a != b for a, b in zip(base, half, strict=True)) == 2 and half[1] is D.KEEP


def test_rules_directives_avoid_a_car_in_the_ego_lane():
    from afsp.scenario import Scenario

    scene = Scenario.model_validate({"name": "t", "road": {"length": 80, "lanes": 3}, "ego": {"lane": 1},
                                     "goal": {"lane": 1, "x": 70}, "target_speed": 4.0,
                                     "obstacles": [{"category": "vehicle", "x": 30, "lane": 1, "length": 4.5,
                                                    "width": 1.8}]})
    directives = rules_directives(scene)
    assert directives[0].value in ("left", "right")


def test_ray_missing_names_the_extra(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "ray", None)
    with pytest.raises(MissingExtra, match=r"afsp\[ray\]"):
        ray_module()


@pytest.mark.slow
def test_ray_engine_rows_equal_the_local_ones(tiny_suite, ray_instance, tmp_path, tiny_spec):
    local = sorted_rows(read_rows(tiny_suite[0]))
    result = run_suite(tiny_spec(), tmp_path, engine="ray")
    remote = sorted_rows(read_rows(tmp_path))
    assert result.new == 4 and all(r["engine"] == "ray" and r["attempts"] == 1 for r in remote)
    assert [deterministic(r) for r in remote] == [deterministic(r) for r in local]
    assert [tuple(r[k] for k in KEY_FIELDS) for r in remote] == [tuple(r[k] for k in KEY_FIELDS) for r in local]


USER_STACK = '''
from afsp.stacks import BaseStack


class KeepLane(BaseStack):
    """The user's own stack: no slow work, so the MPC keeps its lane (a stand-in for a planner of one's own)."""

    name = "keep-lane"
    slow = False
'''


@pytest.mark.slow
def test_a_users_stack_runs_in_the_workers_and_is_paired(tmp_path, user_module, tiny_spec):
    user_module("suite_user_stack", USER_STACK)
    spec = tiny_spec(scenes=1, stacks=("mpc", "suite_user_stack:KeepLane"))
    result = run_suite(spec, tmp_path, workers=2)
    rows = {r["stack"]: r for r in read_rows(tmp_path)}
    assert result.new == 2 and set(rows) == {"mpc", "suite_user_stack:KeepLane"}
    user = rows["suite_user_stack:KeepLane"]
    assert user["error"] is None and user["method"] == "keep-lane"  # the record names it as the stack does
    assert user["run_seed"] == rows["mpc"]["run_seed"]


def test_a_bad_user_stack_is_refused_before_any_run(tmp_path, tiny_spec):
    with pytest.raises(ValueError, match="cannot import no_such_module"):
        run_suite(tiny_spec(stacks=("mpc", "no_such_module:Stack")), tmp_path / "s", workers=1)
    assert not (tmp_path / "s" / "runs.jsonl").exists()


def dies_once_in(markers: str):
    """A worker that kills its process the first time each run is tried; a closure, so that Ray ships it by value
    (its workers cannot import the test module)."""

    def worker(task):
        import os
        from pathlib import Path

        from afsp.suite.spec import flat_row

        marker = Path(markers) / f"{task.key.stack}-{task.key.scene_seed}"
        if not marker.exists():
            marker.touch()
            os._exit(1)
        return flat_row(task.key, {"success": True, "failure": None, "collisions": 0})

    return worker


@pytest.mark.slow
def test_a_dead_ray_worker_is_retried_and_recorded(ray_instance, tmp_path, tiny_spec):
    markers = tmp_path / "markers"
    markers.mkdir()
    result = run_suite(tiny_spec(scenes=1), tmp_path / "suite", engine="ray", worker=dies_once_in(str(markers)))
    rows = read_rows(tmp_path / "suite")
    assert len(rows) == 2 and all(r["failure"] is None and r["engine"] == "ray" for r in rows)  # nothing lost
    assert all(r["attempts"] == 2 and "attempt 1:" in r["errors"] for r in rows)
    assert result.worker_retries == 2
