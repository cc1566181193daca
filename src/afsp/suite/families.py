"""Scenario families of a suite: a generated scene (seeded) plus one perturbation at a level.

Every family starts from the same seeded static scene (:func:`afsp.scenario.generate.random_scenario`: stopped
cars on lane centres and props scattered across lanes, staggered so one lane is always free), so a scene seed
names the same road in every family and every stack drives it with the same run seed: comparisons are paired.
A family then changes one thing at a level:

- ``static``: nothing (level 0); the baseline family.
- ``misalignment``: the planner's map is shifted by ``level`` metres in a direction drawn from the scene seed
  and its obstacle radii are scaled by ``1 + MISALIGN_RADIUS_PER_M · level`` (the paper's perturbation, DESIGN
  §8). Levels 0, 0.5, 1, 2 m. The MPC always perceives the true obstacles.
- ``perception-noise``: the std of the per-object position bias the MPC perceives [m] (per-step jitter is a
  fifth of it). Levels 0, 0.1, 0.2, 0.4 m.
- ``latency``: a fixed slow-layer latency L [s] per job (the reference is usable from request time + L).
  Levels 0, 1, 2, 4 s.
- ``wrong-directives``: the AFSP stack is given the rule-based decision maker's directives for the start
  scene with a share ``level`` of its LEFT/RIGHT mirrored (which ones: drawn from the scene seed). Levels 0,
  0.5, 1. Stacks that take no directives drive the unperturbed scene.

The registry is open (:func:`register_family`): moving traffic, once the simulator has it, is one more
:class:`Family` (not registered here yet).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from afsp.runtime import LatencyModel, RunConfig
from afsp.scenario import Directive, Scenario
from afsp.scenario.generate import random_scenario
from afsp.scenario.model import Perturbation

MISALIGN_RADIUS_PER_M = 0.15
"""Radius scale added per metre of map shift in the misalignment family (2 m → radii × 1.3, paper-s2's scale)."""


@dataclass(frozen=True)
class SceneParams:
    """The generated road every family starts from (see :func:`random_scenario`)."""

    length: float = 100.0
    lanes: int = 3
    obstacles: int = 7
    target_speed: float = 4.2

    def __post_init__(self) -> None:
        if not (math.isfinite(self.length) and 40.0 <= self.length <= 1000.0):
            raise ValueError(f"--length: expected a road length of 40..1000 m, got {self.length!r}")
        if not 2 <= self.lanes <= 8:
            raise ValueError(f"--lanes: expected 2..8 lanes, got {self.lanes}")
        if not 0 <= self.obstacles <= 100:
            raise ValueError(f"--obstacles: expected 0..100 obstacles, got {self.obstacles}")
        if not (math.isfinite(self.target_speed) and 0.5 <= self.target_speed <= 30.0):
            raise ValueError(f"--target-speed: expected 0.5..30 m/s, got {self.target_speed!r}")


@dataclass(frozen=True)
class Case:
    """One scene of a family at a level: the world and the run configuration a stack drives it with."""

    scenario: Scenario
    config: RunConfig


Builder = Callable[[Scenario, float, int, RunConfig], Case]
"""``build(scene, level, scene_seed, config) -> Case`` (``config`` already names the stack)."""


@dataclass(frozen=True)
class Family:
    name: str
    levels: tuple[float, ...]
    unit: str
    description: str
    build: Builder = field(repr=False)


FAMILIES: dict[str, Family] = {}


def register_family(family: Family) -> Family:
    """Add a family (a user's or a later built-in); its name must be new."""
    if family.name in FAMILIES:
        raise ValueError(f"family {family.name!r} is already registered")
    if not family.levels or any(not math.isfinite(v) for v in family.levels):
        raise ValueError(f"family {family.name!r}: expected finite levels, got {family.levels!r}")
    FAMILIES[family.name] = family
    return family


def get_family(name: str) -> Family:
    try:
        return FAMILIES[name]
    except KeyError:
        raise ValueError(f"--families: unknown family {name!r}; expected one of {', '.join(FAMILIES)}") from None


def base_scene(seed: int, params: SceneParams) -> Scenario:
    return random_scenario(seed, length=params.length, lanes=params.lanes, n_obstacles=params.obstacles,
                           target_speed=params.target_speed, name=f"scene-{seed}")


def build_case(family: str, level: float, scene_seed: int, params: SceneParams, config: RunConfig) -> Case:
    return get_family(family).build(base_scene(scene_seed, params), level, scene_seed, config)


def _level_rng(scene_seed: int, family: str) -> np.random.Generator:
    # One stream per (scene, family), independent of the level, so level 1 and level 2 shift the same way.
    return np.random.default_rng([scene_seed, sum(map(ord, family))])


def _static(scene: Scenario, level: float, scene_seed: int, config: RunConfig) -> Case:
    return Case(scene, config)


def _misalignment(scene: Scenario, level: float, scene_seed: int, config: RunConfig) -> Case:
    angle = float(_level_rng(scene_seed, "misalignment").uniform(0.0, 2.0 * math.pi))
    shift = (round(level * math.cos(angle), 4), round(level * math.sin(angle), 4))
    perturbation = Perturbation(map_shift=shift, radius_scale=1.0 + MISALIGN_RADIUS_PER_M * level)
    return Case(scene.with_changes(perturbation=perturbation), config)


def _perception_noise(scene: Scenario, level: float, scene_seed: int, config: RunConfig) -> Case:
    noise = replace(config.noise, position_bias=level, position_jitter=level / 5.0)
    return Case(scene, replace(config, noise=noise))


def _latency(scene: Scenario, level: float, scene_seed: int, config: RunConfig) -> Case:
    return Case(scene, replace(config, runtime=replace(config.runtime, latency=LatencyModel.fixed(level))))


def rules_directives(scene: Scenario) -> tuple[Directive, ...]:
    """The rule-based decision maker's directives for the start scene (what ``--decider rules`` says first)."""
    from afsp.decision import RulesDecisionMaker
    from afsp.decision.request import DecisionRequest
    from afsp.perception.detector import ego_from_scenario, make_detector, objects_from_scenario

    request = DecisionRequest.from_state(scene, objects_from_scenario(scene), ego_from_scenario(scene),
                                         make_detector("oracle", road=scene.road))
    return tuple(RulesDecisionMaker().decide(request).plan.directives)


MIRROR = {Directive.LEFT: Directive.RIGHT, Directive.RIGHT: Directive.LEFT, Directive.KEEP: Directive.KEEP}


def wrong_directives(directives: tuple[Directive, ...], share: float,
                     rng: np.random.Generator) -> tuple[Directive, ...]:
    """``directives`` with ``round(share · n)`` of its n LEFT/RIGHT mirrored, chosen by ``rng``."""
    turns = [i for i, d in enumerate(directives) if d is not Directive.KEEP]
    flipped = set(rng.permutation(turns)[: int(round(share * len(turns)))].tolist()) if turns else set()
    return tuple(MIRROR[d] if i in flipped else d for i, d in enumerate(directives))


def _wrong_directives(scene: Scenario, level: float, scene_seed: int, config: RunConfig) -> Case:
    if config.stack.name != "afsp":
        return Case(scene, config)
    guide = wrong_directives(rules_directives(scene), level, _level_rng(scene_seed, "wrong-directives"))
    return Case(scene, replace(config, stack=replace(config.stack, guide=guide)))


for _family in (
    Family("static", (0.0,), "-", "generated static obstacles (stopped cars, props), staggered", _static),
    Family("misalignment", (0.0, 0.5, 1.0, 2.0), "m", "planner map shifted by LEVEL m, radii scaled",
           _misalignment),
    Family("perception-noise", (0.0, 0.1, 0.2, 0.4), "m", "std of the MPC's per-object position bias",
           _perception_noise),
    Family("latency", (0.0, 1.0, 2.0, 4.0), "s", "fixed slow-layer latency per job", _latency),
    Family("wrong-directives", (0.0, 0.5, 1.0), "share", "share of AFSP's LEFT/RIGHT directives mirrored",
           _wrong_directives),
):
    register_family(_family)

__all__ = ["FAMILIES", "Case", "Family", "SceneParams", "base_scene", "build_case", "get_family",
           "register_family", "rules_directives", "wrong_directives"]
