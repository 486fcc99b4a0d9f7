"""Fleet learning: a population prior for (log10 C, m) and the fleet's noise levels (SPEC §6).

Nominally identical components share a material, so their Paris constants are
draws from one population, θ_i = (log10 C_i, m_i) ~ N(μ, Σ).  A fit has four
steps, each a standard estimate:

1. **Per-component fits** (:func:`fit_component`): the Paris law integrated
   from the first reading gives the cycles at which the crack reaches each
   measured length; least squares of the crack-length residual (the cycle
   residual times the growth rate) over (log10 C, m, start offset).
   Without noise fitting the estimate's covariance is the Jacobian's, inflated
   for the residuals' autocorrelation (a crack path's deviations from a Paris
   line are smooth, not white, so the plain formula claims far too much
   precision); with it, step 3 supplies the covariance.
2. **Random effects** (:func:`random_effects`): θ̂_i ~ N(μ, Σ + V_i), with V_i
   each fit's own covariance, so a component with few or noisy readings counts
   for less; Σ by restricted maximum likelihood (REML), μ by generalised least
   squares.  A new member's prior is the predictive N(μ̂, Σ̂ + Cov(μ̂)).
3. **Noise levels** (:mod:`app.estimation.fleet_likelihood`): a first σ_v from
   the second differences of the fit residuals (white noise survives
   differencing, a smooth deviation does not), then (σ_v, σ_w, the disturbance's
   memory and stationary sd) by maximum restricted likelihood of the members'
   secant log growth rates under the filters' own model; each member's θ̂
   covariance for step 2 is the one that model implies.  The disturbance is kept
   only when it lowers the AIC against the same model without it; when it is, a
   member without a disturbance gets a prior of its own, step 2 redone with the
   path fits' own covariances (:func:`prior_without_disturbance`).
4. **Check** (:mod:`app.estimation.fleet_validation`): members tracked with the
   fit made without them, scored at 25/50/75 % of their span.

Optionally (``FleetSettings.rate_correction``) a shared model-form correction g(a) of the
log rate (:mod:`app.estimation.fleet_correction`) is fitted after step 1 from the members'
secant log rates; step 1 is then redone with g in the rate, step 3 takes the rates less g,
and the answer's ``rate_correction`` is what a member copies into its model.

Everything here is plain numpy/scipy over arrays; the service hands it the
stored measurements (:class:`ComponentHistory`) and stores the answer.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Annotated, Any, Literal

import numpy as np
from numpy.polynomial.legendre import leggauss
from pydantic import Field
from scipy.optimize import least_squares, minimize

from app.estimation.arrays import Array
from app.estimation.bounds import Flag
from app.estimation.config import ModelConfig, StrictModel
from app.estimation.fleet_correction import CorrectionFit, corrected, fit_rate_correction
from app.estimation.fleet_likelihood import (
    DISTURBANCE_PARAMETERS,
    REFERENCE_CYCLES,
    RateSeries,
    disturbance_supported,
    fit_noise_levels,
    rate_series,
)
from app.estimation.fleet_member import component_defaults
from app.estimation.fleet_validation import CHECKED_METHOD, calibration_report, member_records
from app.estimation.geometry import Geometry, make_geometry
from app.estimation.integration import RateCorrection

_LN10 = math.log(10.0)
#: Gauss–Legendre nodes per interval between two readings, in x = ln a.
_NODES, _WEIGHTS = leggauss(6)
#: Fewest usable components a fleet fit needs (SPEC §6).
MIN_COMPONENTS = 3
#: σ_w of a fit that does not fit the noise levels (the SPEC §4 default).
DEFAULT_PROCESS_NOISE = 0.05


class FleetTooSmall(ValueError):
    """Fewer than :data:`MIN_COMPONENTS` usable components; the message says which were left out."""


class FleetSettings(StrictModel):
    """Settings of a fleet fit (the body of ``POST /v1/fleets/{name}/prior``, all optional)."""

    #: Members with fewer readings are left out (and reported).
    min_measurements: Annotated[int, Field(ge=4, le=10_000, strict=True)] = 8
    #: Fit the noise levels by likelihood; False keeps the SPEC defaults (σ_w = 0.05, no disturbance).
    tune_noise: Flag = True
    #: Check the fit on its own members, cross-fitted (the answer's ``scores``).
    cross_check: Flag = True
    #: Particles and members of that check.
    n_particles: Annotated[int, Field(ge=100, le=5000, strict=True)] = 500
    max_scored_components: Annotated[int, Field(ge=3, le=200, strict=True)] = 24
    seed: Annotated[int, Field(ge=0, le=2**53 - 1, strict=True)] = 0  # exact in every JSON reader, as an asset's
    #: The shared model-form correction g(a) of the log rate (SPEC §6): piecewise linear in the
    #: crack length (``crack``) or its logarithm (``log_crack``), or none.
    rate_correction: Literal["none", "crack", "log_crack"] = "none"
    #: Knots of g; None chooses their number by cross-validation over members (may choose none).
    rate_correction_knots: Annotated[int, Field(ge=3, le=24, strict=True)] | None = None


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
                "cov": _plain(self.cov),
                "rms_residual_m": float(np.sqrt(np.mean(self.residuals_m ** 2))),
                "residual_lag1_autocorrelation": float(self.lag1)}


@dataclass
class FleetFit:
    """The fitted population and noise levels, with what they were fitted from."""

    mean: Array
    cov: Array                       # predictive: Σ̂ + Cov(μ̂)
    population_cov: Array            # Σ̂
    components: list[ComponentFit]
    excluded: list[dict[str, str]]
    noise: dict[str, Any]
    settings: FleetSettings
    #: cross-fitted calibration of the fit on its own members (:func:`cross_fitted_check`)
    scores: list[dict[str, Any]] = field(default_factory=list)
    #: the shared model-form correction g(a), or None (SPEC §6, :mod:`app.estimation.fleet_correction`)
    correction: CorrectionFit | None = None

    @property
    def n_measurements(self) -> int:
        return int(sum(c.n_measurements for c in self.components))

    def to_dict(self) -> dict[str, Any]:
        """The JSON answer of a fit (SPEC §6)."""
        corr = self.population_cov[0, 1] / math.sqrt(self.population_cov[0, 0] * self.population_cov[1, 1])
        return {
            "mean": [float(v) for v in self.mean],
            "cov": _plain(self.cov),
            "population_cov": _plain(self.population_cov),
            "correlation": float(corr),
            "n_components": len(self.components),
            "n_measurements": self.n_measurements,
            "per_component": [c.to_dict() for c in self.components],
            "excluded": list(self.excluded),
            "noise": dict(self.noise),
            "settings": self.settings.model_dump(),
            "scores": list(self.scores),
            "rate_correction": None if self.correction is None else self.correction.to_dict(),
        }


def _plain(a: Array) -> list[list[float]]:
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
    """Least-squares (log10 C, m) of one crack path (step 1 of the module docstring).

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


# ---------------------------------------------------------------- step 2: random effects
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
    """(μ̂, Σ̂, Cov(μ̂)) of θ̂_i ~ N(μ, Σ + V_i) by REML (step 2 of the module docstring).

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


# ---------------------------------------------------------------- step 3a: measurement noise
def measurement_noise(fits: Sequence[ComponentFit]) -> float:
    """σ_v from the second differences of the residuals, pooled over components.

    A white error of sd σ_v gives second differences of variance 6σ_v²; the
    smooth part of a path's deviation (process noise, disturbance) hardly
    survives two differences.  A robust scale (1.4826 × median absolute
    value) keeps a few bad readings from setting it.
    """
    parts = [np.diff(f.residuals_m, 2) for f in fits if f.residuals_m.size > 2]
    if not parts:
        raise ValueError("too few readings to estimate the measurement noise")
    return float(1.4826 * np.median(np.abs(np.concatenate(parts))) / math.sqrt(6.0))


# ---------------------------------------------------------------- the fit
def usable_fits(histories: Sequence[ComponentHistory], settings: FleetSettings
                ) -> tuple[list[ComponentFit], list[dict[str, str]]]:
    """Per-component fits of the histories that have enough readings and grow; the rest with a reason."""
    fits, excluded = [], []
    for h in histories:
        if h.cycles.size < settings.min_measurements:
            excluded.append({"key": h.key, "reason": f"{h.cycles.size} measurements "
                             f"(at least {settings.min_measurements} needed)"})
            continue
        try:
            fits.append(fit_component(h))
        except ValueError as exc:
            excluded.append({"key": h.key, "reason": str(exc)})
    return fits, excluded


def fit_fleet(histories: Sequence[ComponentHistory], settings: FleetSettings | None = None) -> FleetFit:
    """Fit the fleet's population prior and noise levels from its members' readings (SPEC §6).

    Raises :class:`FleetTooSmall` when fewer than :data:`MIN_COMPONENTS` members are usable.
    """
    settings = settings or FleetSettings()
    fits, excluded = usable_fits(histories, settings)
    if len(fits) < MIN_COMPONENTS:
        why = "; ".join(f"{e['key']}: {e['reason']}" for e in excluded)
        raise FleetTooSmall(f"the fleet has {len(fits)} usable component(s), at least {MIN_COMPONENTS} "
                            f"are needed" + (f" ({why})" if why else ""))
    by_key = {h.key: h for h in histories}
    members = [by_key[f.key] for f in fits]
    sigma_v = measurement_noise(fits)
    correction = None
    series: list[RateSeries] | None = None
    if settings.rate_correction != "none":
        series = member_series(members, sigma_v)[0]
        correction = fit_rate_correction(series, settings.rate_correction, settings.rate_correction_knots)
        if correction is not None:
            fits = refit_with_correction(members, fits, RateCorrection(correction.knots_m, correction.values,
                                                                      correction.variable))
    thetas = np.array([f.theta for f in fits])
    covs = np.array([f.cov for f in fits])
    if settings.tune_noise:
        noise, covs = fitted_noise(members, fits, sigma_v, correction)
    else:
        noise = {"measurement_noise_m": sigma_v, "process_noise": DEFAULT_PROCESS_NOISE,
                 "reference_cycles": REFERENCE_CYCLES, "disturbance_scale": 0.0,
                 "disturbance_memory_cycles": None, "tuned": False,
                 "measurement_noise_estimate_m": sigma_v}
    mu, sigma, cov_mu = random_effects(thetas, covs)
    if noise["disturbance_scale"] > 0.0:
        noise["without_disturbance"] |= prior_without_disturbance(fits)
    fit = FleetFit(mu, sigma + cov_mu, sigma, fits, excluded, noise, settings, correction=correction)
    if settings.cross_check:
        fit.scores = cross_fitted_check(members, thetas, covs, noise, settings,
                                        None if correction is None else correction.config())
    return fit


def prior_without_disturbance(fits: Sequence[ComponentFit]) -> dict[str, Any]:
    """The (log10 C, m) prior of a member that has no disturbance, when the fleet keeps one (step 2).

    The V_i of step 2 are the constants' covariances under the full noise model, whose
    disturbance accounts for part of each member's deviation from its Paris line; a method
    without a disturbance (``pf``, ``pf_mh``, ``resample_move``) cannot carry that part, so its
    prior must: the REML refitted with each path fit's own least-squares covariance
    (AR(1)-inflated, :func:`fit_component`), which credits none of the spread to a disturbance.
    Returns ``{"mean", "cov", "population_cov"}`` (``cov`` predictive, as in the answer's top level).
    """
    thetas = np.array([f.theta for f in fits])
    mu, sigma, cov_mu = random_effects(thetas, np.array([f.cov for f in fits]))
    return {"mean": [float(v) for v in mu], "cov": _plain(sigma + cov_mu), "population_cov": _plain(sigma)}


def member_series(members: Sequence[ComponentHistory], sigma_v: float) -> tuple[list[RateSeries], list[float]]:
    """The members' secant log-rate series (:func:`rate_series`) and observed spans; members
    with too little growth between readings are skipped."""
    series, spans = [], []
    for h in members:
        try:
            series.append(rate_series(h.key, make_geometry(h.model), h.cycles, h.values, sigma_v))
            spans.append(float(h.cycles[-1] - h.cycles[0]))
        except ValueError:
            continue
    return series, spans


def refit_with_correction(members: Sequence[ComponentHistory], fits: Sequence[ComponentFit],
                          correction: RateCorrection) -> list[ComponentFit]:
    """Step 1 again with the fleet's g(a) in the rate; a member whose refit fails keeps its first fit."""
    out = []
    for h, f in zip(members, fits, strict=True):
        try:
            out.append(fit_component(h, correction))
        except ValueError:
            out.append(f)
    return out


def fitted_noise(members: Sequence[ComponentHistory], fits: Sequence[ComponentFit],
                 sigma_v: float, correction: CorrectionFit | None = None) -> tuple[dict[str, Any], Array]:
    """Noise levels by maximum likelihood (step 3), and each member's θ̂ covariance under them.

    Two fits: with the OU disturbance (the settings of ``pf_upi`` and ``coupling_aware``)
    and without it (τ = 0: the increment noise a method with no disturbance needs).  A third,
    without it and with σ_v free, tests the disturbance (:func:`disturbance_supported`); when
    the readings do not support it, the fit's disturbance is none (τ = 0) and every method gets
    the levels without it.  With a
    rate correction g the secant log rates' mean includes g(ā) (it is taken off the rates).
    """
    series, spans = member_series(members, sigma_v)
    if correction is not None:
        g = RateCorrection(correction.knots_m, correction.values, correction.variable)
        series = [corrected(s, g) for s in series]
    if len(series) < MIN_COMPONENTS:
        raise FleetTooSmall(f"only {len(series)} member(s) grow enough between readings to fit the noise "
                            f"levels, at least {MIN_COMPONENTS} are needed")
    span = float(np.median(spans))
    with_u = fit_noise_levels(series, sigma_v, span)
    without_u = fit_noise_levels(series, sigma_v, span, with_disturbance=False,
                                 fixed_sigma_v=with_u.measurement_noise_m)
    nested = fit_noise_levels(series, sigma_v, span, with_disturbance=False)
    kept = disturbance_supported(with_u, nested)
    chosen = with_u if kept else without_u
    # each member's covariance of its constants under the full model, whether or not members get its
    # disturbance: the GLS information of its rate series, which allows for the rates' correlated
    # deviations (a member without a usable series keeps its autocorrelation-inflated one)
    by_key = dict(zip(with_u.keys, with_u.covs, strict=True))
    covs = np.array([by_key.get(f.key, f.cov) for f in fits])
    noise = {
        "measurement_noise_m": chosen.measurement_noise_m,
        "process_noise": chosen.process_noise,
        "reference_cycles": REFERENCE_CYCLES,
        "disturbance_scale": with_u.tau if kept else 0.0,
        "disturbance_memory_cycles": with_u.memory_cycles if kept else None,
        "without_disturbance": {"measurement_noise_m": without_u.measurement_noise_m,
                                "process_noise": without_u.process_noise},
        "disturbance": {"supported": kept, "fitted_scale": with_u.tau, "fitted_memory_cycles": with_u.memory_cycles,
                        "log_likelihood_gain": nested.neg_log_likelihood - with_u.neg_log_likelihood,
                        "parameters": DISTURBANCE_PARAMETERS,
                        "criterion": "kept when the gain exceeds its parameters (AIC)"},
        "tuned": True,
        "criterion": "maximum restricted likelihood of the members' secant log growth rates "
                     "(OU disturbance + increment noise + measurement noise), shared by the fleet",
        "log_likelihood": -with_u.neg_log_likelihood,
        "log_likelihood_without_disturbance": -without_u.neg_log_likelihood,
        "converged": with_u.converged and without_u.converged and nested.converged,
        "measurement_noise_estimate_m": sigma_v,
        "members_in_likelihood": len(series),
        "median_span_cycles": span,
    }
    return noise, covs


def cross_fitted_check(members: Sequence[ComponentHistory], thetas: Array, covs: Array,
                       noise: dict[str, Any], settings: FleetSettings,
                       rate_correction: dict[str, Any] | None = None) -> list[dict[str, float]]:
    """Calibration of the fit on its own members, each tracked with a prior fitted without it.

    The rate correction (if any) is the whole fleet's, not refitted without the member.
    """
    records: list[dict[str, float]] = []
    for i in scored_members(len(members), settings.max_scored_components):
        mu, sigma, cov_mu = random_effects(np.delete(thetas, i, axis=0), np.delete(covs, i, axis=0))
        defaults = component_defaults({"mean": mu, "cov": sigma + cov_mu, "noise": noise,
                                       "rate_correction": rate_correction}, CHECKED_METHOD)
        try:
            h = members[i]
            records += member_records(h.model, h.cycles, h.values, defaults, settings.n_particles, settings.seed + i)
        except ValueError:  # a member the filter cannot follow (e.g. a prior outside the support) is not scored
            continue
    return calibration_report(records)


def scored_members(n: int, at_most: int) -> list[int]:
    """Indices of the members the check tracks: all, or ``at_most`` spread evenly."""
    if n <= at_most:
        return list(range(n))
    return sorted({int(round(v)) for v in np.linspace(0, n - 1, at_most)})
