"""Our object categories (``afsp.scenario.categories``) as CARLA blueprints.

Each category names a blueprint choice: an exact blueprint id, or a wildcard pattern with required
attributes (CARLA's walker blueprints carry ``age`` = ``adult``/``child``). Ids are those of the CARLA
0.9.16 catalogue. Where a town's library lacks the choice (other versions, custom builds), the kind's
fallback is used and a warning logged; an unresolvable kind raises. The table, in README form, is
:func:`blueprint_table_markdown`.

CARLA has no animals, trailers as free actors, tractors, poles, tyres, bollards, hydrants or benches as
spawnable props in every version; those rows use the nearest prop of similar size and are marked
"stand-in" in the table.
"""

from __future__ import annotations

import fnmatch
import logging
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from afsp.scenario.categories import CATEGORIES, ObjectKind, category_kind

log = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class BlueprintChoice:
    """A blueprint id or ``fnmatch`` pattern, plus attributes the blueprint must have; ``stand_in`` marks a
    category that CARLA has no model of."""

    pattern: str
    attributes: tuple[tuple[str, str], ...] = ()
    stand_in: bool = False

    def matches(self, blueprint_id: str, attributes: dict[str, str]) -> bool:
        if not fnmatch.fnmatchcase(blueprint_id, self.pattern):
            return False
        return all(attributes.get(key) == value for key, value in self.attributes)


def _c(pattern: str, *attributes: tuple[str, str], stand_in: bool = False) -> BlueprintChoice:
    return BlueprintChoice(pattern, tuple(attributes), stand_in)


CATEGORY_BLUEPRINTS: dict[str, BlueprintChoice] = {
    # vehicles
    "vehicle": _c("vehicle.tesla.model3"),
    "car": _c("vehicle.tesla.model3"),
    "sedan": _c("vehicle.lincoln.mkz_2020"),
    "suv": _c("vehicle.nissan.patrol_2021"),
    "van": _c("vehicle.mercedes.sprinter"),
    "truck": _c("vehicle.carlamotors.carlacola"),
    "pickup": _c("vehicle.ford.ranger"),
    "bus": _c("vehicle.mitsubishi.fusorosa"),
    "trailer": _c("vehicle.carlamotors.european_hgv", stand_in=True),
    "ambulance": _c("vehicle.ford.ambulance"),
    "firetruck": _c("vehicle.carlamotors.firetruck"),
    "police_car": _c("vehicle.dodge.charger_police_2020"),
    "taxi": _c("vehicle.ford.crown"),
    "motorcycle": _c("vehicle.yamaha.yzf"),
    "bicycle": _c("vehicle.diamondback.century"),
    "scooter": _c("vehicle.vespa.zx125"),
    "tractor": _c("vehicle.carlamotors.carlacola", stand_in=True),
    # static props
    "traffic_cone": _c("static.prop.trafficcone01"),
    "barrier": _c("static.prop.streetbarrier"),
    "construction_barrier": _c("static.prop.constructioncone"),
    "street_barrier": _c("static.prop.streetbarrier"),
    "traffic_warning": _c("static.prop.trafficwarning"),
    "warning_sign": _c("static.prop.warningconstruction"),
    "warning_accident": _c("static.prop.warningaccident"),
    "warning_construction": _c("static.prop.warningconstruction"),
    "box": _c("static.prop.box01"),
    "trash_can": _c("static.prop.trashcan01"),
    "garbage_bag": _c("static.prop.trashbag"),
    "bin": _c("static.prop.bin"),
    "barrel": _c("static.prop.barrel"),
    "water_barrier": _c("static.prop.barrel", stand_in=True),
    "road_debris": _c("static.prop.dirtdebris01"),
    "tire": _c("static.prop.barrel", stand_in=True),
    "pole": _c("static.prop.streetsign", stand_in=True),
    "bollard": _c("static.prop.trafficcone02", stand_in=True),
    "traffic_light": _c("static.prop.streetsign", stand_in=True),
    "traffic_sign": _c("static.prop.streetsign"),
    "stop_sign": _c("static.prop.streetsign", stand_in=True),
    "speed_sign": _c("static.prop.streetsign", stand_in=True),
    "bench": _c("static.prop.bench01"),
    "mailbox": _c("static.prop.mailbox"),
    "fire_hydrant": _c("static.prop.trashcan02", stand_in=True),
    "vending_machine": _c("static.prop.vendingmachine"),
    "table": _c("static.prop.table"),
    "chair": _c("static.prop.plasticchair"),
    "plant_pot": _c("static.prop.plantpot01"),
    # dynamic
    "pedestrian": _c("walker.pedestrian.*", ("age", "adult")),
    "child": _c("walker.pedestrian.*", ("age", "child")),
    "animal": _c("walker.pedestrian.*", ("age", "child"), stand_in=True),
}
"""Category -> blueprint choice; covers every category of the vocabulary (checked by the tests)."""

KIND_FALLBACKS: dict[ObjectKind, tuple[BlueprintChoice, ...]] = {
    ObjectKind.VEHICLE: (_c("vehicle.tesla.model3"), _c("vehicle.*", ("number_of_wheels", "4"))),
    ObjectKind.STATIC: (_c("static.prop.box01"), _c("static.prop.*")),
    ObjectKind.DYNAMIC: (_c("walker.pedestrian.*"),),
}
"""What to use, in order, when a category's choice is not in the library."""

EGO_BLUEPRINT = _c("vehicle.tesla.model3")
"""The ego's blueprint: a mid-size car close to the scenario's default 5.0 m x 2.0 m."""


@dataclass(frozen=True, slots=True)
class LibraryEntry:
    """A blueprint as the resolver sees it: its id and its attribute values as strings."""

    id: str
    attributes: dict[str, str]


def library_entries(library: Iterable[Any]) -> list[LibraryEntry]:
    """``carla.BlueprintLibrary`` (or a fake) as sorted entries; attributes are read with ``str()``."""
    entries = []
    for blueprint in library:
        attributes = {}
        for attribute in blueprint:
            attributes[str(attribute.id)] = str(attribute.as_str() if hasattr(attribute, "as_str") else attribute)
        entries.append(LibraryEntry(str(blueprint.id), attributes))
    return sorted(entries, key=lambda e: e.id)


def _first(choice: BlueprintChoice, entries: Sequence[LibraryEntry]) -> str | None:
    for entry in entries:
        if choice.matches(entry.id, entry.attributes):
            return entry.id
    return None


def resolve_blueprint(category: str, entries: Sequence[LibraryEntry]) -> str:
    """The blueprint id for ``category`` in a library (sorted entries: the first match wins, so the choice
    is reproducible). Raises ``ValueError`` for an unknown category or a library without the kind."""
    if category not in CATEGORY_BLUEPRINTS:
        raise ValueError(f"category: expected one of afsp.scenario.categories, got {category!r}")
    found = _first(CATEGORY_BLUEPRINTS[category], entries)
    if found is not None:
        return found
    kind = category_kind(category)
    for fallback in KIND_FALLBACKS[kind]:
        found = _first(fallback, entries)
        if found is not None:
            log.warning("CARLA blueprint %s for %s not in this server's library; using %s",
                        CATEGORY_BLUEPRINTS[category].pattern, category, found)
            return found
    raise ValueError(f"category {category!r}: the CARLA server's blueprint library has no {kind.value} blueprint")


def blueprint_table_markdown() -> str:
    """The category -> blueprint table as markdown rows (for the README)."""
    rows = ["| category | kind | CARLA blueprint | note |", "| --- | --- | --- | --- |"]
    for category in CATEGORIES:
        choice = CATEGORY_BLUEPRINTS[category]
        attrs = ", ".join(f"{k}={v}" for k, v in choice.attributes)
        target = f"`{choice.pattern}`" + (f" ({attrs})" if attrs else "")
        rows.append(f"| {category} | {category_kind(category).value} | {target} | "
                    f"{'stand-in' if choice.stand_in else ''} |")
    return "\n".join(rows)
