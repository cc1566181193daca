"""What a suite runs: its specification, the key of one run, and the run itself (in a worker).

A run is named by its :class:`RunKey` (family, level, scene seed, stack, repeat, config hash). The config hash
covers everything else a run depends on (simulator, generated road, time limit, MPC side rule, camera JPEG
comparison, the planners' prediction when set, record version), so a resumed suite skips exactly the runs
already made with the same settings, and rows made with other settings stay in the folder but never count as
done.

Pairing: the closed-loop run seed is a function of (scene seed, repeat) only, so every stack and every level of
a family drives the same start jitter and noise draws on the same scene.

Fixed scenarios (``RunSettings.scenarios``: built-in names or YAML files, as ``afsp exp3`` runs them) replace
the generated scenes: scene seed i names the i-th scenario, and the run seed is the repeat (seeds 0..R-1, the
seeds ``afsp exp3`` has always used), again the same for every stack and level.
"""

from __future__ import annotations

import hashlib
import json
import math
import traceback
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from afsp.control import MPCConfig
from afsp.experiments.metrics import RECORD_VERSION, run_record
from afsp.runtime import RunConfig, run_closed_loop
from afsp.scenario import Scenario
from afsp.scenario.model import PREDICTIONS
from afsp.stacks import BUILTIN_STACKS
from afsp.stacks.factory import TRAFFIC_STACKS
from afsp.suite.families import SceneParams, base_scene, get_family

MAX_SCENES = 100_000
MAX_REPEATS = 1000
MAX_RUNS = 1_000_000
KEY_FIELDS = ("family", "level", "scene_seed", "stack", "repeat", "config_hash")


@dataclass(frozen=True)
class RunSettings:
    """Everything a run depends on besides its key (hashed into the key's ``config_hash``)."""

    simulator: str = "highway"
    scene: SceneParams = field(default_factory=SceneParams)
    max_time: float = 45.0
    mpc_side: str = "reference"
    jpeg_compare: bool = False
    """Off by default: the camera frame per decision is a bandwidth figure, not a driving metric, and costs time."""

    base: RunConfig | None = None
    """The rest of every run's configuration (the AFSP stack's decider, θ, guide and refinement, the latency
    model, faults, ...: ``afsp exp3``'s options); None: the defaults. The fields above take precedence."""
    scenarios: tuple[str, ...] = ()
    """Fixed scenarios (built-in names or YAML files) instead of generated scenes: scene seed i is the i-th."""
    keep_paths: bool = False
    """Rows of repeat 0 also carry the driven path (``trajectory``) and the reference (``reference_xy``)."""
    prediction: str | None = None
    """How the planners predict moving vehicles in every scene (the scenario key ``grid.prediction``:
    ``constant-velocity`` or ``lane-following``); None: each scene's own (constant velocity unless it says)."""

    def __post_init__(self) -> None:
        if not (math.isfinite(self.max_time) and 1.0 <= self.max_time <= 600.0):
            raise ValueError(f"--max-time: expected 1..600 s, got {self.max_time!r}")
        if self.prediction is not None and self.prediction not in PREDICTIONS:
            raise ValueError(f"--prediction: expected one of {', '.join(PREDICTIONS)}, got {self.prediction!r}")
        MPCConfig(side_rule=self.mpc_side)  # names the option when the value is bad

    @classmethod
    def of_config(cls, config: RunConfig, **fields: Any) -> RunSettings:
        """Settings whose runs are ``config`` driven by each stack (its simulator, time limit, MPC side rule and
        camera comparison included)."""
        return cls(simulator=config.simulator, max_time=config.max_time, mpc_side=config.mpc.side_rule,
                   jpeg_compare=config.runtime.jpeg_compare, base=config, **fields)

    def config_hash(self) -> str:
        data = asdict(self)
        # The fields added for fixed scenarios enter the hash only when set, so the folders of suites made before
        # them keep their hash and still resume.
        for name in ("base", "scenarios", "keep_paths", "prediction"):
            data.pop(name)
        settings: dict[str, Any] = {"settings": data, "record_version": RECORD_VERSION}
        if self.base is not None:
            settings["base"] = asdict(self.base)
        if self.scenarios:
            settings["scenarios"] = [_source_identity(source) for source in self.scenarios]
        if self.keep_paths:
            settings["keep_paths"] = True
        if self.prediction is not None:
            settings["prediction"] = self.prediction
        text = json.dumps(settings, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:12]

    def run_config(self, stack: str, seed: int) -> RunConfig:
        base = self.base or RunConfig()
        return replace(base, stack=replace(base.stack, name=stack), seed=seed, simulator=self.simulator,
                       max_time=self.max_time, mpc=replace(base.mpc, side_rule=self.mpc_side),
                       runtime=replace(base.runtime, jpeg_compare=self.jpeg_compare))

    def run_seed(self, key: RunKey) -> int:
        """The closed-loop seed of ``key``'s run (module docstring: pairing)."""
        return key.repeat if self.scenarios else run_seed(key.scene_seed, key.repeat)

    def start_scene(self, scene_seed: int) -> Scenario:
        """The scene a family starts from: the generated one of ``scene_seed``, or the fixed scenario it names
        (with ``prediction`` when set)."""
        if self.scenarios:
            from afsp.scenario import load_scenario

            scene = load_scenario(self.scenarios[scene_seed])
        else:
            scene = base_scene(scene_seed, self.scene)
        if self.prediction is None:
            return scene
        return scene.with_changes(grid=scene.grid.model_copy(update={"prediction": self.prediction}))


def _source_identity(source: str) -> str:
    # A scenario file is named by its content too: an edited file is a different suite, not a finished one.
    path = Path(source)
    if path.is_file():
        return f"{source}#{hashlib.sha256(path.read_bytes()).hexdigest()[:12]}"
    return source


@dataclass(frozen=True, order=True)
class RunKey:
    family: str
    level: float
    scene_seed: int
    stack: str
    repeat: int
    config_hash: str

    def as_tuple(self) -> tuple:
        return (self.family, self.level, self.scene_seed, self.stack, self.repeat, self.config_hash)

    @classmethod
    def of(cls, row: dict) -> RunKey:
        return cls(str(row["family"]), float(row["level"]), int(row["scene_seed"]), str(row["stack"]),
                   int(row["repeat"]), str(row["config_hash"]))


def run_seed(scene_seed: int, repeat: int) -> int:
    """The closed-loop seed of a run: the same for every stack and level (pairing), distinct per scene and repeat."""
    return int(np.random.SeedSequence([scene_seed, repeat]).generate_state(1)[0])


@dataclass(frozen=True)
class SuiteSpec:
    """Which runs a suite makes: families × levels × scenes × stacks × repeats, with one :class:`RunSettings`."""

    families: tuple[str, ...]
    stacks: tuple[str, ...]
    scenes: int = 10
    first_seed: int = 0
    repeats: int = 1
    levels: tuple[tuple[str, tuple[float, ...]], ...] = ()
    """Levels per family, overriding the family's own (``()``: every family's default levels)."""
    settings: RunSettings = field(default_factory=RunSettings)
    level_free: tuple[str, ...] = ()
    """Stacks whose runs cannot depend on the level (the MPC stack in the latency family: it has no slow
    layer): made at each family's first level only."""

    def __post_init__(self) -> None:
        if self.settings.scenarios and self.scenes != len(self.settings.scenarios):
            raise ValueError(f"--scenes: a suite of {len(self.settings.scenarios)} fixed scenarios has "
                             f"{len(self.settings.scenarios)} scenes, got {self.scenes}")
        if self.settings.scenarios and self.first_seed != 0:
            raise ValueError(f"--seed: fixed scenarios are scenes 0..{len(self.settings.scenarios) - 1} (the run "
                             f"seed is the repeat), got a first seed {self.first_seed}")
        if not self.families:
            raise ValueError("--families: expected at least one family")
        for name in self.families:
            get_family(name)
        if not self.stacks:
            raise ValueError("--stacks: expected at least one stack")
        for name in self.stacks:
            if name not in BUILTIN_STACKS + TRAFFIC_STACKS and ":" not in name:
                raise ValueError(f"--stacks: unknown stack {name!r}; expected "
                                 f"{', '.join(BUILTIN_STACKS + TRAFFIC_STACKS)} or module:ClassName")
        if not 1 <= self.scenes <= MAX_SCENES:
            raise ValueError(f"--scenes: expected 1..{MAX_SCENES} scenes, got {self.scenes}")
        if not 0 <= self.first_seed <= 2**31 - 1 - MAX_SCENES:
            raise ValueError(f"--seed: expected a first scene seed 0..{2**31 - 1 - MAX_SCENES}, got {self.first_seed}")
        if not 1 <= self.repeats <= MAX_REPEATS:
            raise ValueError(f"--repeats: expected 1..{MAX_REPEATS} repeats, got {self.repeats}")
        if self.total > MAX_RUNS:
            raise ValueError(f"--scenes/--repeats: a suite of at most {MAX_RUNS} runs, got {self.total}")

    def check_components(self) -> None:
        """Build each stack and the simulator once: a bad ``module:Class`` is one error before any worker starts."""
        from afsp.runtime import check_components

        for stack in self.stacks:
            check_components(self.settings.run_config(stack, 0))
        for index in range(len(self.settings.scenarios)):
            self.settings.start_scene(index)  # a bad name or file: one error before any run

    def family_levels(self, family: str) -> tuple[float, ...]:
        return dict(self.levels).get(family, get_family(family).levels)

    def family_stacks(self, family: str, level: float) -> tuple[str, ...]:
        first = self.family_levels(family)[0]
        return tuple(s for s in self.stacks if level == first or s not in self.level_free)

    @property
    def total(self) -> int:
        return sum(len(self.family_stacks(f, level)) for f in self.families for level in self.family_levels(f)
                   ) * self.scenes * self.repeats

    def keys(self) -> list[RunKey]:
        digest = self.settings.config_hash()
        return [RunKey(family, float(level), self.first_seed + scene, stack, repeat, digest)
                for family in self.families for level in self.family_levels(family)
                for scene in range(self.scenes) for stack in self.family_stacks(family, level)
                for repeat in range(self.repeats)]

    def to_json(self) -> dict:
        data = json.loads(json.dumps(asdict(self), default=str))  # the base config's enums as their text
        data["levels"] = {family: list(levels) for family, levels in self.levels}
        data["config_hash"] = self.settings.config_hash()
        return data


@dataclass(frozen=True)
class RunTask:
    """One run as it travels to a worker (picklable)."""

    key: RunKey
    settings: RunSettings


# Record fields that depend on the machine's speed, not on the seed: left out when rows are compared.
TIMING_FIELDS = ("wall_s", "mpc_ms_median", "mpc_ms_p99", "step_ms_median", "step_ms_max", "missed_deadlines",
                 "decision_latency_s", "attempts", "errors", "engine")
# Nested record fields a row leaves out (the row is flat, so it is a table column); ``faults`` is summed.
_NESTED = ("slow_jobs", "slow_jobs_unresolved", "plan", "plan_verification", "faults", "directives", "theta")


def flat_row(key: RunKey, record: dict[str, Any], seed: int | None = None) -> dict[str, Any]:
    """``record`` as a flat row under ``key``; ``seed``: the run seed (default: a generated scene's)."""
    row: dict[str, Any] = dict(zip(KEY_FIELDS, key.as_tuple(), strict=True))
    row.update({k: v for k, v in record.items() if k not in _NESTED and k not in row})
    row["faults_total"] = int(sum((record.get("faults") or {}).values()))
    row["directives"] = ",".join(record.get("directives") or []) or None
    row["theta"] = ",".join(f"{v:g}" for v in record["theta"]) if record.get("theta") else None
    row["run_seed"] = run_seed(key.scene_seed, key.repeat) if seed is None else seed
    row["error"] = None
    return row


def run_task(task: RunTask) -> dict[str, Any]:
    """One closed-loop run → its flat row. An exception in the run (a user's stack that raises) is a row with
    ``error`` set and ``failure = "error"``: deterministic, so it is recorded, not retried."""
    key, settings = task.key, task.settings
    seed = settings.run_seed(key)
    config = settings.run_config(key.stack, seed)
    try:
        case = get_family(key.family).build(settings.start_scene(key.scene_seed), key.level, key.scene_seed, config)
        trace = run_closed_loop(case.scenario, case.config)
        row = flat_row(key, run_record(trace), seed) | case.info
        if settings.keep_paths and key.repeat == 0:
            row.update(driven_paths(trace))
    except Exception as exc:  # noqa: BLE001 - one bad run must not end a suite of thousands
        row = flat_row(key, {"success": False, "failure": "error", "collisions": 0}, seed)
        row["error"] = f"{type(exc).__name__}: {exc} | {traceback.format_exc(limit=3)[-400:]}"
    return row


def driven_paths(trace) -> dict[str, list]:
    """The driven path and the cloud reference (every second point) of a run [m, to the mm], for the figures."""
    paths = {"trajectory": np.round(trace.states[:, :2], 3).tolist()}
    if trace.plan is not None and trace.plan.reference is not None:
        reference = trace.plan.reference
        paths["reference_xy"] = np.round(np.column_stack([reference.x, reference.y])[::2], 3).tolist()
    return paths

