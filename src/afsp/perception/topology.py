"""The ego-centric topology graph Z: what the vehicle sends to the cloud instead of an image.

A node z_j = (category, bbox, distance, orientation). The position part is the paper's Eq. (1): the world
offset of the object centre from the ego centre is rotated by −ψ_ego into the ego frame, then made polar:

    [x', y'] = R(−ψ_ego) · (p_obj − p_ego),    d = ‖(x', y')‖,    θ = atan2(y', x'),

with d quantised to 0.1 m and θ to 0.5° (0° straight ahead, positive to the left, range (−180°, 180°]).
The box is the object's image box in coordinates normalised to 0–1000.

Text form (one object per line, the paper's grounding tokens followed by plain text)::

    <ref>vehicle</ref><box>[[448, 456, 552, 545]]</box> distance: 22.0 m, orientation: 0.0 deg

**This project's extension** (not in the paper): a node may carry the object's *relative speed* ``v_rel`` —
its velocity component along the ego's heading minus the ego's speed, 0.1 m/s steps, in
[−:data:`MAX_RELATIVE_SPEED`, +:data:`MAX_RELATIVE_SPEED`] (negative: the ego closes in on it) — written after
the orientation::

    <ref>vehicle</ref><box>[[448, 456, 552, 545]]</box> distance: 22.0 m, orientation: 0.0 deg, speed: -1.7 m/s

The field is present only for objects that move over the ground; a node without it is an object at rest, as
in the paper's format, so old text parses to the same graph and means the same. (A moving object at the ego's
speed reads ``speed: 0.0 m/s``, which is not the same as no field.)

:func:`parse_topology` reads exactly this form back (``parse(serialise(z)) == z``) and rejects anything else
with the line number and the reason. The JSON form is the pydantic model dump with a version field.
"""

from __future__ import annotations

import json
import math
import re
from typing import Annotated, Literal

import networkx as nx
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    SerializerFunctionWrapHandler,
    field_validator,
    model_serializer,
    model_validator,
)

from afsp.perception.camera import BOX_SCALE
from afsp.scenario.categories import CATEGORIES, is_category

TOPOLOGY_VERSION = 1
DISTANCE_STEP = 0.1
"""Quantisation step of the distance [m]."""
ORIENTATION_STEP = 0.5
"""Quantisation step of the orientation [deg]."""
SPEED_STEP = 0.1
"""Quantisation step of the relative speed [m/s] (this project's extension)."""
MAX_RELATIVE_SPEED = 120.0
"""Bound on |relative speed| [m/s]: two objects at the scenario limit of 60 m/s in opposite directions."""

_ON_GRID_TOLERANCE = 1e-6


class TopologyParseError(ValueError):
    """A topology text line is malformed; the message names the line and what was expected."""


def _round_half_up(value: float) -> int:
    return math.floor(value + 0.5)


def quantise_distance(distance: float) -> float:
    """Distance [m] rounded half up to the 0.1 m grid."""
    if distance < 0.0 or not math.isfinite(distance):
        raise ValueError(f"distance: expected a finite non-negative value in metres, got {distance!r}")
    return _round_half_up(distance / DISTANCE_STEP) / 10.0


def quantise_orientation(degrees: float) -> float:
    """Orientation [deg] rounded half up to the 0.5° grid and wrapped to (−180, 180]."""
    if not math.isfinite(degrees):
        raise ValueError(f"orientation: expected a finite angle in degrees, got {degrees!r}")
    steps = _round_half_up(degrees / ORIENTATION_STEP)
    half_turn = round(180.0 / ORIENTATION_STEP)
    steps = (steps + half_turn - 1) % (2 * half_turn) - half_turn + 1  # wrap to (−half_turn, half_turn]
    return steps * ORIENTATION_STEP + 0.0  # + 0.0 turns −0.0 into 0.0


def quantise_speed(speed: float) -> float:
    """Relative speed [m/s] rounded half up to the 0.1 m/s grid; finite and within ±MAX_RELATIVE_SPEED."""
    if not math.isfinite(speed) or abs(speed) > MAX_RELATIVE_SPEED:
        raise ValueError(f"speed: expected a finite relative speed within ±{MAX_RELATIVE_SPEED:g} m/s, "
                         f"got {speed!r}")
    return _round_half_up(speed / SPEED_STEP) / 10.0 + 0.0


def relative_speed(speed: float, heading: float, ego_speed: float, ego_heading: float) -> float:
    """The object's velocity component along the ego's heading minus the ego's speed [m/s] (unquantised)."""
    return speed * math.cos(heading - ego_heading) - ego_speed


def ego_polar(dx: float, dy: float, psi_ego: float) -> tuple[float, float]:
    """Eq. (1) without quantisation: world offset (dx, dy) [m] → (distance [m], orientation [rad])."""
    c, s = math.cos(psi_ego), math.sin(psi_ego)
    forward, left = c * dx + s * dy, -s * dx + c * dy
    return math.hypot(forward, left), math.atan2(left, forward)


def _on_grid(value: float, step: float) -> bool:
    ratio = value / step
    return abs(ratio - round(ratio)) < _ON_GRID_TOLERANCE


Box = tuple[int, int, int, int]


class TopologyNode(BaseModel):
    """One perceived object: category, normalised image box, distance [m] and orientation [deg]."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    category: str = Field(description="a category of afsp.scenario.categories.CATEGORIES")
    box: tuple[Annotated[int, Field(ge=0, le=BOX_SCALE)], ...] = Field(
        description="image box [x1, y1, x2, y2] normalised to 0..1000")
    distance: float = Field(ge=0.0, description="object centre to ego centre [m], on the 0.1 m grid")
    orientation: float = Field(gt=-180.0, le=180.0,
                               description="bearing of the object centre [deg], 0 ahead, + left, 0.5° grid")
    speed: float | None = Field(None, ge=-MAX_RELATIVE_SPEED, le=MAX_RELATIVE_SPEED, allow_inf_nan=False,
                                description="relative speed along the ego heading [m/s], 0.1 m/s grid; "
                                            "None: at rest (this project's extension)")

    @field_validator("category")
    @classmethod
    def _known(cls, value: str) -> str:
        if not is_category(value):
            raise ValueError(f"category: expected one of the {len(CATEGORIES)} vocabulary classes "
                             f"(e.g. vehicle, traffic_cone), got {value!r}")
        return value

    @model_validator(mode="after")
    def _canonical(self) -> TopologyNode:
        if len(self.box) != 4:
            raise ValueError(f"box: expected 4 integers [x1, y1, x2, y2], got {len(self.box)}")
        x1, y1, x2, y2 = self.box
        if x1 > x2 or y1 > y2:
            raise ValueError(f"box: expected x1 <= x2 and y1 <= y2, got {list(self.box)}")
        if not _on_grid(self.distance, DISTANCE_STEP):
            raise ValueError(f"distance: expected a multiple of {DISTANCE_STEP} m, got {self.distance!r}")
        if not _on_grid(self.orientation, ORIENTATION_STEP):
            raise ValueError(f"orientation: expected a multiple of {ORIENTATION_STEP} deg, "
                             f"got {self.orientation!r}")
        # Store the canonical float of the grid value so equal texts give equal nodes.
        object.__setattr__(self, "distance", round(self.distance / DISTANCE_STEP) / 10.0 + 0.0)
        steps = round(self.orientation / ORIENTATION_STEP)
        object.__setattr__(self, "orientation", steps * ORIENTATION_STEP + 0.0)
        if self.speed is not None:
            if not _on_grid(self.speed, SPEED_STEP):
                raise ValueError(f"speed: expected a multiple of {SPEED_STEP} m/s, got {self.speed!r}")
            object.__setattr__(self, "speed", round(self.speed / SPEED_STEP) / 10.0 + 0.0)
        return self

    @model_serializer(mode="wrap")
    def _without_absent_speed(self, handler: SerializerFunctionWrapHandler) -> dict:
        # An object at rest serialises exactly as in the paper's format (and as before the extension).
        data = handler(self)
        if self.speed is None:
            data.pop("speed", None)
        return data

    @classmethod
    def from_polar(cls, category: str, box: Box, distance_m: float, orientation_rad: float,
                   speed_mps: float | None = None) -> TopologyNode:
        """A node from an unquantised distance [m], orientation [rad] and relative speed [m/s] (None: at rest)."""
        return cls(category=category, box=box, distance=quantise_distance(distance_m),
                   orientation=quantise_orientation(math.degrees(orientation_rad)),
                   speed=None if speed_mps is None else quantise_speed(speed_mps))

    @property
    def moving(self) -> bool:
        """Whether the object moves over the ground (it carries a relative speed)."""
        return self.speed is not None

    @property
    def offset(self) -> tuple[float, float]:
        """The object centre in the ego frame [m]: (forward, left) = d · (cos θ, sin θ)."""
        theta = math.radians(self.orientation)
        return self.distance * math.cos(theta), self.distance * math.sin(theta)

    def to_line(self) -> str:
        """The paper's text form of this node (one line, no newline)."""
        x1, y1, x2, y2 = self.box
        line = (f"<ref>{self.category}</ref><box>[[{x1}, {y1}, {x2}, {y2}]]</box> "
                f"distance: {self.distance:.1f} m, orientation: {self.orientation:.1f} deg")
        return line if self.speed is None else f"{line}, speed: {self.speed:.1f} m/s"


class TopologyGraph(BaseModel):
    """The ego-centric topology graph: the ego is the implicit root, every node hangs off it."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    version: Literal[1] = TOPOLOGY_VERSION
    nodes: tuple[TopologyNode, ...] = ()

    def to_text(self) -> str:
        """One line per object, newline-separated, no trailing newline (empty string for no objects)."""
        return "\n".join(node.to_line() for node in self.nodes)

    @classmethod
    def from_text(cls, text: str) -> TopologyGraph:
        return parse_topology(text)

    def to_json(self) -> str:
        """Compact JSON form (with the version field)."""
        return json.dumps(self.model_dump(mode="json"), separators=(",", ":"))

    @classmethod
    def from_json(cls, text: str) -> TopologyGraph:
        return cls.model_validate_json(text)

    @property
    def text_bytes(self) -> int:
        """Size of the text form in UTF-8 bytes."""
        return len(self.to_text().encode("utf-8"))

    @property
    def json_bytes(self) -> int:
        """Size of the JSON form in UTF-8 bytes."""
        return len(self.to_json().encode("utf-8"))

    def to_networkx(self) -> nx.DiGraph:
        """A star graph: node ``"ego"`` with an edge to each object index (distance, orientation)."""
        graph = nx.DiGraph()
        graph.add_node("ego")
        for index, node in enumerate(self.nodes):
            graph.add_node(index, category=node.category, box=node.box)
            graph.add_edge("ego", index, distance=node.distance, orientation=node.orientation)
            if node.speed is not None:
                graph.edges["ego", index]["speed"] = node.speed
        return graph


_LINE_FORM = ("<ref>category</ref><box>[[x1, y1, x2, y2]]</box> distance: D.D m, orientation: A.A deg"
              "[, speed: V.V m/s]")
_REF = re.compile(r"<ref>(?P<category>[^<]*)</ref>")
_BOX = re.compile(r"<box>\[\[(?P<coords>[^\]]*)\]\]</box>")
_TAIL = re.compile(r" distance: (?P<distance>-?\d+\.\d) m, orientation: (?P<orientation>-?\d+\.\d) deg"
                   r"(?:, speed: (?P<speed>-?\d+\.\d) m/s)?")
_INT = re.compile(r"-?\d+")


def parse_line(line: str, number: int = 1) -> TopologyNode:
    """Parse one line of the text form; raises :class:`TopologyParseError` naming what is wrong."""
    where = f"topology line {number}"
    ref = _REF.match(line)
    if ref is None:
        raise TopologyParseError(f"{where}: expected it to start with <ref>category</ref> "
                                 f"(form: {_LINE_FORM})")
    category = ref["category"]
    if not is_category(category):
        raise TopologyParseError(f"{where}: unknown category {category!r}; expected one of the "
                                 f"{len(CATEGORIES)} vocabulary classes")
    box = _BOX.match(line, ref.end())
    if box is None:
        raise TopologyParseError(f"{where}: expected <box>[[x1, y1, x2, y2]]</box> after </ref>")
    parts = box["coords"].split(", ")
    if len(parts) != 4 or not all(_INT.fullmatch(p) for p in parts):
        raise TopologyParseError(f"{where}: box: expected 4 integers separated by ', ', "
                                 f"got [[{box['coords']}]]")
    coords = tuple(int(p) for p in parts)
    if not all(0 <= c <= BOX_SCALE for c in coords):
        raise TopologyParseError(f"{where}: box: expected coordinates in 0..{BOX_SCALE}, got {list(coords)}")
    if coords[0] > coords[2] or coords[1] > coords[3]:
        raise TopologyParseError(f"{where}: box: expected x1 <= x2 and y1 <= y2, got {list(coords)}")
    tail = _TAIL.fullmatch(line, box.end())
    if tail is None:
        raise TopologyParseError(f"{where}: expected ' distance: D.D m, orientation: A.A deg' after </box>, "
                                 f"optionally followed by ', speed: V.V m/s', got {line[box.end():]!r}")
    distance, orientation = float(tail["distance"]), float(tail["orientation"])
    if distance < 0.0:
        raise TopologyParseError(f"{where}: distance: expected a non-negative value, got {tail['distance']}")
    if not -180.0 < orientation <= 180.0 or not _on_grid(orientation, ORIENTATION_STEP):
        raise TopologyParseError(f"{where}: orientation: expected a multiple of 0.5 in (-180, 180], "
                                 f"got {tail['orientation']}")
    speed = None
    if tail["speed"] is not None:
        speed = float(tail["speed"])
        if abs(speed) > MAX_RELATIVE_SPEED:
            raise TopologyParseError(f"{where}: speed: expected a relative speed within "
                                     f"±{MAX_RELATIVE_SPEED:g} m/s, got {tail['speed']}")
    return TopologyNode(category=category, box=coords, distance=distance, orientation=orientation, speed=speed)


def parse_topology(text: str) -> TopologyGraph:
    """Parse the text form (empty text = no objects); rejects blank or malformed lines with the reason."""
    if text == "":
        return TopologyGraph()
    return TopologyGraph(nodes=tuple(parse_line(line, number)
                                     for number, line in enumerate(text.split("\n"), start=1)))
