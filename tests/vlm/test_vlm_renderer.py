"""The panda3d front-camera renderer draws objects where the camera model projects their boxes."""

import numpy as np
import pytest

from afsp.perception.camera import Camera
from afsp.perception.vlm.renderer import PandaRenderer, RendererUnavailable, category_colour
from afsp.scenario import CATEGORIES, Road
from afsp.scenario.state import ObjectState, VehicleState

pytest.importorskip("panda3d")

CAMERA = Camera(width=200, height=150)
ROAD = Road(length=200.0, lanes=3, lane_width=3.0)
EGO = VehicleState(5.0, 2.0, 0.08, 4.0)


@pytest.fixture(scope="module")
def renderer():
    try:
        r = PandaRenderer(CAMERA)
    except RendererUnavailable as exc:
        pytest.skip(f"no offscreen renderer here: {exc}")
    yield r
    r.close()


def _pixel_box(renderer, obj):
    background = np.asarray(renderer.render([], EGO, ROAD)).astype(int)
    frame = np.asarray(renderer.render([obj], EGO, ROAD)).astype(int)
    ys, xs = np.nonzero(np.abs(frame - background).sum(axis=2))
    assert len(xs), f"{obj.category} left no pixels"
    return xs.min(), ys.min(), xs.max() + 1, ys.max() + 1


@pytest.mark.parametrize("obj", [
    ObjectState(0, "vehicle", 17.0, 3.5, 0.3, 0.0, 4.5, 1.8),
    ObjectState(1, "truck", 30.0, 5.0, 0.0, 0.0, 8.0, 2.5),
    ObjectState(2, "traffic_cone", 13.0, 0.0, 0.0, 0.0, 0.6, 0.6, 0.3),
    ObjectState(3, "barrier", 20.0, -0.5, 0.2, 0.0, 1.0, 1.0, 0.5),
    ObjectState(4, "pedestrian", 11.0, 3.0, 0.0, 0.0, 0.6, 0.6, 0.3),
], ids=lambda o: o.category)
def test_rendered_object_pixels_line_up_with_the_projected_ground_truth_box(renderer, obj):
    truth = CAMERA.project_object(obj, EGO)
    assert truth is not None
    x1, y1, x2, y2 = _pixel_box(renderer, obj)
    tolerance = 2.0  # px: rasterisation rounding plus the round shapes inscribed in their boxes
    assert abs(x1 - truth.x1) <= tolerance and abs(x2 - truth.x2) <= tolerance
    assert abs(y1 - truth.y1) <= tolerance and abs(y2 - truth.y2) <= tolerance


def test_frames_are_deterministic_and_show_road_and_sky(renderer):
    objects = [ObjectState(0, "vehicle", 25.0, 2.0, 0.0, 0.0, 4.5, 1.8)]
    first = np.asarray(renderer.render(objects, EGO, ROAD))
    second = np.asarray(renderer.render(objects, EGO, ROAD))
    assert first.shape == (CAMERA.height, CAMERA.width, 3)
    assert np.array_equal(first, second)
    assert first[5, 100].tolist() != first[-5, 100].tolist()  # sky above, road below


def test_every_category_has_its_own_colour():
    colours = {tuple(round(c, 3) for c in category_colour(name)) for name in CATEGORIES}
    assert len(colours) == len(CATEGORIES)
