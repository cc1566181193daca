"""Fault plans (``--fault KIND[:P],…``): the parser's edges and the per-job draw, against the documented rule.

Written for the mutation run of issue #19 (``scripts/mutation.sh faults``): each case pins one documented
behaviour of :mod:`afsp.runtime.faults` that the earlier tests left open.
"""

from __future__ import annotations

import math

import pytest

from afsp.decision.plan import PlanParseError, parse_answer
from afsp.runtime import FaultPlan
from afsp.runtime.faults import GARBAGE_ANSWERS
from afsp.stacks import FaultKind


class Script:
    """A stand-in for numpy's Generator that hands out given uniforms and counts the draws."""

    def __init__(self, *values: float) -> None:
        self.values, self.calls = list(values), 0

    def random(self) -> float:
        self.calls += 1
        return self.values.pop(0)


T, D, G, P = FaultKind.TIMEOUT, FaultKind.DROP, FaultKind.GARBAGE, FaultKind.PLANNER_FAIL


@pytest.mark.parametrize("text", [None, "", "   ", ",", " , ,"])
def test_no_kinds_is_the_empty_plan(text):
    plan = FaultPlan.parse(text)
    assert plan.rates == () and plan.kinds == () and plan.to_json() == {}


def test_kinds_keep_their_order_and_a_missing_probability_is_one():
    plan = FaultPlan.parse("drop:0.25, timeout ,garbage:")
    assert plan.rates == ((D, 0.25), (T, 1.0), (G, 1.0))
    assert plan.kinds == ("drop", "timeout", "garbage")
    assert plan.to_json() == {"drop": 0.25, "timeout": 1.0, "garbage": 1.0}


def test_empty_parts_are_skipped_not_the_end_of_the_list():
    assert FaultPlan.parse("timeout,,drop").kinds == ("timeout", "drop")
    assert FaultPlan.parse(",planner-fail").kinds == ("planner-fail",)


def test_kind_names_are_case_and_space_insensitive():
    assert FaultPlan.parse(" TimeOut : 0.5 ,PLANNER-FAIL").rates == ((T, 0.5), (P, 1.0))


@pytest.mark.parametrize("rate", [1.0, 0.5, 1e-9])
def test_every_probability_in_the_half_open_unit_interval_is_accepted(rate):
    assert FaultPlan.parse(f"drop:{rate!r}").rates == ((D, rate),)
    assert FaultPlan(((D, rate),)).rates == ((D, rate),)


@pytest.mark.parametrize("rate", [0.0, -0.5, 1.0000001, 2.0, math.inf, -math.inf, math.nan])
def test_probabilities_outside_zero_to_one_are_refused_naming_the_kind(rate):
    with pytest.raises(ValueError) as error:
        FaultPlan(((G, rate),))
    assert str(error.value).startswith("--fault garbage: expected a probability in (0, 1], got ")
    with pytest.raises(ValueError, match=r"^--fault garbage: expected a probability in \(0, 1\]"):
        FaultPlan.parse(f"garbage:{rate!r}")


def test_an_unknown_kind_is_refused_with_the_known_ones_and_the_bad_name():
    with pytest.raises(ValueError) as error:
        FaultPlan.parse("timeout, Explode :0.5")
    message = str(error.value)
    assert message.startswith("--fault: expected kinds among timeout, drop, garbage, planner-fail")
    assert message.endswith("got 'Explode'")


def test_a_bad_probability_is_refused_with_an_example_and_the_part():
    with pytest.raises(ValueError) as error:
        FaultPlan.parse("drop:often")
    assert str(error.value) == "--fault drop: expected a probability such as drop:0.5, got 'drop:often'"


def test_a_kind_given_twice_is_refused_even_in_another_spelling():
    with pytest.raises(ValueError, match="^--fault: timeout given twice$"):
        FaultPlan.parse("timeout:0.5, TIMEOUT")
    # ...but two different kinds are not "twice".
    assert FaultPlan.parse("timeout,drop,garbage,planner-fail").kinds == (
        "timeout", "drop", "garbage", "planner-fail")


@pytest.mark.parametrize(("uniforms", "expected"), [
    ((0.7, 0.9), None),       # neither draw falls below its rate
    ((0.7, 0.2), D),          # only the second kind's draw does
    ((0.2, 0.1), T),          # both do: the first kind in the given order wins
    ((0.5, 0.4), D),          # u < P, so u = P is no fault (P(u < P) = P for u uniform on [0, 1))
])
def test_a_job_draws_the_first_kind_whose_uniform_falls_below_its_rate(uniforms, expected):
    rng = Script(*uniforms)
    assert FaultPlan(((T, 0.5), (D, 0.5))).draw(rng) is expected
    # One number per kind, fault or not, so one job's fault does not shift the next job's draws.
    assert rng.calls == 2


def test_an_empty_plan_draws_nothing():
    rng = Script()
    assert FaultPlan().draw(rng) is None and rng.calls == 0


@pytest.mark.parametrize("answer", GARBAGE_ANSWERS)
def test_no_garbage_answer_parses_as_a_plan(answer):
    with pytest.raises(PlanParseError):
        parse_answer(answer, target_speed=5.0)
