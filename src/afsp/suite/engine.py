"""Engines that run a suite's tasks: ``local`` (a process pool on this machine) and ``ray`` (Ray tasks on a
local instance or a running cluster). Both yield the same rows (:func:`afsp.suite.spec.run_task` is a function
of its task), in the order runs finish.

A worker that dies (killed, out of memory, a crashed native library) loses no run: its task is submitted again
up to ``retries`` times; every attempt's failure is kept in the row's ``errors`` and ``attempts`` counts them.
A run that exhausts its retries is a row with ``failure = "worker-died"``. An exception inside a run is not a
dead worker: the run records it (``failure = "error"``) and is not retried, since it would fail again.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from afsp.suite.spec import RunTask, flat_row, run_task

ENGINES = ("local", "ray")
DEFAULT_RETRIES = 2


class MissingExtra(ValueError):
    """An optional dependency is not installed; the message names the extra to install."""


def _finish(row: dict[str, Any], attempts: int, errors: list[str], engine: str) -> dict[str, Any]:
    row.update(attempts=attempts, errors=" | ".join(errors) or None, engine=engine)
    return row


def _dead(task: RunTask, attempts: int, errors: list[str], engine: str) -> dict[str, Any]:
    row = flat_row(task.key, {"success": False, "failure": "worker-died", "collisions": 0},
                   task.settings.run_seed(task.key))
    row["error"] = errors[-1]
    return _finish(row, attempts, errors, engine)


def warm_imports() -> None:
    """Import what every run needs (the closed loop, the simulators; highway-env alone is about 1 CPU-s, most of
    it pandas and matplotlib, which its package imports)."""
    import afsp.runtime.closed_loop  # noqa: F401
    import afsp.sim.highway  # noqa: F401


def run_local(tasks: Sequence[RunTask], workers: int | None = None, retries: int = DEFAULT_RETRIES,
              worker: Callable[[RunTask], dict] = run_task) -> Iterator[dict[str, Any]]:
    """Rows of ``tasks`` from a process pool of ``workers`` (default: one per CPU; 1 runs in this process).

    The pool's workers are forked after :func:`warm_imports`, so they inherit the imports instead of each paying
    for them in its first run. A broken pool (a worker died) fails every unfinished future, so each of them is
    charged an attempt and the rest go to a fresh pool."""
    workers = workers or os.cpu_count() or 1
    if workers == 1:
        for task in tasks:
            yield _finish(worker(task), 1, [], "local")
        return
    warm_imports()
    todo = list(tasks)
    attempts: dict[int, int] = {}
    errors: dict[int, list[str]] = {}
    while todo:
        retry: list[RunTask] = []
        with ProcessPoolExecutor(max_workers=min(workers, len(todo))) as pool:
            futures = {pool.submit(worker, task): (index, task) for index, task in enumerate(todo)}
            pending = set(futures)
            while pending:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                for future in done:
                    index, task = futures[future]
                    ident = id(task)
                    attempts[ident] = attempts.get(ident, 0) + 1
                    try:
                        row = future.result()
                    except BrokenProcessPool as exc:
                        errors.setdefault(ident, []).append(f"attempt {attempts[ident]}: worker died ({exc})")
                        if attempts[ident] > retries:
                            yield _dead(task, attempts[ident], errors[ident], "local")
                        else:
                            retry.append(task)
                        continue
                    yield _finish(row, attempts[ident], errors.get(ident, []), "local")
        todo = retry


def ray_module():
    try:
        import ray
    except ImportError:
        raise MissingExtra("--engine ray: Ray is not installed; install the extra: pip install 'afsp[ray]'") from None
    return ray


MAX_WARM_WORKERS = 256


def _warm_worker() -> int:
    """:func:`warm_imports`, once per Ray worker."""
    import time

    warm_imports()
    time.sleep(0.2)  # held briefly, so that the warm-up tasks spread over the workers instead of queueing on one
    return os.getpid()


def init_ray(address: str | None, workers: int | None):
    """Connect to the cluster at ``address`` (``auto``: the one ``ray start`` made on this machine), or start a
    local instance with ``workers`` CPUs; an instance this process already started is reused.

    The workers are warmed up here: each imports the closed loop and the simulators before the first run, as
    the local engine's forked workers inherit them from the driver, so that the runs' time is the runs' on both
    engines and the imports count as Ray's start-up."""
    ray = ray_module()
    if ray.is_initialized():
        return ray
    if address:
        ray.init(address=address, log_to_driver=False)
    else:
        ray.init(num_cpus=workers or os.cpu_count() or 1, include_dashboard=False, log_to_driver=False)
    cpus = min(int(ray.cluster_resources().get("CPU", 1)), MAX_WARM_WORKERS)
    warm = ray.remote(num_cpus=1)(_warm_worker)
    ray.get([warm.remote() for _ in range(max(cpus, 1))])
    return ray


def run_ray(tasks: Sequence[RunTask], address: str | None = None, workers: int | None = None,
            retries: int = DEFAULT_RETRIES, worker: Callable[[RunTask], dict] = run_task
            ) -> Iterator[dict[str, Any]]:
    """Rows of ``tasks`` as Ray tasks (one CPU each). Ray's own retries are off so that the driver sees each
    dead worker and records it in the row."""
    ray = init_ray(address, workers)
    remote = ray.remote(num_cpus=1, max_retries=0)(worker)
    attempts: dict[int, int] = {}
    errors: dict[int, list[str]] = {}
    # A bounded window of tasks in flight: a suite of 10⁵ runs does not put 10⁵ tasks in the scheduler at once.
    window = max(4, 2 * int(ray.cluster_resources().get("CPU", 1)))
    queue = list(reversed(tasks))
    refs: dict = {}
    while queue or refs:
        while queue and len(refs) < window:
            task = queue.pop()
            refs[remote.remote(task)] = task
        ready, _ = ray.wait(list(refs), num_returns=1)
        for ref in ready:
            task = refs.pop(ref)
            ident = id(task)
            attempts[ident] = attempts.get(ident, 0) + 1
            try:
                row = ray.get(ref)
            except (ray.exceptions.WorkerCrashedError, ray.exceptions.RayTaskError, ray.exceptions.NodeDiedError,
                    ray.exceptions.ObjectLostError) as exc:
                errors.setdefault(ident, []).append(f"attempt {attempts[ident]}: {type(exc).__name__}: "
                                                    f"{str(exc).splitlines()[0][:200]}")
                if attempts[ident] > retries:
                    yield _dead(task, attempts[ident], errors[ident], "ray")
                else:
                    refs[remote.remote(task)] = task
                continue
            yield _finish(row, attempts[ident], errors.get(ident, []), "ray")


def run_engine(engine: str, tasks: Sequence[RunTask], *, workers: int | None = None, address: str | None = None,
               retries: int = DEFAULT_RETRIES, worker: Callable[[RunTask], dict] = run_task
               ) -> Iterator[dict[str, Any]]:
    if engine == "local":
        if address:
            raise ValueError("--address: only with --engine ray")
        return run_local(tasks, workers, retries, worker)
    if engine == "ray":
        ray_module()  # the missing extra is one line before anything starts
        return run_ray(tasks, address, workers, retries, worker)
    raise ValueError(f"--engine: expected one of {', '.join(ENGINES)}, got {engine!r}")
