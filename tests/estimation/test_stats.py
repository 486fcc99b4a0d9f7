"""Weighted summaries used by the filter and the state endpoint."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.estimation.stats import (
    effective_sample_size,
    normalise_log_weights,
    summary,
    weighted_mean_sd,
    weighted_quantiles,
)

pytestmark = pytest.mark.filterwarnings("error")


def test_weighted_quantiles_equal_brute_force_expansion_of_integer_weights():
    rng = np.random.default_rng(0)
    for _ in range(50):
        n = int(rng.integers(1, 30))
        x = np.round(rng.normal(size=n), 1)  # ties on purpose
        k = rng.integers(0, 6, size=n)
        if k.sum() == 0:
            k[0] = 1
        expanded = np.repeat(x, k)
        qs = np.array([0.0, 0.025, 0.1, 0.25, 0.3, 0.5, 0.7, 0.9, 0.975, 1.0, 1.0 / 3.0])
        got = weighted_quantiles(x, k.astype(float), qs)
        # inverse ECDF of the expanded sample: smallest x with (#≤x)/K ≥ q
        xs = np.sort(expanded)
        K = xs.size
        want = [xs[max(0, math.ceil(q * K - 1e-9) - 1)] for q in qs]
        np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(got[1:-1], np.quantile(expanded, qs[1:-1], method="inverted_cdf"))


def test_weighted_quantiles_skip_zero_weight_points():
    x = np.array([-5.0, 1.0, 2.0, 100.0])
    w = np.array([0.0, 1.0, 1.0, 0.0])
    np.testing.assert_array_equal(weighted_quantiles(x, w, [0.0, 0.5, 0.51, 1.0]), [1.0, 1.0, 2.0, 2.0])


def test_weighted_mean_sd_by_hand():
    x = np.array([1.0, 2.0, 4.0])
    w = np.array([0.5, 0.25, 0.25])
    mean = 0.5 * 1 + 0.25 * 2 + 0.25 * 4  # 2.0
    var = 0.5 * 1 + 0.25 * 0 + 0.25 * 4  # 1.5
    m, s = weighted_mean_sd(x, w * 8)  # unnormalised weights are fine
    assert m == pytest.approx(mean) and s == pytest.approx(math.sqrt(var))


def test_summary_keys_and_values():
    rng = np.random.default_rng(1)
    x = rng.normal(3.0, 2.0, 200_000)
    s = summary(x, np.ones_like(x))
    assert set(s) == {"mean", "sd", "q025", "q50", "q975"}
    assert all(type(v) is float for v in s.values())
    assert s["mean"] == pytest.approx(3.0, abs=0.02) and s["sd"] == pytest.approx(2.0, rel=0.01)
    assert s["q025"] == pytest.approx(3.0 - 1.959964 * 2.0, abs=0.03)
    assert s["q975"] == pytest.approx(3.0 + 1.959964 * 2.0, abs=0.03)


def test_summary_equals_its_parts_exactly_on_ties_and_uneven_weights():
    rng = np.random.default_rng(7)
    for _ in range(200):
        x = rng.normal(size=int(rng.integers(1, 40)))
        if rng.random() < 0.4:
            x = np.round(x, 1)  # ties
        w = rng.random(x.size) ** 3
        mean, sd = weighted_mean_sd(x, w)
        q = weighted_quantiles(x, w, (0.025, 0.5, 0.975))
        assert summary(x, w) == {"mean": mean, "sd": sd, "q025": q[0], "q50": q[1], "q975": q[2]}
    with pytest.raises(ValueError):
        summary(np.ones(3), np.zeros(3))


def test_summary_of_a_decreasing_function_from_the_reversed_order():
    """The state's margin a_crit − a is summarised with the crack's order reversed: same numbers."""
    rng = np.random.default_rng(11)
    for _ in range(200):
        a = rng.uniform(0.01, 0.05, size=int(rng.integers(1, 60)))
        if rng.random() < 0.5:
            a = np.round(a, 3)  # ties, as after resampling
        w = rng.random(a.size) ** 3 if rng.random() < 0.7 else np.full(a.size, 1.0 / a.size)
        margin = 0.05 - a
        assert summary(margin, w, np.argsort(a)[::-1]) == summary(margin, w)


def test_normalise_log_weights_is_stable_and_validates():
    logw = np.array([-1000.0, -1001.0, -np.inf, -1000.0 + math.log(2.0)])
    w = normalise_log_weights(logw)
    np.testing.assert_allclose(w, np.array([1.0, math.exp(-1.0), 0.0, 2.0]) / (3.0 + math.exp(-1.0)))
    for bad in ([-np.inf, -np.inf], [0.0, np.nan], [np.inf, 0.0], []):
        with pytest.raises(ValueError):
            normalise_log_weights(np.array(bad))


def test_effective_sample_size():
    assert effective_sample_size(np.full(100, 0.01)) == pytest.approx(100.0)
    assert effective_sample_size(np.array([1.0, 0.0, 0.0])) == pytest.approx(1.0)
    w = np.array([0.5, 0.25, 0.25])
    assert effective_sample_size(w) == pytest.approx(1.0 / (0.25 + 0.0625 + 0.0625))
    assert effective_sample_size(w * 4) == pytest.approx(effective_sample_size(w))


def test_bad_weights():
    with pytest.raises(ValueError):
        weighted_mean_sd(np.ones(3), np.array([1.0, -1.0, 1.0]))
    with pytest.raises(ValueError):
        weighted_quantiles(np.ones(3), np.zeros(3), [0.5])
    with pytest.raises(ValueError):
        weighted_quantiles(np.ones(3), np.ones(2), [0.5])
    with pytest.raises(ValueError):
        weighted_quantiles(np.ones(3), np.ones(3), [1.5])
