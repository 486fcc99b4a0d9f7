"""Step 1 of a fleet fit: the least-squares Paris constants of one member's crack path (SPEC §6).

The Paris law integrated from the first reading gives the cycles at which the crack
reaches each measured length; least squares of the crack-length residual (the cycle
residual times the growth rate) over (log10 C, m, start offset).  The estimate's
covariance is the Jacobian's, inflated for the residuals' autocorrelation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.polynomial.legendre import leggauss
from scipy.optimize import least_squares

from app.estimation.arrays import Array
from app.estimation.config import ModelConfig
from app.estimation.geometry import Geometry, make_geometry
from app.estimation.integration import RateCorrection

_LN10 = math.log(10.0)
#: Gauss–Legendre nodes per interval between two readings, in x = ln a.
_NODES, _WEIGHTS = leggauss(6)


@dataclass(frozen=True)
class ComponentHistory:
    """The stored raw measurements of one fleet member, in cycle order."""

    key: str
    model: ModelConfig
    cycles: Array
    values: Array

    def __post_init__(self) -> None:
        c, v = np.asarray(self.cycles, dtype=float), np.asarray(self.values, dtype=float)
        if c.ndim != 1 or c.shape != v.shape:
            raise ValueError(f"{self.key}: cycles and values must be 1-d arrays of one length")
        if c.size > 1 and not np.all(np.diff(c) > 0):
            raise ValueError(f"{self.key}: cycles must increase strictly")
        object.__setattr__(self, "cycles", c)
        object.__setattr__(self, "values", v)


@dataclass(frozen=True)
class ComponentFit:
    """Least-squares Paris constants of one component and their covariance."""

    key: str
    n_measurements: int
    theta: Array          # (log10 C, m)
    cov: Array            # 2 × 2, plain least squares inflated for the residuals' autocorrelation
    residuals_m: Array    # crack-length residuals at the readings
    lag1: float           # lag-1 autocorrelation of the residuals

    def to_dict(self) -> dict[str, Any]:
        return {"key": self.key, "n_measurements": self.n_measurements,
                "log10_c": float(self.theta[0]), "m": float(self.theta[1]),
                "cov": plain(self.cov),
                "rms_residual_m": float(np.sqrt(np.mean(self.residuals_m ** 2))),
                "residual_lag1_autocorrelation": float(self.lag1)}



def plain(a: Array) -> list[list[float]]:
    """A 2 × 2 covariance as JSON lists, symmetrised."""
    sym = 0.5 * (np.asarray(a) + np.asarray(a).T)
    return [[float(v) for v in row] for row in sym]


# ---------------------------------------------------------------- step 1: per component
def _interval_cycles(geometry: Geometry, y: Array, ell_ref: float, m: float, log_dk_ref: float,
                     correction: RateCorrection | None = None) -> Array:
    """Cycles of Paris growth between successive crack lengths ``y`` (signed, vectorised).

    ∫ a·exp(−ℓ_ref − m·(lnΔK(a) − lnΔK_ref) − g(a)) d ln a on each [ln y_k, ln y_{k+1}],
    with ℓ_ref the log rate at the reference ΔK and g the rate correction (0 without one).
    """
    x0, x1 = np.log(y[:-1]), np.log(y[1:])
    half = 0.5 * (x1 - x0)
    x = (0.5 * (x0 + x1))[:, None] + half[:, None] * _NODES[None, :]
    log_dk = geometry.log_delta_k_from_log_a(x)
    if correction is None:
        integrand = np.exp(x - ell_ref - m * (log_dk - log_dk_ref))
    else:
        integrand = np.exp(x - ell_ref - m * (log_dk - log_dk_ref) - correction.of_log_a(x))
    return (integrand @ _WEIGHTS) * half


def _lag1(r: Array) -> float:
    d = r - r.mean()
    den = float(d @ d)
    return float(d[1:] @ d[:-1] / den) if den > 0 else 0.0


def fit_component(history: ComponentHistory, correction: RateCorrection | None = None) -> ComponentFit:
    """Least-squares (log10 C, m) of one crack path (step 1 of :mod:`app.estimation.fleet.fit`).

    ``correction``: the fleet's g(a), part of the rate along the path (SPEC §6).

    The model is N_k = N_0 + t₀ + T(y_0 → y_k; θ): the cycles at which the Paris
    law, started at the first reading, reaches each reading; the residual in
    metres is the cycle residual times the growth rate at y_k.  The rate is
    written about the path's mid ΔK, ℓ = ln C + m·lnΔK_ref, which decorrelates
    the two constants for the optimiser.  ValueError when the path does not grow.
    """
    model = history.model
    geometry = make_geometry(model)
    c, y = history.cycles, history.values
    if c.size < 4:
        raise ValueError("fewer than 4 readings")
    if not (np.all(np.isfinite(y)) and y.min() > 0):
        raise ValueError("readings must be positive crack lengths")
    # the geometry's limit ends a path: readings at or past it carry no growth information
    keep = y < 0.999 * geometry.upper_limit_m
    c, y = c[keep], y[keep]
    if c.size < 4 or y[-1] <= y[0] * (1 + 1e-6):
        raise ValueError("the crack does not grow over the readings")
    a_mid = math.sqrt(y[0] * y[-1])
    log_dk_ref = float(geometry.log_delta_k_from_log_a(np.array([math.log(a_mid)]))[0])
    slope = (y[-1] - y[0]) / (c[-1] - c[0])
    m0 = 3.0  # a typical Paris exponent: the start only
    ell0 = math.log(slope)

    def predicted(p: Array) -> Array:
        steps = _interval_cycles(geometry, y, p[0], p[1], log_dk_ref, correction)
        return c[0] + p[2] + np.concatenate(([0.0], np.cumsum(steps)))

    def rate(p: Array) -> Array:
        log_dk = geometry.log_delta_k_from_log_a(np.log(y))
        if correction is not None:
            return np.exp(p[0] + p[1] * (log_dk - log_dk_ref) + correction(y))
        return np.exp(p[0] + p[1] * (log_dk - log_dk_ref))

    span = c[-1] - c[0]

    def residual(p: Array) -> Array:
        return (c - predicted(p)) * rate(p) / span  # metres per cycle of span: well scaled for LM

    with np.errstate(over="ignore", invalid="ignore"):
        sol = least_squares(residual, np.array([ell0, m0, 0.0]), x_scale=np.array([1.0, 1.0, 0.01 * span]),
                            method="lm", max_nfev=400)
    p = sol.x
    if not np.all(np.isfinite(p)):
        raise ValueError("the fit did not converge")
    r = sol.fun * span
    dof = max(r.size - 3, 1)
    s2 = float(r @ r) / dof
    jac = sol.jac * span
    try:
        cov_p = np.linalg.inv(jac.T @ jac) * s2
    except np.linalg.LinAlgError as exc:
        raise ValueError("the fit is degenerate") from exc
    rho = max(_lag1(r), 0.0)
    inflation = (1.0 + rho) / max(1.0 - rho, 1e-3)   # n / n_eff for an AR(1) residual
    cov_p = cov_p[:2, :2] * inflation
    # (ℓ, m) → (log10 C, m): log10 C = (ℓ − m·lnΔK_ref)/ln10
    jt = np.array([[1.0 / _LN10, -log_dk_ref / _LN10], [0.0, 1.0]])
    theta = np.array([(p[0] - p[1] * log_dk_ref) / _LN10, p[1]])
    return ComponentFit(history.key, int(history.cycles.size), theta, jt @ cov_p @ jt.T, r, rho)
