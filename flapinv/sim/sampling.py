"""Seeded parameter draws: Latin-hypercube design and uniform/log-uniform ranges."""

from __future__ import annotations

import numpy as np

Array = np.ndarray


def latin_hypercube(n: int, d: int, rng: np.random.Generator) -> Array:
    """[n, d] points in [0, 1)^d with exactly one point in each of the n strata per dimension."""
    u = (rng.random((n, d)) + np.arange(n)[:, None]) / n
    for j in range(d):
        u[:, j] = u[rng.permutation(n), j]
    return u


def scale_uniform(u: Array, bounds: tuple[float, float]) -> Array:
    """Map u ∈ [0, 1] linearly onto ``bounds`` = (lo, hi)."""
    lo, hi = bounds
    return lo + (hi - lo) * np.asarray(u, dtype=np.float64)


def scale_log_uniform(u: Array, bounds: tuple[float, float]) -> Array:
    """Map u ∈ [0, 1] log-linearly onto ``bounds`` = (lo, hi), both > 0."""
    lo, hi = bounds
    if lo <= 0 or hi <= 0:
        raise ValueError(f"log-uniform bounds must be positive, got {bounds}")
    return lo * (hi / lo) ** np.asarray(u, dtype=np.float64)


def draw_uniform(rng: np.random.Generator, bounds: tuple[float, float], size: int) -> Array:
    """``size`` independent uniform draws on ``bounds``."""
    return scale_uniform(rng.random(size), bounds)


def draw_log_uniform(rng: np.random.Generator, bounds: tuple[float, float], size: int) -> Array:
    """``size`` independent log-uniform draws on ``bounds``."""
    return scale_log_uniform(rng.random(size), bounds)
