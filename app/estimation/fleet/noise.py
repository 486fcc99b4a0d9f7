"""Step 3 of a fleet fit: the fleet's noise levels (SPEC §6).

A first σ_v from the second differences of the per-member fit residuals, then the
noise levels by maximum restricted likelihood of the members' secant log growth
rates (:mod:`app.estimation.fleet.likelihood`), with each member's θ̂ covariance
under them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from app.estimation.arrays import Array
from app.estimation.fleet.component import ComponentFit, ComponentHistory
from app.estimation.fleet.correction import CorrectionFit, corrected
from app.estimation.fleet.likelihood import (
    DISTURBANCE_PARAMETERS,
    REFERENCE_CYCLES,
    RateSeries,
    disturbance_supported,
    fit_noise_levels,
    rate_series,
)
from app.estimation.fleet.settings import MIN_COMPONENTS, FleetTooSmall
from app.estimation.geometry import make_geometry
from app.estimation.integration import RateCorrection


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
