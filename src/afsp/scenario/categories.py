"""The fixed object vocabulary shared by scenarios, perception and decision.

The paper's detector distinguishes 49 CARLA classes. We keep a documented list of the same size, grouped by
kind: ``vehicle`` objects are boxes that may move; ``static`` objects are small props modelled as circles
whose planner radius is enlarged; ``dynamic`` props (pedestrians, animals) are circles that may move.
"""

from __future__ import annotations

from enum import StrEnum


class ObjectKind(StrEnum):
    VEHICLE = "vehicle"
    STATIC = "static"
    DYNAMIC = "dynamic"


VEHICLE_CATEGORIES: tuple[str, ...] = (
    "vehicle", "car", "sedan", "suv", "van", "truck", "pickup", "bus", "trailer", "ambulance",
    "firetruck", "police_car", "taxi", "motorcycle", "bicycle", "scooter", "tractor",
)

STATIC_CATEGORIES: tuple[str, ...] = (
    "traffic_cone", "barrier", "construction_barrier", "street_barrier", "traffic_warning", "warning_sign",
    "warning_accident", "warning_construction", "box", "trash_can", "garbage_bag", "bin", "barrel",
    "water_barrier", "road_debris", "tire", "pole", "bollard", "traffic_light", "traffic_sign", "stop_sign",
    "speed_sign", "bench", "mailbox", "fire_hydrant", "vending_machine", "table", "chair", "plant_pot",
)

DYNAMIC_CATEGORIES: tuple[str, ...] = ("pedestrian", "child", "animal")

CATEGORIES: tuple[str, ...] = VEHICLE_CATEGORIES + STATIC_CATEGORIES + DYNAMIC_CATEGORIES

_KIND = (
    {c: ObjectKind.VEHICLE for c in VEHICLE_CATEGORIES}
    | {c: ObjectKind.STATIC for c in STATIC_CATEGORIES}
    | {c: ObjectKind.DYNAMIC for c in DYNAMIC_CATEGORIES}
)


def category_kind(category: str) -> ObjectKind:
    """Kind of a category of the vocabulary; raises ``KeyError`` for an unknown one."""
    return _KIND[category]


def is_category(name: str) -> bool:
    return name in _KIND
