"""A stack of the user's own, named ``module:ClassName``: a lane-change planner that is not A*, and the AFSP
stack wrapped with a fixed θ, driven by the closed loop, ``afsp run`` and ``afsp exp3`` (its worker processes
too), with one-line errors for bad specs."""

import json
import subprocess
import sys

import numpy as np
import pytest

from afsp.experiments.metrics import run_record
from afsp.planning import SemanticCosts
from afsp.runtime import RunConfig, run_closed_loop
from afsp.scenario import load_scenario
from afsp.stacks import Stack, StackConfig, check_stack, make_stack

USER_MODULE = '''
import numpy as np

from afsp.planning import SemanticCosts
from afsp.scenario import Reference
from afsp.stacks import AFSPStack, BaseStack


class GapStack(BaseStack):
    """Not A*: pass every object ahead in the ego's lane in the neighbour lane with the most room ahead, with a
    quintic lane change out before it and back after it."""

    name = "gap"
    plans = 0

    def plan(self, observation, *, job=0, sink=None):
        type(self).plans += 1
        world, ego = self.world, observation.ego
        width = world.road.lane_width
        lane = int(round(ego.y / width))

        def in_lane(j):
            return [o.x for o in observation.objects if o.x > ego.x and abs(o.y - j * width) < width / 2]

        x = np.arange(ego.x - 2.0, world.goal.x + 30.0, 0.5)
        ahead = in_lane(lane)
        offset = np.zeros_like(x)
        if ahead:
            side = max((j for j in (lane - 1, lane + 1) if 0 <= j < world.road.lanes),
                       key=lambda j: min(in_lane(j) + [1e9]))
            smooth = lambda t: t**3 * (10 - 15 * t + 6 * t**2)  # noqa: E731
            change = 12.0
            for at in ahead:
                out = smooth(np.clip((x - (at - change - 4.0)) / change, 0.0, 1.0))
                back = smooth(np.clip((x - (at + 8.0)) / change, 0.0, 1.0))
                offset = np.maximum(offset, out - back)
            offset = offset * (side - lane) * width
        y = lane * width + offset
        slope = np.gradient(y, x)
        curvature = np.gradient(slope, x) / (1 + slope**2) ** 1.5
        return Reference.from_columns(x, y, np.arctan(slope), curvature, world.target_speed, source=self.name)


class CautiousAFSP(AFSPStack):
    """The README's example: the AFSP stack with a fixed θ (a lower C_DELAY), never refined."""

    name = "cautious-afsp"

    def __init__(self):
        super().__init__(theta=SemanticCosts(-5.0, 0.3, 5.0, 0.8))


class NotAStack:
    name = "nothing"


def broken():
    raise RuntimeError("no planner licence")
'''


@pytest.fixture
def module(user_module):
    return user_module("my_stacks", USER_MODULE)


def test_a_users_planner_drives_the_closed_loop_through_the_stack_protocol(module):
    import my_stacks

    stack = make_stack(StackConfig("my_stacks:GapStack"))
    assert isinstance(stack, Stack) and stack.name == "gap"
    before = my_stacks.GapStack.plans
    trace = run_closed_loop(load_scenario("paper-s1"),
                            RunConfig(stack=StackConfig("my_stacks:GapStack"), simulator="kinematic", max_time=30.0))
    record = run_record(trace)
    assert my_stacks.GapStack.plans > before
    assert record["method"] == "gap" and record["success"] and record["collisions"] == 0
    assert record["z_mean"] > 0.5  # the MPC tracked the user's reference, not only its lane
    # paper-s1 has stopped cars in the start lane (y = 3 m) at x = 22 and 49 m: the user's planner passes both in
    # the lower lane (y = 0), the neighbour with the most room ahead.
    for car_x in (22.0, 49.0):
        beside = np.abs(trace.states[:, 0] - car_x) < 2.0
        assert np.all(trace.states[beside, 1] < 0.6)


def test_the_afsp_stack_wrapped_with_a_fixed_theta_plans_with_it_and_never_refines(module):
    record = run_record(run_closed_loop(load_scenario("paper-s1"), RunConfig(
        stack=StackConfig("my_stacks:CautiousAFSP"), simulator="kinematic", max_time=3.0)))
    assert record["method"] == "cautious-afsp"
    assert record["theta"] == [-5.0, 0.3, 5.0, 0.8] and record["refine_trials"] == 0
    assert record["directives"] == ["right", "keep", "left"]  # the rules decider was asked, as in AFSP
    refined = run_record(run_closed_loop(load_scenario("paper-s1"), RunConfig(
        stack=StackConfig("afsp"), simulator="kinematic", max_time=3.0)))
    assert refined["refine_trials"] >= 2 and SemanticCosts(*refined["theta"]) != SemanticCosts(-5.0, 1.0, 5.0, 0.8)


@pytest.mark.parametrize(("spec", "message"), [
    ("no_such_module_xyz:Stack", "cannot import no_such_module_xyz"),
    ("my_stacks:Missing", "no class or factory named Missing"),
    ("my_stacks:NotAStack", "is not a Stack"),
    ("my_stacks:broken", "broken() failed: RuntimeError: no planner licence"),
    ("my_stacks:", "expected module:ClassName"),
    ("dijkstra", "expected one of mpc, astar, afsp or module:ClassName"),
])
def test_bad_user_stacks_are_one_clear_error(module, spec, message):
    with pytest.raises(ValueError, match="--method") as caught:
        check_stack(spec)
    assert message in str(caught.value) and "\n" not in str(caught.value)


def test_afsp_run_and_exp3_take_a_users_stack(module, tmp_path):
    def afsp(*args):
        return subprocess.run([sys.executable, "-m", "afsp.cli.main", *args], capture_output=True, text=True,
                              timeout=300, env=module.env)

    run = afsp("run", "--method", "my_stacks:GapStack", "--sim", "kinematic", "--max-time", "30", "--json")
    assert run.returncode == 0, run.stderr
    assert json.loads(run.stdout)["method"] == "gap"
    exp3 = afsp("exp3", "--sim", "kinematic", "--scenarios", "paper-s1", "--methods", "mpc,my_stacks:GapStack",
                "--repeats", "2", "--workers", "2", "--out", str(tmp_path / "out"), "--json")
    assert exp3.returncode == 0, exp3.stderr
    methods = [json.loads(line)["method"] for line in (tmp_path / "out" / "runs.jsonl").read_text().splitlines()]
    assert sorted(methods) == ["gap", "gap", "mpc", "mpc"]
    assert {row["method"] for row in json.loads(exp3.stdout)["summary"]} == {"mpc", "gap"}
    bad = afsp("run", "--method", "my_stacks:NotAStack", "--sim", "kinematic", "--json")
    assert bad.returncode == 2 and "is not a Stack" in bad.stderr and "Traceback" not in bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1
