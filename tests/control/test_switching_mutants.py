"""Reference blending s* = (1 - z) tau_local + z tau_cloud and the lane-keeping reference: closed-form cases.

Written for the mutation run of issue #19 (``scripts/mutation.sh blend``). The earlier tests blend a flat lane
with a lane change, so the local reference's slope and curvature were zero and any weight on them went unseen.
Here both references are parabolas y = a x^2 + b x + c sampled with their exact heading atan(y') and curvature
y'' / (1 + y'^2)^1.5: the blend of two such graphs is the parabola with blended coefficients, whose heading and
curvature are known in closed form.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from afsp.control import blend_references, lane_keeping_reference
from afsp.control.switching import BEHIND
from afsp.scenario import Reference
from afsp.scenario.state import VehicleState


def parabola(a: float, b: float, c: float, x: np.ndarray, speed) -> Reference:
    slope = 2 * a * x + b
    return Reference.from_columns(x, a * x**2 + b * x + c, np.arctan(slope), 2 * a / (1 + slope**2) ** 1.5, speed,
                                  source="test")


@pytest.mark.parametrize("z", [0.25, 0.5, 0.8])
def test_the_blend_of_two_parabolas_is_the_parabola_of_the_blended_coefficients(z):
    x = np.linspace(0.0, 40.0, 161)
    local = parabola(0.01, 0.1, 0.0, x, 4.0 + 0.05 * x)
    cloud = parabola(-0.02, -0.2, 3.0, x, 6.0 - 0.02 * x)
    out = blend_references(local, cloud, z)
    a, b, c = (1 - z) * 0.01 + z * -0.02, (1 - z) * 0.1 + z * -0.2, z * 3.0
    slope = 2 * a * out.x + b
    np.testing.assert_allclose(out.y, a * out.x**2 + b * out.x + c, atol=1e-3)  # linear interpolation of x^2
    np.testing.assert_allclose(out.heading, np.arctan(slope), atol=1e-9)
    np.testing.assert_allclose(out.curvature, 2 * a / (1 + slope**2) ** 1.5, atol=1e-9)
    np.testing.assert_allclose(out.speed, (1 - z) * (4.0 + 0.05 * out.x) + z * (6.0 - 0.02 * out.x), atol=1e-9)
    assert out.source == "blend"


def test_the_blend_covers_the_overlap_at_the_finer_spacing():
    local = parabola(0.0, 0.0, 0.0, np.arange(-2.0, 30.01, 0.5), 4.0)     # x in [-2, 30], every 0.5 m
    cloud = parabola(0.0, 0.0, 3.0, np.arange(5.0, 60.01, 0.25), 4.0)     # x in [5, 60], every 0.25 m
    out = blend_references(local, cloud, 0.5)
    assert out.x[0] == 5.0 and out.x[-1] == 30.0
    assert len(out) == 101 and np.allclose(np.diff(out.x), 0.25)  # 25 m every 0.25 m
    # the same with the roles of the two references exchanged
    swapped = blend_references(cloud, local, 0.5)
    assert swapped.x[0] == 5.0 and swapped.x[-1] == 30.0 and len(swapped) == 101


def test_the_spacing_rounds_up_to_cover_the_overlap():
    local = parabola(0.0, 0.0, 0.0, np.arange(0.0, 10.01, 1.0), 4.0)
    cloud = parabola(0.0, 0.0, 3.0, np.arange(0.3, 20.01, 1.0), 4.0)
    out = blend_references(local, cloud, 0.5)
    # 9.7 m at a spacing of at most 1 m: ceil(9.7) + 1 = 11 samples, evenly 0.97 m apart
    assert out.x[0] == pytest.approx(0.3) and out.x[-1] == 10.0 and len(out) == 11


def test_a_tiny_overlap_still_gives_two_samples():
    local = parabola(0.0, 0.0, 0.0, np.array([0.0, 10.0]), 4.0)
    cloud = parabola(0.0, 0.0, 2.0, np.array([9.9, 20.0]), 4.0)
    out = blend_references(local, cloud, 0.5)
    np.testing.assert_allclose(out.x, [9.9, 10.0])
    np.testing.assert_allclose(out.y, 1.0)


def test_references_that_only_touch_do_not_overlap():
    local = parabola(0.0, 0.0, 0.0, np.array([0.0, 10.0]), 4.0)
    cloud = parabola(0.0, 0.0, 2.0, np.array([10.0, 20.0]), 4.0)
    with pytest.raises(ValueError, match="^blend_references: the local and cloud references do not overlap in x$"):
        blend_references(local, cloud, 0.5)


@pytest.mark.parametrize("z", [-0.01, 1.01, math.nan, math.inf, "0.5", None])
def test_a_weight_outside_the_unit_interval_is_refused_with_its_value(z):
    ref = parabola(0.0, 0.0, 0.0, np.arange(0.0, 10.0), 4.0)
    with pytest.raises(ValueError) as error:
        blend_references(ref, ref, z)
    assert str(error.value) == f"blend_references.z: expected a number in [0, 1], got {z!r}"


def test_an_integer_weight_is_a_number():
    local = parabola(0.0, 0.0, 0.0, np.arange(0.0, 10.0), 4.0)
    cloud = parabola(0.0, 0.0, 2.0, np.arange(0.0, 10.0), 4.0)
    assert blend_references(local, cloud, 0) is local and blend_references(local, cloud, 1) is cloud


@pytest.mark.parametrize("which", ["local", "cloud"])
def test_a_reference_with_repeated_x_is_refused_naming_it(which):
    good = parabola(0.0, 0.0, 0.0, np.arange(0.0, 10.0), 4.0)
    bad = parabola(0.0, 0.0, 0.0, np.array([0.0, 1.0, 1.0, 2.0]), 4.0)
    args = (bad, good) if which == "local" else (good, bad)
    with pytest.raises(ValueError) as error:
        blend_references(*args, 0.5)
    assert str(error.value) == (f"blend_references.{which}: expected x strictly increasing (a path along the road)")


@pytest.mark.parametrize("which", ["local", "cloud"])
def test_a_reference_of_the_wrong_type_is_refused_naming_it(which):
    good = parabola(0.0, 0.0, 0.0, np.arange(0.0, 10.0), 4.0)
    args = (good.as_array(), good) if which == "local" else (good, good.as_array())
    with pytest.raises(TypeError) as error:
        blend_references(*args, 0.5)
    assert str(error.value) == f"blend_references.{which}: expected an afsp.scenario.Reference, got ndarray"


@pytest.mark.parametrize(("length", "spacing"), [(40.0, 0.5), (40.2, 0.5), (10.0, 3.0), (0.1, 1.0)])
def test_lane_keeping_starts_behind_the_ego_and_reaches_at_least_the_length_ahead(length, spacing):
    ego = VehicleState(7.0, 1.0, 0.2, 3.0)
    ref = lane_keeping_reference(ego, lane_y=3.0, speed=0.0, length=length, spacing=spacing)
    assert BEHIND == 2.0 and ref.x[0] == pytest.approx(7.0 - 2.0)
    np.testing.assert_allclose(np.diff(ref.x), spacing)
    # the fewest samples that reach `length` ahead: the last is less than one spacing beyond it
    assert length <= ref.x[-1] - 7.0 + 1e-9 < length + spacing
    np.testing.assert_allclose(ref.speed, 0.0)


@pytest.mark.parametrize("kwargs", [{"length": -1.0}, {"length": math.inf}, {"spacing": 0.0},
                                    {"spacing": math.nan}, {"length": math.nan}])
def test_lane_keeping_refuses_a_bad_length_or_spacing(kwargs):
    with pytest.raises(ValueError) as error:
        lane_keeping_reference(VehicleState(0, 0, 0, 0), 0.0, 4.0, **kwargs)
    assert str(error.value) == "lane_keeping_reference: expected positive finite length and spacing (m)"


@pytest.mark.parametrize("speed", [-0.1, math.inf, math.nan])
def test_lane_keeping_refuses_a_bad_speed(speed):
    with pytest.raises(ValueError) as error:
        lane_keeping_reference(VehicleState(0, 0, 0, 0), 0.0, speed)
    assert str(error.value) == "lane_keeping_reference.speed: expected a finite speed >= 0 (m/s)"


def test_lane_keeping_defaults_to_40_m_ahead_every_half_metre():
    ref = lane_keeping_reference(VehicleState(1.0, 0.0, 0.0, 2.0), lane_y=0.0, speed=2.0)
    assert len(ref) == 85 and ref.x[0] == pytest.approx(-1.0) and ref.x[-1] == pytest.approx(41.0)  # 42 m / 0.5
