"""Camera projection, visibility and the oracle detector's noise model."""

from __future__ import annotations

import math

import numpy as np
import pytest

from afsp.perception import Camera, NoiseModel, OracleDetector, ego_from_scenario, objects_from_scenario
from afsp.perception.render import jpeg_bytes, render_frame
from afsp.scenario import load_scenario
from afsp.scenario.categories import VEHICLE_CATEGORIES
from afsp.scenario.state import ObjectState, VehicleState

EGO = VehicleState(0.0, 0.0, 0.0, 0.0)


def car(x: float, y: float, object_id: int = 0, category: str = "vehicle") -> ObjectState:
    return ObjectState(object_id, category, x, y, 0.0, 0.0, 4.5, 1.8)


def test_default_camera_is_carla_like():
    camera = Camera()
    assert (camera.width, camera.height, camera.fov_deg, camera.mount_z) == (800, 600, 90.0, 1.5)
    assert camera.fx == pytest.approx(400.0)  # (800 / 2) / tan(45°)
    np.testing.assert_allclose(camera.intrinsics(), [[400, 0, 400], [0, 400, 300], [0, 0, 1]])


def test_points_project_through_the_pinhole():
    camera = Camera()
    ahead = camera.project(camera.ego_to_camera(np.array([[10.0, 0.0, 1.5]])))
    np.testing.assert_allclose(ahead, [[400.0, 300.0]])
    left_edge = camera.project(camera.ego_to_camera(np.array([[10.0, 10.0, 1.5]])))
    np.testing.assert_allclose(left_edge, [[0.0, 300.0]], atol=1e-9)
    ground = camera.project(camera.ego_to_camera(np.array([[10.0, 0.0, 0.0]])))
    np.testing.assert_allclose(ground, [[400.0, 360.0]])  # v = 300 + 400 * 1.5 / 10


def test_box_of_a_car_ahead_matches_the_hand_computed_projection():
    box = Camera().project_object(car(20.0, 0.0), EGO)
    # Nearest face at x = 17.75 m, half width 0.9 m, roof at the camera height, bottom 1.5 m below it.
    assert box.x1 == pytest.approx(400 - 400 * 0.9 / 17.75)
    assert box.x2 == pytest.approx(400 + 400 * 0.9 / 17.75)
    assert box.y1 == pytest.approx(300.0)
    assert box.y2 == pytest.approx(300 + 400 * 1.5 / 17.75)
    assert box.normalised(800, 600) == (475, 500, 525, 556)


def test_objects_partly_behind_the_camera_are_clipped_not_dropped():
    box = Camera().project_object(car(1.0, 0.0), EGO)
    assert box is not None
    assert box.y2 == 600.0  # runs off the bottom of the image


def test_visibility_by_field_of_view_and_range():
    detector = OracleDetector(noise=NoiseModel.none())
    objects = [car(20.0, 0.0, 0), car(-20.0, 0.0, 1), car(5.0, 30.0, 2), car(150.0, 0.0, 3), car(60.0, -20.0, 4)]
    graph = detector.detect(objects, EGO)
    seen = sorted(n.distance for n in graph.nodes)
    assert seen == [20.0, round(math.hypot(60, 20), 1)]
    assert [n.orientation for n in graph.nodes] == [0.0, -18.5]  # atan2(-20, 60) = -18.43°


def test_noise_free_detection_is_the_quantised_transform():
    ego = VehicleState(5.0, 3.0, math.radians(10.0), 4.0)
    obj = car(30.0, 9.0)
    node = OracleDetector(noise=NoiseModel.none()).detect([obj], ego).nodes[0]
    dx, dy = 25.0, 6.0
    forward = math.cos(math.radians(10)) * dx + math.sin(math.radians(10)) * dy
    left = -math.sin(math.radians(10)) * dx + math.cos(math.radians(10)) * dy
    assert node.distance == round(math.hypot(dx, dy), 1)
    assert node.orientation == round(math.degrees(math.atan2(left, forward)) * 2) / 2


def test_seeded_noise_is_reproducible_and_matches_the_papers_mean_errors():
    objects = [car(30.0, 0.5 * k - 5.0, k) for k in range(20)]
    first = OracleDetector(seed=7).detect(objects, EGO)
    assert first == OracleDetector(seed=7).detect(objects, EGO)
    assert first != OracleDetector(seed=8).detect(objects, EGO)
    exact = {n.box: n for n in OracleDetector(noise=NoiseModel.none()).detect(objects, EGO).nodes}
    detector = OracleDetector(noise=NoiseModel(orientation_mae=0.0), seed=1)
    errors = []
    for _ in range(100):
        for node in detector.detect(objects, EGO).nodes:
            errors.append(node.distance - exact[node.box].distance)
    # Table I: 0.41 m mean absolute distance error (quantisation adds a little).
    assert np.mean(np.abs(errors)) == pytest.approx(0.41, abs=0.04)
    assert abs(np.mean(errors)) < 0.05


def test_category_confusion_stays_within_the_kind_and_misses_drop_objects():
    objects = [car(20.0 + 3 * k, 0.0, k, "car") for k in range(10)]
    confused = OracleDetector(noise=NoiseModel(0.0, 0.0, 1.0, 0.0)).detect(objects, EGO)
    assert all(n.category != "car" and n.category in VEHICLE_CATEGORIES for n in confused.nodes)
    missed = OracleDetector(noise=NoiseModel(0.0, 0.0, 0.0, 1.0)).detect(objects, EGO)
    assert missed.nodes == ()


def test_objects_from_scenario_follow_the_yaml():
    scenario = load_scenario("paper-s1")
    objects = objects_from_scenario(scenario)
    assert len(objects) == len(scenario.obstacles)
    first = scenario.obstacles[0]
    assert (objects[0].x, objects[0].y, objects[0].category) == (first.x, first.y_world(3.0), first.category)
    cone = next(o for o in objects if o.category == "traffic_cone")
    assert cone.radius is not None and cone.length == 2 * cone.radius
    ego = ego_from_scenario(scenario)
    assert (ego.x, ego.y) == (scenario.ego.x, scenario.ego_y)


def test_rendered_frame_is_an_800_by_600_jpeg():
    scenario = load_scenario("paper-s1")
    image = render_frame(objects_from_scenario(scenario), ego_from_scenario(scenario), scenario.road)
    assert image.size == (800, 600)
    data = jpeg_bytes(image)
    assert data[:2] == b"\xff\xd8" and len(data) > 5000
    pixels = np.asarray(image)
    assert (np.abs(pixels.astype(int) - [47, 95, 179]).sum(axis=2) < 40).any()  # a vehicle is drawn
