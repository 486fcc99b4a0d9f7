"""Weighted summaries of a particle cloud (SPEC §4, §5 state summaries).

Particles carry normalised weights; these functions turn log-weights into
weights, measure degeneracy (effective sample size) and summarise a weighted
sample by its mean, standard deviation and quantiles.  Quantiles use the
inverse of the weighted empirical CDF (numpy's ``inverted_cdf``): Q(q) is the
smallest sample x with cumulative weight ≥ q (to a relative round-off of
1e-12), which equals the quantile of the sample obtained by repeating each
point in proportion to its weight.  One sort, O(N log N).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from app.estimation.arrays import Array

_CDF_ROUNDOFF = 1e-12


def _check_weights(x: Array, w: ArrayLike) -> tuple[Array, float]:
    w = np.asarray(w, dtype=float)
    if w.shape != x.shape or x.ndim != 1 or x.size == 0:
        raise ValueError("x and w must be non-empty 1-d arrays of the same length")
    total = float(w.sum())
    if not (math.isfinite(total) and total > 0.0) or w.min() < 0.0:
        raise ValueError("weights must be non-negative with a positive finite sum")
    return w, total


def normalise_log_weights(logw: ArrayLike) -> Array:
    """Weights w_i = exp(logw_i − max)/Σ, computed stably.

    Raises ``ValueError`` when every log-weight is −inf (no particle explains
    the data) or when any is NaN or +inf; the caller decides how to recover.
    """
    logw = np.asarray(logw, dtype=float)
    if logw.size == 0:
        raise ValueError("no log-weights given")
    top = float(logw.max())
    if not math.isfinite(top):
        raise ValueError("log-weights must be finite at their maximum (got all -inf, +inf or NaN)")
    w = logw - top
    np.exp(w, out=w)
    w /= w.sum()
    return w


def effective_sample_size(w: ArrayLike) -> float:
    """Kish's effective sample size (Σw)²/Σw² (= 1/Σw² for normalised weights)."""
    w = np.asarray(w, dtype=float)
    s = float(w.sum())
    return s * s / float(np.dot(w, w))


def weighted_mean_sd(x: ArrayLike, w: ArrayLike) -> tuple[float, float]:
    """Weighted mean and (population, not bias-corrected) standard deviation."""
    x = np.asarray(x, dtype=float)
    w, total = _check_weights(x, w)
    return _mean_sd(x, w, total)


def _mean_sd(x: Array, w: Array, total: float) -> tuple[float, float]:
    mean = float(np.dot(w, x)) / total
    d = x - mean
    d *= d
    return mean, math.sqrt(max(float(np.dot(w, d)) / total, 0.0))


def weighted_quantiles(x: ArrayLike, w: ArrayLike, qs: Sequence[float] | ArrayLike,
                       order: NDArray[np.intp] | None = None) -> Array:
    """Weighted quantiles by the inverted weighted ECDF (see module docstring). ``order`` is an
    ascending order of ``x`` (``np.argsort(x)``) when the caller has one: one sort serves several reads."""
    x = np.asarray(x, dtype=float)
    w, total = _check_weights(x, w)
    qs = np.atleast_1d(np.asarray(qs, dtype=float))
    if np.any((qs < 0.0) | (qs > 1.0)) or np.any(np.isnan(qs)):
        raise ValueError("quantile levels must lie in [0, 1]")
    return _quantiles(x, w, qs, order)


def _quantiles(x: Array, w: Array, qs: Array,
               order: NDArray[np.intp] | None = None) -> Array:
    if order is None:
        order = np.argsort(x)  # ties need no order: equal values give equal quantiles
    cw = np.cumsum(w[order])
    target = np.maximum(qs * cw[-1] * (1.0 - _CDF_ROUNDOFF), np.nextafter(0.0, 1.0))
    idx = np.minimum(np.searchsorted(cw, target, side="left"), x.size - 1)
    return x[order[idx]]


_SUMMARY_LEVELS = np.array([0.025, 0.5, 0.975])


def summary(x: ArrayLike, w: ArrayLike, order: NDArray[np.intp] | None = None) -> dict[str, float]:
    """{"mean", "sd", "q025", "q50", "q975"} of a weighted sample, as plain floats.

    The same numbers as :func:`weighted_mean_sd` and :func:`weighted_quantiles`,
    with the weights checked once (it runs for four quantities at every update).
    ``order``, if given, is an ascending order of ``x`` (an argsort); a caller
    summarising a monotone function of a sample it has sorted passes that order
    (reversed for a decreasing function) instead of sorting again.
    """
    x = np.asarray(x, dtype=float)
    w, total = _check_weights(x, w)
    mean, sd = _mean_sd(x, w, total)
    q = _quantiles(x, w, _SUMMARY_LEVELS, order)
    return {"mean": mean, "sd": sd, "q025": float(q[0]), "q50": float(q[1]), "q975": float(q[2])}
