"""Exp 3 and its latency sweep run through the suite engine and give the numbers the old per-run path gave.

The reference is the per-run function ``afsp exp3`` had before it became a suite (inlined here, since the suite
replaced it): load the scenario, drive it with the config's stack at seed ``seed``, take the run record. Runs
are short (kinematic simulator, 8 s limit) so the test compares many fields cheaply; a run that times out is
as deterministic as one that arrives.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from afsp.experiments.exp3 import relative_changes, run_exp3, run_latency_sweep, summarize
from afsp.experiments.metrics import run_record
from afsp.runtime import LatencyModel, RunConfig, run_closed_loop
from afsp.scenario import load_scenario
from afsp.suite import RunSettings
from afsp.suite.spec import TIMING_FIELDS
from afsp.suite.store import read_rows

CONFIG = RunConfig(simulator="kinematic", max_time=8.0)
# Fields a suite row keeps in another form (they are nested in the record, a row is flat) or leaves out.
NESTED = {"faults", "directives", "theta", "slow_jobs", "slow_jobs_unresolved", "plan", "plan_verification"}


def old_run(scenario: str, method: str, seed: int, config: RunConfig = CONFIG) -> tuple[dict, np.ndarray]:
    trace = run_closed_loop(load_scenario(scenario), config.with_stack(method, seed=seed))
    return run_record(trace), trace.states


def assert_same_run(old: dict, row: dict) -> None:
    compared = 0
    for key, value in old.items():
        if key in TIMING_FIELDS:
            continue
        if key == "faults":
            assert row["faults_total"] == sum(value.values())
        elif key == "directives":
            assert (row["directives"].split(",") if row["directives"] else None) == value
        elif key == "theta":
            if value is None:
                assert row["theta"] is None
            else:
                assert [float(v) for v in row["theta"].split(",")] == pytest.approx(value, rel=1e-5)
        elif key in NESTED:
            assert key not in row
        else:
            assert row[key] == value, key
            compared += 1
    assert compared > 40  # the comparison covered the record, not a handful of fields


@pytest.fixture(scope="module")
def exp3_pair(tmp_path_factory):
    folder = tmp_path_factory.mktemp("exp3")
    result = run_exp3(["paper-s1"], ["mpc", "afsp"], repeats=2, config=CONFIG, workers=1, out=folder)
    old = {(m, seed): old_run("paper-s1", m, seed) for m in ("mpc", "afsp") for seed in (0, 1)}
    return folder, result, old


def test_exp3_through_the_suite_gives_the_old_records_field_by_field(exp3_pair):
    _, result, old = exp3_pair
    assert [(r["scenario"], r["method"], r["seed"]) for r in result.records] == [
        ("paper-s1", "mpc", 0), ("paper-s1", "mpc", 1), ("paper-s1", "afsp", 0), ("paper-s1", "afsp", 1)]
    for row in result.records:
        record, states = old[(row["method"], row["seed"])]
        assert_same_run(record, row)
        assert row["family"] == "static" and row["level"] == 0.0 and row["run_seed"] == row["seed"]
        if row["repeat"] == 0:  # the path the trajectory figure draws
            assert row["trajectory"] == np.round(states[:, :2], 3).tolist()
        else:
            assert "trajectory" not in row


def test_exp3_through_the_suite_gives_the_old_table(exp3_pair):
    _, result, old = exp3_pair
    old_records = [old[(m, seed)][0] for m in ("mpc", "afsp") for seed in (0, 1)]
    assert result.summary == summarize(old_records)
    assert result.relative == relative_changes(summarize(old_records))


def test_exp3_rows_are_in_the_suite_store_and_a_rerun_resumes_without_running(exp3_pair):
    folder, result, _ = exp3_pair
    assert len(read_rows(folder)) == 4 and (folder / "runs.parquet").is_file()
    again = run_exp3(["paper-s1"], ["mpc", "afsp"], repeats=2, config=CONFIG, workers=1, out=folder)
    assert (again.suite.new, again.suite.skipped) == (0, 4)
    assert again.summary == result.summary
    assert len(read_rows(folder)) == 4


def test_other_options_are_another_suite_in_the_same_folder(exp3_pair, tmp_path):
    folder, result, _ = exp3_pair
    other = replace(CONFIG, max_time=6.0)
    assert RunSettings.of_config(other).config_hash() != RunSettings.of_config(CONFIG).config_hash()
    made = run_exp3(["paper-s1"], ["mpc"], repeats=1, config=other, workers=1, out=tmp_path)
    assert made.suite.new == 1 and made.records[0]["sim_time"] <= 6.0 + 1e-9


def test_the_latency_sweep_through_the_suite_gives_the_old_records(tmp_path):
    sweep = run_latency_sweep([0.0, 2.0], ["paper-s1"], ["mpc", "afsp"], repeats=1, config=CONFIG, workers=1,
                              out=tmp_path)
    # MPC has no slow layer: made once, listed under both latencies.
    assert len(read_rows(tmp_path)) == 3 and len(sweep.records) == 4
    for row in sweep.records:
        config = replace(CONFIG, runtime=replace(CONFIG.runtime, latency=LatencyModel.fixed(row["latency_s"])))
        if row["method"] == "mpc":
            config = replace(CONFIG, runtime=replace(CONFIG.runtime, latency=LatencyModel.fixed(0.0)))
        record, _ = old_run("paper-s1", row["method"], 0, config)
        assert_same_run(record, row)
    by = {(r["latency_s"], r["method"]): r for r in sweep.rows}
    assert set(by) == {(0.0, "mpc"), (0.0, "afsp"), (2.0, "mpc"), (2.0, "afsp")}
    assert by[(2.0, "mpc")]["mlat"] == by[(0.0, "mpc")]["mlat"]
    first = by[(2.0, "afsp")]["cloud_first_used_s"]
    assert first is None or first >= 2.0 - 1e-9  # the reference is usable only from request time + L


def test_settings_made_before_fixed_scenarios_keep_their_hash():
    # Suite folders made before ``base``/``scenarios``/``keep_paths`` existed must still resume: their rows
    # carry this hash (computed on the code before the change).
    assert RunSettings().config_hash() == "40a858135c30"
    assert RunSettings(scenarios=("paper-s1",)).config_hash() != "40a858135c30"


def test_a_scenario_file_is_named_by_its_content_in_the_hash(tmp_path):
    path = tmp_path / "own.yaml"
    path.write_text("a: 1\n")
    before = RunSettings(scenarios=(str(path),)).config_hash()
    path.write_text("a: 2\n")
    assert RunSettings(scenarios=(str(path),)).config_hash() != before


def test_the_report_of_an_exp3_folder_names_its_scenarios_and_seed_rule(exp3_pair):
    from afsp.suite.report import render_report

    folder, _, _ = exp3_pair
    page = render_report(folder)
    assert "Fixed scenarios (scene seed: scenario) 0: paper-s1; run seed = repeat" in page
    assert "SeedSequence" not in page


def test_a_run_that_raises_is_a_counted_failure_not_a_crash(tmp_path, monkeypatch):
    import afsp.suite.spec as spec

    real = spec.run_closed_loop

    def afsp_raises(scenario, config):
        if config.stack.name == "afsp":
            raise RuntimeError("boom")
        return real(scenario, config)

    monkeypatch.setattr(spec, "run_closed_loop", afsp_raises)
    result = run_exp3(["paper-s1"], ["mpc", "afsp"], repeats=1, config=CONFIG, workers=1, out=tmp_path)
    rows = {r["method"]: r for r in result.summary}
    assert rows["afsp"]["runs"] == 1 and rows["afsp"]["success"] == 0 and rows["afsp"]["ftime"] is None
    assert rows["afsp"]["failures"]["error"] == 1
    assert "error" not in rows["mpc"]["failures"] and rows["mpc"]["runs"] == 1
    failed = next(r for r in result.records if r["method"] == "afsp")
    assert failed["scenario"] == "paper-s1" and "RuntimeError: boom" in failed["error"]
