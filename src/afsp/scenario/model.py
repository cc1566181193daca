"""Scenario data: road, ego start, goal, obstacles and the planner-side perturbation (DESIGN §8).

All positions are in the world frame of DESIGN §2: x forward along the road, y to the left, lane j centred at
``y = j * lane_width`` with lane 0 the rightmost. Units are SI (m, m/s, rad).
"""

from __future__ import annotations

from enum import StrEnum
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from afsp.scenario.categories import ObjectKind, category_kind, is_category

SCHEMA_VERSION = 1


class Directive(StrEnum):
    """A symbolic lateral directive: LEFT is towards +y (higher lane index), RIGHT towards -y."""

    LEFT = "left"
    KEEP = "keep"
    RIGHT = "right"

    @classmethod
    def parse(cls, text: str) -> Directive:
        try:
            return cls(text.strip().lower())
        except ValueError:
            raise ValueError(f"expected one of left, keep, right, got {text!r}") from None


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


PositiveFloat = Annotated[float, Field(gt=0)]
NonNegativeFloat = Annotated[float, Field(ge=0)]


class Road(_Strict):
    """A straight multi-lane road starting at x = 0."""

    length: PositiveFloat = Field(description="road length [m]")
    lanes: Annotated[int, Field(ge=1, le=12)] = Field(description="number of lanes")
    lane_width: PositiveFloat = Field(3.0, description="lane width [m]")

    def lane_center(self, lane: int) -> float:
        """Lateral position of a lane centre [m]."""
        return lane * self.lane_width

    @property
    def y_min(self) -> float:
        """Right road edge [m]."""
        return -0.5 * self.lane_width

    @property
    def y_max(self) -> float:
        """Left road edge [m]."""
        return (self.lanes - 0.5) * self.lane_width


class Ego(_Strict):
    """The ego vehicle's start. Default size matches highway-env's vehicle (5.0 m x 2.0 m)."""

    lane: Annotated[int, Field(ge=0)]
    x: float = 0.0
    y: float | None = Field(None, description="lateral position [m]; defaults to the lane centre")
    heading: float = Field(0.0, description="heading [rad], counter-clockwise from +x")
    speed: NonNegativeFloat = Field(0.0, description="initial speed [m/s]")
    length: PositiveFloat = Field(5.0, description="vehicle length [m]")
    width: PositiveFloat = Field(2.0, description="vehicle width [m]")


class Goal(_Strict):
    lane: Annotated[int, Field(ge=0)]
    x: float


class GridSpec(_Strict):
    cell_length: PositiveFloat = Field(3.0, description="cell length along x [m]; the cell width is the lane width")


class Obstacle(_Strict):
    """An obstacle placed by ``lane`` or ``y`` and shaped as a box (``length``/``width``) or a circle (``radius``)."""

    category: str
    x: float
    lane: Annotated[int, Field(ge=0)] | None = None
    y: float | None = None
    length: PositiveFloat | None = None
    width: PositiveFloat | None = None
    radius: PositiveFloat | None = None
    heading: float = Field(0.0, description="heading [rad]")
    speed: float = Field(0.0, description="speed along the heading [m/s]")

    @field_validator("category")
    @classmethod
    def _known_category(cls, value: str) -> str:
        if not is_category(value):
            raise ValueError(f"expected a category of afsp.scenario.categories (e.g. vehicle, traffic_cone), "
                             f"got {value!r}")
        return value

    @model_validator(mode="after")
    def _placed_and_shaped(self) -> Obstacle:
        if (self.lane is None) == (self.y is None):
            raise ValueError("expected exactly one of 'lane' or 'y' to place the obstacle")
        box = self.length is not None or self.width is not None
        if box and self.radius is not None:
            raise ValueError("expected either 'length'/'width' (a box) or 'radius' (a circle), not both")
        if box and (self.length is None or self.width is None):
            raise ValueError("a box obstacle needs both 'length' and 'width'")
        if not box and self.radius is None:
            raise ValueError("expected 'length' and 'width' (a box) or 'radius' (a circle)")
        return self

    @property
    def kind(self) -> ObjectKind:
        return category_kind(self.category)

    @property
    def is_box(self) -> bool:
        return self.radius is None

    def y_world(self, lane_width: float) -> float:
        """Lateral position of the obstacle centre [m]."""
        return self.y if self.y is not None else self.lane * lane_width  # type: ignore[operator]

    def half_extents(self) -> tuple[float, float]:
        """Half length and half width of the footprint [m] (a circle's bounding square)."""
        if self.is_box:
            return 0.5 * self.length, 0.5 * self.width  # type: ignore[operator]
        return self.radius, self.radius  # type: ignore[return-value]


class Perturbation(_Strict):
    """What the planner believes differs from the world: its map is shifted and obstacle radii are scaled.

    ``map_shift`` is ``[dx, dy]`` in metres (x forward, y left); it moves the planner's grid, start and goal
    relative to the obstacles, which stay where they are in the world.
    """

    map_shift: tuple[float, float] = (0.0, 0.0)
    radius_scale: PositiveFloat = 1.0
    static_inflation: NonNegativeFloat = Field(
        0.0, description="extra radius added to small static objects by the planner [m] (the paper's enlarged radius)")


class Scenario(_Strict):
    """A complete scenario file (DESIGN §8)."""

    version: Literal[1] = SCHEMA_VERSION
    name: str
    description: str = ""
    road: Road
    ego: Ego
    goal: Goal
    target_speed: PositiveFloat = Field(description="cruise speed [m/s]")
    grid: GridSpec = GridSpec()
    guide: tuple[Directive, ...] | None = None
    obstacles: tuple[Obstacle, ...] = ()
    perturbation: Perturbation = Perturbation()

    @field_validator("guide", mode="before")
    @classmethod
    def _parse_guide(cls, value: object) -> object:
        if isinstance(value, str):
            value = [part for part in value.split(",") if part.strip()]
        if isinstance(value, list | tuple):
            return tuple(Directive.parse(str(v)) if not isinstance(v, Directive) else v for v in value)
        return value

    @model_validator(mode="after")
    def _consistent(self) -> Scenario:
        lanes = self.road.lanes
        if self.ego.lane >= lanes:
            raise ValueError(f"ego.lane: expected a lane index 0..{lanes - 1}, got {self.ego.lane}")
        if self.goal.lane >= lanes:
            raise ValueError(f"goal.lane: expected a lane index 0..{lanes - 1}, got {self.goal.lane}")
        if self.goal.x <= self.ego.x:
            raise ValueError(f"goal.x: expected a goal ahead of the start (> ego.x = {self.ego.x}), got {self.goal.x}")
        if self.goal.x > self.road.length:
            raise ValueError(f"goal.x: expected a goal on the road (<= road.length = {self.road.length}), "
                             f"got {self.goal.x}")
        if self.guide is not None and not 1 <= len(self.guide) <= 10:
            raise ValueError("guide: expected 1 to 10 directives")
        for index, obstacle in enumerate(self.obstacles):
            if obstacle.lane is not None and obstacle.lane >= lanes:
                raise ValueError(f"obstacles[{index}].lane: expected a lane index 0..{lanes - 1}, got {obstacle.lane}")
            y = obstacle.y_world(self.road.lane_width)
            if not self.road.y_min <= y <= self.road.y_max:
                raise ValueError(f"obstacles[{index}].y: expected a position on the road "
                                 f"({self.road.y_min:g}..{self.road.y_max:g} m), got {y:g}")
            if not 0.0 <= obstacle.x <= self.road.length:
                raise ValueError(f"obstacles[{index}].x: expected a position on the road (0..{self.road.length:g} m), "
                                 f"got {obstacle.x:g}")
        return self

    @property
    def ego_y(self) -> float:
        return self.ego.y if self.ego.y is not None else self.road.lane_center(self.ego.lane)

    @property
    def route_y(self) -> float:
        """Centre of the goal lane [m]: the lateral route of the planner's deviation cost."""
        return self.road.lane_center(self.goal.lane)

    @property
    def start_lane_y(self) -> float:
        """Centre of the start lane [m]: the reference of the closed-loop lateral metrics (DESIGN §6)."""
        return self.road.lane_center(self.ego.lane)

    def with_changes(self, **changes: object) -> Scenario:
        """A validated copy with top-level fields replaced."""
        data = self.model_dump()
        data.update({k: (v.model_dump() if isinstance(v, BaseModel) else v) for k, v in changes.items()})
        return Scenario.model_validate(data)
