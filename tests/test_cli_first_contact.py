"""What a new user meets first: usage errors, --version, output locations checked before any work, θ that is
not a finite number, JSON that a JSON parser reads (issues #17 item 6 and #18 items 1, 2 and 4)."""

import json
import math
import os
import tomllib
from pathlib import Path

import pytest
from typer.testing import CliRunner

from afsp.cli.app import print_json
from afsp.cli.main import app

ROOT = Path(__file__).resolve().parents[1]


def invoke(*args: str):
    return CliRunner().invoke(app, list(args), terminal_width=200)


def assert_one_line_error(result, *needles: str) -> None:
    assert result.exit_code == 2, result.output
    assert result.stdout == ""
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("error: ")
    assert "Traceback" not in result.output
    for needle in needles:
        assert needle in lines[0], lines[0]


def test_version_is_the_package_version():
    expected = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["project"]["version"]
    result = invoke("--version")
    assert result.exit_code == 0
    assert result.stdout.strip() == f"afsp {expected}"


@pytest.mark.parametrize(("args", "needles"), [
    (("run", "--seed", "abc"), ("--seed", "expected an integer", "'abc'")),
    (("run", "--seed", "-1"), ("--seed", ">= 0", "-1")),
    (("run", "--max-time", "0.5"), ("--max-time", ">= 1", "0.5")),
    (("run", "--max-time", "soon"), ("--max-time", "expected a number", "'soon'")),
    (("exp3", "--repeats", "0"), ("--repeats", ">= 1")),
    (("plan",), ("--scenario",)),
    (("run", "--no-such-option"), ("--no-such-option",)),
    (("runn",), ("runn", "run")),
])
def test_usage_errors_are_one_line_naming_the_option(args, needles):
    assert_one_line_error(invoke(*args), *needles)


def test_help_shows_no_bool_type_after_flags():
    result = invoke("plan", "--help")
    assert result.exit_code == 0
    assert "--vanilla" in result.stdout and "<bool>" not in result.stdout


@pytest.mark.parametrize("value", ["-5,nan,5,0.8", "-5,1,inf,0.8", "-inf,1,5,0.8"])
@pytest.mark.parametrize("command", [("plan", "-s", "paper-s1"), ("exp2",), ("run", "--sim", "kinematic")])
def test_theta_that_is_not_finite_is_refused_naming_the_option(command, value):
    assert_one_line_error(invoke(*command, f"--theta={value}", "--json"), "--theta", "finite")


def test_json_output_never_carries_a_bare_nan(capsys):
    print_json({"a": math.nan, "b": [1.0, math.inf], "c": {"d": -math.inf}, "e": 2.5})
    text = capsys.readouterr().out
    assert "NaN" not in text and "Infinity" not in text
    assert json.loads(text) == {"a": None, "b": [1.0, None], "c": {"d": None}, "e": 2.5}


@pytest.fixture
def a_file(tmp_path):
    path = tmp_path / "results"
    path.write_text("not a folder\n", encoding="utf-8")
    return path


@pytest.fixture
def no_work(monkeypatch):
    """Any command that gets as far as its work fails the test: the output check must come first."""
    def refuse(*_args, **_kwargs):
        raise AssertionError("the command started its work before checking where it writes")

    import afsp.cli.exp3 as exp3_cli
    import afsp.experiments.demo as demo
    import afsp.experiments.exp1 as exp1

    monkeypatch.setattr(exp3_cli, "run_exp3", refuse)
    monkeypatch.setattr(exp3_cli, "run_latency_sweep", refuse)
    monkeypatch.setattr(demo, "run_demo", refuse)
    monkeypatch.setattr(exp1, "run_exp1", refuse)
    monkeypatch.setattr("afsp.cli.exp2.run_exp2", refuse)
    monkeypatch.setattr("afsp.cli.run.run_closed_loop", refuse)
    monkeypatch.setattr("afsp.cli.plan.plan_scenario", refuse)
    monkeypatch.setattr("afsp.cli.refine.refine_theta", refuse)


@pytest.mark.parametrize("command", [
    ("exp2",), ("exp3", "--repeats", "1"), ("exp3", "--latency-sweep", "0,1"), ("demo",), ("run",), ("exp1",),
    ("decide", "-s", "paper-s1"), ("dataset", "build", "--frames", "1"), ("vlm", "tiny"),
])
def test_an_out_folder_that_is_a_file_is_one_line_before_any_work(command, a_file, no_work):
    assert_one_line_error(invoke(*command, "--out", str(a_file)), "--out", str(a_file), "is a file")
    assert a_file.read_text(encoding="utf-8") == "not a folder\n"


@pytest.mark.parametrize(("command", "option", "name"), [
    (("run",), "--out", "run-out"),
    (("run",), "--gif", "run.gif"),
    (("run",), "--timeline", "timeline.png"),
    (("plan", "-s", "paper-s1"), "--plot", "plan.png"),
    (("refine", "-s", "refine-case", "--no-memory"), "--plot", "refine.png"),
    (("refine", "-s", "refine-case"), "--memory", "memory.sqlite"),
    (("exp3", "--repeats", "1"), "--out", "exp3"),
    (("render", "--x", "5"), "--out", "frame.png"),
])
def test_outputs_under_sys_are_one_line_before_any_work(command, option, name, no_work):
    # /sys takes no new files, for root too; it stands for every folder that is read-only.
    path = f"/sys/afsp-test/{name}"
    assert_one_line_error(invoke(*command, option, path), option, path)


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_a_read_only_folder_is_one_line(tmp_path, no_work):
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o555)
    try:
        assert_one_line_error(invoke("refine", "-s", "refine-case", "--memory", str(folder / "m.sqlite")),
                              "--memory", "ermission")
        assert_one_line_error(invoke("exp2", "--out", str(folder / "exp2")), "--out")
    finally:
        folder.chmod(0o755)


def test_a_folder_as_the_memory_is_one_line_also_with_reset(tmp_path, no_work):
    folder = tmp_path / "memdir"
    folder.mkdir()
    (folder / "keep.txt").write_text("x", encoding="utf-8")
    for extra in ((), ("--reset-memory",)):
        assert_one_line_error(invoke("refine", "-s", "refine-case", "--memory", str(folder), *extra),
                              "--memory", "is a folder")
    assert (folder / "keep.txt").exists()


@pytest.mark.parametrize(("command", "option"), [
    (("plan", "-s", "paper-s1"), "--plot"), (("refine", "-s", "refine-case", "--no-memory"), "--plot"),
    (("run",), "--gif"), (("run",), "--timeline"), (("render",), "--out"),
])
def test_a_figure_path_is_a_file_name_with_its_format(command, option, tmp_path, no_work):
    folder = tmp_path / "figures"
    folder.mkdir()
    assert_one_line_error(invoke(*command, option, str(folder)), option, "is a folder")
    # Without a suffix matplotlib would write NAME.png while the command printed NAME.
    assert_one_line_error(invoke(*command, option, str(tmp_path / "figure")), option, "ending in")
    assert list(tmp_path.iterdir()) == [folder]


def test_the_checks_leave_nothing_behind(tmp_path, no_work):
    target = tmp_path / "deep" / "er" / "out"
    assert_one_line_error(invoke("exp2", "--out", str(target), "--theta=1,2"), "--theta")
    assert list(tmp_path.iterdir()) == []


def test_plot_writes_exactly_the_file_it_names(tmp_path):
    path = tmp_path / "sub" / "plan.png"
    result = invoke("plan", "-s", "paper-s1", "--plot", str(path))
    assert result.exit_code == 0, result.output
    assert f"wrote {path}" in result.stdout
    assert path.is_file() and path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_progress_without_a_terminal_is_plain_lines_on_stderr(capsys):
    from afsp.cli.progress import PLAIN_LINES, progress

    with progress("sweep", 95, "runs") as tick:
        for done in range(1, 96):
            tick(done, 95)
            tick(done, 95)  # a runner that reports twice prints once
    captured = capsys.readouterr()
    assert captured.out == ""
    lines = captured.err.splitlines()
    assert lines[0] == "sweep: 0/95 runs"
    assert lines[-1].startswith("sweep: 95/95 runs (")
    assert PLAIN_LINES <= len(lines) <= PLAIN_LINES + 2
    counts = [int(line.split()[1].split("/")[0]) for line in lines]
    assert counts == sorted(set(counts))
