"""``afsp run --sim carla``: in-process against the fake server, and against a real one when
``AFSP_CARLA_HOST`` (and optionally ``AFSP_CARLA_PORT``) names it; the latter is skipped otherwise."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
from test_carla_double import Server, install_fake_carla
from typer.testing import CliRunner

from afsp.cli.main import app


@pytest.fixture(name="fake_server")
def fake_server_fixture(monkeypatch: pytest.MonkeyPatch) -> Server:
    return install_fake_carla(monkeypatch)


def test_afsp_run_sim_carla_goes_through_the_factory(fake_server: Server) -> None:
    result = CliRunner().invoke(app, ["run", "--sim", "carla", "--method", "mpc", "--max-time", "3", "--json"])
    assert result.exit_code == 0, result.output
    record = json.loads(result.stdout)
    assert record["steps"] > 10 and record["collisions"] == 0
    assert fake_server.live_actors() == [] and not fake_server.settings.synchronous_mode


def test_afsp_run_sim_carla_without_a_server_is_one_line(fake_server: Server) -> None:
    fake_server.reachable = False
    result = CliRunner().invoke(app, ["run", "--sim", "carla", "--method", "mpc", "--max-time", "3"])
    assert result.exit_code == 2
    assert "did not answer" in result.output and "Traceback" not in result.output


@pytest.mark.slow
@pytest.mark.skipif(not os.environ.get("AFSP_CARLA_HOST"), reason="set AFSP_CARLA_HOST to run against a CARLA server")
def test_a_short_run_against_a_real_carla_server(tmp_path) -> None:
    pytest.importorskip("carla")
    env = dict(os.environ, CARLA_HOST=os.environ["AFSP_CARLA_HOST"])
    if os.environ.get("AFSP_CARLA_PORT"):
        env["CARLA_PORT"] = os.environ["AFSP_CARLA_PORT"]
    command = [sys.executable, "-m", "afsp.cli.main", "run", "--sim", "carla", "--scenario", "paper-s1",
               "--method", "afsp", "--max-time", "5", "--out", str(tmp_path)]
    done = subprocess.run(command, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    record = json.loads((tmp_path / "run.json").read_text())
    assert record["steps"] >= 40 and record["tlen"] > 5.0
