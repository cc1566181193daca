"""The re-plan trigger of predicted motion: a moving object that will be on the reference in use when the ego
gets there asks the slow layer for a new plan, once per reference."""

from __future__ import annotations

import math

import numpy as np

from afsp.experiments.metrics import run_record
from afsp.runtime import RunConfig, run_closed_loop
from afsp.runtime.config import RuntimeConfig, TriggerConfig
from afsp.runtime.switching import predicted_conflict
from afsp.scenario import ObjectState, Reference, Scenario
from afsp.stacks import BaseStack, StackConfig


def straight(speed: float = 4.0, y: float = 0.0) -> Reference:
    x = np.arange(0.0, 100.0, 0.5)
    return Reference.from_columns(x, np.full_like(x, y), 0.0, 0.0, speed, source="test")


def thing(object_id: int, x: float, y: float, speed: float, heading: float = 0.0) -> ObjectState:
    return ObjectState(object_id, "vehicle", x, y, heading, speed, 4.5, 1.8)


def test_a_car_ahead_in_the_same_direction_is_met_only_beyond_the_look_ahead():
    # Ego 4 m/s, car 40 m ahead at 2 m/s: they meet at t = 20 s, x = 80 m, past the 30 m look-ahead.
    assert predicted_conflict(straight(), [thing(0, 40.0, 0.0, 2.0)], 0.0, 30.0, 1.3) is None
    # With 90 m of look-ahead the meeting is found.
    assert predicted_conflict(straight(), [thing(0, 40.0, 0.0, 2.0)], 0.0, 90.0, 1.3) == 0


def test_an_oncoming_car_and_a_crossing_one_conflict_where_the_ego_will_be():
    # Oncoming from x = 40 at 2 m/s: 4t = 40 - 2t -> t = 6.7 s at x = 26.7 m, inside 30 m.
    assert predicted_conflict(straight(), [thing(3, 40.0, 0.0, 2.0, math.pi)], 0.0, 30.0, 1.3) == 3
    # Crossing from y = 6 at 1.2 m/s: at y = 0 when t = 5 s, where the ego is at x = 20 m.
    assert predicted_conflict(straight(), [thing(4, 20.0, 6.0, 1.2, -math.pi / 2)], 0.0, 30.0, 1.3) == 4
    # The same car crossing at x = 40 is over the lane at t = 5 s, when the ego is 20 m short of it, and gone
    # when it gets there: no conflict; nor for anything at rest (the ``blocked`` status handles those).
    assert predicted_conflict(straight(), [thing(4, 40.0, 6.0, 1.2, -math.pi / 2)], 0.0, 30.0, 1.3) is None
    assert predicted_conflict(straight(), [thing(5, 10.0, 0.0, 0.0)], 0.0, 30.0, 1.3) is None


def test_the_meeting_times_come_from_the_reference_speeds():
    # A car crossing at x = 30 from y = 9 at 3 m/s is over the lane at t = 3 s: a reference at 10 m/s puts the
    # ego there then (conflict); at 4 m/s the ego is at 12 m, and the closest they come is 10.8 m (clear). The
    # times come from the reference's speeds.
    crossing = [thing(1, 30.0, 9.0, 3.0, -math.pi / 2)]
    assert predicted_conflict(straight(4.0), crossing, 0.0, 40.0, 1.3) is None
    assert predicted_conflict(straight(10.0), crossing, 0.0, 40.0, 1.3) == 1


class Straight(BaseStack):
    """Blind to motion: the ego lane's centre at the target speed."""

    name = "straight"

    def plan(self, observation, *, job=0, sink=None):
        world = self.world
        x = np.arange(observation.ego.x - 2.0, world.goal.x + 30.0, 0.5)
        y = np.full_like(x, world.ego.lane * world.road.lane_width)
        return Reference.from_columns(x, y, 0.0, 0.0, world.target_speed, source=self.name)


def oncoming_scene() -> Scenario:
    return Scenario.model_validate({
        "name": "oncoming", "road": {"length": 120.0, "lanes": 2, "lane_width": 3.0},
        "ego": {"lane": 0, "x": 0.0, "speed": 4.0}, "goal": {"lane": 0, "x": 90.0}, "target_speed": 4.0,
        "obstacles": [{"category": "vehicle", "x": 45.0, "lane": 0, "length": 4.5, "width": 1.8, "speed": 2.0,
                       "heading": math.pi}]})


def test_the_closed_loop_re_plans_once_per_reference_for_a_predicted_conflict():
    config = RunConfig(stack=StackConfig("mpc"), simulator="kinematic", max_time=3.0)
    trace = run_closed_loop(oncoming_scene(), config, stack=Straight())
    triggers = [j["trigger"] for j in run_record(trace)["slow_jobs"]]
    # At the start the car is 45 m ahead, meeting the ego at 30 m, inside the 30 m look-ahead from x = 0 only
    # once the ego has moved on; every reference the blind stack returns runs through it again.
    assert triggers[0] == "start" and "predicted" in triggers
    assert triggers.count("predicted") <= len(triggers) - 1  # at most one per reference
    off = RunConfig(stack=StackConfig("mpc"), simulator="kinematic", max_time=3.0,
                    runtime=RuntimeConfig(triggers=TriggerConfig(on_predicted=False)))
    quiet = [j["trigger"] for j in run_record(run_closed_loop(oncoming_scene(), off, stack=Straight()))["slow_jobs"]]
    assert "predicted" not in quiet
