"""A tiny suite (kinematic simulator, 40 m roads, two obstacles), shared by the suite tests to keep them short."""

import pytest

from afsp.suite import RunSettings, SceneParams, SuiteSpec, run_suite

TINY = RunSettings(simulator="kinematic", scene=SceneParams(length=40.0, obstacles=2), max_time=15.0)


def tiny_spec(**changes) -> SuiteSpec:
    data = {"families": ("static",), "stacks": ("mpc", "afsp"), "scenes": 2, "settings": TINY} | changes
    return SuiteSpec(**data)


@pytest.fixture(name="tiny_spec", scope="session")
def tiny_spec_fixture():
    """``tiny_spec(**changes)``: the tiny suite's spec with fields changed."""
    return tiny_spec


@pytest.fixture(scope="session")
def tiny_settings():
    return TINY


@pytest.fixture(scope="session")
def tiny_suite(tmp_path_factory):
    """The tiny suite made in two goes, as an interrupted run and its resumption: 2 runs, then all 4."""
    folder = tmp_path_factory.mktemp("tiny-suite")
    first = run_suite(tiny_spec(), folder, workers=2, limit=2)
    journal_after_first = (folder / "runs.jsonl").read_text()
    second = run_suite(tiny_spec(), folder, workers=2)
    return folder, first, second, journal_after_first


@pytest.fixture(scope="session")
def ray_instance():
    ray = pytest.importorskip("ray", reason="the [ray] extra is not installed")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()
