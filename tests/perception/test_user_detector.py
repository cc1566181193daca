"""A topology detector of the user's own (``--detector module:ClassName``): built by the same factory as the
oracle and the VLM, read by the AFSP stack's slow layer, with one-line errors for bad specs."""

import json
import subprocess
import sys

import pytest

from afsp.experiments.metrics import run_record
from afsp.perception import OracleDetector
from afsp.perception.detector import check_detector, make_detector
from afsp.runtime import RunConfig, run_closed_loop
from afsp.scenario import load_scenario
from afsp.stacks import StackConfig

USER_MODULE = '''
from afsp.perception import OracleDetector


class ConeBlindDetector:
    """The oracle without noise that never sees traffic cones, counting its calls."""

    calls = 0

    def __init__(self):
        self.oracle = OracleDetector()

    def detect(self, objects, ego):
        type(self).calls += 1
        return self.oracle.detect([o for o in objects if o.category != "traffic_cone"], ego)


class NoDetect:
    pass
'''


@pytest.fixture
def module(user_module):
    return user_module("my_detectors", USER_MODULE)


def test_a_users_detector_feeds_the_decision(module):
    scenario = load_scenario("paper-s1")
    detector = make_detector("my_detectors:ConeBlindDetector")
    from afsp.perception import ego_from_scenario, objects_from_scenario

    graph = detector.detect(objects_from_scenario(scenario), ego_from_scenario(scenario))
    oracle = OracleDetector().detect(objects_from_scenario(scenario), ego_from_scenario(scenario))
    assert "traffic_cone" in {n.category for n in oracle.nodes}
    assert "traffic_cone" not in {n.category for n in graph.nodes} and graph.nodes

    config = RunConfig(stack=StackConfig("afsp", detector="my_detectors:ConeBlindDetector"), simulator="kinematic",
                       max_time=3.0)
    before = type(detector).calls
    record = run_record(run_closed_loop(scenario, config))
    assert type(detector).calls > before
    assert record["detector"] == "my_detectors:ConeBlindDetector" and record["directives"]


@pytest.mark.parametrize(("spec", "message"), [
    ("my_detectors:NoDetect", "is not a Detector"),
    ("my_detectors:Nope", "no class or factory named Nope"),
    ("missing_detector_module:X", "cannot import missing_detector_module"),
    ("vlm:/no/such/checkpoint", "no checkpoint directory"),
])
def test_bad_detector_specs_are_one_clear_error(module, spec, message):
    with pytest.raises(ValueError, match="--detector") as caught:
        check_detector(spec)
    assert message in str(caught.value)


def test_afsp_run_takes_a_users_detector(module):
    env = module.env
    command = [sys.executable, "-m", "afsp.cli.main", "run", "--sim", "kinematic", "--max-time", "3", "--json"]
    done = subprocess.run([*command, "--detector", "my_detectors:ConeBlindDetector"], capture_output=True,
                          text=True, timeout=300, env=env)
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["detector"] == "my_detectors:ConeBlindDetector"
    bad = subprocess.run([*command, "--detector", "my_detectors:NoDetect"], capture_output=True, text=True,
                         timeout=300, env=env)
    assert bad.returncode == 2 and "is not a Detector" in bad.stderr and "Traceback" not in bad.stderr
