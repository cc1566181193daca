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
- ``moving-traffic``: moving IDM+MOBIL cars at a density of ``level`` vehicles per km per lane (a ``traffic``
  block, docs/traffic.md) between the start and the goal, slower than the ego (``TRAFFIC_SPEED_SHARE`` of the
  scene's target speed), spawned by the closed loop from the run seed, so every stack meets the same cars.
  Levels 0, 5, 10, 20 (on the default 100 m, 3-lane scene: 0, 1, 3, 5 cars). A scene whose free slots hold
  fewer cars than the density asks gets as many as fit; the row's ``traffic_vehicles`` says how many.

The registry is open (:func:`register_family`): a user's family is one more :class:`Family`.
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
    info: dict[str, float | int | str] = field(default_factory=dict)
    """Extra columns of the run's row: what the family actually made of the level (e.g. the cars that fit)."""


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


TRAFFIC_SPEED_SHARE = (0.4, 0.9)
"""Initial speeds of the moving-traffic family's cars, as shares of the scene's target speed (uniform): slower
than the ego, so it meets them instead of following the traffic at a distance."""


TRAFFIC_MIN_GAP = 6.0
"""Spawn-slot spacing of the moving-traffic cars [m] (they start at least 3 m apart, bumper to bumper)."""


def moving_traffic(scene: Scenario, density: float) -> tuple[Scenario, int]:
    """``scene`` with a ``traffic`` block of ``density`` cars per km per lane between the start and the goal
    (as many as fit when fewer do), and the number of cars it spawns."""
    from afsp.scenario.model import Traffic
    from afsp.scenario.traffic import free_slots, requested_count

    # The level sets the traffic: at 0 (or when no car fits) a fixed scenario's own traffic block goes too.
    without = scene if scene.traffic is None else scene.with_changes(traffic=None)
    if density <= 0:
        return without, 0
    low, high = (share * scene.target_speed for share in TRAFFIC_SPEED_SHARE)
    shape = {"speed": (low, high), "behavior": "idm-mobil", "x": (scene.ego.x, scene.goal.x), "length": 4.5,
             "width": 1.8, "min_gap": TRAFFIC_MIN_GAP}
    asked = Traffic(density=density, **shape)
    count = min(requested_count(scene, asked), len(free_slots(scene, asked)))
    if count == 0:
        return without, 0
    return scene.with_changes(traffic=Traffic(count=count, **shape)), count


def _moving_traffic(scene: Scenario, level: float, scene_seed: int, config: RunConfig) -> Case:
    world, count = moving_traffic(scene, level)
    return Case(world, config, {"traffic_vehicles": count})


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
    Family("moving-traffic", (0.0, 5.0, 10.0, 20.0), "veh/km/lane", "moving IDM+MOBIL cars, slower than the ego",
           _moving_traffic),
):
    register_family(_family)

__all__ = ["FAMILIES", "TRAFFIC_SPEED_SHARE", "Case", "Family", "SceneParams", "base_scene", "build_case",
           "get_family", "moving_traffic", "register_family", "rules_directives", "wrong_directives"]
