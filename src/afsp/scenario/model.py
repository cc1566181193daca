"""Scenario data: road, ego start, goal, obstacles and the planner-side perturbation (DESIGN §8).

All positions are in the world frame of DESIGN §2: x forward along the road, y to the left, lane j centred at
``y = j * lane_width`` with lane 0 the rightmost. Units are SI (m, m/s, rad).

Obstacles drive with a ``behavior`` (``constant``: keep speed and heading, the default and the meaning of every
file written before it existed; ``idm``: highway-env's Intelligent Driver Model along its lane; ``idm-mobil``: IDM
plus highway-env's MOBIL lane changes); a ``traffic`` block adds seeded vehicles (:mod:`afsp.scenario.traffic`,
``docs/traffic.md``).

Every number must be finite and inside the range of :mod:`afsp.scenario.limits` (a file with NaN, infinity or
a road of 10⁹ m is refused before anything runs). The cross-field checks (lanes, goal ahead and on the road,
obstacles on the road, grid rows) are reported together, one ``; ``-separated line.
"""

from __future__ import annotations

from enum import StrEnum
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from afsp.scenario import limits as L
from afsp.scenario.categories import ObjectKind, category_kind, is_category

CONSTANT_VELOCITY, LANE_FOLLOWING = "constant-velocity", "lane-following"
PREDICTIONS = (CONSTANT_VELOCITY, LANE_FOLLOWING)
"""How the planner predicts moving vehicles (``grid.prediction``; :mod:`afsp.planning.grid`)."""

SCHEMA_VERSION = 1


class Behavior(StrEnum):
    """How an obstacle drives (``docs/traffic.md`` lists the IDM and MOBIL parameters, highway-env's defaults)."""

    CONSTANT = "constant"
    """Keep the initial speed and heading (no reaction to anything)."""
    IDM = "idm"
    """Intelligent Driver Model along the lane it is in: speeds up to its desired speed, brakes behind whatever is
    ahead in that lane (the ego included)."""
    IDM_MOBIL = "idm-mobil"
    """IDM plus MOBIL lane changes (highway backend; the kinematic double keeps the lane, IDM only)."""

    @property
    def reactive(self) -> bool:
        return self is not Behavior.CONSTANT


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
    # allow_inf_nan=False: YAML's .nan/.inf and 1e999 are refused where they are, naming the key.
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


Size = Annotated[float, Field(gt=0, le=L.MAX_SIZE_M)]
Position = Annotated[float, Field(ge=-L.MAX_ROAD_LENGTH_M, le=L.MAX_ROAD_LENGTH_M)]
Heading = Annotated[float, Field(ge=-L.MAX_HEADING_RAD, le=L.MAX_HEADING_RAD)]
Lane = Annotated[int, Field(ge=0, lt=L.MAX_LANES)]


class Road(_Strict):
    """A straight multi-lane road starting at x = 0."""

    length: float = Field(gt=0, le=L.MAX_ROAD_LENGTH_M, description="road length [m]")
    lanes: int = Field(ge=1, le=L.MAX_LANES, description="number of lanes")
    lane_width: float = Field(3.0, ge=L.MIN_LANE_WIDTH_M, le=L.MAX_LANE_WIDTH_M, description="lane width [m]")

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

    lane: Lane
    x: Position = 0.0
    y: Position | None = Field(None, description="lateral position [m]; defaults to the lane centre")
    heading: Heading = Field(0.0, description="heading [rad], counter-clockwise from +x")
    speed: float = Field(0.0, ge=0, le=L.MAX_SPEED_MPS, description="initial speed [m/s]")
    length: Size = Field(5.0, description="vehicle length [m]")
    width: Size = Field(2.0, description="vehicle width [m]")


class Goal(_Strict):
    lane: Lane
    x: Position


class GridSpec(_Strict):
    cell_length: float = Field(3.0, ge=L.MIN_CELL_LENGTH_M, le=L.MAX_CELL_LENGTH_M,
                               description="cell length along x [m]; the cell width is the lane width")
    cell_time: float | None = Field(None, gt=0.0, le=L.MAX_CELL_TIME_S, allow_inf_nan=False,
                                    description="[s] when set, a cell is at least as long as the ego drives in this "
                                                "time at the planned speed (cells scale with speed); unset: "
                                                "cell_length at every speed")
    prediction: Literal["constant-velocity", "lane-following"] = Field(
        CONSTANT_VELOCITY, description="how the planner predicts moving vehicles: constant-velocity (along the "
                                       "heading) or lane-following (a lane change ends at the centre of the lane "
                                       "it enters)")

    def length_at(self, speed: float) -> float:
        """The cell length [m] a grid planned at ``speed`` [m/s] uses: ``max(cell_length, speed * cell_time)``
        (capped at the largest cell length), or ``cell_length`` when ``cell_time`` is unset. Never shorter than
        ``cell_length``, so a scene's row count stays within what its validation checked."""
        if self.cell_time is None:
            return self.cell_length
        return min(max(self.cell_length, speed * self.cell_time), L.MAX_CELL_LENGTH_M)


class Obstacle(_Strict):
    """An obstacle placed by ``lane`` or ``y`` and shaped as a box (``length``/``width``) or a circle (``radius``)."""

    category: str = Field(max_length=64)
    x: Position
    lane: Lane | None = None
    y: Position | None = None
    length: Size | None = None
    width: Size | None = None
    radius: Size | None = None
    heading: Heading = Field(0.0, description="heading [rad]")
    speed: float = Field(0.0, ge=-L.MAX_SPEED_MPS, le=L.MAX_SPEED_MPS, description="speed along the heading [m/s]")
    behavior: Behavior = Field(Behavior.CONSTANT, description="how it drives: constant, idm or idm-mobil")
    target_speed: float | None = Field(
        None, ge=0, le=L.MAX_SPEED_MPS,
        description="desired speed of an idm / idm-mobil vehicle [m/s]; defaults to its initial speed")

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
        if self.behavior.reactive:
            if self.kind is not ObjectKind.VEHICLE or not box:
                raise ValueError(f"behavior {self.behavior.value}: expected a vehicle category with 'length'/'width' "
                                 f"(IDM drives cars), got {self.category!r}{'' if box else ' with a radius'}")
            if self.speed < 0:
                raise ValueError(f"behavior {self.behavior.value}: expected a speed >= 0 m/s, got {self.speed:g}")
        elif self.target_speed is not None:
            raise ValueError("target_speed: only an idm or idm-mobil vehicle has a desired speed (set 'behavior')")
        return self

    @property
    def desired_speed(self) -> float:
        """The IDM's desired speed [m/s]: ``target_speed`` when given, else the initial speed."""
        return self.target_speed if self.target_speed is not None else self.speed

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

    map_shift: tuple[Annotated[float, Field(ge=-L.MAX_MAP_SHIFT_M, le=L.MAX_MAP_SHIFT_M)],
                     Annotated[float, Field(ge=-L.MAX_MAP_SHIFT_M, le=L.MAX_MAP_SHIFT_M)]] = (0.0, 0.0)
    radius_scale: float = Field(1.0, gt=0, le=L.MAX_RADIUS_SCALE)
    static_inflation: float = Field(
        0.0, ge=0, le=L.MAX_INFLATION_M,
        description="extra radius added to small static objects by the planner [m] (the paper's enlarged radius)")


Speed = Annotated[float, Field(ge=0, le=L.MAX_SPEED_MPS)]


class Traffic(_Strict):
    """Vehicles spawned per run seed (``docs/traffic.md``; :func:`afsp.scenario.traffic.spawn_traffic`).

    Exactly one of ``count`` (vehicles in all) or ``density`` (vehicles per km per lane, rounded) sets how many.
    They are placed in ``lanes`` (default: all) over the spawn region ``x`` [m] (default: the whole road, so
    behind the ego too when ``ego.x`` > 0), each at least ``min_gap / 2`` bumper to bumper from every other
    vehicle, spawned or not, and from the ego; speeds are uniform in ``speed`` [m/s].
    """

    count: int | None = Field(None, ge=1, le=L.MAX_OBSTACLES, description="vehicles to spawn")
    density: float | None = Field(None, gt=0, le=L.MAX_TRAFFIC_DENSITY, description="vehicles per km per lane")
    speed: tuple[Speed, Speed] = Field(description="[min, max] initial speed [m/s], uniform")
    lanes: tuple[Lane, ...] | None = Field(None, min_length=1, max_length=L.MAX_LANES,
                                           description="lanes to spawn in (default: every lane)")
    x: tuple[Position, Position] | None = Field(None, description="[start, end] of the spawn region [m]")
    behavior: Behavior = Field(Behavior.IDM, description="how the spawned vehicles drive")
    category: str = Field("car", max_length=64)
    length: Size = Field(5.0, description="vehicle length [m]")
    width: Size = Field(2.0, description="vehicle width [m]")
    min_gap: float = Field(10.0, ge=0, le=L.MAX_TRAFFIC_GAP_M,
                           description="spacing of the spawn slots [m]; vehicles end at least half of it apart")

    @field_validator("category")
    @classmethod
    def _vehicle_category(cls, value: str) -> str:
        if not is_category(value) or category_kind(value) is not ObjectKind.VEHICLE:
            raise ValueError(f"expected a vehicle category of afsp.scenario.categories (e.g. car, truck), "
                             f"got {value!r}")
        return value

    @field_validator("speed")
    @classmethod
    def _ordered_speeds(cls, value: tuple[float, float]) -> tuple[float, float]:
        if value[0] > value[1]:
            raise ValueError(f"expected [min, max] with min <= max, got [{value[0]:g}, {value[1]:g}]")
        return value

    @field_validator("lanes")
    @classmethod
    def _distinct_lanes(cls, value: tuple[int, ...] | None) -> tuple[int, ...] | None:
        # A lane listed twice would offer its slots twice, and two cars could take the same one.
        if value is not None and len(set(value)) != len(value):
            raise ValueError(f"expected distinct lane indices, got {list(value)}")
        return value

    @field_validator("x")
    @classmethod
    def _ordered_region(cls, value: tuple[float, float] | None) -> tuple[float, float] | None:
        if value is not None and value[0] >= value[1]:
            raise ValueError(f"expected [start, end] with start < end, got [{value[0]:g}, {value[1]:g}]")
        return value

    @model_validator(mode="after")
    def _one_amount(self) -> Traffic:
        if (self.count is None) == (self.density is None):
            raise ValueError("expected exactly one of 'count' or 'density'")
        return self


class Scenario(_Strict):
    """A complete scenario file (DESIGN §8)."""

    version: Literal[1] = SCHEMA_VERSION
    name: str = Field(min_length=1, max_length=L.MAX_NAME_CHARS)
    description: str = Field("", max_length=L.MAX_DESCRIPTION_CHARS)
    road: Road
    ego: Ego
    goal: Goal
    target_speed: float = Field(gt=0, le=L.MAX_SPEED_MPS, description="cruise speed [m/s]")
    grid: GridSpec = GridSpec()
    guide: tuple[Directive, ...] | None = None
    obstacles: tuple[Obstacle, ...] = Field((), max_length=L.MAX_OBSTACLES)
    perturbation: Perturbation = Perturbation()
    traffic: Traffic | None = None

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
        problems = self.cross_field_problems()
        if problems:
            raise ValueError("; ".join(problems))
        return self

    def cross_field_problems(self) -> list[str]:
        """Every check that needs more than one field, each as ``key: expected …, got …`` (all, not the first)."""
        road, lanes, problems = self.road, self.road.lanes, []
        if self.ego.lane >= lanes:
            problems.append(f"ego.lane: expected a lane index 0..{lanes - 1}, got {self.ego.lane}")
        if self.goal.lane >= lanes:
            problems.append(f"goal.lane: expected a lane index 0..{lanes - 1}, got {self.goal.lane}")
        if self.goal.x <= self.ego.x:
            problems.append(f"goal.x: expected a goal ahead of the start (> ego.x = {self.ego.x:g}), "
                            f"got {self.goal.x:g}")
        elif self.goal.x > road.length:
            problems.append(f"goal.x: expected a goal on the road (<= road.length = {road.length:g}), "
                            f"got {self.goal.x:g}")
        else:
            rows = (self.goal.x - self.ego.x) / self.grid.cell_length
            if rows > L.MAX_ROWS:
                problems.append(f"grid.cell_length: expected at most {L.MAX_ROWS} planner rows between ego.x and "
                                f"goal.x, got {rows:.0f} ({self.goal.x - self.ego.x:g} m at "
                                f"{self.grid.cell_length:g} m cells)")
        if self.guide is not None and not 1 <= len(self.guide) <= L.MAX_DIRECTIVES:
            problems.append(f"guide: expected 1 to {L.MAX_DIRECTIVES} directives, got {len(self.guide)}")
        for index, obstacle in enumerate(self.obstacles):
            if obstacle.lane is not None and obstacle.lane >= lanes:
                problems.append(f"obstacles[{index}].lane: expected a lane index 0..{lanes - 1}, got {obstacle.lane}")
                continue
            y = obstacle.y_world(road.lane_width)
            if not road.y_min <= y <= road.y_max:
                problems.append(f"obstacles[{index}].y: expected a position on the road "
                                f"({road.y_min:g}..{road.y_max:g} m), got {y:g}")
            if not 0.0 <= obstacle.x <= road.length:
                problems.append(f"obstacles[{index}].x: expected a position on the road (0..{road.length:g} m), "
                                f"got {obstacle.x:g}")
        if self.traffic is not None:
            from afsp.scenario.traffic import traffic_problems

            problems += traffic_problems(self)
        return problems

    @property
    def moving(self) -> bool:
        """Whether anything in the scenario moves: an obstacle with a speed or a reactive behaviour, or traffic."""
        return self.traffic is not None or any(o.speed != 0.0 or o.behavior.reactive for o in self.obstacles)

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
