# Copyright 2026 The ua2mdc_ros Authors
# SPDX-License-Identifier: Apache-2.0
"""Statistics the result tables share: Wilson intervals, ranks, AUROC and the sign test."""

import math
from typing import Optional

import numpy as np


Z_95 = 1.959963984540054


def wilson_interval(count: int, n: int, z: float = Z_95):
    """Return the Wilson score interval of the proportion count / n (Newcombe 1998, method 3)."""
    if n == 0:
        return (float('nan'), float('nan'))
    p = count / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return (max(0.0, centre - half), min(1.0, centre + half))


def average_ranks(values) -> np.ndarray:
    """Rank the values from 1, giving tied values the mean of the ranks they span."""
    values = np.asarray(values, dtype=float)
    order = np.argsort(values, kind='stable')
    ranks = np.empty(values.size)
    ranks[order] = np.arange(1, values.size + 1)
    for value in np.unique(values):
        tied = values == value
        ranks[tied] = ranks[tied].mean()
    return ranks


def spearman(x, y) -> Optional[float]:
    """Return Spearman's rank correlation: Pearson's on the average ranks (None: a constant)."""
    x, y = average_ranks(x), average_ranks(y)
    if np.ptp(x) == 0 or np.ptp(y) == 0:
        return None
    return float(np.corrcoef(x, y)[0, 1])


# what a seed's training says of its evaluation needs a few seeds to say it


def sign_test(avoided: int, added: int) -> float:
    """Exact two-sided sign test: P(a split of the discordant episodes this uneven | p = 1/2)."""
    n = avoided + added
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, k) for k in range(min(avoided, added) + 1)) / 2 ** n
    return min(1.0, 2 * tail)


def crash_auroc(spread: np.ndarray, crashed: np.ndarray) -> Optional[float]:
    """
    P(a crashed episode's spread > another episode's), ties counted half: the AUROC.

    The Mann-Whitney form; None without both kinds of episode.
    """
    crash, other = spread[crashed], spread[~crashed]
    if not crash.size or not other.size:
        return None
    difference = crash[:, None] - other[None, :]
    return float(((difference > 0) + 0.5 * (difference == 0)).mean())
