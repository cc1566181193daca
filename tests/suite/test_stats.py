"""Suite statistics against hand-computed values."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from afsp.suite.stats import Z95, bootstrap_mean_ci, family_table, paired_difference, wilson


def test_wilson_matches_hand_values():
    # k = 0: lower 0, upper z²/(n + z²); k = n = 1: lower 1/(1 + z²); k = 5 of 10 by the formula on paper.
    z2 = Z95**2
    assert wilson(0, 10) == pytest.approx((0.0, z2 / (10 + z2)))
    assert wilson(0, 10)[1] == pytest.approx(0.2775, abs=1e-4)
    assert wilson(1, 1)[0] == pytest.approx(1 / (1 + z2)) and wilson(1, 1)[1] == 1.0
    assert wilson(5, 10) == pytest.approx((0.2366, 0.7634), abs=1e-4)
    # 8 of 10 (a common textbook example): 0.4902 .. 0.9433.
    assert wilson(8, 10) == pytest.approx((0.4902, 0.9433), abs=1e-4)
    assert wilson(0, 0) == (0.0, 1.0)
    with pytest.raises(ValueError, match="k <= n"):
        wilson(3, 2)


@given(st.integers(1, 500).flatmap(lambda n: st.tuples(st.integers(0, n), st.just(n))))
def test_wilson_contains_the_estimate_and_stays_in_0_1(kn):
    k, n = kn
    low, high = wilson(k, n)
    assert 0.0 <= low <= k / n <= high <= 1.0
    assert wilson(n - k, n) == pytest.approx((1 - high, 1 - low))  # symmetric in success/failure


def test_bootstrap_interval_is_near_the_normal_one_for_a_large_sample():
    data = np.random.default_rng(3).normal(1.0, 1.0, 400)
    low, high = bootstrap_mean_ci(data)
    half = 1.96 * data.std(ddof=1) / math.sqrt(len(data))
    assert low < data.mean() < high
    assert low == pytest.approx(data.mean() - half, abs=0.25 * half)
    assert high == pytest.approx(data.mean() + half, abs=0.25 * half)


def test_bootstrap_degenerate_cases():
    assert bootstrap_mean_ci([1.5]) == (None, None)
    assert bootstrap_mean_ci([2.0, 2.0, 2.0]) == (2.0, 2.0)


def _row(stack, scene, ftime, mlat, success=True, clearance=1.0, family="static"):
    return {"family": family, "level": 0.0, "scene_seed": scene, "repeat": 0, "config_hash": "h", "stack": stack,
            "ftime": ftime, "mlat": mlat, "success": success, "collisions": int(not success), "error": None,
            "min_clearance": clearance, "tlen": None, "avg_ld": None, "svar": None}


ROWS = [
    _row("afsp", 0, 10.0, 1.0, clearance=1.2), _row("mpc", 0, 12.0, 2.0, clearance=1.0),
    _row("afsp", 1, 11.0, 2.0, clearance=0.5), _row("mpc", 1, 10.0, 2.0, clearance=1.0),
    _row("afsp", 2, 9.0, 0.5), _row("mpc", 2, None, 3.0, success=False),  # FTime not paired: mpc failed
    _row("afsp", 3, 10.0, 1.0),  # no mpc partner: not a pair
]


def test_paired_difference_by_hand():
    ftime = paired_difference(ROWS, "ftime", "afsp", "mpc")
    # pairs (10-12, 11-10) = (-2, +1): mean -0.5; afsp faster once, slower once → win rate 0.5
    assert ftime["pairs"] == 2 and ftime["mean_diff"] == pytest.approx(-0.5) and ftime["win_rate"] == 0.5
    mlat = paired_difference(ROWS, "mlat", "afsp", "mpc")
    # (1-2, 2-2, 0.5-3) = (-1, 0, -2.5): mean -7/6; wins 2 + tie 0.5 of 3
    assert mlat["pairs"] == 3 and mlat["mean_diff"] == pytest.approx(-3.5 / 3)
    assert mlat["win_rate"] == pytest.approx(2.5 / 3)
    assert mlat["ci_low"] <= mlat["mean_diff"] <= mlat["ci_high"]
    clearance = paired_difference(ROWS, "min_clearance", "afsp", "mpc")
    # (0.2, -0.5, 0): higher is better → one win, one tie of three
    assert clearance["win_rate"] == pytest.approx(1.5 / 3)


def test_family_table_counts_and_rates():
    table = {r["stack"]: r for r in family_table(ROWS)}
    assert table["mpc"]["runs"] == 3 and table["mpc"]["success"] == 2 and table["mpc"]["collisions"] == 1
    assert table["mpc"]["success_ci"] == pytest.approx(list(wilson(2, 3)))
    assert table["afsp"]["ftime"] == pytest.approx(10.0)  # mean of 10, 11, 9, 10
    assert table["mpc"]["ftime"] == pytest.approx(11.0)  # the failed run's FTime is left out
