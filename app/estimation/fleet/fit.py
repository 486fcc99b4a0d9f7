"""Fleet learning: a population prior for (log10 C, m) and the fleet's noise levels (SPEC §6).

Nominally identical components share a material, so their Paris constants are
draws from one population, θ_i = (log10 C_i, m_i) ~ N(μ, Σ).  A fit has four
steps, each a standard estimate:

1. **Per-component fits** (:func:`app.estimation.fleet.component.fit_component`): the Paris law integrated
   from the first reading gives the cycles at which the crack reaches each
   measured length; least squares of the crack-length residual (the cycle
   residual times the growth rate) over (log10 C, m, start offset).
   Without noise fitting the estimate's covariance is the Jacobian's, inflated
   for the residuals' autocorrelation (a crack path's deviations from a Paris
   line are smooth, not white, so the plain formula claims far too much
   precision); with it, step 3 supplies the covariance.
2. **Random effects** (:func:`app.estimation.fleet.population.random_effects`): θ̂_i ~ N(μ, Σ + V_i), with V_i
   each fit's own covariance, so a component with few or noisy readings counts
   for less; Σ by restricted maximum likelihood (REML), μ by generalised least
   squares.  A new member's prior is the predictive N(μ̂, Σ̂ + Cov(μ̂)).
3. **Noise levels** (:mod:`app.estimation.fleet.noise`, :mod:`app.estimation.fleet.likelihood`): a first σ_v from
   the second differences of the fit residuals (white noise survives
   differencing, a smooth deviation does not), then (σ_v, σ_w, the disturbance's
   memory and stationary sd) by maximum restricted likelihood of the members'
   secant log growth rates under the filters' own model; each member's θ̂
   covariance for step 2 is the one that model implies.  The disturbance is kept
   only when it lowers the AIC against the same model without it; when it is, a
   member without a disturbance gets a prior of its own, step 2 redone with the
   path fits' own covariances (:func:`app.estimation.fleet.population.prior_without_disturbance`).
4. **Check** (:mod:`app.estimation.fleet.validation`): members tracked with the
   fit made without them, scored at 25/50/75 % of their span.

Optionally (``FleetSettings.rate_correction``) a shared model-form correction g(a) of the
log rate (:mod:`app.estimation.fleet.correction`) is fitted after step 1 from the members'
secant log rates; step 1 is then redone with g in the rate, step 3 takes the rates less g,
and the answer's ``rate_correction`` is what a member copies into its model.

Everything here is plain numpy/scipy over arrays; the service hands it the
stored measurements (:class:`ComponentHistory`) and stores the answer.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from app.estimation.arrays import Array
from app.estimation.fleet.component import ComponentFit, ComponentHistory, fit_component, plain
from app.estimation.fleet.correction import CorrectionFit, fit_rate_correction
from app.estimation.fleet.likelihood import REFERENCE_CYCLES, RateSeries
from app.estimation.fleet.member import component_defaults
from app.estimation.fleet.noise import fitted_noise, measurement_noise, member_series
from app.estimation.fleet.population import prior_without_disturbance, random_effects
from app.estimation.fleet.settings import DEFAULT_PROCESS_NOISE, MIN_COMPONENTS, FleetSettings, FleetTooSmall
from app.estimation.fleet.validation import CHECKED_METHOD, calibration_report, member_records
from app.estimation.integration import RateCorrection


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
    #: the shared model-form correction g(a), or None (SPEC §6, :mod:`app.estimation.fleet.correction`)
    correction: CorrectionFit | None = None

    @property
    def n_measurements(self) -> int:
        return int(sum(c.n_measurements for c in self.components))

    def to_dict(self) -> dict[str, Any]:
        """The JSON answer of a fit (SPEC §6)."""
        corr = self.population_cov[0, 1] / math.sqrt(self.population_cov[0, 0] * self.population_cov[1, 1])
        return {
            "mean": [float(v) for v in self.mean],
            "cov": plain(self.cov),
            "population_cov": plain(self.population_cov),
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
