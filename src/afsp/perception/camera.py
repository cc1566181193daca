"""Pinhole camera model of the front RGB camera and projection of 3-D object boxes to clipped 2-D boxes.

Frames. The ego frame has x forward, y left, z up, origin at the ego centre on the ground. The camera frame
is the usual computer-vision one: X right, Y down, Z along the optical axis (forward). Defaults follow
CARLA's RGB camera: 800 × 600 pixels, 90° horizontal field of view, square pixels, mounted 1.5 m above the
ground at the ego centre, looking straight ahead (no pitch).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from afsp.scenario.categories import ObjectKind, category_kind
from afsp.scenario.state import ObjectState, VehicleState

BOX_SCALE = 1000
"""Image coordinates in the topology are normalised to 0..BOX_SCALE (the paper's 0-1000 convention)."""

OBJECT_HEIGHT: dict[ObjectKind, float] = {
    ObjectKind.VEHICLE: 1.5,
    ObjectKind.STATIC: 0.8,
    ObjectKind.DYNAMIC: 1.7,
}
"""Default object height [m] by kind, for the 3-D box that is projected into the image."""

HEIGHT_OVERRIDES: dict[str, float] = {
    "truck": 3.2, "bus": 3.2, "trailer": 3.5, "firetruck": 3.2, "ambulance": 2.6, "van": 2.2, "tractor": 2.8,
    "traffic_cone": 0.7, "traffic_light": 3.5, "traffic_sign": 2.2, "stop_sign": 2.2, "speed_sign": 2.2,
    "pole": 3.0, "child": 1.2, "animal": 0.8,
}
"""Category-specific heights [m] where the kind's default would be far off."""


def object_height(category: str) -> float:
    """Height [m] of an object's 3-D box."""
    return HEIGHT_OVERRIDES.get(category, OBJECT_HEIGHT[category_kind(category)])


@dataclass(frozen=True, slots=True)
class PixelBox:
    """An axis-aligned image box in pixels, already clipped to the image: ``x1 < x2``, ``y1 < y2``."""

    x1: float
    y1: float
    x2: float
    y2: float

    def normalised(self, width: int, height: int) -> tuple[int, int, int, int]:
        """The box in integer image coordinates normalised to 0..1000 (rounded half up)."""
        def scale(value: float, size: int) -> int:
            return min(BOX_SCALE, max(0, math.floor(value / size * BOX_SCALE + 0.5)))
        return scale(self.x1, width), scale(self.y1, height), scale(self.x2, width), scale(self.y2, height)


@dataclass(frozen=True)
class Camera:
    """A pinhole camera mounted on the ego vehicle, looking forward."""

    width: int = 800
    """Image width [px]."""
    height: int = 600
    """Image height [px]."""
    fov_deg: float = 90.0
    """Horizontal field of view [deg]."""
    mount_x: float = 0.0
    """Forward offset of the optical centre from the ego centre [m]."""
    mount_y: float = 0.0
    """Leftward offset of the optical centre from the ego centre [m]."""
    mount_z: float = 1.5
    """Height of the optical centre above the ground [m]."""
    max_range: float = 100.0
    """Objects whose centre is farther than this from the ego centre are not detected [m]."""
    near: float = 0.1
    """Near clipping plane [m]: geometry closer to the camera along the optical axis is cut off."""

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"camera width/height: expected positive pixel counts, "
                             f"got {self.width}x{self.height}")
        if not 0.0 < self.fov_deg < 180.0:
            raise ValueError(f"camera fov_deg: expected a value in (0, 180) degrees, got {self.fov_deg}")
        if self.max_range <= 0.0 or self.near <= 0.0:
            raise ValueError("camera max_range/near: expected positive distances in metres")

    @property
    def fx(self) -> float:
        """Focal length [px]: f = (W / 2) / tan(FOV / 2)."""
        return 0.5 * self.width / math.tan(math.radians(0.5 * self.fov_deg))

    @property
    def fy(self) -> float:
        """Square pixels: the same focal length vertically [px]."""
        return self.fx

    @property
    def cx(self) -> float:
        return 0.5 * self.width

    @property
    def cy(self) -> float:
        return 0.5 * self.height

    def intrinsics(self) -> np.ndarray:
        """The 3 × 3 intrinsic matrix K."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def ego_to_camera(self, points: np.ndarray) -> np.ndarray:
        """Ego-frame points (N, 3: forward, left, up) to camera-frame points (N, 3: right, down, forward)."""
        points = np.asarray(points, dtype=float).reshape(-1, 3)
        forward = points[:, 0] - self.mount_x
        left = points[:, 1] - self.mount_y
        up = points[:, 2] - self.mount_z
        return np.stack([-left, -up, forward], axis=1)

    def project(self, camera_points: np.ndarray) -> np.ndarray:
        """Camera-frame points (N, 3), Z > 0, to pixels (N, 2): u = fx X/Z + cx, v = fy Y/Z + cy."""
        pts = np.asarray(camera_points, dtype=float).reshape(-1, 3)
        u = self.fx * pts[:, 0] / pts[:, 2] + self.cx
        v = self.fy * pts[:, 1] / pts[:, 2] + self.cy
        return np.stack([u, v], axis=1)

    def clip_to_near(self, camera_points: np.ndarray, edges: list[tuple[int, int]]) -> np.ndarray:
        """A polytope's vertices in front of the near plane plus the points where its edges cross it."""
        pts = np.asarray(camera_points, dtype=float)
        kept = [p for p in pts if p[2] >= self.near]
        for a, b in edges:
            za, zb = pts[a, 2], pts[b, 2]
            if (za - self.near) * (zb - self.near) < 0.0:
                t = (self.near - za) / (zb - za)
                kept.append(pts[a] + t * (pts[b] - pts[a]))
        return np.array(kept).reshape(-1, 3)

    def project_polytope(self, ego_points: np.ndarray, edges: list[tuple[int, int]]) -> np.ndarray:
        """Pixel coordinates of the part of a convex polytope in front of the camera (empty when none is)."""
        clipped = self.clip_to_near(self.ego_to_camera(ego_points), edges)
        if len(clipped) == 0:
            return np.empty((0, 2))
        return self.project(clipped)

    def box_of(self, pixels: np.ndarray) -> PixelBox | None:
        """The bounding box of projected points clipped to the image, or None when nothing of it is inside."""
        if len(pixels) == 0:
            return None
        x1, y1 = max(float(pixels[:, 0].min()), 0.0), max(float(pixels[:, 1].min()), 0.0)
        x2 = min(float(pixels[:, 0].max()), float(self.width))
        y2 = min(float(pixels[:, 1].max()), float(self.height))
        if x2 <= x1 or y2 <= y1:
            return None
        return PixelBox(x1, y1, x2, y2)

    def project_object(self, obj: ObjectState, ego: VehicleState) -> PixelBox | None:
        """The clipped image box of an object's 3-D box, or None when the camera does not see any of it."""
        corners = object_corners_ego(obj, ego)
        return self.box_of(self.project_polytope(corners, BOX_EDGES))


BOX_EDGES: list[tuple[int, int]] = [
    (0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4), (0, 4), (1, 5), (2, 6), (3, 7),
]
"""The 12 edges of a box whose corners are ordered as :func:`object_corners_ego` returns them."""


def world_to_ego(x: float, y: float, ego: VehicleState) -> tuple[float, float]:
    """A world point in the ego frame: the offset rotated by −ψ_ego (the first half of the paper's Eq. 1)."""
    dx, dy = x - ego.x, y - ego.y
    c, s = math.cos(ego.psi), math.sin(ego.psi)
    return c * dx + s * dy, -s * dx + c * dy


def object_corners_ego(obj: ObjectState, ego: VehicleState) -> np.ndarray:
    """The 8 corners (8, 3) of an object's 3-D box in the ego frame: bottom face 0..3, top face 4..7."""
    fx, fy = world_to_ego(obj.x, obj.y, ego)
    rel = obj.heading - ego.psi
    c, s = math.cos(rel), math.sin(rel)
    hl, hw = 0.5 * obj.length, 0.5 * obj.width
    footprint = [(hl, hw), (hl, -hw), (-hl, -hw), (-hl, hw)]
    height = object_height(obj.category)
    corners = []
    for z in (0.0, height):
        for lx, ly in footprint:
            corners.append((fx + c * lx - s * ly, fy + s * lx + c * ly, z))
    return np.array(corners)
