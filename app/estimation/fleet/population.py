"""Step 2 of a fleet fit: the population of (log10 C, m) by random effects (SPEC §6).

θ̂_i ~ N(μ, Σ + V_i), with V_i each member fit's own covariance, so a component with
few or noisy readings counts for less; Σ by restricted maximum likelihood (REML), μ by
generalised least squares.  A new member's prior is the predictive N(μ̂, Σ̂ + Cov(μ̂)).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy.optimize import minimize

from app.estimation.arrays import Array
from app.estimation.fleet.component import ComponentFit, plain


def _sigma_from(chol: Array) -> Array:
    """Σ = L·Lᵀ from (ln L00, L10, ln L11): positive definite for any three numbers."""
    l00, l10, l11 = math.exp(chol[0]), chol[1], math.exp(chol[2])
    return np.array([[l00 * l00, l00 * l10], [l00 * l10, l10 * l10 + l11 * l11]])


def _reml_terms(chol: Array, thetas: Array, covs: Array) -> tuple[float, Array, Array]:
    """−REML log-likelihood for Σ = :func:`_sigma_from` (``chol``), with μ̂ and Cov(μ̂)."""
    total = covs + _sigma_from(chol)
    prec = np.linalg.inv(total)
    info = prec.sum(axis=0)
    cov_mu = np.linalg.inv(info)
    mu = cov_mu @ np.einsum("kij,kj->i", prec, thetas)
    d = thetas - mu
    quad = float(np.einsum("ki,kij,kj->", d, prec, d))
    _, logdet = np.linalg.slogdet(total)
    _, logdet_info = np.linalg.slogdet(info)
    return 0.5 * (float(logdet.sum()) + logdet_info + quad), mu, cov_mu


def random_effects(thetas: Array, covs: Array) -> tuple[Array, Array, Array]:
    """(μ̂, Σ̂, Cov(μ̂)) of θ̂_i ~ N(μ, Σ + V_i) by REML (step 2 of :mod:`app.estimation.fleet.fit`).

    Σ is parametrised by its Cholesky factor (log-diagonal), so every candidate
    is positive definite; the start is the sample covariance less the mean V_i
    (floored), and scipy's BFGS does the rest.
    """
    thetas, covs = np.asarray(thetas, dtype=float), np.asarray(covs, dtype=float)
    if thetas.shape[0] < 2:
        raise ValueError("random effects need at least two components")
    sample = np.cov(thetas.T) if thetas.shape[0] > 2 else np.diag(thetas.var(axis=0) + 1e-6)
    start = sample - covs.mean(axis=0)
    floor = 1e-4 * (float(np.diag(sample).min()) + 1e-12)  # eigenvalues floored: a PD start
    vals, vecs = np.linalg.eigh(0.5 * (start + start.T))
    start = (vecs * np.maximum(vals, floor)) @ vecs.T
    l0 = np.linalg.cholesky(start)
    x0 = np.array([math.log(l0[0, 0]), l0[1, 0], math.log(l0[1, 1])])
    res = minimize(lambda x: _reml_terms(x, thetas, covs)[0], x0, method="BFGS")
    x = res.x if np.all(np.isfinite(res.x)) else x0
    _, mu, cov_mu = _reml_terms(x, thetas, covs)
    return mu, _sigma_from(x), cov_mu



def prior_without_disturbance(fits: Sequence[ComponentFit]) -> dict[str, Any]:
    """The (log10 C, m) prior of a member that has no disturbance, when the fleet keeps one (step 2).

    The V_i of step 2 are the constants' covariances under the full noise model, whose
    disturbance accounts for part of each member's deviation from its Paris line; a method
    without a disturbance (``pf``, ``pf_mh``, ``resample_move``) cannot carry that part, so its
    prior must: the REML refitted with each path fit's own least-squares covariance
    (AR(1)-inflated, :func:`app.estimation.fleet.component.fit_component`), which credits none of the
    spread to a disturbance.
    Returns ``{"mean", "cov", "population_cov"}`` (``cov`` predictive, as in the answer's top level).
    """
    thetas = np.array([f.theta for f in fits])
    mu, sigma, cov_mu = random_effects(thetas, np.array([f.cov for f in fits]))
    return {"mean": [float(v) for v in mu], "cov": plain(sigma + cov_mu), "population_cov": plain(sigma)}
