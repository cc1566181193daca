"""Perception: the ego-centric topology graph, its text/JSON forms, the camera model, the oracle detector and
a schematic camera-frame renderer."""

from afsp.perception.camera import (
    BOX_SCALE,
    Camera,
    PixelBox,
    object_corners_ego,
    object_height,
    world_to_ego,
)
from afsp.perception.detector import (
    Detector,
    NoiseModel,
    OracleDetector,
    ego_from_scenario,
    objects_from_scenario,
)
from afsp.perception.topology import (
    DISTANCE_STEP,
    MAX_RELATIVE_SPEED,
    ORIENTATION_STEP,
    SPEED_STEP,
    TOPOLOGY_VERSION,
    TopologyGraph,
    TopologyNode,
    TopologyParseError,
    ego_polar,
    parse_line,
    parse_topology,
    quantise_distance,
    quantise_orientation,
    quantise_speed,
    relative_speed,
)

__all__ = [
    "BOX_SCALE", "Camera", "DISTANCE_STEP", "Detector", "MAX_RELATIVE_SPEED", "NoiseModel", "ORIENTATION_STEP",
    "OracleDetector", "PixelBox", "SPEED_STEP", "TOPOLOGY_VERSION", "TopologyGraph", "TopologyNode",
    "TopologyParseError", "ego_from_scenario", "ego_polar", "object_corners_ego", "object_height",
    "objects_from_scenario", "parse_line", "parse_topology", "quantise_distance", "quantise_orientation",
    "quantise_speed", "relative_speed", "world_to_ego",
]
