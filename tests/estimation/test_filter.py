"""Filter core (SPEC §4): log-weights, ESS, resampling trigger, window."""

import math

import numpy as np
import pytest

from app.estimation.config import ModelConfig
from app.estimation.estimator_config import EstimatorConfig
from app.estimation.filter import ParticleCloud
from app.estimation.paris import ParisModel

MODEL = {
    "geometry": {"type": "infinite_plate"}, "load": {"delta_sigma_mpa": 75.0}, "critical_crack_m": 0.05,
    "prior": {"crack_m": {"mean": 0.01, "sd": 0.0005}, "log10_c": {"mean": -9.9, "sd": 0.3},
              "m": {"mean": 3.9, "sd": 0.2}},
    "measurement_noise_m": 0.001,
}


def _cloud(n=4, **est):
    return ParticleCloud(ParisModel(ModelConfig.model_validate(MODEL)), EstimatorConfig(**est), n,
                         np.random.default_rng(0))


def test_log_weights_and_ess_by_hand():
    c = _cloud(3)
    w = c.add_log_likelihood(np.log(np.array([2.0, 1.0, 1.0])))
    assert np.allclose(w, [0.5, 0.25, 0.25])
    assert c.ess == pytest.approx(1.0 / (0.25 + 0.0625 + 0.0625))
    assert c.logw.max() == 0.0
    w = c.add_log_likelihood(np.array([-1000.0, -1000.0, -1001.0]))
    expected = np.array([0.5, 0.25, 0.25 * math.exp(-1)])
    assert np.allclose(w, expected / expected.sum())


def test_resampling_only_below_threshold_and_resets_weights():
    c = _cloud(4, ess_threshold=0.5)
    c.extras["u"] = np.array([10.0, 20.0, 30.0, 40.0])
    w = c.add_log_likelihood(np.log(np.array([1.0, 1.0, 1.0, 0.9])))
    assert not c.resample(w)
    w = c.add_log_likelihood(np.log(np.array([1.0, 1e-9, 1e-9, 1e-9])))
    a0 = c.a[0]
    assert c.ess < 2.0 and c.resample(w)
    assert np.all(c.a == a0) and np.all(c.extras["u"] == 10.0)
    assert np.all(c.logw == 0.0)


def test_window_keeps_last_l():
    c = _cloud()
    for k in range(5):
        c.push_window(100.0 * k, 0.01 + k, 0.001, 3)
    assert c.window.shape == (3, 3)
    assert np.array_equal(c.window[:, 0], [200.0, 300.0, 400.0])


def test_disturbance_step_scale():
    c = _cloud()
    assert c.disturbance_step_scale(0.1, 250.0) == pytest.approx(0.1 * math.sqrt(250.0 / 1000.0))


def test_propagate_never_shrinks():
    c = _cloud(1000)
    a0 = c.a.copy()
    a_prev, g = c.propagate(500.0, 0.0)
    assert np.array_equal(a_prev, a0)
    assert np.all(c.a >= a0) and np.all(g >= 0)


def test_parameter_order_is_kept_while_the_array_lasts():
    c = _cloud(50)
    order = c.parameter_order("log10_c")
    assert np.array_equal(order, np.argsort(c.log10_c))
    assert c.parameter_order("log10_c") is order  # same array: no new sort
    with pytest.raises(ValueError):
        c.log10_c[0] = 0.0  # stored order would go stale: the array is read-only now
    c.log10_c = c.log10_c[::-1].copy()  # a new array (as resampling or the kernel make)
    fresh = c.parameter_order("log10_c")
    assert fresh is not order and np.array_equal(fresh, np.argsort(c.log10_c))
    with pytest.raises(ValueError, match="no parameter"):
        c.parameter_order("a")


def test_kept_rate_gives_the_same_transition_and_guards_its_use():
    c = _cloud(200)
    model, a = c.model, c.a.copy()
    rate = model.undisturbed_rate(c.log10_c, c.m)
    fresh = model.transition(a, c.log10_c, c.m, 0.0, 250.0, np.random.default_rng(3))
    kept = model.transition(a, c.log10_c, c.m, 0.0, 250.0, np.random.default_rng(3), rate=rate)
    assert np.array_equal(fresh[0], kept[0]) and np.array_equal(fresh[1], kept[1])
    with pytest.raises(ValueError, match="u = 0"):
        model.transition(a, c.log10_c, c.m, 0.1, 250.0, np.random.default_rng(3), rate=rate)
    with pytest.raises(ValueError, match="number of particles"):
        model.transition(a[:10], c.log10_c[:10], c.m[:10], 0.0, 250.0, np.random.default_rng(3), rate=rate)
    c.propagate(100.0, 0.0)
    with pytest.raises(ValueError):
        c.m[0] = 3.0  # the cloud keeps the rate of these arrays: they are read-only now
