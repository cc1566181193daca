"""Reference switching: the lane-keeping reference and s* = (1 - z) tau_local + z tau_cloud."""

import math

import numpy as np
import pytest

from afsp.control import blend_references, lane_change_reference, lane_keeping_reference
from afsp.scenario import Reference
from afsp.scenario.state import VehicleState


def test_lane_keeping_reference_is_the_lane_centre_from_behind_the_ego():
    ref = lane_keeping_reference(VehicleState(10.3, 0.4, 0.1, 3.0), lane_y=3.0, speed=4.2, length=40.0,
                                 spacing=0.5)
    assert ref.source == "lane" and ref.observed_at is None
    assert ref.x[0] < 10.3 and ref.x[-1] >= 10.3 + 40.0
    np.testing.assert_allclose(np.diff(ref.x), 0.5)
    np.testing.assert_allclose(ref.y, 3.0)
    np.testing.assert_allclose(np.column_stack([ref.heading, ref.curvature]), 0.0)
    np.testing.assert_allclose(ref.speed, 4.2)


@pytest.mark.parametrize("kwargs", [{"length": 0.0}, {"spacing": -1.0}, {"speed": float("nan")}])
def test_lane_keeping_reference_rejects_bad_arguments(kwargs):
    args = {"lane_y": 0.0, "speed": 4.2, **kwargs}
    with pytest.raises(ValueError, match="lane_keeping_reference"):
        lane_keeping_reference(VehicleState(0, 0, 0, 0), **args)


def test_blend_endpoints_return_the_inputs():
    local = lane_keeping_reference(VehicleState(0, 0, 0, 0), 0.0, 4.2)
    cloud = lane_change_reference(0.0, 3.0, 5.0, 20.0, 3.0, x_min=-5.0, x_max=60.0)
    assert blend_references(local, cloud, 0.0) is local
    assert blend_references(local, cloud, 1.0) is cloud
    assert blend_references(local, cloud.stamped(observed_at=2.5), 0.5).observed_at == 2.5


def test_half_blend_of_two_lanes_is_the_line_between_them():
    ego = VehicleState(0, 0, 0, 0)
    mid = blend_references(lane_keeping_reference(ego, 0.0, 4.0), lane_keeping_reference(ego, 3.0, 2.0), 0.5)
    np.testing.assert_allclose(mid.y, 1.5)
    np.testing.assert_allclose(np.column_stack([mid.heading, mid.curvature]), 0.0, atol=1e-12)
    np.testing.assert_allclose(mid.speed, 3.0)


def test_blend_heading_and_curvature_are_those_of_the_blended_path():
    local = lane_keeping_reference(VehicleState(0, 0, 0, 0), 0.0, 4.2, length=60.0, spacing=0.1)
    cloud = lane_change_reference(0.0, 3.0, 5.0, 20.0, 4.2, x_min=-5.0, x_max=60.0, spacing=0.1)
    z = 0.3
    out = blend_references(local, cloud, z)
    x, y = out.x, out.y
    assert np.all(np.diff(x) > 0) and x[0] == pytest.approx(-2.0) and x[-1] == pytest.approx(60.0)
    np.testing.assert_allclose(np.interp(40.0, x, y), 0.9, atol=1e-6)  # 0.3 of the 3 m change
    dydx = np.gradient(y, x)
    np.testing.assert_allclose(out.heading[5:-5], np.arctan(dydx[5:-5]), atol=2e-3)
    kappa_num = np.gradient(dydx, x) / (1 + dydx**2) ** 1.5
    np.testing.assert_allclose(out.curvature[5:-5], kappa_num[5:-5], atol=3e-3)
    # the peak slope of the blended path is z times the cloud's (the local path is flat)
    assert math.tan(out.heading.max()) == pytest.approx(z * math.tan(cloud.heading.max()), rel=1e-3)


def test_blend_rejects_bad_inputs():
    ref = lane_keeping_reference(VehicleState(0, 0, 0, 0), 0.0, 4.2)
    with pytest.raises(ValueError, match="z"):
        blend_references(ref, ref, 1.5)
    with pytest.raises(ValueError, match="cloud"):
        blend_references(ref, Reference(ref.as_array()[::-1]), 0.5)
    with pytest.raises(TypeError, match="Reference"):
        blend_references(ref, ref.as_array(), 0.5)
    far = Reference(ref.as_array() + [1000.0, 0.0, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="overlap"):
        blend_references(ref, far, 0.5)
