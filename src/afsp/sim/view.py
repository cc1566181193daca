"""The top-down camera shared by the backends' ``render``: frame size, zoom and where the view is centred."""

from __future__ import annotations

from dataclasses import dataclass

from afsp.scenario.model import Scenario


@dataclass(frozen=True, slots=True)
class ViewConfig:
    """A top-down view: ``width`` x ``height`` pixels at ``scaling`` pixels per metre.

    The default 1200 x 300 px at 20 px/m shows 60 m of road along x and 15 m across.
    """

    width: int = 1200
    height: int = 300
    scaling: float = 20.0

    def __post_init__(self) -> None:
        if self.width < 16 or self.height < 16:
            raise ValueError(f"ViewConfig.width/height: expected at least 16 x 16 px, "
                             f"got {self.width} x {self.height}")
        if not self.scaling > 0:
            raise ValueError(f"ViewConfig.scaling: expected a positive px/m, got {self.scaling}")

    def centre(self, scenario: Scenario, ego_x: float, ego_y: float) -> tuple[float, float]:
        """World point [m] at the middle of the frame.

        Along x the view follows the ego. Across, it shows the whole road when the road fits in the frame (so
        that every lane stays visible while the ego changes lanes), and follows the ego otherwise.
        """
        road = scenario.road
        if road.y_max - road.y_min <= self.height / self.scaling:
            return ego_x, 0.5 * (road.y_min + road.y_max)
        return ego_x, ego_y


# --- how objects look in every top-down drawing (the GIFs of both backends and the matplotlib figures) ---
# Props are small: drawn to scale they are dots of one colour, and a cone cannot be told from a barrier. So
# each family of categories gets its own marker shape and colour, drawn at a readable size over the footprint.

EGO_RGB = (50, 200, 0)
VEHICLE_RGB = (95, 115, 150)
"""Other vehicles: blue-grey, so that no prop colour and not the ego's green is mistaken for them."""


@dataclass(frozen=True, slots=True)
class PropStyle:
    label: str
    shape: str
    """``triangle``, ``square``, ``diamond``, ``circle`` or ``pentagon`` (matplotlib markers ^ s D o p)."""
    rgb: tuple[int, int, int]

    @property
    def marker(self) -> str:
        return {"triangle": "^", "square": "s", "diamond": "D", "circle": "o", "pentagon": "p"}[self.shape]

    @property
    def hex(self) -> str:
        return "#{:02x}{:02x}{:02x}".format(*self.rgb)


_CONE = PropStyle("cone / bollard", "triangle", (255, 127, 14))
_BARRIER = PropStyle("barrier", "square", (140, 86, 75))
_SIGN = PropStyle("warning or sign", "diamond", (255, 215, 0))
_PERSON = PropStyle("pedestrian / animal", "circle", (227, 119, 194))
_OTHER = PropStyle("other prop", "pentagon", (148, 103, 189))
_FAMILY = {
    "traffic_cone": _CONE, "bollard": _CONE,
    "barrier": _BARRIER, "construction_barrier": _BARRIER, "street_barrier": _BARRIER, "water_barrier": _BARRIER,
    "traffic_warning": _SIGN, "warning_sign": _SIGN, "warning_accident": _SIGN, "warning_construction": _SIGN,
    "traffic_sign": _SIGN, "stop_sign": _SIGN, "speed_sign": _SIGN, "traffic_light": _SIGN, "pole": _SIGN,
    "pedestrian": _PERSON, "child": _PERSON, "animal": _PERSON,
}


def prop_style(category: str) -> PropStyle:
    """The marker of a non-vehicle category (any name; unknown ones share the "other prop" style)."""
    return _FAMILY.get(category, _OTHER)


def marker_polygon(shape: str, u: float, v: float, r: float) -> list[tuple[float, float]]:
    """Corners [px] of a marker of "radius" ``r`` centred on pixel (u, v), image rows pointing down."""
    import math

    if shape == "triangle":
        angles, scale = (90, 210, 330), 1.2
    elif shape == "square":
        angles, scale = (45, 135, 225, 315), 1.1
    elif shape == "diamond":
        angles, scale = (0, 90, 180, 270), 1.25
    elif shape == "pentagon":
        angles, scale = (90, 162, 234, 306, 18), 1.05
    else:
        angles, scale = tuple(range(0, 360, 30)), 1.0
    return [(u + scale * r * math.cos(math.radians(a)), v - scale * r * math.sin(math.radians(a))) for a in angles]
