"""Whale optimisation migration (SPEC §4.2)."""

import math

import numpy as np
import pytest

from app.estimation.config import ModelConfig
from app.estimation.estimator_config import WOAConfig
from app.estimation.observation import log_likelihood
from app.estimation.paris import ParisModel
from app.estimation.window_fitness import WindowFitness, back_predict, window_log_likelihood
from app.estimation.woa import fitness_ess, whale_migration, worst_indices

TARGET = np.array([0.02, -9.8, 3.7])


def _setup(n=400, seed=0):
    rng = np.random.default_rng(seed)
    x = np.column_stack((rng.normal(0.018, 0.002, n), rng.normal(-9.9, 0.2, n), rng.normal(3.9, 0.2, n)))
    scale = np.array([0.002, 0.2, 0.2])

    def fit(cand, idx):
        return -np.sum(((cand - TARGET) / scale) ** 2, axis=1)

    lower = np.column_stack((x[:, 0] - 0.001, np.full(n, -10.0), np.full(n, 3.0)))
    upper = np.array([0.05, -9.6, 4.5])
    x = np.clip(x, lower, upper)
    return x, fit, lower, upper, np.full(n, 1.0 / n)


def test_only_worst_fraction_moves_and_fitness_improves():
    x, fit, lower, upper, w = _setup()
    f0 = fit(x, None)
    cfg = WOAConfig(iterations=5, worst_fraction=0.3)
    new, f1, moved = whale_migration(x, f0, w, fit, lower, upper, cfg, np.random.default_rng(1))
    worst = set(worst_indices(f0, 0.3).tolist())
    assert len(worst) == math.ceil(0.3 * x.shape[0])
    assert moved.size > 0 and set(moved.tolist()) <= worst
    untouched = np.setdiff1d(np.arange(x.shape[0]), moved)
    assert np.array_equal(new[untouched], x[untouched])
    assert np.all(f1[moved] > f0[moved])
    assert np.allclose(f1, fit(new, None))
    assert np.all(new >= lower) and np.all(new <= upper)
    assert np.all(new[:, 0] >= x[:, 0] - 0.001)


def test_fixed_and_immovable_coordinates_stay():
    x, fit, lower, upper, w = _setup()
    x[:, 1] = -9.8
    lower[:, 1] = -10.0
    new, _, moved = whale_migration(
        x, fit(x, None), w, fit, lower, upper, WOAConfig(), np.random.default_rng(2),
        movable=np.array([False, True, True]),
    )
    assert np.array_equal(new[:, 1], x[:, 1])
    assert np.array_equal(new[:, 0], x[:, 0])
    assert moved.size > 0


def test_worst_indices():
    f = np.array([5.0, 1.0, 3.0, 0.0, 4.0])
    assert sorted(worst_indices(f, 0.4).tolist()) == [1, 3]
    assert worst_indices(f, 0.01).tolist() == [3]


def _plate_model():
    return ParisModel(ModelConfig.model_validate({
        "geometry": {"type": "infinite_plate"}, "load": {"delta_sigma_mpa": 75.0}, "critical_crack_m": 0.05,
        "prior": {"crack_m": {"mean": 0.01}, "log10_c": {"mean": -10.0}, "m": {"mean": 3.8}},
        "measurement_noise_m": 0.001,
    }))


def _plate_closed_form(a_end, c, m, dn):
    """a(N − dn) from a^{1−m/2} linear in N for the plate: d(a^{1−m/2})/dN = (1−m/2)·C·(Δσ√π)^m."""
    k = 1 - m / 2
    return (a_end**k - k * c * (75.0 * math.sqrt(math.pi)) ** m * dn) ** (1 / k)


def test_back_prediction_matches_closed_form():
    model = _plate_model()
    a = np.array([0.02, 0.03, 0.04])
    c, m = 1.5e-10, 3.8
    coef = np.full(3, math.log(c))
    past = back_predict(model, a, coef, np.full(3, m), [100.0, 300.0])
    first = _plate_closed_form(a, c, m, 100.0)
    # the plate is integrated exactly in the power-law variable: round-off only
    assert np.allclose(past[0], first, rtol=1e-10)
    assert np.allclose(past[1], _plate_closed_form(first, c, m, 300.0), rtol=1e-10)


def test_window_log_likelihood_is_sum_of_gaussians():
    model = _plate_model()
    c, m = 1.5e-10, 3.8
    a = np.array([0.02])
    window = np.array([[800.0, 0.0185, 0.001], [900.0, 0.0192, 0.002], [1000.0, 0.0201, 0.001]])
    a900 = _plate_closed_form(0.02, c, m, 100.0)
    a800 = _plate_closed_form(a900, c, m, 100.0)

    def lg(y, x, s):
        return -0.5 * ((y - x) / s) ** 2 - math.log(s) - 0.5 * math.log(2 * math.pi)

    expected = lg(0.0201, 0.02, 0.001) + lg(0.0192, a900, 0.002) + lg(0.0185, a800, 0.001)
    got = window_log_likelihood(model, a, np.array([math.log10(c)]), np.array([m]), 0.0, window, "gaussian")
    assert got[0] == pytest.approx(expected, rel=1e-9)


@pytest.mark.parametrize("kind", ["gaussian", "student_t"])
def test_window_fitness_matches_window_log_likelihood(kind):
    """The cached closed-form plate fitness equals the chained back-prediction (m = 2 and m < 2 included)."""
    model = _plate_model()
    rng = np.random.default_rng(5)
    n = 500
    a = rng.uniform(0.012, 0.03, n)
    u = rng.normal(0.0, 0.3, n)
    window = np.array([[700.0, 0.0150, 0.001], [900.0, 0.0172, 0.002], [1000.0, 0.0201, 0.001]])
    lc = rng.normal(-10.0, 1.0, n)
    m = rng.normal(3.5, 1.0, n)
    m[:5] = 2.0  # k = 0
    m[5:10] = 1.5  # k > 0
    lc[10:15] = -3.0  # absurdly fast: back-prediction floors at the minimum crack
    fit = WindowFitness(model, a, u, window, kind)
    idx = np.arange(0, n, 2)
    cand = np.column_stack((a[idx], lc[idx], m[idx]))
    expected = window_log_likelihood(model, a[idx], lc[idx], m[idx], u[idx], window, kind)
    assert np.allclose(fit(cand, idx), expected, rtol=1e-9, atol=1e-9)
    assert np.allclose(fit(cand, idx), expected, rtol=1e-9, atol=1e-9)  # cached subset constants
    # the k = 0 particle against the closed form a(N − ΔN) = a·exp(−ΔN·C·e^u·K0^2) by hand
    i = 0
    rate = 10.0 ** lc[i] * math.exp(u[i]) * (75.0 * math.sqrt(math.pi)) ** 2
    a_past = [a[i] * math.exp(-rate * (1000.0 - cyc)) for cyc in (700.0, 900.0)]
    by_hand = sum(-0.5 * ((y - x) / s) ** 2 - math.log(s) - 0.5 * math.log(2 * math.pi)
                  for y, x, s in [(0.0150, a_past[0], 0.001), (0.0172, a_past[1], 0.002), (0.0201, a[i], 0.001)])
    if kind == "gaussian":
        assert fit(cand, idx)[0] == pytest.approx(by_hand, rel=1e-9)
    whole = WindowFitness(model, a, u, window, kind)
    assert np.allclose(whole.full(lc, m), window_log_likelihood(model, a, lc, m, u, window, kind),
                       rtol=1e-9, atol=1e-9)
    # after full(), a subset reuses its per-particle constants: the same numbers as a fresh subset
    assert np.array_equal(whole(cand, idx), fit(cand, idx))
    assert np.array_equal(whole.full(lc, m)[idx], fit(cand, idx))
    # a caller that has the current-measurement term passes it in: the same fitness
    now = log_likelihood(0.0201, a, 0.001, kind)
    given = WindowFitness(model, a, u, window, kind, fit_now=now)
    assert np.array_equal(given.full(lc, m), whole.full(lc, m))
    assert np.array_equal(given(cand, idx), fit(cand, idx))


def test_fitness_ess_by_hand():
    # v = w·e^fitness ∝ (1, 2, 3) → ESS = (1 + 2 + 3)² / (1 + 4 + 9) = 36/14
    logw = np.zeros(3)
    fitness = np.log([1.0, 2.0, 3.0]) - 7.0
    assert fitness_ess(logw, fitness) == pytest.approx(36.0 / 14.0, rel=1e-12)
    # the weights carried into the step count too: w ∝ (3, 2, 1) with fitness (1, 2, 3) → v ∝ (3, 4, 3)
    assert fitness_ess(np.log([3.0, 2.0, 1.0]), np.log([1.0, 2.0, 3.0])) == pytest.approx(100.0 / 34.0, rel=1e-12)
    assert fitness_ess(np.zeros(5), np.full(5, -3.0)) == pytest.approx(5.0)
    assert fitness_ess(np.zeros(2), np.full(2, -np.inf)) == 0.0
