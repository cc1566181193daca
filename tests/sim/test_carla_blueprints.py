"""Our categories -> CARLA blueprints (no carla package needed)."""

from __future__ import annotations

import logging

import pytest
from test_carla_double import DEFAULT_LIBRARY

from afsp.scenario.categories import CATEGORIES, ObjectKind, category_kind
from afsp.sim.carla.blueprints import (
    CATEGORY_BLUEPRINTS,
    blueprint_table_markdown,
    library_entries,
    resolve_blueprint,
)

PREFIX = {ObjectKind.VEHICLE: "vehicle.", ObjectKind.STATIC: "static.prop.", ObjectKind.DYNAMIC: "walker."}


@pytest.mark.parametrize("category", CATEGORIES)
def test_every_category_maps_to_a_blueprint_of_its_kind(category: str) -> None:
    assert CATEGORY_BLUEPRINTS[category].pattern.startswith(PREFIX[category_kind(category)])


def test_exact_ids_and_attribute_choices_resolve() -> None:
    entries = library_entries(DEFAULT_LIBRARY)
    assert resolve_blueprint("traffic_cone", entries) == "static.prop.trafficcone01"
    assert resolve_blueprint("child", entries) == "walker.pedestrian.0011"
    assert resolve_blueprint("pedestrian", entries) == "walker.pedestrian.0001"


def test_a_missing_blueprint_falls_back_to_its_kind_with_a_warning(caplog: pytest.LogCaptureFixture) -> None:
    entries = library_entries(DEFAULT_LIBRARY)
    with caplog.at_level(logging.WARNING):
        assert resolve_blueprint("barrel", entries) == "static.prop.box01"
        assert resolve_blueprint("bus", entries) == "vehicle.tesla.model3"
    assert "static.prop.barrel" in caplog.text


def test_a_library_without_the_kind_or_an_unknown_category_is_an_error() -> None:
    vehicles_only = library_entries([b for b in DEFAULT_LIBRARY if b.id.startswith("vehicle.")])
    with pytest.raises(ValueError, match="no static blueprint"):
        resolve_blueprint("traffic_cone", vehicles_only)
    with pytest.raises(ValueError, match="category"):
        resolve_blueprint("spaceship", vehicles_only)


def test_the_table_has_one_row_per_category() -> None:
    rows = blueprint_table_markdown().splitlines()[2:]
    assert [row.split("|")[1].strip() for row in rows] == list(CATEGORIES)
