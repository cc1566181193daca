"""The oracle topology detector: simulator ground truth + camera visibility + a seeded noise model.

It stands in for the paper's on-vehicle VLM. It takes exactly what any simulator provides — the objects'
ground truth as :class:`~afsp.scenario.state.ObjectState` in the world frame and the ego
:class:`~afsp.scenario.state.VehicleState` — so it works with every backend.

Visibility: an object is seen when its centre is within the camera's range and some part of its 3-D box
projects into the image (field of view). Occlusion between objects is not modelled.

Noise (defaults from the paper's Table I, read as mean absolute errors of zero-mean Gaussians, so
σ = MAE · √(π/2)): distance 0.41 m, orientation 0.10°, category error 0.04 % (a confused object gets another
category of the same kind); misses are off by default. Noise is applied before quantisation.

Speed (this project's extension of the topology): an object whose ground speed is not zero carries its relative
speed along the ego's heading (:func:`~afsp.perception.topology.relative_speed`), exact up to the 0.1 m/s
quantisation (the paper reports no speed error to model); objects at rest carry none.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from afsp.perception.camera import Camera
from afsp.perception.topology import (
    MAX_RELATIVE_SPEED,
    TopologyGraph,
    TopologyNode,
    ego_polar,
    relative_speed,
)
from afsp.scenario.categories import DYNAMIC_CATEGORIES, STATIC_CATEGORIES, VEHICLE_CATEGORIES, ObjectKind
from afsp.scenario.model import Road, Scenario
from afsp.scenario.state import ObjectState, VehicleState

log = logging.getLogger(__name__)

_MAE_TO_SIGMA = math.sqrt(math.pi / 2.0)
_SAME_KIND = {ObjectKind.VEHICLE: VEHICLE_CATEGORIES, ObjectKind.STATIC: STATIC_CATEGORIES,
              ObjectKind.DYNAMIC: DYNAMIC_CATEGORIES}


@dataclass(frozen=True)
class NoiseModel:
    """Detector errors. All defaults from the paper's Table I except ``miss_rate`` (not reported there)."""

    distance_mae: float = 0.41
    """Mean absolute distance error [m]."""
    orientation_mae: float = 0.10
    """Mean absolute orientation error [deg]."""
    category_error: float = 0.0004
    """Probability that an object is reported with another category of the same kind."""
    miss_rate: float = 0.0
    """Probability that a visible object is not reported."""

    def __post_init__(self) -> None:
        for name in ("distance_mae", "orientation_mae"):
            if getattr(self, name) < 0.0:
                raise ValueError(f"noise {name}: expected a non-negative value, got {getattr(self, name)}")
        for name in ("category_error", "miss_rate"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"noise {name}: expected a probability in [0, 1], got {getattr(self, name)}")

    @classmethod
    def none(cls) -> NoiseModel:
        """A perfect detector (only quantisation remains)."""
        return cls(distance_mae=0.0, orientation_mae=0.0, category_error=0.0, miss_rate=0.0)


class Detector(Protocol):
    """Anything that turns ground truth (or an image) into a topology graph."""

    def detect(self, objects: Sequence[ObjectState], ego: VehicleState) -> TopologyGraph: ...


class OracleDetector:
    """Ground truth → topology graph, with camera visibility and seeded noise (module docstring)."""

    def __init__(self, camera: Camera | None = None, noise: NoiseModel | None = None, seed: int = 0) -> None:
        self.camera = camera or Camera()
        self.noise = noise if noise is not None else NoiseModel()
        self.seed = seed
        self._rng = np.random.default_rng(seed)

    def detect(self, objects: Sequence[ObjectState], ego: VehicleState) -> TopologyGraph:
        """The topology graph of the visible objects, nearest first (ties by orientation, then category)."""
        nodes: list[TopologyNode] = []
        for obj in objects:
            distance, bearing = ego_polar(obj.x - ego.x, obj.y - ego.y, ego.psi)
            if distance > self.camera.max_range:
                continue
            pixel_box = self.camera.project_object(obj, ego)
            if pixel_box is None:
                continue
            if self.noise.miss_rate > 0.0 and self._rng.random() < self.noise.miss_rate:
                log.debug("object %d missed", obj.object_id)
                continue
            category = self._maybe_confuse(obj)
            if self.noise.distance_mae > 0.0:
                distance = max(0.0, distance + self._rng.normal(0.0, self.noise.distance_mae * _MAE_TO_SIGMA))
            if self.noise.orientation_mae > 0.0:
                bearing += math.radians(self._rng.normal(0.0, self.noise.orientation_mae * _MAE_TO_SIGMA))
            box = pixel_box.normalised(self.camera.width, self.camera.height)
            # Only objects that move over the ground carry a speed, so a static scene reads as in the paper.
            speed = None
            if obj.speed != 0.0:
                speed = min(max(relative_speed(obj.speed, obj.heading, max(ego.v, 0.0), ego.psi),
                                -MAX_RELATIVE_SPEED), MAX_RELATIVE_SPEED)
            nodes.append(TopologyNode.from_polar(category, box, distance, bearing, speed))
        nodes.sort(key=lambda n: (n.distance, n.orientation, n.category))
        return TopologyGraph(nodes=tuple(nodes))

    def _maybe_confuse(self, obj: ObjectState) -> str:
        if self.noise.category_error <= 0.0 or self._rng.random() >= self.noise.category_error:
            return obj.category
        others = [c for c in _SAME_KIND[obj.kind] if c != obj.category]
        return str(others[int(self._rng.integers(len(others)))]) if others else obj.category


def objects_from_scenario(scenario: Scenario) -> list[ObjectState]:
    """The scenario's obstacles as ground-truth object states (world frame, ids = obstacle indices)."""
    lane_width = scenario.road.lane_width
    states = []
    for index, obstacle in enumerate(scenario.obstacles):
        if obstacle.is_box:
            length, width = float(obstacle.length), float(obstacle.width)  # type: ignore[arg-type]
        else:
            length = width = 2.0 * float(obstacle.radius)  # type: ignore[arg-type]
        states.append(ObjectState(object_id=index, category=obstacle.category, x=obstacle.x,
                                  y=obstacle.y_world(lane_width), heading=obstacle.heading,
                                  speed=obstacle.speed, length=length, width=width, radius=obstacle.radius))
    return states


def ego_from_scenario(scenario: Scenario, x: float | None = None, lane: int | None = None) -> VehicleState:
    """The ego's start state; ``x``/``lane`` move it (lane centre, heading 0) to a later scene."""
    if x is None and lane is None:
        return VehicleState(scenario.ego.x, scenario.ego_y, scenario.ego.heading, scenario.ego.speed)
    y = scenario.road.lane_center(lane if lane is not None else scenario.ego.lane)
    return VehicleState(scenario.ego.x if x is None else x, y, 0.0, scenario.ego.speed)


def make_detector(spec: str, *, camera: Camera | None = None, road: Road | None = None, seed: int = 0,
                  noise: NoiseModel | None = None, **vlm_options: Any) -> Detector:
    """A detector from its spec: ``oracle`` (ground truth + noise model), ``vlm:PATH`` (a checkpoint), or
    ``module:Name`` — the user's own class or zero-argument factory whose object has
    ``detect(objects, ego) -> TopologyGraph`` (see :mod:`afsp.plugins`; a module named ``vlm`` is not
    possible, as ``vlm:`` is taken).

    ``vlm_options`` go to :class:`~afsp.perception.vlm.inference.VlmDetector` (``renderer``,
    ``max_new_tokens``, ``trust_remote_code``, ``allow_download``, ``device``).
    """
    if spec == "oracle":
        return OracleDetector(camera, noise, seed)
    if spec.startswith("vlm:") and len(spec) > 4:
        from afsp.perception.vlm.inference import VlmDetector  # torch and transformers only when asked for

        return VlmDetector(spec[4:], camera=camera, road=road, **vlm_options)
    if ":" in spec:
        from afsp.plugins import load_plugin

        return load_plugin(spec, "--detector", "a Detector", lambda made: callable(getattr(made, "detect", None)),
                           "a detect(objects, ego) method that returns a TopologyGraph")
    raise ValueError(f"--detector: expected oracle, vlm:PATH (a local checkpoint directory) or module:ClassName, "
                     f"got {spec!r}")


def check_detector(spec: str) -> None:
    """Fail fast on a ``--detector`` value before worker processes start: a user's ``module:Name`` is built
    once; a ``vlm:PATH`` must name an existing directory (the model itself loads in the workers)."""
    if spec == "oracle":
        return
    if spec.startswith("vlm:") and len(spec) > 4:
        if not Path(spec[4:]).is_dir():
            raise ValueError(f"--detector {spec}: no checkpoint directory {spec[4:]}")
        return
    make_detector(spec)
