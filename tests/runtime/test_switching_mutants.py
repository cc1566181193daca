"""The status rule of a cloud reference (``afsp.runtime.switching.reference_status``, rule 2 of the module
docstring) and the z ramp, on hand-made references and observations.

Written for the mutation run of issue #19 (``scripts/mutation.sh switching``): until then the status rule was
only exercised through closed-loop runs. Every expected status follows from the documented rule and the
defaults of ``SwitchingConfig`` (lost beyond 1.5 lane widths, blocked within size + ego half-width + 0.3 m of
the reference in the 30 m ahead, stale after 30 s).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from afsp.runtime import Status, SwitchingConfig
from afsp.runtime.switching import CloudReference, ZSwitch, reference_status
from afsp.scenario import ObjectState, Reference
from afsp.scenario.state import VehicleState
from afsp.stacks.observation import Observation

LANE = 3.0
HALF_WIDTH = 1.0
MOVE = 1.0  # the orchestrator's move threshold [m]


def straight(y: float = 0.0, x0: float = 0.0, x1: float = 100.0, step: float = 1.0) -> Reference:
    x = np.arange(x0, x1 + step / 2, step)
    return Reference.from_columns(x, y, 0.0, 0.0, 5.0)


def cloud(reference: Reference, objects=(), observed_at: float = 0.0) -> CloudReference:
    return CloudReference(job=1, observed_at=observed_at, ready_at=observed_at, reference=reference,
                          objects=tuple(objects), outcome=None)


def obs(x: float, y: float = 0.0, objects=(), time: float = 1.0) -> Observation:
    return Observation(time=time, step=int(round(time / 0.1)), ego=VehicleState(x, y, 0.0, 5.0),
                       objects=tuple(objects))


def cone(object_id: int, x: float, y: float, radius: float = 0.5) -> ObjectState:
    return ObjectState(object_id, "traffic_cone", x, y, 0.0, 0.0, 2 * radius, 2 * radius, radius)


def car(object_id: int, x: float, y: float, speed: float = 0.0) -> ObjectState:
    return ObjectState(object_id, "vehicle", x, y, 0.0, speed, 4.0, 3.0)  # half-diagonal 2.5 m


def status(ref: CloudReference, o: Observation, config: SwitchingConfig | None = None, followed=False) -> Status:
    return reference_status(ref, o, LANE, HALF_WIDTH, config or SwitchingConfig(), MOVE, followed)


def test_a_fresh_reference_under_the_ego_is_valid():
    assert status(cloud(straight()), obs(10.0)) is Status.VALID


def test_it_ends_only_once_the_ego_is_past_its_last_sample():
    ref = cloud(straight(x1=50.0))
    assert status(ref, obs(50.0)) is Status.VALID
    assert status(ref, obs(50.01)) is Status.ENDED
    # Ended takes precedence over everything else, even lost and stale.
    assert status(ref, obs(60.0, y=20.0, time=100.0)) is Status.ENDED


@pytest.mark.parametrize(("offset", "expected"), [(4.4, Status.VALID), (4.5, Status.VALID), (4.6, Status.LOST),
                                                  (-4.6, Status.LOST)])
def test_it_is_lost_beyond_one_and_a_half_lane_widths_from_the_reference_at_the_ego(offset, expected):
    # A sloped reference: y = 0.1 x, so at x = 40 it lies at y = 4 (not at its first or last sample).
    x = np.arange(0.0, 101.0, 2.0)
    ref = cloud(Reference.from_columns(x, 0.1 * x, math.atan(0.1), 0.0, 5.0))
    assert status(ref, obs(40.0, y=4.0 + offset)) is expected


def test_a_followed_reference_cannot_be_lost():
    ref = cloud(straight())
    assert status(ref, obs(10.0, y=9.0)) is Status.LOST
    assert status(ref, obs(10.0, y=9.0), followed=True) is Status.VALID


def test_the_lost_distance_scales_with_the_configured_lane_count():
    ref = cloud(straight())
    assert status(ref, obs(10.0, y=5.0), SwitchingConfig(max_offset_lanes=2.0)) is Status.VALID  # 5 < 6 m
    assert status(ref, obs(10.0, y=5.0)) is Status.LOST                                           # 5 > 4.5 m


def test_a_new_object_on_the_path_ahead_blocks_it_and_an_old_unmoved_one_does_not():
    on_path = cone(7, 20.0, 0.0)
    assert status(cloud(straight()), obs(10.0, objects=[on_path])) is Status.BLOCKED
    assert status(cloud(straight(), objects=[on_path]), obs(10.0, objects=[on_path])) is Status.VALID


def test_an_object_that_moved_more_than_the_threshold_blocks_it():
    before = cone(7, 20.0, 5.0)
    assert status(cloud(straight(), [before]), obs(10.0, objects=[cone(7, 20.0, 0.0)])) is Status.BLOCKED
    # Moved by 0.5 m only (below the 1 m threshold), even onto the path: still the reference's own object.
    near = cone(7, 20.0, 0.5)
    assert status(cloud(straight(), [near]), obs(10.0, objects=[cone(7, 20.0, 0.0)])) is Status.VALID


@pytest.mark.parametrize(("lateral", "expected"), [
    (0.5 + HALF_WIDTH + 0.3 - 0.01, Status.BLOCKED),  # a cone: radius + ego half-width + margin = 1.8 m
    (0.5 + HALF_WIDTH + 0.3 + 0.01, Status.VALID),
])
def test_a_circle_blocks_within_its_radius_plus_half_width_plus_margin(lateral, expected):
    assert status(cloud(straight()), obs(10.0, objects=[cone(7, 20.0, lateral)])) is expected


@pytest.mark.parametrize(("lateral", "expected"), [
    (2.5 + HALF_WIDTH + 0.3 - 0.01, Status.BLOCKED),  # a 4 x 3 m box: half its diagonal, 2.5 m, is its size
    (2.5 + HALF_WIDTH + 0.3 + 0.01, Status.VALID),
])
def test_a_box_blocks_within_half_its_diagonal_plus_half_width_plus_margin(lateral, expected):
    assert status(cloud(straight()), obs(10.0, objects=[car(7, 20.0, lateral)])) is expected


def test_the_block_margin_is_the_configured_one():
    o = obs(10.0, objects=[cone(7, 20.0, 2.5)])  # 2.5 m off: beyond 1.8 m, within 0.5 + 1 + 1.2 = 2.7 m
    assert status(cloud(straight()), o) is Status.VALID
    assert status(cloud(straight()), o, SwitchingConfig(block_margin_m=1.2)) is Status.BLOCKED


@pytest.mark.parametrize(("x", "expected"), [
    (7.5, Status.VALID),      # behind the ego (x = 10), 2.5 m from the first sample checked
    (8.5, Status.BLOCKED),    # behind the ego, but within 1.8 m of the reference at the ego
    (39.5, Status.BLOCKED),   # within the 30 m ahead (samples up to x = 40)
    (41.5, Status.BLOCKED),   # just beyond, but still within 1.8 m of the sample at x = 40
    (42.0, Status.VALID),     # 2 m from the last sample checked
])
def test_only_the_reference_in_the_lookahead_window_is_checked(x, expected):
    assert status(cloud(straight()), obs(10.0, objects=[cone(7, x, 0.0)])) is expected


def test_the_lookahead_is_the_configured_one():
    o = obs(10.0, objects=[cone(7, 50.0, 0.0)])
    assert status(cloud(straight()), o) is Status.VALID
    assert status(cloud(straight()), o, SwitchingConfig(lookahead_m=45.0)) is Status.BLOCKED


def test_no_sample_ahead_within_the_lookahead_means_not_blocked():
    # Samples 50 m apart: none lies in [10, 40], so there is nothing ahead to check (and no crash).
    ref = cloud(Reference.from_columns([0.0, 50.0, 100.0], 0.0, 0.0, 0.0, 5.0))
    assert status(ref, obs(10.0, objects=[cone(7, 20.0, 0.0)])) is Status.VALID


def test_a_second_object_blocks_even_when_the_first_new_one_does_not():
    far, near = cone(7, 20.0, 9.0), cone(8, 25.0, 0.0)
    assert status(cloud(straight()), obs(10.0, objects=[far, near])) is Status.BLOCKED
    assert status(cloud(straight()), obs(10.0, objects=[far])) is Status.VALID


def test_a_moving_object_is_predicted_at_constant_velocity_from_the_observation():
    # Seen at x = 20 driving at 2 m/s along x; 5 s later it is at x = 30 as predicted: not changed, not blocking.
    before = car(3, 20.0, 0.0, speed=2.0)
    now = car(3, 30.0, 0.0, speed=2.0)
    assert status(cloud(straight(), [before], observed_at=0.0), obs(10.0, objects=[now], time=5.0)) is Status.VALID


@pytest.mark.parametrize(("age", "expected"), [(29.9, Status.VALID), (30.0, Status.VALID), (30.1, Status.STALE)])
def test_it_goes_stale_once_its_observation_is_older_than_the_maximum_age(age, expected):
    assert status(cloud(straight(), observed_at=2.0), obs(10.0, time=2.0 + age)) is expected


def test_blocked_takes_precedence_over_stale_and_lost_over_blocked():
    blocker = cone(7, 20.0, 0.0)
    assert status(cloud(straight()), obs(10.0, objects=[blocker], time=40.0)) is Status.BLOCKED
    assert status(cloud(straight()), obs(10.0, y=9.0, objects=[blocker])) is Status.LOST


def test_the_maximum_age_is_the_configured_one():
    o = obs(10.0, time=12.0)
    assert status(cloud(straight()), o) is Status.VALID
    assert status(cloud(straight()), o, SwitchingConfig(max_age_s=10.0)) is Status.STALE


def test_the_age_counts_from_the_observation_not_the_ready_time():
    ref = CloudReference(job=1, observed_at=0.0, ready_at=25.0, reference=straight(), objects=(), outcome=None)
    assert ref.age(31.0) == 31.0
    assert status(ref, obs(10.0, time=31.0)) is Status.STALE


def test_z_is_zero_at_the_first_step_unless_the_reference_is_valid_then():
    for first in (Status.STALE, Status.BLOCKED, None):
        assert ZSwitch(SwitchingConfig(), 0.1).update(first) == 0.0


def test_z_ramps_down_over_the_blend_out_window_when_stale_and_stops_at_zero():
    z = ZSwitch(SwitchingConfig(blend_out_s=0.4), 0.1)
    assert z.update(Status.VALID) == 1.0
    ramp = [z.update(Status.STALE) for _ in range(5)]
    assert ramp[:3] == pytest.approx([0.75, 0.5, 0.25]) and ramp[3:] == [0.0, 0.0]


def test_z_ramps_up_over_the_blend_in_window_and_holds_at_one():
    z = ZSwitch(SwitchingConfig(blend_in_s=0.4), 0.1)
    assert z.update(None) == 0.0
    ramp = [z.update(Status.VALID) for _ in range(5)]
    assert ramp[:3] == pytest.approx([0.25, 0.5, 0.75]) and ramp[3:] == [1.0, 1.0]


@pytest.mark.parametrize("status_", [Status.LOST, Status.ENDED, Status.STALLED, Status.BLOCKED])
def test_z_drops_to_zero_at_once_for_every_fallback_status(status_):
    z = ZSwitch(SwitchingConfig(), 0.1)
    z.update(Status.VALID)
    assert z.update(status_) == 0.0 and z.z == 0.0


def test_blocking_is_measured_from_the_reference_where_it_lies():
    # A reference along y = 3: a cone on it blocks, its mirror image at y = -3 (6 m off) does not.
    ref = cloud(straight(y=3.0))
    assert status(ref, obs(10.0, y=3.0, objects=[cone(7, 20.0, 3.0)])) is Status.BLOCKED
    assert status(ref, obs(10.0, y=3.0, objects=[cone(7, 20.0, -3.0)])) is Status.VALID


def test_a_reference_is_taken_as_not_yet_followed_unless_said_otherwise():
    ref = cloud(straight())
    far = obs(10.0, y=9.0)
    assert reference_status(ref, far, LANE, HALF_WIDTH, SwitchingConfig(), MOVE) is Status.LOST
