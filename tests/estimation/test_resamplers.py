"""Resamplers (SPEC §4): unbiased copy counts, valid indices, registry."""

import numpy as np
import pytest

from app.estimation.resamplers import RESAMPLERS, get_resampler

N = 50
SEEDS = 4000


def _weights() -> np.ndarray:
    w = np.random.default_rng(0).gamma(0.7, size=N)
    return w / w.sum()


#: the Metropolis resampler's many chains make this check statistical and long (7.7 s of CPU measured)
@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.slow) if n == "metropolis" else n
                                  for n in sorted(RESAMPLERS)])
def test_expected_copy_counts_equal_n_times_w(name):
    """Mean copy count over many seeds matches N·w within 5 Monte-Carlo standard errors.

    The standard error of a mean count is bounded by sqrt(N·w(1−w)/seeds) (the
    multinomial variance, the largest of the schemes); a floor of 0.01 absorbs
    the tiny-variance entries.  Metropolis is only asymptotically unbiased, so
    it gets B = 200 rounds here and an extra 0.05 tolerance.
    """
    w = _weights()
    fn = get_resampler(name, rounds=200)
    rng = np.random.default_rng(1)
    counts = np.zeros(N)
    for _ in range(SEEDS):
        idx = fn(w, rng)
        assert idx.shape == (N,)
        assert idx.min() >= 0 and idx.max() < N
        counts += np.bincount(idx, minlength=N)
    mean = counts / SEEDS
    se = np.sqrt(N * w * (1 - w) / SEEDS)
    tol = 5 * se + 0.01 + (0.05 if name == "metropolis" else 0.0)
    assert np.all(np.abs(mean - N * w) <= tol), np.max(np.abs(mean - N * w) - tol)


def test_residual_deterministic_part():
    """floor(N·w) copies are always present in residual resampling."""
    w = _weights()
    fn = get_resampler("residual")
    for seed in range(20):
        counts = np.bincount(fn(w, np.random.default_rng(seed)), minlength=N)
        assert np.all(counts >= np.floor(N * w))


def test_systematic_counts_are_floor_or_ceil():
    """Systematic resampling gives each particle floor or ceil of N·w copies."""
    w = _weights()
    for seed in range(20):
        counts = np.bincount(get_resampler("systematic")(w, np.random.default_rng(seed)), minlength=N)
        assert np.all((counts == np.floor(N * w)) | (counts == np.ceil(N * w)))


def test_output_size_n_and_degenerate_weights():
    w = np.zeros(10)
    w[3] = 1.0
    for name in RESAMPLERS:
        idx = get_resampler(name)(w, np.random.default_rng(0), n=25)
        assert idx.shape == (25,)
        assert np.all(idx == 3), name


def test_registry_rejects_unknown_name():
    with pytest.raises(ValueError, match="systematic"):
        get_resampler("bootstrap")


def test_reproducible():
    w = _weights()
    for name in RESAMPLERS:
        a = get_resampler(name)(w, np.random.default_rng(5))
        b = get_resampler(name)(w, np.random.default_rng(5))
        assert np.array_equal(a, b)


def test_systematic_matches_the_binary_search_form():
    """Counting copies per particle equals searching (U + k)/n in the cumulative weights."""
    from app.estimation.resamplers import systematic_resample

    rng = np.random.default_rng(8)
    for n in (7, 1000, 10_000):
        w = rng.random(n) ** 6
        idx = systematic_resample(w, np.random.default_rng(n))
        u = np.random.default_rng(n).random()
        cum = np.cumsum(w) / w.sum()
        cum[-1] = 1.0
        expected = np.searchsorted(cum, (u + np.arange(n)) / n, side="right")
        assert np.array_equal(idx, expected)
