"""Φ, the translation logic: one test per cell of DESIGN §4's table."""

import pytest

from afsp.planning import Category, Move, SemanticCosts, translate
from afsp.planning.semantic_astar import advance, target_lanes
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


# Reverting a realization (docs/planner.md): the cases below are written from the rule, one per clause.

def test_a_target_lane_is_the_start_lane_plus_the_guides_lateral_directives_so_far():
    assert target_lanes((L, L), 1) == (2, 3)
    assert target_lanes((R, K, L), 1) == (0, 0, 1)


@pytest.mark.parametrize(("directive", "move"), [(L, FL), (R, FR), (K, F)])
def test_the_realizing_move_outside_the_target_lane_does_not_realize(directive, move):
    category, realizes = translate(directive, move, F, on_target=False)
    assert not realizes and category is (Category.DELAY if move is F else Category.WRONG)
    assert advance((directive,), 0, move, F, on_target=False)[1] == 0


@pytest.mark.parametrize(
    ("directives", "k", "move", "previous", "expected"),
    [
        # LEFT, LEFT with the first realized: going right undoes it (WRONG after F or FL, OVERACT after FR).
        ((L, L), 1, FR, F, (Category.WRONG, 0)),
        ((L, L), 1, FR, FL, (Category.WRONG, 0)),
        ((L, L), 1, FR, FR, (Category.OVERACT, 0)),
        # The KEEPs realized after the undone lateral directive are undone with it.
        ((L, K, L), 2, FR, F, (Category.WRONG, 0)),
        ((R, K, K, R), 3, FL, F, (Category.WRONG, 0)),
        # Only the most recent lateral realization counts: RIGHT then LEFT realized, a right move undoes LEFT.
        ((R, L, K), 2, FR, F, (Category.WRONG, 1)),
        # A lateral move in the same direction as the last realization undoes nothing.
        ((L, K), 1, FL, FL, (Category.OVERACT, 1)),
        # Nothing lateral realized yet: nothing to undo.
        ((K, L), 1, FR, F, (Category.WRONG, 1)),
        ((L,), 0, FR, F, (Category.WRONG, 0)),
        # Every directive realized: the way back to the route lane undoes nothing.
        ((L,), 1, FR, F, (Category.WRONG, 1)),
        ((R, L), 2, FL, FL, (Category.OVERACT, 2)),
        # A move that realizes the current directive never undoes the previous one.
        ((L, R), 1, FR, F, (Category.CORRECT, 2)),
        # Going straight undoes nothing.
        ((L, L), 1, F, FL, (Category.DELAY, 1)),
    ],
)
def test_a_non_realizing_move_opposite_to_the_last_lateral_realization_undoes_it(directives, k, move, previous,
                                                                                  expected):
    assert advance(directives, k, move, previous) == expected
