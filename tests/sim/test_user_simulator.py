"""A simulator of the user's own, named ``module:ClassName``: built through the same factory as the built-ins,
driven by the closed loop and by ``afsp run`` / ``afsp exp3``, with one-line errors for bad specs."""

import json
import subprocess
import sys

import pytest

from afsp.runtime import RunConfig, run_closed_loop
from afsp.scenario import load_scenario
from afsp.sim import KinematicSimulator, check_simulator, make_simulator
from afsp.stacks import StackConfig

USER_MODULE = '''
from afsp.sim import KinematicSimulator


class CountingSimulator(KinematicSimulator):
    """The kinematic double, counting the control steps it is given."""

    steps_taken = 0

    def step(self, control):
        type(self).steps_taken += 1
        return super().step(control)


class NotASimulator:
    pass


def broken():
    raise RuntimeError("no licence server")
'''


@pytest.fixture
def module(user_module):
    return user_module("my_sims", USER_MODULE)


def test_a_users_class_is_built_and_drives_the_closed_loop_like_the_backend_it_wraps(module):
    sim = make_simulator("my_sims:CountingSimulator")
    assert isinstance(sim, KinematicSimulator) and type(sim).__name__ == "CountingSimulator"
    scenario = load_scenario("paper-s1")
    config = RunConfig(stack=StackConfig("mpc"), simulator="my_sims:CountingSimulator", max_time=5.0)
    own = run_closed_loop(scenario, config)
    assert type(sim).steps_taken == len(own.t) - 1 > 0
    builtin = run_closed_loop(scenario, RunConfig(stack=StackConfig("mpc"), simulator="kinematic", max_time=5.0))
    assert (own.states == builtin.states).all()


@pytest.mark.parametrize(("spec", "message"), [
    ("no_such_module_xyz:Sim", "cannot import no_such_module_xyz"),
    ("my_sims:Missing", "no class or factory named Missing"),
    ("my_sims:NotASimulator", "is not a Simulator"),
    ("my_sims:broken", "broken() failed: RuntimeError: no licence server"),
    ("my_sims:", "expected module:ClassName"),
])
def test_bad_user_simulators_are_one_clear_error(module, spec, message):
    with pytest.raises(ValueError, match="simulator") as caught:
        check_simulator(spec)
    assert message in str(caught.value) and "\n" not in str(caught.value)


def test_check_simulator_knows_the_builtins_without_building_them():
    check_simulator("highway")
    with pytest.raises(ValueError, match="expected one of highway, kinematic, carla or module:ClassName"):
        check_simulator("gazebo")


def test_afsp_run_and_exp3_take_a_users_simulator(module, tmp_path):
    env = module.env

    def afsp(*args):
        return subprocess.run([sys.executable, "-m", "afsp.cli.main", *args], capture_output=True, text=True,
                              timeout=300, env=env)

    run = afsp("run", "--sim", "my_sims:CountingSimulator", "--method", "mpc", "--max-time", "5", "--json")
    assert run.returncode == 0, run.stderr
    assert json.loads(run.stdout)["simulator"] == "my_sims:CountingSimulator"
    exp3 = afsp("exp3", "--sim", "my_sims:CountingSimulator", "--scenarios", "paper-s1", "--methods", "mpc",
                "--repeats", "2", "--workers", "2", "--out", str(tmp_path / "out"))
    assert exp3.returncode == 0, exp3.stderr
    assert len((tmp_path / "out" / "runs.jsonl").read_text().splitlines()) == 2
    bad = afsp("exp3", "--sim", "my_sims:NotASimulator", "--repeats", "1", "--out", str(tmp_path / "bad"))
    assert bad.returncode == 2 and "is not a Simulator" in bad.stderr and "Traceback" not in bad.stderr
