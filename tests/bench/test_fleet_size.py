"""Fast tests of the fleet-size section's helpers (bench/fleet_size.py): the synthetic members'
closed-form crack against an independent integration, the population they are drawn from, and
the reference prior. No benchmark is run."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad

from bench import fleet_size as S
from bench.common import A0, A_CRIT, DELTA_SIGMA


def test_plate_life_is_the_integral_of_the_inverse_paris_rate():
    log10_c, m = -9.9, 3.7
    rate = lambda a: 10.0 ** log10_c * (DELTA_SIGMA * math.sqrt(math.pi * a)) ** m  # noqa: E731
    life, _ = quad(lambda a: 1.0 / rate(a), A0, A_CRIT)
    assert S.plate_life(log10_c, m) == pytest.approx(life, rel=1e-9)
    assert S.plate_crack(np.array([0.0, life]), log10_c, m) == pytest.approx([A0, A_CRIT], rel=1e-9)
    half, _ = quad(lambda a: 1.0 / rate(a), A0, 0.02)
    assert S.plate_crack(np.array([half]), log10_c, m)[0] == pytest.approx(0.02, rel=1e-9)


def test_members_come_from_the_stated_population():
    members = S.draw_members(4000, np.random.default_rng(3))
    thetas = np.array([t for t, *_ in members])
    assert thetas.mean(axis=0) == pytest.approx(S.POPULATION_MEAN, abs=0.005)
    assert thetas.std(axis=0) == pytest.approx(S.POPULATION_SD, rel=0.05)
    assert np.corrcoef(thetas.T)[0, 1] == pytest.approx(S.POPULATION_RHO, abs=0.02)
    theta, cycles, values, life = members[0]
    assert cycles[0] == 0.0 and cycles[-1] == life and cycles.size == S.READINGS
    residual = values - S.plate_crack(cycles, *theta)
    assert 0.0 < np.abs(residual).max() < 6 * S.SIGMA_V, "readings are the true crack plus white noise"


def test_the_true_prior_replaces_the_fitted_prior_and_noise_only():
    fit = {"mean": [-10.0, 3.0], "cov": [[1.0, 0.0], [0.0, 1.0]], "correlation": 0.0,
           "noise": {"measurement_noise_m": 3e-4, "process_noise": 0.05, "reference_cycles": 1000.0,
                     "disturbance_scale": 0.2, "disturbance_memory_cycles": 5000.0,
                     "without_disturbance": {"measurement_noise_m": 3e-4, "process_noise": 0.1}}}
    true = S.true_prior_fit(fit)
    assert true["mean"] == list(S.POPULATION_MEAN)
    assert np.array(true["cov"]) == pytest.approx(S.population_cov())
    assert true["noise"]["measurement_noise_m"] == S.SIGMA_V and true["noise"]["disturbance_scale"] == 0.0
    assert true["noise"]["without_disturbance"] == {"measurement_noise_m": S.SIGMA_V, "process_noise": S.TRUE_SIGMA_W}
    assert true["noise"]["reference_cycles"] == 1000.0
    assert fit["mean"] == [-10.0, 3.0] and fit["noise"]["process_noise"] == 0.05, "the fit itself is left alone"
