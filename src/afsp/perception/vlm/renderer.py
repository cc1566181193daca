"""Front-camera renderer: the scene drawn from the ego's camera with panda3d, offscreen.

The renderer uses exactly the pinhole model of :class:`~afsp.perception.camera.Camera` (size, horizontal
field of view, mounting point, near plane), so the boxes that the oracle detector projects line up with the
pixels. Frames: the scene is built in the ego frame (x forward, y left, z up) and handed to panda3d, whose
frame is X right, Y forward, Z up, through ``(X, Y, Z) = (−y, x, z)`` — a proper rotation by 90° about the
vertical axis, so headings stay counter-clockwise.

What is drawn: sky (the clear colour), grass, the road surface, lane markings (solid edges, dashed inner
lines), and every object as a simple shape in its category's colour with its faces shaded by a fixed light
direction (baked into vertex colours, so no lighting support is needed from the software renderers):
vehicles as a body box with a cabin on top, cones as truncated cones, round props and people as cylinders,
everything else as a box. Every shape fits inside the object's 3-D box as the camera model defines it
(footprint × :func:`~afsp.perception.camera.object_height`) and touches its extremes, which is what lets
the ground-truth boxes line up with the rendered pixels.

Graphics back-ends, tried in order: ``egl`` (headless OpenGL through EGL, e.g. Mesa's llvmpipe on a CPU or
a GPU driver) and ``tiny`` (panda3d's own software rasteriser, always present, needs no system library).
``AFSP_RENDER_DISPLAY=egl|tiny`` forces one. When neither can open an offscreen buffer,
:class:`RendererUnavailable` is raised.
"""

from __future__ import annotations

import colorsys
import logging
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from PIL import Image

from afsp.perception.camera import Camera, object_height, world_to_ego
from afsp.scenario.categories import CATEGORIES, ObjectKind, category_kind
from afsp.scenario.model import Road
from afsp.scenario.state import ObjectState, VehicleState

log = logging.getLogger(__name__)

DISPLAYS = {"egl": ("p3headlessgl", "eglGraphicsPipe"), "tiny": ("p3tinydisplay", "TinyOffscreenGraphicsPipe")}
"""panda3d offscreen back-ends by name: (display module, pipe type), tried in this order."""

SKY = (0.61, 0.78, 0.93)
GRASS = (0.36, 0.50, 0.30)
ASPHALT = (0.33, 0.33, 0.34)
MARKING = (0.95, 0.95, 0.92)
MARK_LENGTH = 3.0
"""Length of a dashed lane-marking segment and of the gap after it [m]."""
MARK_WIDTH = 0.15
"""Width of a lane marking [m]."""
GROUND_BEHIND = 5.0
"""How far behind the ego the ground is drawn [m]."""
LIGHT = np.array([0.35, -0.45, 0.82]) / np.linalg.norm([0.35, -0.45, 0.82])
"""Direction towards the light in the ego frame (ahead-right, high), for the baked face shading."""
AMBIENT = 0.45
"""Ambient share of the face shading (0..1)."""
ROUND_SEGMENTS = 16
"""Number of sides of a cylinder or cone."""

_CONES = frozenset({"traffic_cone"})
_ROUND = frozenset({"barrel", "bin", "trash_can", "tire", "pole", "bollard", "plant_pot", "fire_hydrant",
                    "garbage_bag", "traffic_light", "traffic_sign", "stop_sign", "speed_sign"})
_KIND_HUES = {ObjectKind.VEHICLE: (0.55, 0.75), ObjectKind.STATIC: (0.02, 0.16), ObjectKind.DYNAMIC: (0.28, 0.42)}


class RendererUnavailable(RuntimeError):
    """panda3d is not installed or no display module could open an offscreen buffer."""


def category_colour(category: str) -> tuple[float, float, float]:
    """The fixed RGB colour (0..1) of a category: a hue band per kind, spread over the kind's classes."""
    kind = category_kind(category)
    members = [c for c in CATEGORIES if category_kind(c) == kind]
    lo, hi = _KIND_HUES[kind]
    index = members.index(category)
    hue = lo + (hi - lo) * index / max(1, len(members) - 1)
    value = 0.85 if index % 2 == 0 else 0.65  # neighbouring classes differ in brightness as well as hue
    return colorsys.hsv_to_rgb(hue, 0.8, value)


@dataclass(frozen=True)
class Mesh:
    """Triangles in the ego frame: vertices (N, 3) [m], one RGB colour (0..1) per vertex, triangle indices."""

    vertices: np.ndarray
    colours: np.ndarray
    triangles: np.ndarray

    @staticmethod
    def concat(meshes: Sequence[Mesh]) -> Mesh:
        if not meshes:
            return Mesh(np.empty((0, 3)), np.empty((0, 3)), np.empty((0, 3), dtype=int))
        offsets = np.cumsum([0] + [len(m.vertices) for m in meshes[:-1]])
        return Mesh(np.concatenate([m.vertices for m in meshes]), np.concatenate([m.colours for m in meshes]),
                    np.concatenate([m.triangles + o for m, o in zip(meshes, offsets, strict=True)]))


def _shade(colour: Sequence[float], normal: np.ndarray) -> np.ndarray:
    lambert = max(0.0, float(np.dot(normal, LIGHT)))
    return np.clip(np.asarray(colour) * (AMBIENT + (1.0 - AMBIENT) * lambert), 0.0, 1.0)


def _faces(polygons: list[np.ndarray], colour: Sequence[float]) -> Mesh:
    """Flat-shaded convex polygons (each (k, 3), counter-clockwise seen from outside) as one mesh."""
    vertices, colours, triangles = [], [], []
    base = 0
    for poly in polygons:
        normal = np.cross(poly[1] - poly[0], poly[2] - poly[0])
        norm = np.linalg.norm(normal)
        normal = normal / norm if norm > 0 else np.array([0.0, 0.0, 1.0])
        shaded = _shade(colour, normal)
        vertices.extend(poly)
        colours.extend([shaded] * len(poly))
        triangles.extend([(base, base + i, base + i + 1) for i in range(1, len(poly) - 1)])
        base += len(poly)
    return Mesh(np.array(vertices, dtype=float), np.array(colours, dtype=float), np.array(triangles, dtype=int))


def _prism(outline: np.ndarray, z0: float, z1: float, colour: Sequence[float],
           top_scale: float = 1.0, centre: np.ndarray | None = None) -> Mesh:
    """A vertical prism (or frustum when ``top_scale`` < 1) over a CCW 2-D outline (k, 2) in the ego frame."""
    centre = outline.mean(axis=0) if centre is None else centre
    top_outline = centre + top_scale * (outline - centre)
    bottom = np.column_stack([outline, np.full(len(outline), z0)])
    top = np.column_stack([top_outline, np.full(len(outline), z1)])
    polygons = [top, bottom[::-1]]
    k = len(outline)
    for i in range(k):
        j = (i + 1) % k
        polygons.append(np.array([bottom[i], bottom[j], top[j], top[i]]))
    return _faces(polygons, colour)


def _footprint(cx: float, cy: float, heading: float, half_length: float, half_width: float) -> np.ndarray:
    c, s = math.cos(heading), math.sin(heading)
    local = [(half_length, -half_width), (half_length, half_width), (-half_length, half_width),
             (-half_length, -half_width)]  # counter-clockwise seen from above
    return np.array([(cx + c * lx - s * ly, cy + s * lx + c * ly) for lx, ly in local])


def object_mesh(obj: ObjectState, ego: VehicleState) -> Mesh:
    """The shape of one object in the ego frame (see the module docstring for the shapes)."""
    cx, cy = world_to_ego(obj.x, obj.y, ego)
    heading = obj.heading - ego.psi
    height = object_height(obj.category)
    colour = category_colour(obj.category)
    hl, hw = 0.5 * obj.length, 0.5 * obj.width
    kind = category_kind(obj.category)
    if kind == ObjectKind.VEHICLE:
        # Body up to 60 % of the height, a cabin over the middle reaching the full height: the full-height
        # part spans the full width, so the silhouette still touches the 3-D box's extremes from the front.
        body = _prism(_footprint(cx, cy, heading, hl, hw), 0.0, 0.6 * height, colour)
        cabin_colour = tuple(0.6 * c for c in colour)
        cabin = _prism(_footprint(cx, cy, heading, 0.55 * hl, hw), 0.6 * height, height, cabin_colour)
        return Mesh.concat([body, cabin])
    if obj.category in _CONES or obj.category in _ROUND or kind == ObjectKind.DYNAMIC:
        angles = np.linspace(0.0, 2.0 * math.pi, ROUND_SEGMENTS, endpoint=False)
        outline = np.column_stack([cx + hl * np.cos(angles + heading), cy + hw * np.sin(angles + heading)])
        top_scale = 0.2 if obj.category in _CONES else 1.0
        return _prism(outline, 0.0, height, colour, top_scale=top_scale, centre=np.array([cx, cy]))
    return _prism(_footprint(cx, cy, heading, hl, hw), 0.0, height, colour)


def _ground_rect(ego: VehicleState, x0: float, x1: float, y0: float, y1: float, colour: Sequence[float]) -> Mesh:
    corners = [world_to_ego(x, y, ego) for x, y in ((x0, y0), (x1, y0), (x1, y1), (x0, y1))]
    poly = np.array([(fx, fy, 0.0) for fx, fy in corners])
    return Mesh(poly, np.array([colour] * 4, dtype=float), np.array([(0, 1, 2), (0, 2, 3)]))


def ground_meshes(road: Road | None, ego: VehicleState, camera: Camera) -> list[Mesh]:
    """Grass, road surface and lane markings, in drawing order (each later layer on top)."""
    far = camera.max_range * 2.0
    x_near, x_far = ego.x - GROUND_BEHIND - far, ego.x + far
    layers = [_ground_rect(ego, x_near, x_far, ego.y - far, ego.y + far, GRASS)]
    if road is None:
        return layers
    r0, r1 = max(0.0, ego.x - GROUND_BEHIND - camera.max_range), min(road.length, ego.x + far)
    if r1 <= r0:
        return layers
    layers.append(_ground_rect(ego, r0, r1, road.y_min, road.y_max, ASPHALT))
    marks = []
    for j in range(road.lanes + 1):
        y = road.y_min + j * road.lane_width
        if j in (0, road.lanes):
            marks.append(_ground_rect(ego, r0, r1, y - MARK_WIDTH / 2, y + MARK_WIDTH / 2, MARKING))
            continue
        x = math.floor(r0 / (2 * MARK_LENGTH)) * 2 * MARK_LENGTH  # dashes fixed to the road, not the ego
        while x < r1:
            marks.append(_ground_rect(ego, max(x, r0), min(x + MARK_LENGTH, r1), y - MARK_WIDTH / 2,
                                      y + MARK_WIDTH / 2, MARKING))
            x += 2 * MARK_LENGTH
    layers.append(Mesh.concat(marks))
    return layers


class PandaRenderer:
    """Offscreen panda3d renderer of the front camera; one buffer of the camera's size, reused per frame."""

    def __init__(self, camera: Camera | None = None, display: str | None = None) -> None:
        self.camera = camera or Camera()
        try:
            from panda3d import core as p3d
        except ImportError as exc:
            raise RendererUnavailable("renderer: panda3d is not installed (pip install 'afsp[render]')") from exc
        self._p3d = p3d
        p3d.load_prc_file_data("afsp-render", "\n".join([
            "window-type none", "load-display p3tinydisplay", "audio-library-name null", "sync-video false",
            "notify-level warning",
            "notify-level-display fatal", "notify-level-x11display fatal", "notify-level-egldisplay fatal",
            "notify-level-device fatal", "framebuffer-multisample false",
        ]))
        self._engine = p3d.GraphicsEngine.get_global_ptr()
        choice = display or os.environ.get("AFSP_RENDER_DISPLAY")
        if choice is not None and choice not in DISPLAYS:
            raise RendererUnavailable(f"AFSP_RENDER_DISPLAY: expected one of {', '.join(DISPLAYS)}, "
                                      f"got {choice!r}")
        names = (choice,) if choice else tuple(DISPLAYS)
        self._buffer = None
        for name in names:
            buffer = self._open_buffer(*DISPLAYS[name])
            if buffer is not None:
                self._buffer, self.display = buffer, name
                break
        if self._buffer is None:
            raise RendererUnavailable(f"renderer: no panda3d back-end could open an offscreen buffer "
                                      f"(tried {', '.join(names)})")
        log.info("panda3d renderer on %s (%dx%d)", self.display, self.camera.width, self.camera.height)
        self._texture = p3d.Texture()
        self._buffer.add_render_texture(self._texture, p3d.GraphicsOutput.RTM_copy_ram)
        self._buffer.set_clear_color_active(True)
        self._buffer.set_clear_color(p3d.LColor(*SKY, 1.0))
        self._root = p3d.NodePath("afsp-scene")
        self._root.set_two_sided(True)  # the meshes' winding is not relied on
        self._root.set_shader_off()
        self._root.set_light_off()
        lens = p3d.PerspectiveLens()
        vfov = 2.0 * math.degrees(math.atan(math.tan(math.radians(self.camera.fov_deg / 2.0))
                                            * self.camera.height / self.camera.width))
        lens.set_fov(self.camera.fov_deg, vfov)
        lens.set_near_far(self.camera.near, 4.0 * self.camera.max_range)
        cam_node = p3d.Camera("front-camera")
        cam_node.set_lens(lens)
        self._cam = self._root.attach_new_node(cam_node)
        self._cam.set_pos(-self.camera.mount_y, self.camera.mount_x, self.camera.mount_z)
        region = self._buffer.make_display_region()
        region.set_camera(self._cam)
        self._scene: object | None = None

    def _open_buffer(self, module: str, pipe_type: str):  # noqa: ANN202 - a panda3d GraphicsOutput or None
        p3d = self._p3d
        try:
            pipe = p3d.GraphicsPipeSelection.get_global_ptr().make_pipe(pipe_type, module)
        except Exception:  # noqa: BLE001 - a missing module raises different things on different builds
            return None
        if pipe is None or not pipe.is_valid():
            return None
        fb = p3d.FrameBufferProperties()
        fb.set_rgb_color(True)
        fb.set_rgba_bits(8, 8, 8, 0)
        fb.set_depth_bits(24 if module == "p3headlessgl" else 16)
        props = p3d.WindowProperties.size(self.camera.width, self.camera.height)
        buffer = self._engine.make_output(pipe, f"afsp-{module}", 0, fb, props,
                                          p3d.GraphicsPipe.BF_refuse_window, None, None)
        return buffer

    def _geom_node(self, name: str, mesh: Mesh):  # noqa: ANN202 - a panda3d NodePath
        p3d = self._p3d
        vdata = p3d.GeomVertexData(name, p3d.GeomVertexFormat.get_v3c4(), p3d.Geom.UH_static)
        vdata.set_num_rows(len(mesh.vertices))
        vertex = p3d.GeomVertexWriter(vdata, "vertex")
        colour = p3d.GeomVertexWriter(vdata, "color")
        for (x, y, z), (r, g, b) in zip(mesh.vertices, mesh.colours, strict=True):
            vertex.add_data3(-y, x, z)  # ego (forward, left, up) -> panda (right, forward, up)
            colour.add_data4(r, g, b, 1.0)
        prim = p3d.GeomTriangles(p3d.Geom.UH_static)
        for a, b, c in mesh.triangles:
            prim.add_vertices(int(a), int(b), int(c))
        geom = p3d.Geom(vdata)
        geom.add_primitive(prim)
        node = p3d.GeomNode(name)
        node.add_geom(geom)
        return p3d.NodePath(node)

    def render(self, objects: Sequence[ObjectState], ego: VehicleState, road: Road | None = None) -> Image.Image:
        """The camera frame of a scene: an RGB image of the camera's size."""
        if self._scene is not None:
            self._scene.remove_node()  # type: ignore[attr-defined]
        scene = self._root.attach_new_node("frame")
        for order, layer in enumerate(ground_meshes(road, ego, self.camera)):
            if len(layer.triangles) == 0:
                continue
            node = self._geom_node(f"ground-{order}", layer)
            # Flat layers on z = 0: painter's order instead of the depth buffer avoids z-fighting, and
            # objects (drawn later with depth) always stand on top of the ground.
            node.set_bin("background", order)
            node.set_depth_test(False)
            node.set_depth_write(False)
            node.reparent_to(scene)
        meshes = [object_mesh(obj, ego) for obj in objects]
        if meshes:
            self._geom_node("objects", Mesh.concat(meshes)).reparent_to(scene)
        self._scene = scene
        self._engine.render_frame()
        self._engine.render_frame()  # the copy to RAM lands one frame late on some pipes
        data = self._texture.get_ram_image_as("RGB")
        pixels = np.frombuffer(bytes(data), dtype=np.uint8).reshape(self._texture.get_y_size(),
                                                                    self._texture.get_x_size(), 3)
        return Image.fromarray(np.ascontiguousarray(pixels[::-1]))  # panda3d images are bottom-up

    def close(self) -> None:
        """Release the offscreen buffer."""
        if self._buffer is not None:
            self._engine.remove_window(self._buffer)
            self._buffer = None

    def __enter__(self) -> PandaRenderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class SchematicRenderer:
    """The flat matplotlib frame of :mod:`afsp.perception.render` behind the same ``render`` interface."""

    display = "schematic"

    def __init__(self, camera: Camera | None = None) -> None:
        self.camera = camera or Camera()

    def render(self, objects: Sequence[ObjectState], ego: VehicleState, road: Road | None = None) -> Image.Image:
        from afsp.perception.render import render_frame

        return render_frame(objects, ego, road, self.camera)

    def close(self) -> None:
        pass


RENDERERS = ("auto", "panda3d", "schematic")


def make_renderer(kind: str = "auto", camera: Camera | None = None) -> PandaRenderer | SchematicRenderer:
    """``panda3d``, ``schematic``, or ``auto`` (panda3d when it can start, else the schematic frame)."""
    if kind not in RENDERERS:
        raise ValueError(f"--renderer: expected one of {', '.join(RENDERERS)}, got {kind!r}")
    if kind == "schematic":
        return SchematicRenderer(camera)
    try:
        return PandaRenderer(camera)
    except RendererUnavailable as exc:
        if kind == "panda3d":
            raise
        log.warning("%s; falling back to the schematic renderer", exc)
        return SchematicRenderer(camera)
