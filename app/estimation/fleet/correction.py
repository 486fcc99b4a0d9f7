"""The fleet's shared model-form correction g(a) of the log growth rate (SPEC §6).

Under ``da/dN = C·e^{u + g(a)}·ΔK^m`` a member's secant log rate between two kept
readings (:func:`app.estimation.fleet.likelihood.rate_series`) is

    e_k = ln10·log10C_i + m_i·lnΔK(ā_k) + g(ā_k) + noise,

with g shared by the fleet and (log10 C_i, m_i) each member's own.  g is piecewise
linear, g(a) = Σ_j β_j·φ_j(a) with the hat functions φ_j of knots κ_1 < … < κ_K in the
crack length (``crack``) or its logarithm (``log_crack``), constant outside the knots.

Estimate.  With the members' constants as fixed effects, β is the least-squares fit of
the pooled rates after each member's own projection onto {1, lnΔK} is removed
(M_i = I − X_i(X_iᵀX_i)⁻¹X_iᵀ, X_i = [ln 10, lnΔK(ā)]):

    min_β Σ_i ‖M_i (e_i − Φ_i β)‖²   subject to   Σ_i X_iᵀ Φ_i β = 0,

the constraint making g orthogonal to {1, lnΔK} over the fleet's intervals, so it cannot
take up any part of C and m (without it, β would be undetermined along the constant and
ill-determined along the nearly log-ΔK-shaped directions, which the members' constants
absorb).  It is solved in the null space of the 2 × K constraint.

Knots.  At the quantiles j/(K−1), j = 0 … K−1, of the fleet's interval mid cracks (in the
chosen variable), so every piece has the same share of the data and the ends are the
fleet's smallest and largest mid cracks.  K is chosen by grouped cross-validation over
members (:data:`CV_FOLDS` folds, member i in fold i mod folds): for each K in
:data:`KNOT_CANDIDATES`, and for K = 0 (no correction), β is fitted on the other folds and
scored by the held-out members' residual sum of squares after their own fixed-effect
projection; the fewest knots whose total is within one standard error of the best total
win (:func:`choose_knots`), K = 0 included (then the fit has no correction).  Members, not
intervals, are held out because a member's rate deviations are strongly autocorrelated: an
interval's neighbours would give its value away.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.linalg import null_space

from app.estimation.arrays import Array
from app.estimation.fleet.likelihood import RateSeries

#: Numbers of knots tried (K = 0, no correction, is always a candidate).
KNOT_CANDIDATES = (3, 4, 5, 6, 7, 8, 10, 12)
#: Folds of the grouped (by member) cross-validation that picks K.
CV_FOLDS = 5
VARIABLES = ("crack", "log_crack")


def _coordinate(a: Array, variable: str) -> Array:
    return np.log(a) if variable == "log_crack" else np.asarray(a, dtype=float)


def quantile_knots(a: Array, n_knots: int, variable: str) -> Array:
    """K knots (m) at the quantiles j/(K−1) of the mid cracks ``a``, in ``variable``; strictly increasing."""
    z = np.quantile(_coordinate(a, variable), np.linspace(0.0, 1.0, n_knots))
    knots = np.exp(z) if variable == "log_crack" else z
    return np.unique(knots)


def hat_basis(a: Array, knots: Array, variable: str) -> Array:
    """n × K matrix of the piecewise-linear hat functions at ``a`` (constant beyond the end knots)."""
    z, zk = _coordinate(a, variable), _coordinate(knots, variable)
    eye = np.eye(zk.size)
    return np.column_stack([np.interp(z, zk, eye[j]) for j in range(zk.size)])


def _annihilate(x: Array, v: Array) -> Array:
    """M·v, M the projection off the columns of ``x`` (a member's fixed effects)."""
    q, _ = np.linalg.qr(x)
    return v - q @ (q.T @ v)


@dataclass(frozen=True)
class _Member:
    ae: Array   # M_i e_i
    aphi: Array  # M_i Φ_i
    xtphi: Array  # X_iᵀ Φ_i (2 × K)


def _members(series: Sequence[RateSeries], knots: Array, variable: str) -> list[_Member]:
    out = []
    for s in series:
        if s.a_mid is None:
            raise ValueError(f"member {s.key!r} has no mid cracks to evaluate a rate correction at")
        phi = hat_basis(s.a_mid, knots, variable)
        out.append(_Member(_annihilate(s.x, s.e), _annihilate(s.x, phi), s.x.T @ phi))
    return out


def _solve(members: Sequence[_Member]) -> Array:
    """β of the constrained least squares (module docstring) over ``members``."""
    constraint = sum(m.xtphi for m in members)
    basis = null_space(constraint)
    if basis.shape[1] == 0:
        return np.zeros(basis.shape[0])  # one zero per knot
    a = np.vstack([m.aphi @ basis for m in members])
    b = np.concatenate([m.ae for m in members])
    gamma, *_ = np.linalg.lstsq(a, b, rcond=None)
    return basis @ gamma


def _cv_scores(series: Sequence[RateSeries], n_knots: int, variable: str, a_all: Array) -> Array:
    """Per member, the held-out residual sum of squares of K knots (K = 0: no correction)."""
    if n_knots == 0:
        return np.array([float(_annihilate(s.x, s.e) @ _annihilate(s.x, s.e)) for s in series])
    knots = quantile_knots(a_all, n_knots, variable)
    members = _members(series, knots, variable)
    out = np.zeros(len(members))
    folds = min(CV_FOLDS, len(series))
    for f in range(folds):
        beta = _solve([m for i, m in enumerate(members) if i % folds != f])
        for i, m in enumerate(members):
            if i % folds == f:
                r = m.ae - m.aphi @ beta
                out[i] = float(r @ r)
    return out


def choose_knots(scores: dict[int, Array]) -> int:
    """The fewest knots within one standard error of the best (the one-standard-error rule).

    The error is that of the paired difference: over members, sd(s_i(K) − s_i(K*))·√n
    for the total score, K* the best; K = 0 (no correction) is a candidate like any other.
    """
    totals = {k: float(v.sum()) for k, v in scores.items()}
    best = min(totals, key=totals.__getitem__)
    for k in sorted(scores):
        diff = scores[k] - scores[best]
        se = float(np.std(diff, ddof=1)) * math.sqrt(diff.size) if diff.size > 1 else 0.0
        if totals[k] - totals[best] <= se:
            return k
    return best


@dataclass(frozen=True)
class CorrectionFit:
    """The fitted g and how it was chosen."""

    knots_m: Array
    values: Array
    variable: str
    cv_scores: dict[int, float]   # K → held-out residual sum of squares (K = 0: none)
    n_intervals: int

    def config(self) -> dict[str, Any]:
        """The model's ``rate_correction`` block (:class:`~app.estimation.config.RateCorrectionConfig`)."""
        return {"knots_m": [float(v) for v in self.knots_m], "values": [float(v) for v in self.values],
                "variable": self.variable}

    def to_dict(self) -> dict[str, Any]:
        return self.config() | {"n_knots": int(self.knots_m.size), "n_intervals": self.n_intervals,
                                "cross_validation_rss": {str(k): float(v) for k, v in self.cv_scores.items()},
                                "criterion": "least squares of the members' secant log rates with per-member "
                                             "(log10 C, m), g orthogonal to {1, ln ΔK} over the fleet's "
                                             "intervals; knots at quantiles of the mid cracks, their number "
                                             "by member-grouped cross-validation"}


def fit_rate_correction(series: Sequence[RateSeries], variable: str = "crack",
                        n_knots: int | None = None, knots_m: Sequence[float] | None = None) -> CorrectionFit | None:
    """g(a) of the fleet (module docstring), or None when cross-validation prefers none.

    ``n_knots`` fixes K instead of choosing it (the cross-validation scores are still reported);
    ``knots_m`` fixes the knots themselves (no cross-validation).
    """
    if variable not in VARIABLES:
        raise ValueError(f"variable must be one of {', '.join(VARIABLES)}, got {variable!r}")
    if len(series) < 2:
        return None
    a_all = np.concatenate([s.a_mid for s in series])
    if knots_m is not None:
        knots = np.asarray(knots_m, dtype=float)
        beta = _solve(_members(series, knots, variable))
        return CorrectionFit(knots, beta, variable, {}, int(a_all.size))
    candidates = (0, *KNOT_CANDIDATES) if n_knots is None else (0, int(n_knots))
    per_member = {k: _cv_scores(series, k, variable, a_all) for k in candidates}
    best = choose_knots(per_member) if n_knots is None else int(n_knots)
    if best == 0:
        return None
    knots = quantile_knots(a_all, best, variable)
    beta = _solve(_members(series, knots, variable))
    return CorrectionFit(knots, beta, variable, {k: float(v.sum()) for k, v in per_member.items()},
                         int(a_all.size))


def corrected(series: RateSeries, correction) -> RateSeries:
    """``series`` with g(ā) taken off its log rates (the noise likelihood's mean then includes g)."""
    from dataclasses import replace

    return replace(series, e=series.e - correction(series.a_mid))
