"""The model-form correction g(a) of the log growth rate in the engine (SPEC §6).

da/dN = C·e^{u + g(a)}·ΔK^m with g piecewise linear through ``model.rate_correction``'s knots
(in a or ln a), constant outside them; it must reach the transition, the RUL (quadrature and
stochastic) and the methods, and without it nothing may change.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pydantic import ValidationError

from app.estimation import Estimator
from app.estimation.config import ModelConfig
from app.estimation.integration import RateCorrection
from app.estimation.paris import ParisModel
from app.estimation.rul.hitting import hitting_cycles_quadrature
from app.estimation.window_fitness import WindowFitness, window_log_likelihood

MT = {"geometry": {"type": "mt", "width_m": 0.1524, "thickness_m": 0.00254}, "load": {"delta_sigma_mpa": 48.26},
      "critical_crack_m": 0.0498, "measurement_noise_m": 1e-4, "process_noise": 0.05,
      "prior": {"crack_m": {"mean": 0.009, "sd": 1e-4},
                "paris": {"mean": [-10.0, 2.9], "cov": [[0.01, -0.009], [-0.009, 0.01]]}}}
PLATE = dict(MT, geometry={"type": "infinite_plate"})
CORRECTION = {"knots_m": [0.01, 0.015, 0.02, 0.03, 0.04], "values": [-0.2, 0.05, 0.08, -0.05, 0.02]}
READINGS = [(20000.0, 0.0101), (40000.0, 0.0114), (60000.0, 0.0130), (80000.0, 0.0151)]
METHODS = ("pf", "pf_mh", "pf_upi", "coupling_aware", "resample_move")
ESTIMATOR = {"disturbance_scale": 0.1, "disturbance_memory_cycles": 15000.0}


def _model(base=MT, **correction):
    return ParisModel(ModelConfig.model_validate(dict(base, rate_correction=correction or CORRECTION)))


# ------------------------------------------------------------------ the formula and its validation
def test_g_is_piecewise_linear_in_a_and_constant_outside_the_knots():
    """Hand-computed: halfway between 10 and 15 mm g = (−0.2 + 0.05)/2; at 25 mm (0.08 − 0.05)/2."""
    g = RateCorrection(CORRECTION["knots_m"], CORRECTION["values"])
    a = np.array([0.005, 0.0125, 0.025, 0.036, 0.2])
    expected = [-0.2, -0.075, 0.015, -0.05 + 0.6 * 0.07, 0.02]
    np.testing.assert_allclose(g(a), expected, rtol=0, atol=1e-15)
    np.testing.assert_allclose(g.of_log_a(np.log(a)), expected, rtol=0, atol=1e-13)


def test_g_in_log_crack_is_linear_in_ln_a():
    """variable = log_crack: at the geometric mean of two knots g is the mean of their values."""
    g = RateCorrection([0.01, 0.04], [0.3, -0.1], "log_crack")
    assert g(np.array([0.02]))[0] == pytest.approx(0.1, abs=1e-14)  # √(0.01·0.04) = 0.02
    assert g(np.array([0.001]))[0] == 0.3 and g(np.array([1.0]))[0] == -0.1


def test_the_growth_rate_is_multiplied_by_exp_g():
    plain, corrected = ParisModel(ModelConfig.model_validate(MT)), _model()
    a = np.array([0.009, 0.0125, 0.025, 0.045])
    ratio = corrected.growth_rate(a, -10.0, 2.9) / plain.growth_rate(a, -10.0, 2.9)
    np.testing.assert_allclose(ratio, np.exp([-0.2, -0.075, 0.015, 0.02]), rtol=1e-13)


@pytest.mark.parametrize("bad, why", [
    ({"knots_m": [0.01, 0.01], "values": [0.0, 0.1]}, "increase strictly"),
    ({"knots_m": [0.02, 0.01], "values": [0.0, 0.1]}, "increase strictly"),
    ({"knots_m": [0.01, 0.02, 0.03], "values": [0.0, 0.1]}, "one value per knot"),
    ({"knots_m": [0.01], "values": [0.0]}, "at least 2"),
    ({"knots_m": [0.01, float("inf")], "values": [0.0, 0.1]}, "finite"),
    ({"knots_m": [0.01, 0.02], "values": [0.0, float("nan")]}, "finite"),
    ({"knots_m": [-0.01, 0.02], "values": [0.0, 0.1]}, "greater than or equal to 0.000001"),
    ({"knots_m": [0.01, 0.02], "values": [0.0, 0.1], "variable": "cycles"}, "crack"),
])
def test_a_bad_correction_is_refused(bad, why):
    with pytest.raises(ValidationError, match=why):
        ModelConfig.model_validate(dict(MT, rate_correction=bad))


# ------------------------------------------------------------------ integration and RUL
@pytest.mark.parametrize("base", [MT, PLATE], ids=["mt", "plate"])
def test_the_quadrature_hitting_time_matches_a_brute_force_integral(base):
    """T = ∫ da / rate(a) with the corrected rate: the knot-split Gauss–Legendre rule against a
    400,001-point trapezoid in a (kinks at the knots included), within 1e-9 relative."""
    model = _model(base)
    a0 = np.array([0.009, 0.012, 0.025, 0.0499])
    t = hitting_cycles_quadrature(model, a0, np.full(4, -10.3), np.full(4, 3.0))
    for ai, ti in zip(a0[:3], t[:3], strict=True):
        grid = np.linspace(ai, 0.0498, 400_001)
        assert ti == pytest.approx(np.trapezoid(1.0 / model.growth_rate(grid, -10.3, 3.0), grid), rel=1e-9)
    assert t[3] == 0.0


@pytest.mark.parametrize("base", [MT, PLATE], ids=["mt", "plate"])
def test_the_transition_and_the_quadrature_agree(base):
    """Growing for a fraction f of the hitting time in one transition leaves (1 − f) of it, to 2e-4
    of the life across the kinks (the uncorrected mt transition is off by up to 1.4e-4 here too)."""
    model = _model(base)
    a0, lc, m = np.array([0.009, 0.014]), np.array([-10.3, -10.1]), np.array([3.0, 2.8])
    t0 = hitting_cycles_quadrature(model, a0, lc, m)
    for f in (0.2, 0.5, 0.9):
        a1 = np.array([model.deterministic_growth(a0[i:i + 1], lc[i:i + 1], m[i:i + 1], 0.0, f * t0[i])[0]
                       for i in range(2)])
        np.testing.assert_allclose(hitting_cycles_quadrature(model, a1, lc, m) / t0, 1.0 - f, atol=2e-4)


def test_backward_integration_retraces_the_forward_step():
    model = _model()
    x = np.log(np.array([0.0095, 0.012, 0.019]))
    rate = model.power_law_rate(model.log_rate_coefficient(np.full(3, -10.0), 0.0), np.full(3, 2.9))
    fwd = model.integrate_log_crack(x, rate, 30_000.0)
    back = model.integrate_log_crack(fwd, rate, -30_000.0, floor_m=1e-12)
    np.testing.assert_allclose(back, x, atol=1e-6)


def test_the_plate_window_fitness_takes_the_integrator_with_a_correction():
    """The plate's closed-form WOA back-prediction holds without g only; with g the fitness is
    that of the integrator."""
    model = _model(PLATE)
    rng = np.random.default_rng(1)
    a = 0.015 + 1e-4 * rng.standard_normal(50)
    lc, m = -10.0 + 0.05 * rng.standard_normal(50), 2.9 + 0.05 * rng.standard_normal(50)
    window = np.array([[40000.0, 0.0114, 1e-4], [60000.0, 0.0130, 1e-4], [80000.0, 0.0151, 1e-4]])
    fit = WindowFitness(model, a, 0.0, window, "gaussian").full(lc, m)
    np.testing.assert_array_equal(fit, window_log_likelihood(model, a, lc, m, 0.0, window, "gaussian"))


# ------------------------------------------------------------------ estimators
@pytest.mark.parametrize("method", METHODS)
def test_every_method_runs_with_a_correction_and_its_state_round_trips(method):
    est = Estimator.create(dict(MT, rate_correction=CORRECTION), {"method": method, **ESTIMATOR},
                           n_particles=300, seed=7)
    for c, y in READINGS:
        est.update(c, y)
    quad = est.rul_distribution()
    assert np.isfinite(quad.times).all() and (quad.times > 0).all()
    stoch = est.rul_distribution(horizon_cycles=2e6, mode="stochastic")
    assert np.isfinite(stoch.times).mean() > 0.99
    # the stochastic RUL simulates the same corrected rate: its median is near the quadrature's
    assert np.median(stoch.times) == pytest.approx(np.median(quad.times), rel=0.1)
    again = Estimator.from_bytes(est.to_bytes())
    assert again.model.correction is not None
    np.testing.assert_array_equal(again.rul_distribution().times, quad.times)


def test_a_correction_moves_the_rul_the_way_its_sign_says():
    """g < 0 everywhere slows the growth: a longer RUL than without it, by about e^{−g}."""
    slow = {"knots_m": [0.005, 0.06], "values": [-0.2, -0.2]}
    runs = {}
    for name, extra in (("plain", {}), ("slow", {"rate_correction": slow})):
        est = Estimator.create(dict(MT, **extra), {"method": "pf"}, n_particles=500, seed=3)
        runs[name] = float(np.median(est.rul_distribution().times))
    assert runs["slow"] / runs["plain"] == pytest.approx(math.exp(0.2), rel=1e-9)


#: A correction that is zero everywhere: it takes the corrected code path (the knots, the
#: interpolation, the quadrature of a corrected rate) but adds nothing to the log rate.
ZERO_CORRECTION = {"knots_m": [0.01, 0.04], "values": [0.0, 0.0]}


def _tracked(model: dict, method: str) -> Estimator:
    est = Estimator.create(model, {"method": method, **ESTIMATOR}, n_particles=300, seed=7)
    for c, y in READINGS:
        est.update(c, y)
    return est


@pytest.mark.parametrize("method", METHODS)
def test_without_the_field_every_result_is_bit_identical(method):
    """A model without ``rate_correction``, with it null, and with a zero correction agree.

    Both sides are computed in this run, so the comparison holds on any CPU (numpy's SIMD
    kernels may change the last bits between machines, never within one run). Without the
    field and with it null the whole stored session is the same bytes. A zero correction
    passes through the correction's code: every state is bit-identical (adding 0.0 to the
    log rate is exact), and its RUL, integrated by the corrected quadrature instead of the
    closed form, agrees to 1e-12 relative — far below any change of the algorithm (the
    smallest ever made moved these RULs by 0.35 %) and far above rounding.
    """
    plain = _tracked(MT, method)
    null = _tracked(dict(MT, rate_correction=None), method)
    zero = _tracked(dict(MT, rate_correction=ZERO_CORRECTION), method)
    assert null.to_bytes() == plain.to_bytes()
    assert plain.model.correction is None and zero.model.correction is not None
    np.testing.assert_array_equal(zero.cloud.a, plain.cloud.a)
    np.testing.assert_array_equal(zero.cloud.logw, plain.cloud.logw)
    for name in ("log10_c", "m"):
        np.testing.assert_array_equal(getattr(zero.cloud, name), getattr(plain.cloud, name))
    np.testing.assert_allclose(np.sort(zero.rul_distribution().times), np.sort(plain.rul_distribution().times),
                               rtol=1e-12, atol=0)
