"""A weighted sample of RUL in cycles (+inf: censored), and the first failure of components in series (SPEC §4.3)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from app.estimation.arrays import Array


@dataclass
class RulDistribution:
    """Weighted sample of RUL in cycles; +inf marks a censored (not failed) particle.

    ``weights`` are normalised on construction.  ``horizon_cycles`` is the
    censoring horizon the sample was produced with, if any (stochastic mode).
    """

    times: Array
    weights: Array
    horizon_cycles: float | None = None

    def __post_init__(self) -> None:
        self.times = np.asarray(self.times, dtype=float)
        self.weights = np.asarray(self.weights, dtype=float)
        if self.times.ndim != 1 or self.times.shape != self.weights.shape or self.times.size == 0:
            raise ValueError("times and weights must be non-empty 1-d arrays of equal length")
        if np.isnan(self.times).any() or (self.times < 0).any():
            raise ValueError("RUL times must be non-negative (inf for censored), not NaN")
        total = float(self.weights.sum())
        if not (math.isfinite(total) and total > 0) or (self.weights < 0).any():
            raise ValueError("weights must be non-negative with a positive finite sum")
        self.weights = self.weights / total


def series_system(
    dists: Sequence[RulDistribution], rng: np.random.Generator, n_samples: int = 10_000
) -> RulDistribution:
    """System RUL of independent components in series: the first failure (SPEC §4.3).

    Draws ``n_samples`` times from each component's weighted distribution (in
    the order given), takes the elementwise minimum and returns them with equal
    weights.  The system is censored at the smallest component horizon.
    """
    if not dists:
        raise ValueError("need at least one component RUL distribution")
    if n_samples < 1:
        raise ValueError("n_samples must be positive")
    t = np.full(int(n_samples), np.inf)
    for d in dists:
        idx = rng.choice(d.times.size, size=int(n_samples), p=d.weights)
        np.minimum(t, d.times[idx], out=t)
    horizons = [d.horizon_cycles for d in dists if d.horizon_cycles is not None]
    h = min(horizons) if horizons else None
    if h is not None:
        t[t > h] = np.inf
    return RulDistribution(t, np.full(t.size, 1.0 / t.size), h)
