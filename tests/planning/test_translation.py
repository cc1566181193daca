"""Φ, the translation logic: one test per cell of DESIGN §4's table."""

import pytest

from afsp.planning import Category, Move, SemanticCosts, translate
from afsp.scenario import Directive

L, K, R = Directive.LEFT, Directive.KEEP, Directive.RIGHT
F, FL, FR = Move.F, Move.FL, Move.FR


@pytest.mark.parametrize("previous", [F, FL, FR])
@pytest.mark.parametrize(("directive", "move"), [(L, FL), (R, FR), (K, F)])
def test_the_realizing_move_is_correct_and_advances(directive, move, previous):
    assert translate(directive, move, previous) == (Category.CORRECT, True)


@pytest.mark.parametrize("previous", [F, FL, FR])
@pytest.mark.parametrize("directive", [L, R])
def test_going_straight_under_a_lateral_directive_is_a_delay(directive, previous):
    assert translate(directive, F, previous) == (Category.DELAY, False)


@pytest.mark.parametrize(
    ("directive", "move", "previous", "expected"),
    [
        (L, FR, FR, Category.OVERACT), (L, FR, F, Category.WRONG), (L, FR, FL, Category.WRONG),
        (R, FL, FL, Category.OVERACT), (R, FL, F, Category.WRONG), (R, FL, FR, Category.WRONG),
        (K, FL, FL, Category.OVERACT), (K, FL, F, Category.WRONG), (K, FL, FR, Category.WRONG),
        (K, FR, FR, Category.OVERACT), (K, FR, F, Category.WRONG), (K, FR, FL, Category.WRONG),
        (None, FL, FL, Category.OVERACT), (None, FL, F, Category.WRONG), (None, FL, FR, Category.WRONG),
        (None, FR, FR, Category.OVERACT), (None, FR, F, Category.WRONG), (None, FR, FL, Category.WRONG),
    ],
)
def test_a_lateral_move_that_does_not_realize_is_overact_when_repeated_else_wrong(directive, move, previous,
                                                                                  expected):
    assert translate(directive, move, previous) == (expected, False)


@pytest.mark.parametrize("previous", [F, FL, FR])
def test_going_straight_after_all_directives_is_neutral(previous):
    assert translate(None, F, previous) == (Category.NEUTRAL, False)


def test_costs_default_to_the_paper_and_parse_from_text():
    costs = SemanticCosts()
    assert tuple(costs) == (-5.0, 1.0, 5.0, 0.8)
    assert costs.of(Category.CORRECT) == -5.0 and costs.of(Category.NEUTRAL) == 0.0
    assert costs.of(Category.OVERACT) == 0.8 and costs.of(Category.WRONG) == 5.0
    assert SemanticCosts.parse("-4,0.5,6,1") == SemanticCosts(-4.0, 0.5, 6.0, 1.0)
    with pytest.raises(ValueError, match="theta"):
        SemanticCosts.parse("1,2,3")
