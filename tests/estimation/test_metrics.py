"""Prognostic metrics (SPEC §4.4)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from app.estimation.metrics import (
    alpha_lambda_accuracy,
    crps,
    interval_coverage,
    prognostic_horizon,
    rul_errors,
)
from app.estimation.rul.distribution import RulDistribution

pytestmark = pytest.mark.filterwarnings("error")


def test_rul_errors_by_hand():
    e = rul_errors(900.0, 1000.0)
    assert e == {"absolute": 100.0, "relative": 0.1}
    arr = rul_errors([1200.0, 0.0, 5.0], [1000.0, 0.0, 0.0])
    np.testing.assert_allclose(arr["absolute"], [200.0, 0.0, 5.0])
    np.testing.assert_allclose(arr["relative"], [0.2, 0.0, np.inf])
    with pytest.raises(ValueError):
        rul_errors(1.0, -1.0)


def test_alpha_lambda_point_and_distribution():
    # true RUL 1000, α = 0.2: cone [800, 1200]
    assert alpha_lambda_accuracy(1150.0, 1000.0)["accurate"] is True
    assert alpha_lambda_accuracy(1250.0, 1000.0)["accurate"] is False
    d = RulDistribution(np.array([700.0, 900.0, 1100.0, 1300.0]), np.array([0.2, 0.3, 0.3, 0.2]))
    r = alpha_lambda_accuracy(d, 1000.0, alpha=0.2, beta=0.5)
    assert r["probability_mass"] == pytest.approx(0.6) and r["accurate"] is True
    assert (r["lower"], r["upper"]) == (800.0, 1200.0)
    assert alpha_lambda_accuracy(d, 1000.0, alpha=0.2, beta=0.7)["accurate"] is False
    with pytest.raises(ValueError):
        alpha_lambda_accuracy(d, 1000.0, alpha=1.5)


def test_prognostic_horizon_by_hand():
    # EoL at 1000 cycles, α = 0.1 → band r* ± 100.
    cycles = [100.0, 300.0, 500.0, 700.0]
    preds = [1100.0, 600.0, 900.0, 310.0]  # r* = 900, 700, 500, 300 → off, ok, off, ok
    assert prognostic_horizon(cycles, preds, 1000.0, alpha=0.1) == 700.0  # first hit at t = 300
    assert prognostic_horizon(cycles, preds, 1000.0, alpha=0.1, persistent=True) == 300.0  # from t = 700
    assert prognostic_horizon(cycles, [0.0] * 4, 1000.0, alpha=0.1) is None
    d = RulDistribution(np.array([850.0, 1500.0]), np.array([0.6, 0.4]))
    assert prognostic_horizon([100.0], [d], 1000.0, alpha=0.1, beta=0.5) == 900.0
    assert prognostic_horizon([100.0], [d], 1000.0, alpha=0.1, beta=0.7) is None


def brute_force_crps(x, w, y):
    w = np.asarray(w, float) / np.sum(w)
    first = sum(wi * abs(xi - y) for xi, wi in zip(x, w, strict=True))
    second = sum(wi * wj * abs(xi - xj) for (xi, wi), (xj, wj) in itertools.product(zip(x, w, strict=True), repeat=2))
    return first - 0.5 * second


def test_crps_matches_brute_force_on_small_inputs():
    rng = np.random.default_rng(0)
    for _ in range(30):
        n = int(rng.integers(1, 12))
        x = np.round(rng.normal(size=n), 1)  # ties included
        w = rng.uniform(0.0, 1.0, n) + 1e-3
        y = float(rng.normal())
        assert crps(x, w, y) == pytest.approx(brute_force_crps(x, w, y), abs=1e-12)
    assert crps(np.array([2.0]), None, 5.0) == 3.0  # a point forecast scores its absolute error


def test_crps_matches_gaussian_closed_form():
    mu, sigma, y = 2.0, 1.5, 3.1
    x = np.random.default_rng(1).normal(mu, sigma, 400_000)
    z = (y - mu) / sigma
    phi = math.exp(-0.5 * z * z) / math.sqrt(2 * math.pi)
    cdf = 0.5 * math.erfc(-z / math.sqrt(2))
    exact = sigma * (z * (2 * cdf - 1) + 2 * phi - 1 / math.sqrt(math.pi))
    assert crps(x, None, y) == pytest.approx(exact, rel=5e-3)


def test_crps_rejects_censored_samples():
    with pytest.raises(ValueError):
        crps(np.array([1.0, np.inf]), None, 1.0)


def test_interval_coverage():
    lo = np.array([0.0, 1.0, 2.0, 3.0])
    hi = np.array([1.0, 2.0, 3.0, 4.0])
    truth = np.array([0.5, 2.0, 3.5, 2.0])
    assert interval_coverage(lo, hi, truth) == 0.5
    with pytest.raises(ValueError):
        interval_coverage(hi, lo, truth)
