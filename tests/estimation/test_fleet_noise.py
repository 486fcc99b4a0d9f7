"""The fleet's noise levels (SPEC §6): likelihood, recovery, cross-fitted check.

Synthetic fleets are simulated here independently of the engine's transition: the infinite
plate grows exactly in Y = a^{1−m/2} between steps, at the rate C·e^u·(Δσ√π)^m, with u an
Ornstein–Uhlenbeck log-rate deviation (exact AR(1) steps) and each increment multiplied by a
mean-one log-normal factor of log-sd σ_w·√(ΔN/ΔN_ref); readings add N(0, σ_v²).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.estimation.config import ModelConfig
from app.estimation.fleet.component import ComponentHistory
from app.estimation.fleet.fit import fit_fleet
from app.estimation.fleet.likelihood import (
    NoiseFit,
    RateSeries,
    disturbance_supported,
    fit_noise_levels,
    member_gls,
    rate_series,
)
from app.estimation.fleet.member import component_defaults, member_configs
from app.estimation.fleet.population import random_effects
from app.estimation.fleet.settings import FleetSettings, FleetTooSmall
from app.estimation.fleet.validation import calibration_report, interval_score
from app.estimation.geometry import make_geometry
from app.estimation.paris import ParisModel

DELTA_SIGMA, A0, A_END = 75.0, 0.01, 0.05
MU = np.array([math.log10(1.5e-10), 3.8])
SD, RHO = np.array([0.25, 0.1]), -0.9
SIGMA = np.array([[SD[0] ** 2, RHO * SD[0] * SD[1]], [RHO * SD[0] * SD[1], SD[1] ** 2]])
MODEL = ModelConfig.model_validate({
    "geometry": {"type": "infinite_plate"}, "load": {"delta_sigma_mpa": DELTA_SIGMA}, "critical_crack_m": A_END,
    "measurement_noise_m": 2e-4, "prior": {"crack_m": {"mean": A0}, "log10_c": {"mean": MU[0]}, "m": {"mean": MU[1]}}})


def simulate_member(theta, rng, *, tau, memory, sigma_w, sigma_v, step=50.0):
    """One plate crack from A0 until A_END, read every ``step`` cycles (module docstring)."""
    log10_c, m = theta
    k = 1.0 - m / 2.0
    rate0 = 10.0 ** log10_c * (DELTA_SIGMA * math.sqrt(math.pi)) ** m
    a, t, u = A0, 0.0, (tau * rng.standard_normal() if tau > 0 else 0.0)
    cycles, values = [0.0], [A0 + sigma_v * rng.standard_normal()]
    phi = math.exp(-step / memory) if tau > 0 else 0.0
    s = sigma_w * math.sqrt(step / 1000.0)
    while True:
        y = a ** k + k * rate0 * math.exp(u) * step
        a_det = y ** (1.0 / k) if y > 0 else math.inf
        a += (a_det - a) * math.exp(s * rng.standard_normal() - 0.5 * s * s)
        t += step
        if tau > 0:
            u = phi * u + tau * math.sqrt(1.0 - phi * phi) * rng.standard_normal()
        if a >= A_END:
            return np.array(cycles), np.array(values)
        cycles.append(t)
        values.append(a + sigma_v * rng.standard_normal())


def simulate_fleet(n, seed, **noise):
    rng = np.random.default_rng(seed)
    thetas = rng.multivariate_normal(MU, SIGMA, size=n)
    out = []
    for i, th in enumerate(thetas):
        c, y = simulate_member(th, rng, **noise)
        out.append(ComponentHistory(f"c{i}", MODEL, c, y))
    return out


def _series(histories, sigma_v0):
    geometry = make_geometry(MODEL)
    return [rate_series(h.key, geometry, h.cycles, h.values, sigma_v0) for h in histories]


# ------------------------------------------------------------------ formulas
def test_member_reml_term_matches_the_dense_formula():
    """member_gls: θ̂ is GLS, its covariance (XᵀC⁻¹X)⁻¹, the term ½[ln|C| + ln|XᵀC⁻¹X| + rᵀC⁻¹r]
    with C built by hand from its three parts and e corrected by s²/2 + σ_v²/Δy²."""
    rng = np.random.default_rng(3)
    k = 7
    dy = rng.uniform(1e-3, 3e-3, k)
    gaps = rng.uniform(80, 120, k)
    t = np.cumsum(gaps) - gaps / 2
    x = np.column_stack((np.full(k, math.log(10)), rng.uniform(2.5, 3.5, k)))
    bbt = np.diag(2 / dy ** 2)
    for i in range(k - 1):
        bbt[i, i + 1] = bbt[i + 1, i] = -1 / (dy[i] * dy[i + 1])
    e = x @ np.array([-9.8, 3.8]) + 0.05 * rng.standard_normal(k)
    series = RateSeries("s", e, x, t, gaps, bbt)
    tau, memory, sw, sv = 0.12, 300.0, 0.04, 1e-4
    s2 = sw ** 2 * gaps / 1000.0
    c = tau ** 2 * np.exp(-np.abs(t[:, None] - t[None, :]) / memory) + np.diag(s2) + sv ** 2 * bbt
    ee = e + s2 / 2 + sv ** 2 / dy ** 2
    ci = np.linalg.inv(c)
    info = x.T @ ci @ x
    theta = np.linalg.solve(info, x.T @ ci @ ee)
    r = ee - x @ theta
    want = 0.5 * (np.linalg.slogdet(c)[1] + np.linalg.slogdet(info)[1] + r @ ci @ r)
    term, got_theta, got_cov = member_gls(series, tau, memory, sw, sv)
    assert term == pytest.approx(want, rel=1e-10)
    np.testing.assert_allclose(got_theta, theta, rtol=1e-10)
    np.testing.assert_allclose(got_cov, np.linalg.inv(info), rtol=1e-10)


def test_rate_series_by_hand():
    """Secant log rates of the kept intervals: a reading that grew less than 10 σ_v since the last
    kept one, and one at the geometry's upper limit (1 m for an infinite plate), are skipped; the
    design is [ln 10, ln(Δσ√(π·ā))] and B·Bᵀ of the differenced reading errors is tridiagonal."""
    cycles = np.array([0.0, 100.0, 200.0, 250.0, 300.0, 400.0, 500.0])
    values = np.array([0.010, 0.011, 0.012, 0.01201, 0.013, 0.014, 1.0])
    s = rate_series("k", make_geometry(MODEL), cycles, values, 1e-5)
    a_mid = np.array([0.0105, 0.0115, 0.0125, 0.0135])
    np.testing.assert_allclose(s.e, np.full(4, math.log(0.001 / 100.0)), rtol=1e-9)
    np.testing.assert_allclose(s.x[:, 0], math.log(10.0))
    np.testing.assert_allclose(s.x[:, 1], np.log(DELTA_SIGMA * np.sqrt(math.pi * a_mid)), rtol=1e-9)
    np.testing.assert_allclose(s.t, [50.0, 150.0, 250.0, 350.0])
    np.testing.assert_allclose(s.gaps, 100.0)
    np.testing.assert_allclose(s.a_mid, a_mid, rtol=1e-12)
    expected = np.diag(np.full(4, 2e6)) + np.diag(np.full(3, -1e6), 1) + np.diag(np.full(3, -1e6), -1)
    np.testing.assert_allclose(s.bbt, expected, rtol=1e-9)
    with pytest.raises(ValueError, match="too little growth"):
        rate_series("k", make_geometry(MODEL), cycles[:4], values[:4], 1e-5)


def test_interval_score_by_hand():
    assert interval_score(10.0, 20.0, 15.0) == 10.0          # inside: the width
    assert interval_score(10.0, 20.0, 8.0) == 10.0 + 20 * 2  # 2 below: + (2/0.1)·2
    assert interval_score(10.0, 20.0, 21.0) == 10.0 + 20 * 1


def test_calibration_report_aggregates_per_stage():
    recs = [{"stage": 0.25, "relative_error": e, "covered": c, "relative_width": w, "relative_interval_score": s}
            for e, c, w, s in ((0.1, True, 0.3, 0.3), (0.3, False, 0.2, 1.0), (0.2, True, 0.5, 0.5))]
    (row,) = calibration_report(recs)
    assert row == {"stage": 0.25, "members": 3, "median_relative_error": 0.2, "coverage_90": 2 / 3,
                   "median_relative_width": 0.3, "mean_relative_interval_score": 0.6}


# ------------------------------------------------------------------ recovery
OU = dict(tau=0.15, memory=600.0, sigma_w=0.02, sigma_v=2e-4)


def test_likelihood_recovers_an_ou_disturbance_and_the_measurement_noise():
    """A 40-member fleet with τ = 0.15, M = 600 cycles, σ_v = 0.2 mm (lives ≈ 3,000 cycles, readings
    every 50).  Over a few memories per life the likelihood pins the diffusion 2τ²/M better than τ
    and M apart (a long memory and a large τ look alike), so the tolerances are: σ_v within 15 %,
    τ within a factor 2, 2τ²/M within a factor 2.5, and the disturbance clearly preferred."""
    fleet = simulate_fleet(40, 12, **OU)
    fit = fit_noise_levels(_series(fleet, 2e-4), 2e-4, float(np.median([h.cycles[-1] for h in fleet])))
    without = fit_noise_levels(_series(fleet, 2e-4), 2e-4, float(np.median([h.cycles[-1] for h in fleet])),
                               with_disturbance=False, fixed_sigma_v=fit.measurement_noise_m)
    assert fit.measurement_noise_m == pytest.approx(OU["sigma_v"], rel=0.15)
    assert 0.5 * OU["tau"] <= fit.tau <= 2.0 * OU["tau"]
    truth = 2 * OU["tau"] ** 2 / OU["memory"]
    assert truth / 2.5 <= 2 * fit.tau ** 2 / fit.memory_cycles <= truth * 2.5
    assert without.neg_log_likelihood - fit.neg_log_likelihood > 20.0


def test_likelihood_finds_little_disturbance_where_there_is_none():
    """The same fleet without a disturbance: the fitted OU carries almost nothing (τ < 0.08, a
    diffusion under a fifth of the case above) and σ_v is still found within 15 %."""
    fleet = simulate_fleet(40, 12, **(OU | {"tau": 0.0}))
    fit = fit_noise_levels(_series(fleet, 2e-4), 2e-4, float(np.median([h.cycles[-1] for h in fleet])))
    assert fit.measurement_noise_m == pytest.approx(OU["sigma_v"], rel=0.15)
    assert fit.tau < 0.08
    assert 2 * fit.tau ** 2 / fit.memory_cycles < 0.2 * 2 * OU["tau"] ** 2 / OU["memory"]


def _noise_fit(neg_log_likelihood: float) -> NoiseFit:
    return NoiseFit(0.1, 1.0, 0.05, 1e-4, np.zeros((1, 2)), np.zeros((1, 2, 2)), ["c"], neg_log_likelihood, True)


@pytest.mark.parametrize(("gain", "kept"), [(2.5, True), (2.0, False), (1.0, False), (-0.5, False)])
def test_the_disturbance_is_kept_when_it_lowers_the_aic(gain, kept):
    """Two parameters (τ, M): kept when the log-likelihood gain exceeds 2, i.e. ΔAIC = 2·2 − 2·gain < 0."""
    assert disturbance_supported(_noise_fit(100.0 - gain), _noise_fit(100.0)) is kept


def test_noise_levels_need_three_members_with_a_rate_series(monkeypatch):
    """Members whose readings grow too little between them give no rate series: with only two
    series among four usable members the noise fit refuses, naming the count."""
    import app.estimation.fleet.noise as noise_module

    real = noise_module.member_series
    monkeypatch.setattr(noise_module, "member_series", lambda members, sigma_v: tuple(
        part[:2] for part in real(members, sigma_v)))
    with pytest.raises(FleetTooSmall, match="only 2 member"):
        fit_fleet(simulate_fleet(4, 3, **(OU | {"tau": 0.0})), FleetSettings(cross_check=False))


def test_the_aic_compares_against_the_nested_model_with_sigma_v_free(monkeypatch):
    """The full model's gain is judged against τ = 0 with σ_v free (gain 1 here: dropped), not
    against τ = 0 with σ_v held at the full model's (gain 10), which would overstate it."""
    import app.estimation.fleet.noise as noise_module

    def crafted(series, sigma_v0, span, with_disturbance=True, fixed_sigma_v=None):
        nll = 100.0 if with_disturbance else (110.0 if fixed_sigma_v is not None else 101.0)
        n = len(series)
        return NoiseFit(0.1 if with_disturbance else 0.0, 500.0, 0.05, 2e-4, np.zeros((n, 2)),
                        np.tile(np.eye(2), (n, 1, 1)), [x.key for x in series], nll, True)

    monkeypatch.setattr(noise_module, "fit_noise_levels", crafted)
    fleet = simulate_fleet(4, 3, **(OU | {"tau": 0.0}))
    noise = fit_fleet(fleet, FleetSettings(cross_check=False)).to_dict()["noise"]
    assert noise["disturbance"]["log_likelihood_gain"] == 1.0
    assert not noise["disturbance"]["supported"] and noise["disturbance_scale"] == 0.0


def test_fit_fleet_keeps_the_disturbance_its_readings_show():
    """The OU fleet above, through ``fit_fleet``: the gain is far beyond the AIC's 2, and members
    of the disturbance methods get the fitted scale and memory."""
    fleet = simulate_fleet(40, 12, **OU)
    d = fit_fleet(fleet, FleetSettings(cross_check=False)).to_dict()["noise"]
    assert d["disturbance"]["supported"] and d["disturbance"]["log_likelihood_gain"] > 20
    assert d["disturbance_scale"] == d["disturbance"]["fitted_scale"] > 0.5 * OU["tau"]
    assert d["disturbance_memory_cycles"] == d["disturbance"]["fitted_memory_cycles"]
    assert d["process_noise"] != d["without_disturbance"]["process_noise"]
    # σ_v is a property of the readings: the levels without a disturbance keep the full model's
    assert d["without_disturbance"]["measurement_noise_m"] == d["measurement_noise_m"]
    # the AIC's nested model has τ = 0 and σ_v free (not held at the full model's σ_v)
    nested = fit_noise_levels(_series(fleet, d["measurement_noise_estimate_m"]), d["measurement_noise_estimate_m"],
                              d["median_span_cycles"], with_disturbance=False)
    assert d["disturbance"]["log_likelihood_gain"] == pytest.approx(
        nested.neg_log_likelihood + d["log_likelihood"], rel=1e-9)
    assert d["disturbance"]["log_likelihood_gain"] < d["log_likelihood"] - d["log_likelihood_without_disturbance"]


def test_with_tuned_noise_the_random_effects_use_each_members_covariance_under_it():
    """Step 2 weighs each member's constants by their covariance under the fitted noise model (the
    GLS information of its rate series, which allows for the correlated disturbance), not by the
    plain least-squares one: the population estimate is the random-effects fit with those."""
    fleet = simulate_fleet(12, 21, **OU)
    fit = fit_fleet(fleet, FleetSettings(cross_check=False))
    noise = fit.noise
    sigma_v0 = noise["measurement_noise_estimate_m"]
    with_u = fit_noise_levels(_series(fleet, sigma_v0), sigma_v0, noise["median_span_cycles"])
    assert with_u.keys == [c.key for c in fit.components]
    thetas = np.array([c.theta for c in fit.components])
    mu, sigma, _ = random_effects(thetas, with_u.covs)
    np.testing.assert_allclose(fit.mean, mu, rtol=1e-9)
    np.testing.assert_allclose(fit.population_cov, sigma, rtol=1e-9, atol=1e-15)
    plain_mu, _, _ = random_effects(thetas, np.array([c.cov for c in fit.components]))
    assert not np.allclose(plain_mu, mu, rtol=1e-6), "the two weightings differ on this fleet"


def test_a_member_without_a_disturbance_gets_the_population_refitted_with_the_path_fits_covariances():
    """When the fleet keeps a disturbance, ``noise.without_disturbance`` carries a prior of its own
    for ``pf``, ``pf_mh`` and ``resample_move`` members: step 2 with each path fit's own covariance,
    which credits none of the members' spread to a disturbance, so the population comes out wider
    than the one weighted by the full model's covariances (which credit part of it to the OU)."""
    fleet = simulate_fleet(12, 21, **OU)
    fit = fit_fleet(fleet, FleetSettings(cross_check=False))
    assert fit.noise["disturbance"]["supported"]
    plain = fit.noise["without_disturbance"]
    thetas = np.array([c.theta for c in fit.components])
    mu, sigma, cov_mu = random_effects(thetas, np.array([c.cov for c in fit.components]))
    np.testing.assert_allclose(plain["mean"], mu, rtol=1e-12)
    np.testing.assert_allclose(plain["population_cov"], sigma, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(plain["cov"], sigma + cov_mu, rtol=1e-12, atol=1e-15)
    assert np.linalg.det(plain["population_cov"]) > np.linalg.det(fit.population_cov)
    assert component_defaults(fit.to_dict(), "pf")["prior"]["paris"] == {"mean": plain["mean"], "cov": plain["cov"]}


def test_fit_fleet_recovers_the_population():
    """Default settings on a 40-member fleet without a disturbance: μ within 3 of its reported
    standard errors, the population sds within 30 % and the correlation within 0.15."""
    fleet = simulate_fleet(40, 13, **(OU | {"tau": 0.0}))
    d = fit_fleet(fleet, FleetSettings(cross_check=False)).to_dict()
    pop = np.array(d["population_cov"])
    se = np.sqrt(np.diag(np.array(d["cov"]) - pop))
    assert np.all(np.abs(np.array(d["mean"]) - MU) <= 3 * se), (d["mean"], se)
    np.testing.assert_allclose(np.sqrt(np.diag(pop)), SD, rtol=0.30)
    assert d["correlation"] == pytest.approx(RHO, abs=0.15)
    # the reported correlation is the population's (Σ̂), not the predictive covariance's
    assert d["correlation"] == pytest.approx(pop[0, 1] / math.sqrt(pop[0, 0] * pop[1, 1]), rel=1e-12)
    assert d["noise"]["tuned"] and d["n_components"] == 40
    # no disturbance in the readings: the AIC drops the one the likelihood tried
    noise = d["noise"]
    assert not noise["disturbance"]["supported"] and noise["disturbance"]["log_likelihood_gain"] <= 2
    assert noise["disturbance_scale"] == 0.0 and noise["disturbance_memory_cycles"] is None
    assert noise["process_noise"] == noise["without_disturbance"]["process_noise"]
    assert "mean" not in noise["without_disturbance"], "without a disturbance every member gets the one prior"
    # a member's increment noise over a gap is the simulation's σ_w·√(ΔN/1000): the fitted σ_w
    # comes with the ΔN_ref it was fitted at (measured: +31 %)
    model, _ = member_configs(MODEL.model_dump(mode="json", exclude_none=True), A0, component_defaults(d, "pf"), "pf")
    member = ParisModel(ModelConfig.model_validate(model))
    assert member.noise_scale(50.0) == pytest.approx(OU["sigma_w"] * math.sqrt(50.0 / 1000.0), rel=0.5)


def test_the_cross_check_scores_each_member_with_a_prior_fitted_without_it(monkeypatch):
    """Member i is tracked with the predictive prior (μ̂, Σ̂ + Cov μ̂) of the others' constants, the
    fleet's noise levels and g (when it has one), and its own readings and seed; with ``max_scored_components`` 3 of 7,
    the first, middle and last members."""
    import app.estimation.fleet.fit as fit_module

    calls = []

    def spy(model, cycles, values, defaults, n_particles, seed):
        calls.append((cycles[0], defaults, seed))
        return []

    monkeypatch.setattr(fit_module, "member_records", spy)
    fleet = simulate_fleet(7, 15, **(OU | {"tau": 0.0}))
    # noise levels not tuned, so each member's θ̂ covariance is its own fit's (as reported)
    fit = fit_fleet(fleet, FleetSettings(max_scored_components=3, rate_correction="crack", seed=40,
                                         tune_noise=False))
    thetas = np.array([c.theta for c in fit.components])
    covs = np.array([c.cov for c in fit.components])
    assert [seed for *_, seed in calls] == [40, 43, 46]
    for (first_cycle, defaults, _seed), i in zip(calls, (0, 3, 6), strict=True):
        mu, sigma, cov_mu = random_effects(np.delete(thetas, i, axis=0), np.delete(covs, i, axis=0))
        np.testing.assert_allclose(defaults["prior"]["paris"]["mean"], mu, rtol=1e-12)
        np.testing.assert_allclose(defaults["prior"]["paris"]["cov"], sigma + cov_mu, rtol=1e-12)
        assert defaults["model"]["measurement_noise_m"] == fit.noise["measurement_noise_m"]
        assert (defaults["model"].get("rate_correction") is None) == (fit.correction is None)
        assert first_cycle == fleet[i].cycles[0]


def test_a_member_is_scored_against_its_remaining_span(monkeypatch):
    """At each stage the truth is the last reading's cycles less the cycles tracked so far: an RUL
    summary that answers exactly that (±10 %) scores zero error, full coverage and width 0.2."""
    import app.estimation.fleet.validation as validation

    end = {}

    def exact(dist, cycles_now, quantiles):
        y = end["cycles"] - cycles_now
        return {"rul_cycles": {"quantiles": {repr(quantiles[0]): 0.9 * y, repr(quantiles[1]): y,
                                             repr(quantiles[2]): 1.1 * y}}}

    monkeypatch.setattr(validation, "summarise_rul", exact)
    [h] = simulate_fleet(1, 16, **(OU | {"tau": 0.0}))
    end["cycles"] = float(h.cycles[-1])
    fit = fit_fleet(simulate_fleet(4, 17, **(OU | {"tau": 0.0})), FleetSettings(cross_check=False))
    records = validation.member_records(h.model, h.cycles, h.values, component_defaults(fit.to_dict()), 100, 1)
    assert [r["stage"] for r in records] == [0.25, 0.5, 0.75]
    for r in records:
        assert r["relative_error"] == pytest.approx(0.0, abs=1e-12) and r["covered"]
        assert r["relative_width"] == pytest.approx(0.2, rel=1e-9)


def test_cross_check_reports_calibration_per_stage():
    """The check tracks members with priors fitted without them: three stages, each with the
    members it scored and a coverage between 0 and 1 (its values are judged in docs/fleets.md)."""
    fleet = simulate_fleet(8, 14, **OU)
    d = fit_fleet(fleet, FleetSettings(n_particles=200)).to_dict()
    assert [row["stage"] for row in d["scores"]] == [0.25, 0.5, 0.75]
    for row in d["scores"]:  # the pieces are checked exactly above; here the whole path runs
        assert row["members"] == 8 and (row["coverage_90"] * 8) == pytest.approx(round(row["coverage_90"] * 8))
        assert all(math.isfinite(row[k]) and row[k] > 0 for k in
                   ("median_relative_error", "median_relative_width", "mean_relative_interval_score"))
