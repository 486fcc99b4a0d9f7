"""Remaining useful life: hitting times, summary, series systems (SPEC §4.3)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy import stats
from scipy.integrate import quad

from app.estimation.config import ModelConfig
from app.estimation.paris import ParisModel
from app.estimation.rul.distribution import RulDistribution, series_system
from app.estimation.rul.hitting import hitting_cycles_quadrature, hitting_cycles_stochastic
from app.estimation.rul.summary import summarise_rul
from tests.factories import paris_model_body

pytestmark = pytest.mark.filterwarnings("error")

DSIG = 100.0


def model(geometry: dict, load: dict, **extra) -> ParisModel:
    return ParisModel(ModelConfig.model_validate(paris_model_body(geometry, load, 0.01, 0.05, **extra)))


def plate(**extra) -> ParisModel:
    return model({"type": "infinite_plate"}, {"delta_sigma_mpa": DSIG}, **extra)


def plate_hitting_time(a0, a_c, log10_c, m, u):
    """∫ da / (C e^u (Δσ√π)^m a^{m/2}) = (a_c^k − a0^k) / (k·C e^u (Δσ√π)^m), k = 1 − m/2."""
    k = 1.0 - m / 2.0
    return (a_c**k - a0**k) / (k * 10.0**log10_c * np.exp(u) * (DSIG * math.sqrt(math.pi)) ** m)


def test_quadrature_matches_plate_closed_form():
    mdl = plate(critical_crack_m=0.5)
    rng = np.random.default_rng(0)
    n = 500
    a = rng.uniform(1e-4, 0.3, n)
    lc = rng.uniform(-12.0, -10.0, n)
    m = rng.uniform(2.2, 6.0, n)
    u = rng.normal(0.0, 0.5, n)
    got = hitting_cycles_quadrature(mdl, a, lc, m, u)
    np.testing.assert_allclose(got, plate_hitting_time(a, 0.5, lc, m, u), rtol=1e-6)


@pytest.mark.parametrize(
    "geometry,load",
    [
        ({"type": "ct", "width_m": 0.05, "thickness_m": 0.0125}, {"delta_p_n": 5000.0}),
        ({"type": "mt", "width_m": 0.1524, "thickness_m": 0.00254}, {"delta_sigma_mpa": 48.28}),
    ],
)
def test_quadrature_matches_scipy_quad(geometry, load):
    mdl = model(geometry, load, critical_crack_m=10.0)  # capped at the geometry limit
    a_c = mdl.upper_limit_m
    assert mdl.a_crit == a_c
    a = np.array([0.2, 0.35, 0.6, 0.9]) * a_c
    lc = np.array([-11.0, -10.5, -10.0, -11.5])
    m = np.array([2.5, 3.0, 4.0, 6.0])
    got = hitting_cycles_quadrature(mdl, a, lc, m, 0.1)
    for i in range(4):
        want = quad(
            lambda x, lc_i=lc[i], m_i=m[i]: 1.0 / float(mdl.growth_rate(x, lc_i, m_i, 0.1)),
            a[i], a_c * (1 - 1e-15), epsabs=0.0, epsrel=1e-12, limit=200,
        )[0]
        assert got[i] == pytest.approx(want, rel=1e-6)


def test_quadrature_failed_particles_and_a_crit_override():
    mdl = plate(critical_crack_m=0.05)
    a = np.array([0.01, 0.05, 0.2])
    got = hitting_cycles_quadrature(mdl, a, -11.0, 3.0)
    assert got[0] == pytest.approx(plate_hitting_time(0.01, 0.05, -11.0, 3.0, 0.0), rel=1e-9)
    np.testing.assert_array_equal(got[1:], 0.0)
    other = hitting_cycles_quadrature(mdl, a, -11.0, 3.0, 0.0, a_crit=0.1)
    assert other[0] == pytest.approx(plate_hitting_time(0.01, 0.1, -11.0, 3.0, 0.0), rel=1e-9)
    with pytest.raises(ValueError):
        hitting_cycles_quadrature(mdl, a, -11.0, 3.0, 0.0, a_crit=-1.0)


def test_stochastic_approaches_quadrature_as_noise_vanishes():
    mdl = plate(critical_crack_m=0.03, process_noise=1e-4)
    rng = np.random.default_rng(4)
    n = 200
    a = rng.uniform(0.01, 0.02, n)
    lc = np.full(n, -10.0)
    m = rng.uniform(2.8, 3.2, n)
    t_quad = hitting_cycles_quadrature(mdl, a, lc, m, 0.0)
    t_sim = hitting_cycles_stochastic(mdl, a, lc, m, 0.0, rng, horizon_cycles=2.0 * t_quad.max())
    assert np.isfinite(t_sim).all()
    # noise of 1e-4 per ΔN_ref and a linear crossing within the last step: agree to 1e-3
    np.testing.assert_allclose(t_sim, t_quad, rtol=1e-3)


def test_stochastic_mean_is_unbiased_with_noise():
    # With mean-one increment noise the hitting time scatters but stays centred near the
    # deterministic one (to first order); 2000 paths, tolerance ~4 standard errors.
    mdl = plate(critical_crack_m=0.03, process_noise=0.05)
    n = 2000
    a = np.full(n, 0.01)
    t_quad = hitting_cycles_quadrature(mdl, a[:1], -10.0, 3.0)[0]
    t_sim = hitting_cycles_stochastic(mdl, a, -10.0, 3.0, 0.0, np.random.default_rng(8), horizon_cycles=3 * t_quad)
    assert np.isfinite(t_sim).all() and t_sim.std() > 0
    assert t_sim.mean() == pytest.approx(t_quad, abs=4 * t_sim.std() / math.sqrt(n) + 0.002 * t_quad)


def test_stochastic_censors_at_the_horizon():
    mdl = plate(critical_crack_m=0.03, process_noise=1e-4)
    a = np.array([0.01, 0.02, 0.029, 0.03])
    t_quad = hitting_cycles_quadrature(mdl, a, -10.0, 3.0)
    horizon = 0.5 * (t_quad[0] + t_quad[1])
    t = hitting_cycles_stochastic(mdl, a, -10.0, 3.0, 0.0, np.random.default_rng(0), horizon_cycles=horizon)
    assert math.isinf(t[0]) and t[3] == 0.0
    np.testing.assert_allclose(t[1:3], t_quad[1:3], rtol=1e-3)
    with pytest.raises(ValueError):
        hitting_cycles_stochastic(mdl, a, -10.0, 3.0, 0.0, np.random.default_rng(0), horizon_cycles=math.inf)


EXPECTED_KEYS = {"cycles_now", "rul_cycles", "censored_fraction", "eol_cycles", "failure_probability",
                 "reliability", "histogram"}
POINT_KEYS = {"mean", "median", "sd", "quantiles"}


def test_summary_shape_and_values_without_censoring():
    times = np.array([100.0, 200.0, 300.0, 400.0])
    w = np.array([1.0, 1.0, 1.0, 1.0])
    s = summarise_rul(RulDistribution(times, w), cycles_now=1000.0, quantiles=(0.05, 0.5, 0.95))
    assert set(s) == EXPECTED_KEYS
    assert set(s["rul_cycles"]) == POINT_KEYS and set(s["eol_cycles"]) == POINT_KEYS
    assert set(s["rul_cycles"]["quantiles"]) == {"0.05", "0.5", "0.95"}
    assert s["rul_cycles"]["mean"] == 250.0
    assert s["rul_cycles"]["sd"] == pytest.approx(math.sqrt((150**2 + 50**2) * 2 / 4))
    assert s["rul_cycles"]["median"] == 200.0  # inverse ECDF: smallest t with F(t) ≥ 0.5
    assert s["rul_cycles"]["quantiles"] == {"0.05": 100.0, "0.5": 200.0, "0.95": 400.0}
    assert s["eol_cycles"]["mean"] == 1250.0 and s["eol_cycles"]["quantiles"]["0.95"] == 1400.0
    assert s["eol_cycles"]["sd"] == s["rul_cycles"]["sd"]
    assert s["censored_fraction"] == 0.0
    assert s["failure_probability"] == {"horizon_cycles": None, "p": 1.0}
    rel = s["reliability"]
    assert len(rel) == 50 and rel[0] == {"cycles": 0.0, "r": 1.0} and rel[-1]["cycles"] == 400.0
    assert rel[-1]["r"] == 0.0
    for point in rel:  # R(t) = fraction with T > t
        assert point["r"] == pytest.approx(float(np.mean(times > point["cycles"])))
    assert len(s["histogram"]["edges"]) == 31 and sum(s["histogram"]["counts"]) == pytest.approx(1.0)
    json.dumps(s, allow_nan=False)


def test_summary_with_censoring_at_horizon():
    times = np.array([100.0, 200.0, 300.0, np.inf, 900.0])
    w = np.array([0.1, 0.2, 0.3, 0.15, 0.25])
    s = summarise_rul(RulDistribution(times, w), 0.0, quantiles=(0.1, 0.5, 0.9), horizon_cycles=500.0)
    json.dumps(s, allow_nan=False)
    assert s["censored_fraction"] == pytest.approx(0.4)
    assert s["failure_probability"] == {"horizon_cycles": 500.0, "p": pytest.approx(0.6)}
    # mean/sd conditional on failure within the horizon
    cond_mean = (0.1 * 100 + 0.2 * 200 + 0.3 * 300) / 0.6
    assert s["rul_cycles"]["mean"] == pytest.approx(cond_mean)
    # quantiles of the full distribution: F(100)=0.1, F(200)=0.3, F(300)=0.6, then censored
    assert s["rul_cycles"]["quantiles"] == {"0.1": 100.0, "0.5": 300.0, "0.9": None}
    assert s["rul_cycles"]["median"] == 300.0
    assert s["reliability"][-1] == {"cycles": 500.0, "r": pytest.approx(0.4)}
    assert sum(s["histogram"]["counts"]) == pytest.approx(0.6)
    assert s["histogram"]["edges"][0] == 100.0 and s["histogram"]["edges"][-1] == 300.0


def test_summary_of_hitting_times_too_far_to_square_is_finite():
    """A particle whose crack barely grows (inside the bounds) can take 1e174 cycles: the sd of such
    times is computed without overflow (pytest turns the engine's RuntimeWarnings into errors)."""
    times = np.array([1e174, 3e174, 100.0, 200.0])
    s = summarise_rul(RulDistribution(times, np.ones(4)), cycles_now=0.0)
    json.dumps(s, allow_nan=False)
    # scaled by 1e-174 the times are 1, 3 and two of about 1e-172: mean 1, deviations 0, 2, -1, -1
    assert s["rul_cycles"]["mean"] == pytest.approx(1e174, rel=1e-12)
    assert s["rul_cycles"]["sd"] == pytest.approx(math.sqrt(1.5) * 1e174, rel=1e-12)
    small = summarise_rul(RulDistribution(np.array([100.0, 300.0]), np.ones(2)), cycles_now=0.0)
    assert small["rul_cycles"]["sd"] == 100.0  # below the scaling threshold: the plain formula


def test_summary_everything_censored_is_json_safe():
    d = RulDistribution(np.full(5, np.inf), np.ones(5), horizon_cycles=1e5)
    s = summarise_rul(d, 10.0)
    json.dumps(s, allow_nan=False)
    assert s["rul_cycles"] == {"mean": None, "median": None, "sd": None,
                               "quantiles": {"0.05": None, "0.5": None, "0.95": None}}
    assert s["censored_fraction"] == 1.0 and s["failure_probability"] == {"horizon_cycles": 1e5, "p": 0.0}
    assert s["histogram"] == {"edges": [], "counts": []}
    assert all(p["r"] == 1.0 for p in s["reliability"])


def test_summary_single_value_and_validation():
    s = summarise_rul(RulDistribution(np.array([0.0, 0.0]), np.ones(2)), 5.0)
    json.dumps(s, allow_nan=False)
    assert s["rul_cycles"]["mean"] == 0.0 and s["reliability"] == [{"cycles": 0.0, "r": 0.0}]
    with pytest.raises(ValueError):
        RulDistribution(np.array([1.0, np.nan]), np.ones(2))
    with pytest.raises(ValueError):
        RulDistribution(np.array([1.0, 2.0]), np.zeros(2))
    with pytest.raises(ValueError):
        summarise_rul(RulDistribution(np.ones(2), np.ones(2)), 0.0, quantiles=(1.5,))


def test_series_system_of_two_exponentials_is_exponential_with_summed_rate():
    rng = np.random.default_rng(12)
    l1, l2 = 1 / 1000.0, 1 / 3000.0
    d1 = RulDistribution(rng.exponential(1 / l1, 20_000), np.ones(20_000))
    d2 = RulDistribution(rng.exponential(1 / l2, 20_000), np.ones(20_000))
    sys = series_system([d1, d2], np.random.default_rng(3), n_samples=20_000)
    assert sys.times.size == 20_000 and np.allclose(sys.weights, 1 / 20_000)
    expected_mean = 1.0 / (l1 + l2)  # 750 cycles
    assert sys.times.mean() == pytest.approx(expected_mean, rel=0.03)
    assert stats.kstest(sys.times, "expon", args=(0, expected_mean)).pvalue > 0.01


def test_series_system_weighted_point_masses_and_horizon():
    # component 1: 100 with p 0.25, 500 with p 0.75; component 2: always 300
    d1 = RulDistribution(np.array([100.0, 500.0]), np.array([0.25, 0.75]))
    d2 = RulDistribution(np.array([300.0]), np.array([1.0]), horizon_cycles=1000.0)
    sys = series_system([d1, d2], np.random.default_rng(0), n_samples=40_000)
    assert set(np.unique(sys.times)) == {100.0, 300.0}
    assert np.mean(sys.times == 100.0) == pytest.approx(0.25, abs=4 * math.sqrt(0.25 * 0.75 / 40_000))
    assert sys.horizon_cycles == 1000.0
    with pytest.raises(ValueError):
        series_system([], np.random.default_rng(0))


def test_summary_horizon_is_bounded_by_the_samples_own_horizon():
    d = RulDistribution(np.array([100.0, 400.0, np.inf]), np.ones(3), horizon_cycles=500.0)
    assert summarise_rul(d, 0.0)["failure_probability"] == {"horizon_cycles": 500.0, "p": pytest.approx(2 / 3)}
    wide = summarise_rul(d, 0.0, horizon_cycles=1e6)["failure_probability"]
    assert wide["horizon_cycles"] == 500.0
    narrow = summarise_rul(d, 0.0, horizon_cycles=200.0)
    assert narrow["failure_probability"] == {"horizon_cycles": 200.0, "p": pytest.approx(1 / 3)}
    assert narrow["censored_fraction"] == pytest.approx(2 / 3)


# ------------------------------------------------------------------ the cost of a stochastic RUL
def test_stochastic_work_counts_the_steps_the_simulation_takes(monkeypatch):
    """stochastic_steps is the number of transitions hitting_cycles_stochastic makes (at most 2000),
    and the work counts each at max(N, STEP_COST_PARTICLES) particles."""
    from app.estimation.rul import hitting

    mdl = model({"type": "infinite_plate"}, {"delta_sigma_mpa": DSIG}, process_noise=0.0, critical_crack_m=0.9)
    made = []
    real = ParisModel.transition

    def counted(self, *args, **kwargs):
        made.append(1)
        return real(self, *args, **kwargs)

    monkeypatch.setattr(ParisModel, "transition", counted)
    rng = np.random.default_rng(0)
    a = np.full(5, 1e-4)  # slow cracks: none fails, every step is taken
    for horizon in (500.0, 1000.0, 2500.5, 1e6, 3e6, 1e12):
        made.clear()
        hitting_cycles_stochastic(mdl, a, -20.0, 0.5, 0.0, rng, horizon)
        assert len(made) == hitting.stochastic_steps(mdl, horizon) <= hitting.MAX_STOCHASTIC_STEPS
    assert hitting.stochastic_steps(mdl, 1e12) == hitting.MAX_STOCHASTIC_STEPS
    assert hitting.stochastic_work(mdl, 50, 1e12) == 2000 * hitting.STEP_COST_PARTICLES
    assert hitting.stochastic_work(mdl, 200_000, 1e12) == 2000 * 200_000


def test_a_stochastic_rul_to_its_default_horizon_is_the_one_to_that_horizon_given():
    """Estimator.stochastic_horizon gives the default horizon; asking for it explicitly changes nothing."""
    from app.estimation import Estimator
    from app.estimation.rul.hitting import STEP_COST_PARTICLES
    from app.estimation.rul.hitting import stochastic_steps as rul_steps
    from tests.factories import plate_measurements, plate_model

    est = Estimator.create(plate_model(), {"method": "coupling_aware", "n_particles": 300}, seed=4)
    for m in plate_measurements(3):
        est.update(m["cycles"], m["value"])
    h = est.stochastic_horizon()
    default, given = est.rul_distribution(mode="stochastic"), est.rul_distribution(horizon_cycles=h, mode="stochastic")
    np.testing.assert_array_equal(default.times, given.times)
    assert default.horizon_cycles == given.horizon_cycles == h
    assert est.stochastic_work(h) == rul_steps(est.model, h) * STEP_COST_PARTICLES  # 300 particles cost 5,000
