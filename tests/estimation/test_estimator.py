"""Public Estimator API (SPEC §4, §5): validation, state, reads, robustness."""

import json

import numpy as np
import pytest

from app.estimation import Estimator
from app.estimation.defaults import DEFAULT_DISTURBANCE_SCALE, DEFAULT_N_PARTICLES
from app.estimation.stats import summary
from tests.factories import plate_model

METHODS = ["pf", "pf_mh", "pf_upi", "coupling_aware", "resample_move"]
PLATE = plate_model()
CT = {
    "geometry": {"type": "ct", "width_m": 0.05, "thickness_m": 0.01}, "load": {"delta_p_n": 4000.0},
    "fracture_toughness_mpa_sqrt_m": 60.0,
    "prior": {"crack_m": {"mean": 0.012, "sd": 0.0005}, "log10_c": {"mean": -11.0, "sd": 0.3},
              "m": {"mean": 3.0, "sd": 0.2}},
    "measurement_noise_m": 0.0002,
}
STATE_KEYS = {"cycles", "as_of_cycles", "crack_m", "log10_c", "m", "disturbance", "ess", "n_particles", "margin_m",
              "outside_validity", "predicted_crack_m", "updates", "life", "life_start_cycles", "method", "degenerate"}


def _json_safe(obj):
    json.dumps(obj, allow_nan=False)


def test_precedence_of_n_particles_and_disturbance_scale():
    est = Estimator.create(PLATE, {"n_particles": 50, "disturbance_scale": 0.3}, n_particles=40, disturbance_scale=0.2)
    assert est.n_particles == 40 and est.disturbance_scale == 0.2
    est = Estimator.create(PLATE, {"n_particles": 50, "disturbance_scale": 0.3})
    assert est.n_particles == 50 and est.disturbance_scale == 0.3
    est = Estimator.create(PLATE)
    assert est.n_particles == DEFAULT_N_PARTICLES and est.disturbance_scale == DEFAULT_DISTURBANCE_SCALE
    assert est.estimator_cfg.method == "coupling_aware"


def test_prior_state_before_any_measurement():
    st = Estimator.create(PLATE, n_particles=100).state()
    assert set(st) == STATE_KEYS
    assert st["cycles"] == 0.0 and st["updates"] == 0 and st["predicted_crack_m"] is None
    assert st["crack_m"]["mean"] == 0.01 and st["crack_m"]["sd"] == 0.0
    _json_safe(st)


def test_update_validation():
    est = Estimator.create(PLATE, n_particles=100)
    est.update(0, 0.0101)
    with pytest.raises(ValueError):
        est.update(0, 0.0102)
    for bad in (dict(cycles=100, value=float("nan")), dict(cycles=100, value=-0.01),
                dict(cycles=100, value=float("inf")), dict(cycles=100, value=0.01, sigma_m=0.0),
                dict(cycles=float("inf"), value=0.01), dict(cycles=100, value=0.01, sigma_m=-1.0)):
        with pytest.raises(ValueError):
            est.update(**bad)
    with pytest.raises(TypeError):
        est.update("100", 0.01)
    assert est.updates == 1
    est.update(100, 0.0102, sigma_m=0.002)
    assert est.state()["cycles"] == 100.0
    with pytest.raises(ValueError):
        Estimator.create(PLATE, n_particles=100).update(-1, 0.01)
    with pytest.raises(ValueError):
        Estimator.create(PLATE, {"method": "nope"})
    with pytest.raises(ValueError):
        Estimator.create(PLATE, n_particles=100).rul(mode="exact")


@pytest.mark.parametrize("method", METHODS)
def test_state_and_rul_are_json_safe_and_reads_are_pure(method):
    est = Estimator.create(PLATE, {"method": method}, n_particles=300, seed=5)
    twin = Estimator.create(PLATE, {"method": method}, n_particles=300, seed=5)
    for k in range(1, 6):
        est.update(100 * k, 0.01 + 0.0004 * k)
        twin.update(100 * k, 0.01 + 0.0004 * k)
        st = est.state()
        _json_safe(st)
        r1 = est.rul(mode="stochastic")
        r2 = est.rul(mode="stochastic")
        assert r1 == r2
        _json_safe(r1)
        _json_safe(est.rul(horizon_cycles=500.0))
    assert est.state() == twin.state()
    assert est.state()["predicted_crack_m"]["mean"] > 0
    assert est.state()["method"] == method
    assert isinstance(est.rul_distribution().times, np.ndarray)


def _finite_everywhere(est):
    st = est.state()
    _json_safe(st)
    _json_safe(est.rul())
    for arr in (est.cloud.a, est.cloud.log10_c, est.cloud.m, est.cloud.logw):
        assert np.all(np.isfinite(arr))


@pytest.mark.parametrize("method", METHODS)
def test_no_nan_beyond_validity_huge_gaps_fixed_priors_outliers(method):
    # crack beyond the CT limit (0.95 W = 0.0475 m), gaps of 1 and 1e7 cycles
    est = Estimator.create(CT, {"method": method, "outliers": "accept"}, n_particles=300, seed=1)
    est.update(0, 0.012)
    est.update(1, 0.012)
    est.update(10_000_001, 0.03)
    est.update(10_000_002, 0.0474)
    _finite_everywhere(est)
    assert est.state()["crack_m"]["q975"] <= 0.95 * 0.05
    # below the lower validity limit (0.2 W = 0.01 m)
    low = Estimator.create({**CT, "prior": {**CT["prior"], "crack_m": {"mean": 0.005, "sd": 0.0}}}, {"method": method},
                           n_particles=100, seed=2)
    low.update(10, 0.005)
    assert low.state()["outside_validity"] is True
    # every prior fixed (sd = 0) and a Student-t likelihood with an outlier
    fixed = {**PLATE, "likelihood": "student_t",
             "prior": {"crack_m": {"mean": 0.01}, "log10_c": {"mean": -9.8}, "m": {"mean": 3.8}}}
    est = Estimator.create(fixed, {"method": method, "outliers": "accept"}, n_particles=200, seed=3)
    for k, y in enumerate([0.0102, 0.0105, 0.5, 0.0111, 0.0114], start=1):
        est.update(100 * k, y)
    _finite_everywhere(est)
    st = est.state()
    assert np.all(est.cloud.log10_c == -9.8) and np.all(est.cloud.m == 3.8)
    assert st["log10_c"]["sd"] < 1e-12 and st["log10_c"]["mean"] == pytest.approx(-9.8)
    assert st["crack_m"]["mean"] < 0.02


def test_sequential_updates_are_deterministic():
    runs = []
    for _ in range(2):
        est = Estimator.create(PLATE, {"method": "coupling_aware"}, n_particles=400, seed=9)
        for k in range(1, 8):
            est.update(100 * k, 0.01 + 0.0003 * k)
        runs.append((est.state(), est.cloud.a.copy(), est.rul()))
    assert runs[0][0] == runs[1][0] and np.array_equal(runs[0][1], runs[1][1]) and runs[0][2] == runs[1][2]


@pytest.mark.parametrize("method", ["pf", "coupling_aware"])
def test_state_summaries_equal_independent_ones_at_every_step(method):
    """state() reuses sort orders (the crack's, reversed, for the margin; the parameters' while
    they last): its summaries equal ones computed from scratch, before and after resamplings."""
    est = Estimator.create(plate_model(), {"method": method}, n_particles=300, seed=4)
    resampled = 0
    for k in range(1, 16):
        est.update(100.0 * k, 0.01 + 0.0004 * k + 0.00003 * k * k)
        c, st = est.cloud, est.state()
        w = c.weights()
        resampled += not c.logw.any()
        assert st["crack_m"] == summary(c.a, w)
        assert st["margin_m"] == summary(est.model.margin(c.a), w)
        assert st["log10_c"] == summary(c.log10_c, w)
        assert st["m"] == summary(c.m, w)
    assert resampled  # the data exercise the kernel's new arrays too
