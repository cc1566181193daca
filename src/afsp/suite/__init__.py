"""Benchmark suites: scenario families at levels × scenes × stacks × repeats, run on a process pool or Ray,
journalled per run (resumable, mergeable), with paired statistics and an HTML report (docs/suite.md)."""

from afsp.suite.engine import ENGINES, MissingExtra, run_engine
from afsp.suite.families import FAMILIES, Case, Family, SceneParams, build_case, get_family, register_family
from afsp.suite.runner import SuiteResult, run_suite
from afsp.suite.spec import KEY_FIELDS, RunKey, RunSettings, RunTask, SuiteSpec, run_seed, run_task
from afsp.suite.store import merge, read_rows

__all__ = [
    "ENGINES", "FAMILIES", "KEY_FIELDS", "Case", "Family", "MissingExtra", "RunKey", "RunSettings", "RunTask",
    "SceneParams", "SuiteResult", "SuiteSpec", "build_case", "get_family", "merge", "read_rows", "register_family",
    "run_engine", "run_seed", "run_suite", "run_task",
]
