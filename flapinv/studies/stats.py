"""Paired statistics over test events: Wilcoxon signed-rank p-value and share of events won."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy import stats


def paired(a: dict[Any, float], b: dict[Any, float]) -> tuple[np.ndarray, np.ndarray]:
    """Per-event values of ``a`` and ``b`` on their common keys (events, or (seed, event) pairs), in key order."""
    events = sorted(set(a) & set(b))
    return np.array([a[e] for e in events], dtype=float), np.array([b[e] for e in events], dtype=float)


def wilcoxon_p(a: Sequence[float] | np.ndarray, b: Sequence[float] | np.ndarray) -> float:
    """Two-sided Wilcoxon signed-rank p-value of paired samples (``scipy.stats.wilcoxon``).

    Identical samples (every difference zero) have no evidence of a difference: 1.0.
    Fewer than one pair gives NaN.
    """
    x, y = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if x.shape != y.shape:
        raise ValueError(f"paired samples differ in length: {x.shape} vs {y.shape}")
    if x.size == 0:
        return math.nan
    if np.all(x == y):
        return 1.0
    return float(stats.wilcoxon(x, y).pvalue)


def share_won(a: Sequence[float] | np.ndarray, b: Sequence[float] | np.ndarray) -> float:
    """Share of pairs where ``a`` has the strictly lower error than ``b`` (NaN when empty)."""
    x, y = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return float(np.mean(x < y)) if x.size else math.nan
