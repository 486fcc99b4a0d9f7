"""The JSON-ready summary of a RUL distribution (SPEC §4.3); semantics in docs/rul.md.

A :class:`~app.estimation.rul.distribution.RulDistribution` is a weighted sample of hitting
times in which +inf marks a particle whose crack does not reach a_crit (within
the horizon): a censored life.  A summary has to say something true about both
parts.  The quantiles are those of the full, censored distribution, so a
quantile that falls in the censored mass is null (not reached) rather than a
guess; the mean and sd are conditional on failure within the horizon, and the
censored fraction and the failure probability P(T ≤ horizon) carry the rest.
The reliability curve and the histogram are of the same sample, and every
non-finite number becomes null, since JSON has no inf or NaN.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from app.estimation.arrays import Array
from app.estimation.rul.distribution import RulDistribution
from app.estimation.stats import weighted_quantiles


def _num(x: float) -> float | None:
    """Plain float, or None for a non-finite value (JSON has no inf/NaN)."""
    x = float(x)
    return x if math.isfinite(x) else None


#: Deviations beyond this would overflow when squared (1.34e154² is the largest double): the sd of
#: such hitting times (a particle whose crack barely grows, inside the bounds) is computed scaled.
_SQUARE_SAFE = 1e150


def _weighted_sd(t: Array, w: Array, mean: float) -> float:
    """The weighted sd of finite hitting times ``t`` around ``mean``, finite for any finite ``t``."""
    dev = t - mean
    scale = float(np.max(np.abs(dev), initial=0.0))
    if scale < _SQUARE_SAFE:
        return math.sqrt(max(float(np.dot(w, dev ** 2) / w.sum()), 0.0))
    dev /= scale
    return scale * math.sqrt(max(float(np.dot(w, dev ** 2) / w.sum()), 0.0))


def _point_summary(
    times: Array, w: Array, finite: NDArray[np.bool_], quantiles: Sequence[float], shift: float,
    qv: Array | None = None,
) -> dict:
    """mean/sd conditional on failure; quantiles of the full (censored) distribution.

    ``qv`` (the weighted quantiles at 0.5 and ``quantiles``) may be passed in
    so the RUL and end-of-life summaries share one sort.
    """
    fw = w[finite]
    if fw.sum() > 0:
        ft = times[finite]
        mean = float(np.dot(fw, ft) / fw.sum())
        sd = _weighted_sd(ft, fw, mean)
    else:
        mean, sd = math.inf, math.inf
    if qv is None:
        qv = weighted_quantiles(times, w, [0.5, *quantiles])
    return {
        "mean": _num(mean + shift),
        "median": _num(qv[0] + shift),
        "sd": _num(sd),
        "quantiles": {repr(float(q)): _num(v + shift) for q, v in zip(quantiles, qv[1:], strict=True)},
    }


def summarise_rul(
    dist: RulDistribution,
    cycles_now: float,
    quantiles: Sequence[float] = (0.05, 0.5, 0.95),
    horizon_cycles: float | None = None,
    n_reliability_points: int = 50,
    n_bins: int = 30,
) -> dict:
    """JSON-ready RUL summary (SPEC §4.3); semantics in docs/rul.md.

    Times beyond the horizon (the smaller of the given one and the
    distribution's own) are censored.  mean/sd are conditional on failure within the horizon; median
    and quantiles are of the full distribution (null where the censored mass
    lies).  ``failure_probability.p`` is P(T ≤ horizon), or P(T < ∞) with a
    null horizon.  The reliability grid (RUL cycles from now) spans 0 to the
    horizon, else to the largest finite RUL.  Histogram counts are weighted
    fractions of all particles (they sum to 1 − censored_fraction).
    """
    if not math.isfinite(cycles_now):
        raise ValueError("cycles_now must be finite")
    qs = [float(q) for q in quantiles]
    if any(not 0.0 <= q <= 1.0 for q in qs):
        raise ValueError("quantiles must lie in [0, 1]")
    if n_reliability_points < 2 or n_bins < 1:
        raise ValueError("need n_reliability_points ≥ 2 and n_bins ≥ 1")
    h = None if horizon_cycles is None else float(horizon_cycles)
    if h is not None and not (math.isfinite(h) and h > 0):
        raise ValueError("horizon_cycles must be a positive finite number of cycles")
    if dist.horizon_cycles is not None:  # the sample knows nothing beyond its own horizon
        h = dist.horizon_cycles if h is None else min(h, dist.horizon_cycles)
    times, w = dist.times, dist.weights
    if h is not None:
        times = np.where(times > h, np.inf, times)
    finite = np.isfinite(times)
    censored = min(float(w[~finite].sum()), 1.0)  # a fraction, whatever the weights' round-off
    qv = weighted_quantiles(times, w, [0.5, *qs])
    rul = _point_summary(times, w, finite, qs, 0.0, qv)
    eol = _point_summary(times, w, finite, qs, float(cycles_now), qv)

    order = np.argsort(times)
    st, cw = times[order], np.cumsum(w[order])
    t_max = h if h is not None else (float(st[finite[order]][-1]) if finite.any() else 0.0)
    grid = np.linspace(0.0, t_max, n_reliability_points) if t_max > 0 else np.zeros(1)
    below = np.searchsorted(st, grid, side="right")
    r = 1.0 - np.where(below > 0, cw[np.maximum(below - 1, 0)], 0.0)
    reliability = [{"cycles": float(t), "r": float(min(max(v, 0.0), 1.0))} for t, v in zip(grid, r, strict=True)]

    if finite.any():
        ft = times[finite]
        lo, hi = float(ft.min()), float(ft.max())
        if not hi - lo > 1e-9 * max(abs(hi), 1.0):  # one value (to rounding): a bin of a cycle or a ppm
            hi = lo + max(1.0, 1e-6 * abs(lo))
        counts, edges = np.histogram(ft, bins=n_bins, range=(lo, hi), weights=w[finite])
        histogram = {"edges": [float(e) for e in edges], "counts": [float(c) for c in counts]}
    else:
        histogram = {"edges": [], "counts": []}
    return {
        "cycles_now": float(cycles_now),
        "rul_cycles": rul,
        "censored_fraction": censored,
        "eol_cycles": eol,
        "failure_probability": {"horizon_cycles": h, "p": min(max(1.0 - censored, 0.0), 1.0)},
        "reliability": reliability,
        "histogram": histogram,
    }
