"""The AFSP stack opens its refinement memory once per run and hands that one memory to every slow job."""

from __future__ import annotations

import afsp.planning.refinement as refinement
from afsp.planning.refinement import Memory
from afsp.suite.spec import RunKey, RunSettings, RunTask, run_task


def test_the_memory_is_opened_once_per_run_and_used_by_every_job(monkeypatch):
    opened, used = [], []
    real_open, real_refine = Memory.open.__func__, refinement.refine_theta

    def counting_open(cls, path=None, **kwargs):
        opened.append(path)
        return real_open(cls, path, **kwargs)

    def recording_refine(scene, directives, refiner, memory, *args, **kwargs):
        used.append(memory)
        return real_refine(scene, directives, refiner, memory, *args, **kwargs)

    monkeypatch.setattr(Memory, "open", classmethod(counting_open))
    monkeypatch.setattr(refinement, "refine_theta", recording_refine)
    settings = RunSettings(simulator="kinematic")
    # Static scene 3 re-plans often (its ego is stopped by parked cars): several slow jobs refine θ.
    for scene_seed in (3, 0):
        run_task(RunTask(RunKey("static", 0.0, scene_seed, "afsp", 0, settings.config_hash()), settings))
    first_run = [m for m in used if m.path == opened[0]]
    assert len(first_run) >= 2  # several jobs refined θ in the first run ...
    assert all(memory is first_run[0] for memory in first_run)  # ... all with the one memory it opened
    assert len(opened) == 2 and opened[0] != opened[1]  # one opening per run, each run its own fresh memory
