"""A schematic front-camera frame of a scene, to compare the uplink size of an image with the topology text.

The frame is what the camera model of :mod:`afsp.perception.camera` sees, drawn flat-shaded with matplotlib:
sky, a grey road plane with white lane markings (projected through the same pinhole model), and each object as
the filled convex outline of its projected 3-D box (vehicles blue, static props orange, dynamic objects
green), painted far to near. It is not photo-realistic: a JPEG of a real camera frame (texture, noise,
lighting) is several times larger than this one, so byte ratios measured against it understate the
paper's saving.
"""

from __future__ import annotations

import io
from collections.abc import Sequence

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Polygon
from PIL import Image

from afsp.perception.camera import BOX_EDGES, Camera, object_corners_ego, world_to_ego
from afsp.scenario.categories import ObjectKind
from afsp.scenario.model import Road
from afsp.scenario.state import ObjectState, VehicleState

_COLOURS = {ObjectKind.VEHICLE: "#2f5fb3", ObjectKind.STATIC: "#f08a24", ObjectKind.DYNAMIC: "#2e9e4f"}
_MARK_LENGTH = 3.0
"""Length of a dashed lane-marking segment [m] (and of the gap after it)."""


def _convex_hull(points: np.ndarray) -> np.ndarray:
    """Monotone-chain convex hull of 2-D points, counter-clockwise."""
    pts = sorted(set(map(tuple, np.round(points, 6))))
    if len(pts) <= 2:
        return np.array(pts)

    def cross(o: tuple, a: tuple, b: tuple) -> float:
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list[tuple] = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    upper: list[tuple] = []
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1])


def _ground_quad(camera: Camera, ego: VehicleState, x0: float, x1: float, y0: float, y1: float) -> np.ndarray:
    """Pixels of a world ground rectangle [x0, x1] × [y0, y1], clipped at the near plane."""
    corners = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
    ego_pts = np.array([(*world_to_ego(x, y, ego), 0.0) for x, y in corners])
    return camera.project_polytope(ego_pts, [(0, 1), (1, 2), (2, 3), (3, 0)])


def render_frame(objects: Sequence[ObjectState], ego: VehicleState, road: Road | None = None,
                 camera: Camera | None = None) -> Image.Image:
    """The schematic camera frame (an RGB image of the camera's size) described in the module docstring."""
    camera = camera or Camera()
    dpi = 100
    fig = Figure(figsize=(camera.width / dpi, camera.height / dpi), dpi=dpi)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
    ax.set_xlim(0, camera.width)
    ax.set_ylim(camera.height, 0)
    ax.axis("off")
    horizon = camera.cy  # no pitch: the horizon is the image's middle row
    ax.add_patch(Polygon([(0, 0), (camera.width, 0), (camera.width, horizon), (0, horizon)], color="#9cc7ec"))
    ax.add_patch(Polygon([(0, horizon), (camera.width, horizon), (camera.width, camera.height),
                          (0, camera.height)], color="#6d8f55"))
    far = ego.x + camera.max_range
    if road is not None:
        x_near, x_far = max(0.0, ego.x - 5.0), min(road.length, far)
        road_px = _ground_quad(camera, ego, x_near, x_far, road.y_min, road.y_max)
        if len(road_px) >= 3:
            ax.add_patch(Polygon(_convex_hull(road_px), color="#5a5a5a"))
        for j in range(road.lanes + 1):
            y = road.y_min + j * road.lane_width
            edge = j in (0, road.lanes)
            x = max(0.0, ego.x - 5.0)
            while x < min(road.length, far):
                x_end = min(x + (_MARK_LENGTH * 2 if edge else _MARK_LENGTH), road.length)
                mark = _ground_quad(camera, ego, x, x_end, y - 0.08, y + 0.08)
                if len(mark) >= 3:
                    ax.add_patch(Polygon(_convex_hull(mark), color="white"))
                x += 2 * _MARK_LENGTH
    ordered = sorted(objects, key=lambda o: -np.hypot(o.x - ego.x, o.y - ego.y))
    for obj in ordered:
        pixels = camera.project_polytope(object_corners_ego(obj, ego), BOX_EDGES)
        if len(pixels) < 3:
            continue
        hull = _convex_hull(pixels)
        if len(hull) >= 3:
            ax.add_patch(Polygon(hull, facecolor=_COLOURS[obj.kind], edgecolor="black", linewidth=0.8))
    canvas.draw()
    rgba = np.asarray(canvas.buffer_rgba())
    return Image.fromarray(rgba[:, :, :3].copy())


def jpeg_bytes(image: Image.Image, quality: int = 90) -> bytes:
    """The image JPEG-encoded with Pillow at the given quality (1..95)."""
    if not 1 <= quality <= 95:
        raise ValueError(f"jpeg quality: expected 1..95, got {quality}")
    buffer = io.BytesIO()
    image.save(buffer, format="JPEG", quality=quality)
    return buffer.getvalue()


def camera_inside(objects: Sequence[ObjectState], ego: VehicleState,
                  camera: Camera | None = None) -> ObjectState | None:
    """The object whose footprint holds the camera, if any. Every renderer then draws that object from the
    inside (sky and one flat colour) and nothing of the road: a frame worth a warning, not a dataset image."""
    camera = camera or Camera()
    c, s = np.cos(ego.psi), np.sin(ego.psi)
    cx, cy = ego.x + c * camera.mount_x - s * camera.mount_y, ego.y + s * camera.mount_x + c * camera.mount_y
    for obj in objects:
        dx, dy = cx - obj.x, cy - obj.y
        if obj.radius is not None:
            if np.hypot(dx, dy) <= obj.radius:
                return obj
            continue
        ch, sh = np.cos(obj.heading), np.sin(obj.heading)
        along, across = ch * dx + sh * dy, -sh * dx + ch * dy
        if abs(along) <= 0.5 * obj.length and abs(across) <= 0.5 * obj.width:
            return obj
    return None
