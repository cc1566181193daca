"""The paper's plan consistency score between two sets of sampled plans.

Similarity of two plans: 1 − Levenshtein distance between their directive sequences divided by the longer
length (1 for equal sequences, 0 for entirely different ones of equal length). Score of M plans against N
plans: build the M × N similarity matrix, find the one-to-one assignment with the largest total similarity
(Hungarian method, ``scipy.optimize.linear_sum_assignment``) and divide that total by min(M, N).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.optimize import linear_sum_assignment

from afsp.scenario.model import Directive

Tokens = Sequence[Directive] | Sequence[str]


def levenshtein(a: Tokens, b: Tokens) -> int:
    """Edit distance (insertions, deletions, substitutions of one token each) between two token sequences."""
    previous = list(range(len(b) + 1))
    for i, x in enumerate(a, start=1):
        current = [i]
        for j, y in enumerate(b, start=1):
            current.append(min(previous[j] + 1, current[j - 1] + 1, previous[j - 1] + (x != y)))
        previous = current
    return previous[-1]


def plan_similarity(a: Tokens, b: Tokens) -> float:
    """1 − normalised Levenshtein distance; two empty sequences are identical (1.0)."""
    longest = max(len(a), len(b))
    return 1.0 if longest == 0 else 1.0 - levenshtein(a, b) / longest


def similarity_matrix(plans_a: Sequence[Tokens], plans_b: Sequence[Tokens]) -> np.ndarray:
    return np.array([[plan_similarity(a, b) for b in plans_b] for a in plans_a], dtype=float).reshape(
        len(plans_a), len(plans_b))


def consistency_score(plans_a: Sequence[Tokens], plans_b: Sequence[Tokens]) -> float:
    """Hungarian-matched mean similarity of two plan sets (module docstring)."""
    if not plans_a or not plans_b:
        raise ValueError("consistency score: expected at least one plan on each side")
    matrix = similarity_matrix(plans_a, plans_b)
    rows, cols = linear_sum_assignment(matrix, maximize=True)
    return float(matrix[rows, cols].sum() / min(len(plans_a), len(plans_b)))
