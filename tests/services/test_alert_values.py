"""The batched values alert rules read of a RUL sample (app.services.alert_evaluator): the same as one
rule at a time, whatever the ties, the censored (infinite) times and the horizons asked."""

from __future__ import annotations

import numpy as np
import pytest

from app.estimation.stats import weighted_quantiles
from app.services.alert_evaluator import failure_probabilities


@pytest.mark.parametrize("seed", range(5))
def test_failure_probabilities_are_the_weight_within_each_horizon(seed):
    rng = np.random.default_rng(seed)
    times = np.round(rng.gamma(2.0, 500.0, size=2000), -1)  # rounded: many ties
    times[rng.random(times.size) < 0.1] = np.inf  # censored: they never fail within a horizon
    weights = rng.random(times.size)
    weights /= weights.sum()
    horizons = sorted({0.0, 10.0, *np.round(rng.uniform(0, 4000, size=30), -1).tolist(), 1e12})
    expected = [float(weights[times <= h].sum()) for h in horizons]
    assert failure_probabilities(times, weights, horizons) == pytest.approx(expected, rel=1e-12, abs=1e-15)


def test_quantiles_asked_together_are_those_asked_one_by_one():
    rng = np.random.default_rng(3)
    times, weights = rng.gamma(2.0, 500.0, size=500), rng.random(500)
    levels = [0.01, 0.05, 0.5, 0.95]
    together = weighted_quantiles(times, weights, levels).tolist()
    assert together == [float(weighted_quantiles(times, weights, [q])[0]) for q in levels]
