"""The paper's consistency score: Levenshtein similarity and Hungarian matching."""

from __future__ import annotations

import pytest

from afsp.decision import consistency_score, levenshtein, plan_similarity


@pytest.mark.parametrize(("a", "b", "distance"), [
    ("", "", 0), ("RKL", "RKL", 0), ("RKL", "LKR", 2), ("RKL", "RL", 1), ("K", "RKL", 2), ("", "RK", 2),
    ("RKLK", "KRKL", 2),
])
def test_levenshtein_over_tokens(a, b, distance):
    assert levenshtein(list(a), list(b)) == distance


def test_similarity_is_normalised_by_the_longer_plan():
    assert plan_similarity(["RIGHT", "KEEP", "LEFT"], ["RIGHT", "LEFT"]) == pytest.approx(2 / 3)
    assert plan_similarity(["KEEP"], ["LEFT"]) == 0.0


def test_score_uses_the_best_one_to_one_assignment():
    a = [list("RKL"), list("K")]
    b = [list("K"), list("LKR")]
    # Best assignment RKL-LKR (1/3) + K-K (1) beats RKL-K (1/3) + K-LKR (1/3); divided by min(M, N) = 2.
    assert consistency_score(a, b) == pytest.approx((1 / 3 + 1) / 2)


def test_score_with_unequal_sample_counts_divides_by_the_smaller():
    a = [list("RKL"), list("LKR"), list("K")]
    assert consistency_score(a, [list("LKR")]) == 1.0
    assert consistency_score([list("RKL")] * 4, [list("RKL")] * 2) == 1.0


def test_score_needs_plans_on_both_sides():
    with pytest.raises(ValueError, match="at least one plan"):
        consistency_score([], [["KEEP"]])
