"""Fast layer: LTV-MPC on the kinematic bicycle and cloud-guided reference switching."""

from afsp.control.bench import bench_mpc, lane_change_reference
from afsp.control.mpc import (
    LTVMPC,
    MPCConfig,
    MPCSolution,
    ObstacleCircle,
    circles_for_box,
    horizon_reference,
)
from afsp.control.switching import blend_references, lane_keeping_reference
from afsp.control.vehicle import VehicleParams, bicycle_step, slip_angle, steer_for_curvature

__all__ = [
    "LTVMPC", "MPCConfig", "MPCSolution", "ObstacleCircle", "VehicleParams", "bench_mpc", "bicycle_step",
    "blend_references", "circles_for_box", "horizon_reference", "lane_change_reference",
    "lane_keeping_reference", "slip_angle", "steer_for_curvature",
]
