"""Fleet fits (SPEC §6): per-component Paris fits, random effects, measurement noise, the fleet fit.

Synthetic paths come from the closed form of the infinite plate or from scipy's solve_ivp with
ΔK written out from SPEC §3 (independent of app.estimation.geometry).  Statistical checks use
fixed seeds; each tolerance is stated where it is used.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats
from scipy.integrate import solve_ivp
from scipy.optimize import minimize

from app.estimation import Estimator
from app.estimation.config import ModelConfig, PriorConfig
from app.estimation.fleet.component import ComponentFit, ComponentHistory, fit_component
from app.estimation.fleet.fit import fit_fleet
from app.estimation.fleet.member import component_defaults
from app.estimation.fleet.noise import measurement_noise
from app.estimation.fleet.population import random_effects
from app.estimation.fleet.settings import FleetSettings, FleetTooSmall
from tests.factories import ACK_A0, ACK_DELTA_SIGMA, plate_model

pytestmark = pytest.mark.filterwarnings("error")

PLATE = ModelConfig.model_validate(plate_model())
MT_W, MT_B, MT_P = 0.1, 0.005, 20_000.0  # m, m, N
MT = ModelConfig.model_validate({
    "geometry": {"type": "mt", "width_m": MT_W, "thickness_m": MT_B}, "load": {"delta_p_n": MT_P},
    "critical_crack_m": 0.04,
    "prior": {"crack_m": {"mean": 0.005}, "log10_c": {"mean": -11.0}, "m": {"mean": 3.0}},
    "measurement_noise_m": 1e-4,
})


# ------------------------------------------------------------------ synthetic paths
def plate_cycles_to(a: np.ndarray, log10_c: float, m: float, a0: float = ACK_A0) -> np.ndarray:
    """Closed-form cycles for the plate crack to grow a0 → a: (a^k − a0^k)/(k·C·(Δσ√π)^m), k = 1 − m/2."""
    k = 1.0 - m / 2.0
    return (a**k - a0**k) / (k * 10.0**log10_c * (ACK_DELTA_SIGMA * math.sqrt(math.pi)) ** m)


def plate_path(log10_c: float, m: float, n: int = 30, a_end: float = 0.04) -> tuple[np.ndarray, np.ndarray]:
    """n readings equally spaced in cycles from a0 up to the cycle the crack reaches a_end (closed form)."""
    k = 1.0 - m / 2.0
    coef = k * 10.0**log10_c * (ACK_DELTA_SIGMA * math.sqrt(math.pi)) ** m
    cycles = np.linspace(0.0, float(plate_cycles_to(np.array(a_end), log10_c, m)), n)
    return cycles, (ACK_A0**k + coef * cycles) ** (1.0 / k)


def mt_delta_k(a: float) -> float:
    """SPEC §3 middle tension: ΔK = ΔP/B·√(πα/(2W)·sec(πα/2)), α = 2a/W, ΔP in MN."""
    alpha = 2.0 * a / MT_W
    return MT_P / 1e6 / MT_B * math.sqrt(math.pi * alpha / (2.0 * MT_W) / math.cos(math.pi * alpha / 2.0))


def mt_path(log10_c: float, m: float, n: int = 25, a0: float = 0.005, a_end: float = 0.04):
    """n readings equally spaced in cycles until the crack reaches a_end, by solve_ivp (rtol 1e-12)."""
    end = lambda _t, a: a[0] - a_end  # noqa: E731
    end.terminal = True
    sol = solve_ivp(lambda _t, a: [10.0**log10_c * mt_delta_k(a[0]) ** m], (0.0, 1e12), [a0],
                    rtol=1e-12, atol=1e-16, dense_output=True, events=end)
    cycles = np.linspace(0.0, sol.t_events[0][0], n)
    return cycles, sol.sol(cycles)[0]


# ------------------------------------------------------------------ fit_component
def test_fit_component_recovers_plate_constants_noise_free():
    """Readings from the plate's closed form (not starting at a0, not at cycle 0): θ̂ = θ to 1e-9."""
    theta = (math.log10(1.5e-10), 3.8)
    cycles, crack = plate_path(*theta, n=40)
    cycles, crack = cycles[5:] + 12_345.0, crack[5:]  # the fit must find its own start
    fit = fit_component(ComponentHistory("p1", PLATE, cycles, crack))
    np.testing.assert_allclose(fit.theta, theta, rtol=0, atol=1e-9)
    assert fit.n_measurements == 35
    assert np.sqrt(np.mean(fit.residuals_m**2)) < 1e-12


def test_fit_component_recovers_mt_constants_noise_free():
    """Middle-tension readings from solve_ivp (rtol 1e-12): θ̂ = θ to 1e-7, far below any real uncertainty."""
    theta = (-10.7, 3.3)
    cycles, crack = mt_path(*theta)
    fit = fit_component(ComponentHistory("m1", MT, cycles, crack))
    np.testing.assert_allclose(fit.theta, theta, rtol=0, atol=1e-7)


@pytest.mark.parametrize("geometry", ["plate", "mt"])
def test_fit_component_errors_are_within_reported_standard_errors(geometry):
    """Gaussian reading noise over 20 seeds: z = (θ̂ − θ)/se from the fit's own covariance.

    With white noise the fit's covariance is the usual least-squares one (lag-1 ≤ 0 → no
    inflation), so z ~ N(0, 1): Σz²/20 must lie in the central 1 − 2e-4 range of χ²₂₀/20 and
    every |z| < 4.5 (chance of a false alarm over the 40 values ≈ 3e-4).
    """
    if geometry == "plate":
        theta = (math.log10(1.5e-10), 3.8)
        (cycles, crack), cfg, sigma = plate_path(*theta), PLATE, 2e-4
    else:
        theta, (cycles, crack), cfg, sigma = (-10.7, 3.3), mt_path(-10.7, 3.3), MT, 2e-4
    z = []
    for seed in range(20):
        noisy = crack + np.random.default_rng(seed).normal(0.0, sigma, crack.size)
        fit = fit_component(ComponentHistory(f"s{seed}", cfg, cycles, noisy))
        z.append((fit.theta - theta) / np.sqrt(np.diag(fit.cov)))
    z = np.array(z)
    lo, hi = stats.chi2.ppf([1e-4, 1 - 1e-4], 20) / 20
    msz = (z**2).mean(axis=0)
    assert np.all((lo < msz) & (msz < hi)), msz
    assert np.abs(z).max() < 4.5


def test_a_short_paths_errors_follow_students_t_with_n_minus_3_degrees_of_freedom():
    """8 readings with white noise, 800 seeds: the residual variance is RSS/(n − 3) (three fitted
    numbers: ℓ, m and the start), so z = (θ̂ − θ)/se follows Student's t with 5 degrees of freedom
    and z² an F(1, 5), median 0.528 (measured 0.561 / 0.553). The median of 800 z² lies between the
    F's 0.44 and 0.56 quantiles but with a chance of 4e-4 per side; RSS/n would put it near 0.9, and
    a negative lag-1 correlation allowed to *deflate* the covariance (no clamp at 0) near 0.8.
    A residual series with a negative lag-1 correlation reports 0 and is left uninflated."""
    theta = (math.log10(1.5e-10), 3.8)
    cycles, crack = plate_path(*theta, n=8)
    z, negative = [], 0
    for seed in range(800):
        noisy = crack + np.random.default_rng(seed).normal(0.0, 2e-4, crack.size)
        fit = fit_component(ComponentHistory(f"s{seed}", PLATE, cycles, noisy))
        z.append((fit.theta - theta) / np.sqrt(np.diag(fit.cov)))
        d = fit.residuals_m - fit.residuals_m.mean()
        if d[1:] @ d[:-1] < 0:
            negative += 1
            assert fit.lag1 == 0.0
        else:
            assert fit.lag1 == pytest.approx(float(d[1:] @ d[:-1] / (d @ d)))
    assert negative > 400, "most short white-noise residual series have a negative lag-1 correlation"
    med = np.median(np.array(z) ** 2, axis=0)
    lo, hi = stats.f.ppf([0.44, 0.56], 1, 5)
    assert np.all((lo < med) & (med < hi)), (med, lo, hi)


def test_correlated_reading_errors_widen_the_reported_standard_errors():
    """AR(1) reading errors (ρ = 0.7, sd 2e-4) over 40 seeds: the residuals' lag-1 correlation inflates
    the covariance by (1 + ρ̂)/(1 − ρ̂), so the mean z² stays near 1 (measured 1.5: ρ̂ ≈ 0.47 falls short
    of 0.7, part of the correlation is fitted away); without the inflation it is 4.0."""
    theta = (math.log10(1.5e-10), 3.8)
    cycles, crack = plate_path(*theta)
    z = []
    for seed in range(40):
        rng = np.random.default_rng(seed)
        e = np.empty(crack.size)
        e[0] = rng.normal()
        for k in range(1, crack.size):
            e[k] = 0.7 * e[k - 1] + math.sqrt(1 - 0.49) * rng.normal()
        fit = fit_component(ComponentHistory(f"s{seed}", PLATE, cycles, crack + 2e-4 * e))
        assert fit.lag1 > 0
        z.append((fit.theta - theta) / np.sqrt(np.diag(fit.cov)))
    msz = (np.array(z) ** 2).mean(axis=0)
    assert np.all((0.5 < msz) & (msz < 2.5)), msz


def test_fit_component_rejects_paths_that_do_not_grow():
    cycles = np.arange(10) * 100.0
    with pytest.raises(ValueError, match="does not grow"):
        fit_component(ComponentHistory("flat", PLATE, cycles, np.full(10, 0.01)))
    with pytest.raises(ValueError, match="fewer than 4 readings"):
        fit_component(ComponentHistory("short", PLATE, cycles[:3], np.array([0.01, 0.011, 0.012])))


# ------------------------------------------------------------------ random effects
MU = np.array([-11.0, 3.2])
SIGMA = np.array([[0.09, -0.9 * 0.3 * 0.15], [-0.9 * 0.3 * 0.15, 0.0225]])
V_BASE = np.array([[0.04, -0.8 * 0.2 * 0.1], [-0.8 * 0.2 * 0.1, 0.01]])


def _draw_fleet(seed: int, n: int = 60) -> tuple[np.ndarray, np.ndarray]:
    """θ̂_i ~ N(μ, Σ + V_i) with heterogeneous V_i = c_i·V_base, c_i ~ U(0.05, 3)."""
    rng = np.random.default_rng(seed)
    covs = rng.uniform(0.05, 3.0, n)[:, None, None] * V_BASE
    thetas = np.array([rng.multivariate_normal(MU, SIGMA + v) for v in covs])
    return thetas, covs


def test_random_effects_recovers_population_over_seeds():
    """60 components, 20 seeds: the mean of μ̂ and Σ̂ is within 4 of its own standard errors
    (sd over seeds / √20) of the truth; Cov(μ̂) reported by the fit matches the spread of μ̂ over
    seeds (variance ratio inside the 1e-4 … 1 − 1e-4 range of χ²₁₉/19)."""
    mus, sigmas, cov_mus = [], [], []
    for seed in range(20):
        mu, sigma, cov_mu = random_effects(*_draw_fleet(seed))
        mus.append(mu), sigmas.append(sigma), cov_mus.append(cov_mu)
    mus, sigmas, cov_mus = np.array(mus), np.array(sigmas), np.array(cov_mus)
    se_mu = mus.std(axis=0, ddof=1) / math.sqrt(20)
    np.testing.assert_array_less(np.abs(mus.mean(axis=0) - MU), 4 * se_mu)
    se_sigma = sigmas.std(axis=0, ddof=1) / math.sqrt(20)
    np.testing.assert_array_less(np.abs(sigmas.mean(axis=0) - SIGMA), 4 * se_sigma)
    assert np.all(np.linalg.eigvalsh(sigmas) > 0)
    lo, hi = stats.chi2.ppf([1e-4, 1 - 1e-4], 19) / 19
    ratio = mus.var(axis=0, ddof=1) / cov_mus[:, [0, 1], [0, 1]].mean(axis=0)
    assert np.all((lo < ratio) & (ratio < hi)), ratio


def _reml_reference(thetas: np.ndarray, covs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Independent REML: −2ℓ_R = Σ ln|Σ+V_i| + ln|Σ (Σ+V_i)⁻¹| + Σ rᵢᵀ(Σ+V_i)⁻¹rᵢ, rᵢ = θ̂ᵢ − μ̂(Σ) (GLS),
    minimised over (ln sd₁, ln sd₂, atanh ρ) by Nelder–Mead with tight tolerances."""
    def sigma_of(p):
        s1, s2, r = math.exp(p[0]), math.exp(p[1]), math.tanh(p[2])
        return np.array([[s1 * s1, r * s1 * s2], [r * s1 * s2, s2 * s2]])

    def gls(sig):
        w = [np.linalg.inv(sig + v) for v in covs]
        info = sum(w)
        mu = np.linalg.solve(info, sum(wi @ t for wi, t in zip(w, thetas, strict=True)))
        return mu, w, info

    def objective(p):
        sig = sigma_of(p)
        mu, w, info = gls(sig)
        total = sum(np.linalg.slogdet(sig + v)[1] for v in covs) + np.linalg.slogdet(info)[1]
        return total + sum((t - mu) @ wi @ (t - mu) for wi, t in zip(w, thetas, strict=True))

    s = np.cov(thetas.T)
    p0 = np.array([0.5 * math.log(s[0, 0]), 0.5 * math.log(s[1, 1]), 0.0])  # deliberately uncorrelated start
    res = minimize(objective, p0, method="Nelder-Mead",
                   options={"xatol": 1e-10, "fatol": 1e-12, "maxiter": 20_000, "maxfev": 40_000})
    sig = sigma_of(res.x)
    return gls(sig)[0], sig


def test_random_effects_matches_an_independent_reml():
    """Heterogeneous V_i: μ̂ and Σ̂ agree with a separately coded REML optimised another way."""
    thetas, covs = _draw_fleet(123, n=40)
    mu, sigma, cov_mu = random_effects(thetas, covs)
    mu_ref, sigma_ref = _reml_reference(thetas, covs)
    np.testing.assert_allclose(mu, mu_ref, rtol=0, atol=1e-5)
    np.testing.assert_allclose(sigma, sigma_ref, rtol=1e-4, atol=1e-7)
    # Cov(μ̂) of GLS at Σ̂: (Σ (Σ̂ + V_i)⁻¹)⁻¹
    info = sum(np.linalg.inv(sigma_ref + v) for v in covs)
    np.testing.assert_allclose(cov_mu, np.linalg.inv(info), rtol=1e-3)


def test_random_effects_without_fit_uncertainty_is_sample_mean_and_unbiased_covariance():
    """V_i = 0: μ̂ is the sample mean, REML Σ̂ the unbiased sample covariance (np.cov, ddof 1) —
    not the ML one (ddof 0, smaller by (n−1)/n) — and Cov(μ̂) = Σ̂/n."""
    n = 30
    thetas = np.random.default_rng(7).multivariate_normal(MU, SIGMA, size=n)
    mu, sigma, cov_mu = random_effects(thetas, np.zeros((n, 2, 2)))
    np.testing.assert_allclose(mu, thetas.mean(axis=0), rtol=0, atol=1e-10)
    np.testing.assert_allclose(sigma, np.cov(thetas.T), rtol=1e-6)
    assert not np.allclose(sigma, np.cov(thetas.T, ddof=0), rtol=1e-2)
    np.testing.assert_allclose(cov_mu, sigma / n, rtol=1e-6)


def test_random_effects_with_equal_fit_covariances_subtracts_them():
    """V_i = V for all i: REML of Σ + V is the sample covariance, so Σ̂ = np.cov − V, μ̂ = the mean."""
    n = 50
    v = 0.3 * V_BASE
    thetas = np.random.default_rng(8).multivariate_normal(MU, SIGMA + v, size=n)
    mu, sigma, _ = random_effects(thetas, np.broadcast_to(v, (n, 2, 2)).copy())
    np.testing.assert_allclose(mu, thetas.mean(axis=0), rtol=0, atol=1e-8)
    np.testing.assert_allclose(sigma, np.cov(thetas.T) - v, rtol=1e-5, atol=1e-8)


# ------------------------------------------------------------------ measurement noise
def _fits_from_residuals(residuals: list[np.ndarray]) -> list[ComponentFit]:
    return [ComponentFit(f"c{i}", r.size, np.array([-11.0, 3.0]), np.eye(2), r, 0.0) for i, r in enumerate(residuals)]


def test_measurement_noise_recovers_white_noise_sd():
    """20 components × 500 white residuals of sd σ: σ̂ within 7% (the robust estimate from ~10,000
    MA(2)-correlated second differences has a relative sd ≈ 1.3%, found by simulation over 200
    seeds: 7% is > 5 of those)."""
    sigma = 1e-4
    rng = np.random.default_rng(0)
    white = [rng.normal(0.0, sigma, 500) for _ in range(20)]
    est = measurement_noise(_fits_from_residuals(white))
    assert est == pytest.approx(sigma, rel=0.07)


def test_measurement_noise_ignores_a_smooth_deviation():
    """Adding a twice-integrated random walk (increments 0.05σ, yet an rms ≫ σ) changes σ̂ by < 2%:
    its second differences are the increments, which add only 0.05²/6 of the white part's variance."""
    sigma = 1e-4
    rng = np.random.default_rng(1)
    white = [rng.normal(0.0, sigma, 500) for _ in range(20)]
    smooth = [np.cumsum(np.cumsum(rng.normal(0.0, 0.05 * sigma, 500))) for _ in range(20)]
    assert np.sqrt(np.mean(np.concatenate(smooth) ** 2)) > 10 * sigma  # a plain residual sd would be far off
    plain = measurement_noise(_fits_from_residuals(white))
    mixed = measurement_noise(_fits_from_residuals([w + s for w, s in zip(white, smooth, strict=True)]))
    assert mixed == pytest.approx(plain, rel=0.02)
    assert mixed == pytest.approx(sigma, rel=0.07)


def test_measurement_noise_needs_residuals():
    """Second differences need three residuals in one member: two and one give none."""
    with pytest.raises(ValueError, match="too few readings to estimate the measurement noise"):
        measurement_noise(_fits_from_residuals([np.zeros(2), np.zeros(1)]))


# ------------------------------------------------------------------ fit_fleet
SETTINGS = FleetSettings(tune_noise=False, cross_check=False)  # the tuning and the check are tested elsewhere
MEMBERS = [(-9.80, 3.85), (-9.95, 3.95), (-9.70, 3.78), (-9.88, 3.90)]


def _good(key: str, theta: tuple[float, float], seed: int) -> ComponentHistory:
    cycles, crack = plate_path(*theta, n=20)
    noisy = crack + np.random.default_rng(seed).normal(0.0, 1e-4, crack.size)
    return ComponentHistory(key, PLATE, cycles, noisy)


def _bad() -> list[ComponentHistory]:
    short_c, short_y = plate_path(*MEMBERS[0], n=5)
    return [ComponentHistory("short", PLATE, short_c, short_y),
            ComponentHistory("flat", PLATE, np.arange(12) * 100.0, np.full(12, 0.012))]


def test_fit_fleet_with_two_usable_components_raises_and_says_why():
    """FleetTooSmall (a ValueError, 422 upstream) with 2 usable members; the message names the
    excluded ones and why (too few measurements, not growing)."""
    histories = [_good("g0", MEMBERS[0], 0), _good("g1", MEMBERS[1], 1), *_bad()]
    with pytest.raises(FleetTooSmall) as info:
        fit_fleet(histories, SETTINGS)
    msg = str(info.value)
    assert isinstance(info.value, ValueError)
    assert "2 usable" in msg
    assert "short: 5 measurements" in msg and "at least 8" in msg
    assert "flat: " in msg and "does not grow" in msg


def test_fit_fleet_reports_exclusions_and_combines_the_steps():
    """Three usable members + two excluded: the fit is random_effects of the per-component fits, its
    predictive cov is Σ̂ + Cov(μ̂), and the excluded members are listed with reasons."""
    good = [_good(f"g{i}", th, i) for i, th in enumerate(MEMBERS[:3])]
    fit = fit_fleet([*good, *_bad()], SETTINGS)
    assert [c.key for c in fit.components] == ["g0", "g1", "g2"]
    reasons = {e["key"]: e["reason"] for e in fit.excluded}
    assert set(reasons) == {"short", "flat"}
    assert "5 measurements" in reasons["short"] and "does not grow" in reasons["flat"]
    per = [fit_component(h) for h in good]
    mu, sigma, cov_mu = random_effects(np.array([f.theta for f in per]), np.array([f.cov for f in per]))
    np.testing.assert_allclose(fit.mean, mu, rtol=1e-12)
    np.testing.assert_allclose(fit.population_cov, sigma, rtol=1e-12)
    np.testing.assert_allclose(fit.cov, sigma + cov_mu, rtol=1e-12)
    assert fit.noise["tuned"] is False
    assert fit.noise["measurement_noise_m"] == pytest.approx(measurement_noise(per), rel=1e-12)
    d = fit.to_dict()
    assert d["n_components"] == 3 and d["n_measurements"] == 60
    assert len(d["per_component"]) == 3 and {e["key"] for e in d["excluded"]} == {"short", "flat"}
    # the per-component fits are close to the truth (reading noise 1e-4 m on a 1–4 cm crack)
    for f, th in zip(fit.components, MEMBERS[:3], strict=True):
        np.testing.assert_array_less(np.abs(f.theta - th), 6 * np.sqrt(np.diag(f.cov)))


def test_component_defaults_maps_a_fit_as_documented():
    """component_defaults: the joint prior from mean/cov, the model's noise levels and the estimator's
    disturbance settings with the joint Liu–West kernel; the result builds a working estimator."""
    fit = {"mean": [-9.9, 3.9], "cov": [[0.04, -0.018], [-0.018, 0.01]],
           "noise": {"measurement_noise_m": 2e-4, "process_noise": 0.07, "reference_cycles": 500.0,
                     "disturbance_scale": 0.15, "disturbance_memory_cycles": 3000.0, "tuned": True}}
    out = component_defaults(fit)
    assert out == {
        "prior": {"paris": {"mean": [-9.9, 3.9], "cov": [[0.04, -0.018], [-0.018, 0.01]]}},
        "model": {"measurement_noise_m": 2e-4, "process_noise": 0.07, "reference_cycles": 500.0},
        "estimator": {"disturbance_scale": 0.15, "disturbance_memory_cycles": 3000.0, "liu_west": "joint"},
    }
    out["prior"]["paris"]["cov"][0][0] = 1.0
    assert fit["cov"][0][0] == 0.04  # a copy, not the stored fit's lists
    model = plate_model(prior={"crack_m": {"mean": 0.01, "sd": 0.0}, **component_defaults(fit)["prior"]},
                        **component_defaults(fit)["model"])
    est = Estimator.create(model, {"method": "pf_upi", **component_defaults(fit)["estimator"]}, n_particles=50)
    assert est.cloud.cfg.disturbance_memory_cycles == 3000.0 and est.cloud.cfg.liu_west == "joint"
    assert isinstance(est.model_cfg.prior, PriorConfig) and est.model_cfg.prior.paris is not None


def test_component_defaults_of_a_real_fit_round_trip():
    """The dict of an actual fit maps to a prior that validates and equals the fit's mean and predictive cov."""
    fit = fit_fleet([_good(f"g{i}", th, 10 + i) for i, th in enumerate(MEMBERS)], SETTINGS)
    d = component_defaults(fit.to_dict())
    prior = PriorConfig.model_validate({"crack_m": {"mean": 0.01}, **d["prior"]})
    np.testing.assert_allclose(prior.paris_mean(), fit.mean, rtol=1e-12)
    np.testing.assert_allclose(prior.paris_cov(), 0.5 * (fit.cov + fit.cov.T), rtol=1e-12)
    assert d["model"]["measurement_noise_m"] == fit.noise["measurement_noise_m"]
    assert d["estimator"]["disturbance_memory_cycles"] is None


@pytest.mark.parametrize("method", ["pf", "pf_mh", "resample_move"])
def test_component_defaults_for_a_method_without_disturbance(method):
    """Documented: a method without a disturbance gets the noise levels fitted without one (when the fit
    has them) and no disturbance settings; a disturbance method gets the fit's disturbance settings."""
    noise = {"measurement_noise_m": 2e-4, "process_noise": 0.07, "reference_cycles": 1000.0,
             "disturbance_scale": 0.15, "disturbance_memory_cycles": 3000.0,
             "without_disturbance": {"measurement_noise_m": 2.5e-4, "process_noise": 0.2}}
    fit = {"mean": [-9.9, 3.9], "cov": [[0.04, -0.018], [-0.018, 0.01]], "noise": noise}
    out = component_defaults(fit, method)
    assert out["model"] == {"measurement_noise_m": 2.5e-4, "process_noise": 0.2, "reference_cycles": 1000.0}
    assert out["estimator"] == {"liu_west": "joint"}
    assert out["prior"] == {"paris": {"mean": [-9.9, 3.9], "cov": [[0.04, -0.018], [-0.018, 0.01]]}}
    for with_u in ("pf_upi", "coupling_aware"):
        d = component_defaults(fit, with_u)
        assert d["model"]["process_noise"] == 0.07 and d["model"]["measurement_noise_m"] == 2e-4
        assert d["estimator"] == {"liu_west": "joint", "disturbance_scale": 0.15, "disturbance_memory_cycles": 3000.0}
    # an untuned fit has no separate levels: the method without a disturbance takes the plain ones
    plain = {k: v for k, v in noise.items() if k != "without_disturbance"}
    assert component_defaults({**fit, "noise": plain}, method)["model"]["process_noise"] == 0.07
    # a fit that keeps a disturbance has a prior for a member without one; the others keep the fit's
    own = {"mean": [-9.7, 3.6], "cov": [[0.09, -0.05], [-0.05, 0.04]]}
    kept = {**fit, "noise": {**noise, "without_disturbance": {**noise["without_disturbance"], **own}}}
    assert component_defaults(kept, method)["prior"] == {"paris": own}
    for with_u in ("pf_upi", "coupling_aware", None):
        assert component_defaults(kept, with_u)["prior"] == {"paris": {"mean": fit["mean"], "cov": fit["cov"]}}


def test_member_configs_keep_the_members_own_fields_and_take_the_rest_from_the_fleet():
    """member_configs: geometry, load and failure criterion stay the member's; its prior and σ_v are
    replaced by the fleet's (crack prior at the first reading with sd = the fleet's σ_v); the method
    is the one asked for, with the fleet's estimator settings."""
    from app.estimation.fleet.member import member_configs

    fit = {"mean": [-9.8, 3.8], "cov": [[0.01, -0.004], [-0.004, 0.0025]],
           "noise": {"measurement_noise_m": 2e-4, "process_noise": 0.03, "reference_cycles": 500.0,
                     "disturbance_scale": 0.15, "disturbance_memory_cycles": 800.0}}
    own = plate_model(measurement_noise_m=9e-4)
    model, estimator = member_configs(own, 0.0123, component_defaults(fit, "coupling_aware"), "coupling_aware")
    assert model["geometry"] == own["geometry"] and model["critical_crack_m"] == own["critical_crack_m"]
    assert model["measurement_noise_m"] == 2e-4 and model["process_noise"] == 0.03
    assert model["prior"] == {"crack_m": {"mean": 0.0123, "sd": 2e-4},
                              "paris": {"mean": fit["mean"], "cov": fit["cov"]}}
    assert estimator == {"method": "coupling_aware", "liu_west": "joint", "disturbance_scale": 0.15,
                         "disturbance_memory_cycles": 800.0}
    Estimator.create(model, estimator, n_particles=50, seed=1)  # a valid configuration
