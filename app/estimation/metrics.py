"""Prognostic performance metrics for benchmarks and validation (SPEC §4.4).

Point errors of the RUL, the α–λ accuracy and the prognostic horizon of
Saxena et al. (2008, "Metrics for evaluating performance of prognostic
techniques", PHM 2008), the continuous ranked probability score of a weighted
RUL sample, and the empirical coverage of interval estimates.  For the two
Saxena metrics a prediction is either a point RUL or a weighted sample
(:class:`RulDistribution`); a sample "meets" a band when its probability mass
inside the band is at least β (the β-criterion, default β = 0.5).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from app.estimation.arrays import Array
from app.estimation.rul.distribution import RulDistribution

Prediction = float | RulDistribution


def rul_errors(predicted: ArrayLike, true: ArrayLike) -> dict[str, float | Array]:
    """Absolute |r̂ − r*| and relative |r̂ − r*|/r* RUL error (SPEC §4.4).

    Relative error is +inf where the true RUL is 0 and the prediction is not.
    """
    p, t = np.asarray(predicted, dtype=float), np.asarray(true, dtype=float)
    if np.any(t < 0) or np.any(~np.isfinite(t)):
        raise ValueError("true RUL must be finite and non-negative")
    absolute = np.abs(p - t)
    with np.errstate(divide="ignore", invalid="ignore"):
        relative = np.where(absolute == 0, 0.0, absolute / t)
    if absolute.ndim == 0:
        return {"absolute": float(absolute), "relative": float(relative)}
    return {"absolute": absolute, "relative": relative}


def _mass_in_band(pred: Prediction, lo: float, hi: float) -> float:
    """Probability mass of the prediction inside [lo, hi] (1/0 for a point)."""
    if isinstance(pred, RulDistribution):
        inside = (pred.times >= lo) & (pred.times <= hi)
        return float(pred.weights[inside].sum())
    p = float(pred)
    return 1.0 if lo <= p <= hi else 0.0


def alpha_lambda_accuracy(
    prediction: Prediction, true_rul: float, alpha: float = 0.2, beta: float = 0.5
) -> dict[str, float | bool]:
    """α–λ accuracy at one evaluation time t_λ (Saxena et al. 2008; SPEC §4.4).

    The prediction is accurate when its probability mass inside the shrinking
    cone [(1−α)·r*, (1+α)·r*] around the true RUL r* is at least β (a point
    prediction: when it lies inside).  Returns the mass, the bounds and the verdict.
    """
    if not 0 < alpha < 1 or not 0 < beta <= 1:
        raise ValueError("need 0 < alpha < 1 and 0 < beta <= 1")
    if not (math.isfinite(true_rul) and true_rul >= 0):
        raise ValueError("true_rul must be finite and non-negative")
    lo, hi = (1.0 - alpha) * true_rul, (1.0 + alpha) * true_rul
    mass = _mass_in_band(prediction, lo, hi)
    return {"probability_mass": mass, "lower": lo, "upper": hi, "accurate": bool(mass >= beta)}


def prognostic_horizon(
    cycles: Sequence[float],
    predictions: Sequence[Prediction],
    eol_cycles: float,
    alpha: float = 0.05,
    beta: float = 0.5,
    persistent: bool = False,
) -> float | None:
    """Prognostic horizon PH = t_EoL − t_i (Saxena et al. 2008; SPEC §4.4).

    t_i is the first evaluation time whose prediction puts mass ≥ β inside the
    constant-width band r*(t) ± α·t_EoL, with r*(t) = t_EoL − t.  With
    ``persistent=True`` every later prediction must meet the band too.  None
    when no prediction qualifies.
    """
    if len(cycles) != len(predictions) or not cycles:
        raise ValueError("cycles and predictions must be non-empty and of equal length")
    if not 0 < alpha < 1 or not 0 < beta <= 1:
        raise ValueError("need 0 < alpha < 1 and 0 < beta <= 1")
    order = np.argsort(np.asarray(cycles, dtype=float), kind="stable")
    width = alpha * eol_cycles
    ok = []
    for i in order:
        r_true = eol_cycles - float(cycles[i])
        ok.append(_mass_in_band(predictions[i], r_true - width, r_true + width) >= beta)
    for k, i in enumerate(order):
        if ok[k] and (not persistent or all(ok[k:])):
            return float(eol_cycles - float(cycles[i]))
    return None


def crps(samples: ArrayLike, weights: ArrayLike | None, true_value: float) -> float:
    """Exact CRPS of a weighted sample: E|X − y| − ½E|X − X'| (SPEC §4.4).

    With the sample sorted and cumulative weights W_k,
    E|X − X'| = 2 Σ_k w_k x_k (W_{k−1} + W_k − 1); one sort, O(N log N).
    Censored (infinite) samples make the CRPS undefined: ValueError.
    """
    x = np.asarray(samples, dtype=float)
    w = np.full(x.size, 1.0) if weights is None else np.asarray(weights, dtype=float)
    if x.ndim != 1 or x.size == 0 or w.shape != x.shape:
        raise ValueError("samples and weights must be non-empty 1-d arrays of equal length")
    if not np.all(np.isfinite(x)) or not math.isfinite(true_value):
        raise ValueError("CRPS needs finite samples and a finite true value (censored samples?)")
    total = float(w.sum())
    if not (math.isfinite(total) and total > 0) or (w < 0).any():
        raise ValueError("weights must be non-negative with a positive finite sum")
    w = w / total
    order = np.argsort(x, kind="stable")
    xs, ws = x[order], w[order]
    cw = np.cumsum(ws)
    spread = 2.0 * float(np.dot(ws * xs, cw - ws + cw - 1.0))
    return float(np.dot(ws, np.abs(xs - true_value))) - 0.5 * spread


def interval_coverage(lower: ArrayLike, upper: ArrayLike, truth: ArrayLike) -> float:
    """Fraction of true values inside [lower, upper] (e.g. 95% intervals of the crack; SPEC §4.4)."""
    lo, hi, t = (np.asarray(v, dtype=float) for v in (lower, upper, truth))
    if not (lo.shape == hi.shape == t.shape) or t.size == 0:
        raise ValueError("lower, upper and truth must be non-empty arrays of equal shape")
    if np.any(lo > hi):
        raise ValueError("every lower bound must be ≤ its upper bound")
    return float(np.mean((t >= lo) & (t <= hi)))
