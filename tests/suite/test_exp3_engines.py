"""``afsp exp3`` on the Ray engine makes the rows of the local engine (it is a suite like any other)."""

from afsp.experiments.exp3 import run_exp3
from afsp.runtime import RunConfig
from afsp.suite.store import deterministic, read_rows, sorted_rows

CONFIG = RunConfig(simulator="kinematic", max_time=8.0)


def test_exp3_on_ray_gives_the_local_rows(ray_instance, tmp_path):
    local = run_exp3(["paper-s1"], ["mpc", "astar"], repeats=1, config=CONFIG, workers=1, out=tmp_path / "local")
    ray = run_exp3(["paper-s1"], ["mpc", "astar"], repeats=1, config=CONFIG, engine="ray", out=tmp_path / "ray")
    assert ray.suite.engine == "ray" and ray.summary == local.summary
    rows = [[deterministic(r) for r in sorted_rows(read_rows(tmp_path / name))] for name in ("local", "ray")]
    assert rows[0] == rows[1] and len(rows[0]) == 2
