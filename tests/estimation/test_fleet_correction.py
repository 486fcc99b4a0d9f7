"""The fleet's model-form correction g(a) (SPEC §6, app.estimation.fleet.correction).

Synthetic fleets of infinite plates are simulated independently of the engine: the crack grows
in small steps of the power-law variable Y = a^{1−m/2} at the rate C·e^{g(a)}·(Δσ√π)^m, with g
taken at the start of each 25-cycle step, each increment multiplied by a mean-one log-normal
factor (log-sd σ_w·√(ΔN/ΔN_ref)) and read with N(0, σ_v²) errors.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.estimation.config import ModelConfig
from app.estimation.fleet.component import ComponentHistory
from app.estimation.fleet.correction import choose_knots, fit_rate_correction, hat_basis, quantile_knots
from app.estimation.fleet.fit import fit_fleet
from app.estimation.fleet.likelihood import rate_series
from app.estimation.fleet.member import component_defaults, member_configs
from app.estimation.fleet.settings import FleetSettings
from app.estimation.geometry import make_geometry
from app.estimation.integration import RateCorrection

DELTA_SIGMA, A0, A_END = 75.0, 0.01, 0.05
MU = np.array([math.log10(1.5e-10), 3.8])
SD, RHO = np.array([0.2, 0.08]), -0.9
SIGMA = np.array([[SD[0] ** 2, RHO * SD[0] * SD[1]], [RHO * SD[0] * SD[1], SD[1] ** 2]])
MODEL = ModelConfig.model_validate({
    "geometry": {"type": "infinite_plate"}, "load": {"delta_sigma_mpa": DELTA_SIGMA}, "critical_crack_m": A_END,
    "measurement_noise_m": 2e-5, "prior": {"crack_m": {"mean": A0}, "log10_c": {"mean": MU[0]}, "m": {"mean": MU[1]}}})
TRUE_KNOTS = np.array([0.01, 0.015, 0.02, 0.03, 0.04, 0.05])
TRUE_VALUES = np.array([-0.25, 0.05, 0.12, 0.0, -0.1, 0.05])
SIGMA_W, SIGMA_V = 0.02, 2e-5


def simulate_member(theta, rng, g, step=25.0, every=8):
    log10_c, m = theta
    k = 1.0 - m / 2.0
    rate0 = 10.0 ** log10_c * (DELTA_SIGMA * math.sqrt(math.pi)) ** m
    s = SIGMA_W * math.sqrt(step / 1000.0)
    a, t, j = A0, 0.0, 0
    cycles, values = [0.0], [A0 + SIGMA_V * rng.standard_normal()]
    while True:
        y = a ** k + k * rate0 * math.exp(g(a)) * step
        a_det = y ** (1.0 / k) if y > 0 else math.inf
        a += (a_det - a) * math.exp(s * rng.standard_normal() - 0.5 * s * s)
        t += step
        j += 1
        if a >= A_END:
            return np.array(cycles), np.array(values)
        if j % every == 0:
            cycles.append(t)
            values.append(a + SIGMA_V * rng.standard_normal())


def simulate_fleet(n, seed, values=TRUE_VALUES):
    rng = np.random.default_rng(seed)
    g = RateCorrection(TRUE_KNOTS, values)
    thetas = rng.multivariate_normal(MU, SIGMA, size=n)
    return [ComponentHistory(f"c{i}", MODEL, *simulate_member(th, rng, lambda a: float(g(a)))) for i, th in
            enumerate(thetas)]


@pytest.fixture(scope="module")
def fleet():
    return simulate_fleet(24, seed=5)


def _series(histories):
    geometry = make_geometry(MODEL)
    return [rate_series(h.key, geometry, h.cycles, h.values, SIGMA_V) for h in histories]


def _orthogonal_part(values, series):
    """values at the pooled mid cracks less their least-squares fit on {1, ln ΔK} (pooled)."""
    x = np.vstack([s.x for s in series])
    coef, *_ = np.linalg.lstsq(x, values, rcond=None)
    return values - x @ coef


# ------------------------------------------------------------------ basis and knots
def test_hat_basis_interpolates_and_sums_to_one():
    knots = np.array([0.01, 0.02, 0.04])
    a = np.array([0.005, 0.015, 0.03, 0.05])
    phi = hat_basis(a, knots, "crack")
    np.testing.assert_allclose(phi, [[1, 0, 0], [0.5, 0.5, 0], [0, 0.5, 0.5], [0, 0, 1]])
    np.testing.assert_allclose(hat_basis(a, knots, "log_crack").sum(axis=1), 1.0)
    assert quantile_knots(np.linspace(0.01, 0.05, 101), 5, "crack") == pytest.approx([0.01, 0.02, 0.03, 0.04, 0.05])


# ------------------------------------------------------------------ the fit
@pytest.mark.parametrize("variable", ["crack", "log_crack"])
def test_the_fitted_g_is_orthogonal_to_one_and_log_delta_k_over_the_fleet(fleet, variable):
    series = _series(fleet)
    fit = fit_rate_correction(series, variable)
    assert fit is not None
    g = RateCorrection(fit.knots_m, fit.values, variable)
    gv = np.concatenate([g(s.a_mid) for s in series])
    x = np.vstack([s.x for s in series])
    # Σ g(ā)·[ln 10, ln ΔK(ā)] = 0 to rounding, relative to the size of g
    assert np.abs(x.T @ gv).max() <= 1e-9 * np.abs(x).max() * np.abs(gv).sum()


def test_a_known_g_is_recovered(fleet):
    """With the true knots, the fitted g matches the part of the true g orthogonal to {1, ln ΔK}
    (the rest is C and m's) within 0.03 in the log rate everywhere on the fleet's intervals,
    against a true g that spans 0.37; its rms error is under 0.01."""
    series = _series(fleet)
    fit = fit_rate_correction(series, "crack", knots_m=TRUE_KNOTS)
    a = np.concatenate([s.a_mid for s in series])
    fitted = RateCorrection(fit.knots_m, fit.values)(a)
    target = _orthogonal_part(RateCorrection(TRUE_KNOTS, TRUE_VALUES)(a), series)
    err = fitted - target
    assert np.abs(err).max() < 0.03
    assert math.sqrt(np.mean(err ** 2)) < 0.01


def test_the_one_standard_error_rule_by_hand():
    """Totals 4.2 / 3.55 / 3.5 for K = 0 / 4 / 8. K = 4 is 0.05 above the best, within the paired
    se sd([−.08, .12, −.04, .05])·√4 = 0.180; K = 0 is 0.70 above, beyond its se 0.154: K = 4."""
    scores = {0: np.array([1.0, 1.2, 0.9, 1.1]), 4: np.array([0.70, 1.10, 0.80, 0.95]),
              8: np.array([0.78, 0.98, 0.84, 0.90])}
    assert choose_knots(scores) == 4
    # with the same totals but paired differences this steady, K = 4 is not within one se of K = 8
    scores[4] = scores[8] + np.array([0.02, 0.02, 0.01, 0.0])
    assert choose_knots(scores) == 8


def test_cross_validation_finds_the_knots_a_fleet_needs(fleet):
    """K chosen from the data: some correction for a fleet with g, none for a plain Paris fleet."""
    fit = fit_rate_correction(_series(fleet), "crack")
    assert fit is not None and fit.cv_scores[0] > min(fit.cv_scores.values())
    assert len(fit.knots_m) >= 4
    plain = simulate_fleet(24, seed=6, values=np.zeros(TRUE_VALUES.size))
    assert fit_rate_correction(_series(plain), "crack") is None


def test_the_fleet_fit_carries_g_to_its_members(fleet):
    """fit_fleet with rate_correction = "crack": the answer has the block, its per-member constants
    are the path fits with g in the rate (closer to the truth than without), and a member created
    from the fit gets g in its model; without the setting nothing changes."""
    plain = fit_fleet(fleet, FleetSettings(cross_check=False))
    fit = fit_fleet(fleet, FleetSettings(cross_check=False, rate_correction="crack"))
    d = fit.to_dict()
    assert plain.to_dict()["rate_correction"] is None and d["rate_correction"] is not None
    rc = d["rate_correction"]
    assert rc["variable"] == "crack" and len(rc["knots_m"]) == len(rc["values"]) >= 4
    # the secant rates less g fit the noise model better than the rates themselves
    assert d["noise"]["log_likelihood"] > plain.to_dict()["noise"]["log_likelihood"]
    defaults = component_defaults(d, "coupling_aware")
    assert defaults["model"]["rate_correction"] == {k: rc[k] for k in ("knots_m", "values", "variable")}
    assert "rate_correction" not in component_defaults(plain.to_dict(), "pf")["model"]
    model, _ = member_configs(MODEL.model_dump(mode="json", exclude_none=True), A0, defaults, "coupling_aware")
    assert ModelConfig.model_validate(model).rate_correction.knots_m == rc["knots_m"]
    for method in ("pf", "pf_mh", "pf_upi", "resample_move"):  # SPEC §6: members use g, whatever the method
        assert component_defaults(d, method)["model"]["rate_correction"] == defaults["model"]["rate_correction"]

    # the per-member constants are refitted with g in the rate: with them and g, the log cycles between
    # every 5th reading (integrated here, apart from the engine) come out closer than with the plain
    # fit's constants, with g or without
    def gap_error(per_component, knots, values):
        errors = []
        for h, c in zip(fleet, per_component, strict=True):
            for k in range(0, len(h.cycles) - 5, 5):
                a = np.linspace(h.values[k], h.values[k + 5], 400)
                rate = (10.0 ** c["log10_c"] * np.exp(np.interp(a, knots, values))
                        * (DELTA_SIGMA * np.sqrt(math.pi * a)) ** c["m"])
                predicted = np.trapezoid(1.0 / rate, a)
                errors.append(math.log(predicted / (h.cycles[k + 5] - h.cycles[k])))
        return math.sqrt(np.mean(np.square(errors)))

    with_g = gap_error(d["per_component"], rc["knots_m"], rc["values"])
    without = gap_error(plain.to_dict()["per_component"], [A0], [0.0])
    plain_constants_with_g = gap_error(plain.to_dict()["per_component"], rc["knots_m"], rc["values"])
    # measured: 0.008 against 0.13 without g and 0.10 with g on the plain constants
    assert with_g < 0.5 * plain_constants_with_g < 0.5 * without, (with_g, plain_constants_with_g, without)
