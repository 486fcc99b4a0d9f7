"""The five methods (SPEC §4 table)."""

import math

import numpy as np
import pytest

from app.estimation import Estimator
from app.estimation.paris import PARAMETER_BOUNDS
from app.estimation.window_fitness import WindowFitness
from app.estimation.woa import fitness_ess
from tests.factories import plate_model

MODEL = plate_model()
DATA = [(100.0 * k, 0.01 + 0.00035 * k + 0.00003 * k * k) for k in range(1, 9)]


def _run(method, scale=None, n=500, seed=3, data=DATA):
    est = Estimator.create(MODEL, {"method": method}, n_particles=n, disturbance_scale=scale, seed=seed)
    for c, y in data:
        est.update(c, y)
    return est


@pytest.mark.parametrize("method", ["coupling_aware", "pf_upi"])
def test_zero_disturbance_scale_reduces_to_pf(method):
    a, b = _run("pf"), _run(method, scale=0.0)
    for key in ("a", "log10_c", "m", "logw"):
        assert np.array_equal(getattr(a.cloud, key), getattr(b.cloud, key))
    sa, sb = a.state(), b.state()
    sa.pop("method"), sb.pop("method")
    assert sa == sb
    assert sb["disturbance"] == {"u": 0.0, "se": 0.0}


def test_pf_mh_resamples_every_step():
    est = Estimator.create(MODEL, {"method": "pf_mh"}, n_particles=300, seed=1)
    for c, y in DATA:
        est.update(c, y)
        assert np.all(est.cloud.logw == 0.0)


def test_liu_west_kernel_follows_each_resampling_and_only_that():
    """SPEC §3: the kernel spreads the duplicates a resampling makes.  A step that resamples leaves
    no two particles with the same (log10 C, m); a step that does not leaves the parameters as they were."""
    est = Estimator.create(MODEL, {"method": "pf"}, n_particles=400, seed=5)
    seen = {True: 0, False: 0}
    for c, y in DATA:
        before = (est.cloud.log10_c.copy(), est.cloud.m.copy())
        est.update(c, y)
        resampled = bool(np.all(est.cloud.logw == 0.0))
        if resampled:
            assert np.unique(est.cloud.log10_c).size == est.cloud.n
            assert np.unique(est.cloud.m).size == est.cloud.n
        else:
            assert np.array_equal(before[0], est.cloud.log10_c) and np.array_equal(before[1], est.cloud.m)
        seen[resampled] += 1
    assert seen[True] and seen[False]  # the data exercise both cases


def test_coupling_aware_woa_invariants():
    """After prediction + WOA: no crack below its previous value, parameters in bounds, ≤ q·N moved."""
    est = _run("coupling_aware", scale=0.2, data=DATA[:4])
    c, meth = est.cloud, est.method
    w = c.weights()
    c.push_window(500.0, 0.0128, 0.001, 3)
    a_prev, _ = c.propagate(100.0, meth.transition_disturbance(100.0))
    before = (c.a.copy(), c.log10_c.copy(), c.m.copy())
    moved = meth.after_predict(a_prev, w, 100.0)
    assert 0 < moved.size <= math.ceil(0.3 * c.n)
    assert np.all(c.a >= a_prev)
    for name in ("log10_c", "m"):
        lo, hi = PARAMETER_BOUNDS[name]
        assert np.all((getattr(c, name) >= lo) & (getattr(c, name) <= hi))
    still = np.setdiff1d(np.arange(c.n), moved)
    assert np.array_equal(c.log10_c[still], before[1][still])


def test_coupling_aware_reports_em_disturbance():
    est = _run("coupling_aware", scale=0.2)
    d = est.state()["disturbance"]
    assert d["u"] == est.method.em.u and d["se"] == pytest.approx(1 / math.sqrt(est.method.em.curvature))
    # RUL holds û and lets each δ_i revert with the memory of its per-step decay ρ at the mean gap
    fc = est.method.rul_forecast()
    c, rho = est.cloud, est.estimator_cfg.em.forgetting
    gap = float(np.diff(c.window[:, 0]).mean())  # the cadence of the readings in the window
    assert fc.level == est.method.em.u and np.array_equal(fc.deviation, c.extras["du"])
    assert fc.memory_cycles == pytest.approx(gap / -math.log(rho))
    tau = 0.2 * math.sqrt(gap / est.model.reference_cycles)
    assert fc.stationary_sd == pytest.approx(tau / math.sqrt(1 - rho * rho))
    assert not fc.spread_in_quadrature  # per-reading dynamics: the quadrature carries the mean path only
    assert est.rul_distribution().times.size == c.n


def test_pf_upi_disturbance_is_weighted_moments():
    est = _run("pf_upi", scale=0.3)
    u, w = est.cloud.extras["u"], est.cloud.weights()
    d = est.state()["disturbance"]
    assert d["u"] == pytest.approx(float(w @ u))
    assert d["se"] == pytest.approx(math.sqrt(float(w @ (u - w @ u) ** 2)))
    assert d["se"] > 0


def test_resample_move_statistics_by_hand():
    est = Estimator.create(MODEL, {"method": "resample_move"}, n_particles=10, seed=0)
    c, meth = est.cloud, est.method
    a_prev = np.full(10, 0.01)
    c.a = np.linspace(0.0102, 0.0104, 10)
    meth.after_update(c.weights(), a_prev, np.ones(10), 0.0, 100.0, np.empty(0, dtype=np.intp))
    s = 0.05 * math.sqrt(0.1)
    x1 = np.log(75.0 * np.sqrt(math.pi * 0.5 * (a_prev + c.a)))
    y = np.log(c.a - a_prev) - math.log(100.0) + s * s / 2
    st = c.extras["rm"]
    assert np.allclose(st[:, 0], math.log(10) ** 2 / s**2)
    assert np.allclose(st[:, 1], math.log(10) * x1 / s**2)
    assert np.allclose(st[:, 2], x1 * x1 / s**2)
    assert np.allclose(st[:, 3], math.log(10) * y / s**2)
    assert np.allclose(st[:, 4], x1 * y / s**2)


def test_resample_move_leaves_gaussian_conditional_invariant():
    """Particles drawn from p(θ | path) stay distributed as p(θ | path) after the MH move."""
    n = 100_000
    est = Estimator.create(MODEL, {"method": "resample_move"}, n_particles=n, seed=0)
    c, meth = est.cloud, est.method
    s_mat = np.array([[400.0, 150.0], [150.0, 80.0]])
    b = np.array([-3000.0, -1050.0])
    st = np.zeros((n, 5))
    st[:, 0], st[:, 1], st[:, 2], st[:, 3], st[:, 4] = s_mat[0, 0], s_mat[0, 1], s_mat[1, 1], b[0], b[1]
    c.extras["rm"] = st
    prec0 = np.diag([(math.log(10) / 1.1) ** 2, 1 / 0.04])
    mu0 = np.array([-23 / math.log(10), 4.0])
    post_prec = s_mat + prec0
    post_cov = np.linalg.inv(post_prec)
    post_mean = post_cov @ (b + prec0 @ mu0)
    theta = np.random.default_rng(1).multivariate_normal(post_mean, post_cov, size=n)
    c.log10_c, c.m = theta[:, 0].copy(), theta[:, 1].copy()
    for _ in range(3):
        meth.after_resample()
    assert 0.2 < meth.acceptance < 0.8
    new = np.column_stack((c.log10_c, c.m))
    assert np.allclose(new.mean(axis=0), post_mean, atol=4 * np.sqrt(np.diag(post_cov) / n) * 3)
    assert np.allclose(np.cov(new.T), post_cov, rtol=0.03)
    assert not np.array_equal(new, theta)


def _predicted(est, y, gap=100.0, sigma=0.001):
    """Advance a coupling_aware cloud to the prediction of a measurement y (window pushed), as step() does."""
    c, meth = est.cloud, est.method
    w = c.weights()
    c.push_window(c.cycles + gap, y, sigma, c.cfg.woa.window)
    a_prev, _ = c.propagate(gap, meth.transition_disturbance(gap))
    return a_prev, w


@pytest.mark.parametrize("sigma, y, migrates", [(0.01, 0.012, False), (0.001, 0.0175, True)])
def test_woa_runs_only_when_the_window_fitness_ess_is_low(sigma, y, migrates):
    """Default trigger 0.5: migrate iff ESS(w·e^fitness) < 0.5·N; vague readings (σ = 1 cm) move nothing."""
    est = Estimator.create(MODEL, {"method": "coupling_aware"}, n_particles=500, disturbance_scale=0.2, seed=3)
    for c, y_k in DATA[:4]:
        est.update(c, y_k, sigma_m=sigma)
    c, meth = est.cloud, est.method
    a_prev, w = _predicted(est, y, sigma=sigma)
    fit = WindowFitness(c.model, c.a, meth._u_step, c.window, "gaussian").full(c.log10_c, c.m)
    ess = fitness_ess(c.logw, fit)
    before = (c.log10_c.copy(), c.m.copy())
    moved = meth.after_predict(a_prev, w, 100.0)
    assert (ess < 0.5 * c.n) is migrates, ess / c.n
    assert (moved.size > 0) is migrates
    if not migrates:
        assert np.array_equal(c.log10_c, before[0]) and np.array_equal(c.m, before[1])


def test_woa_trigger_one_migrates_at_every_measurement():
    est = Estimator.create(MODEL, {"method": "coupling_aware", "woa": {"trigger_ess": 1.0}}, n_particles=500,
                           disturbance_scale=0.2, seed=3)
    for c, y in DATA[:4]:
        est.update(c, y)
    a_prev, w = _predicted(est, 0.0128)
    assert est.method.after_predict(a_prev, w, 100.0).size > 0


def test_coupling_aware_with_a_memory_splits_u_without_changing_it():
    """With disturbance_memory_cycles the EM step (in after_update) re-parameterises u_i = û + δ_i into
    a shared and an own part and leaves every u_i as it was; without a memory û moves on its own, so
    u_i moves with it."""
    for memory, unchanged in ((2000.0, True), (None, False)):
        est = Estimator.create(plate_model(measurement_noise_m=1e-4),
                               {"method": "coupling_aware", "disturbance_memory_cycles": memory},
                               n_particles=400, disturbance_scale=0.2, seed=3)
        method, moves = est.method, []
        original = method.after_update

        def spy(*args, method=method, moves=moves, original=original, **kwargs):
            u_hat, u = method.em.u, method.em.u + method.cloud.extras["du"]
            original(*args, **kwargs)
            moves.append((method.em.u - u_hat, float(np.abs(method.em.u + method.cloud.extras["du"] - u).max())))

        method.after_update = spy
        for c, y in DATA:
            est.update(c, y)
        assert any(abs(d_hat) > 1e-6 for d_hat, _ in moves)  # the EM did move û
        for d_hat, d_u in moves:
            assert (d_u < 1e-12) is unchanged or d_hat == 0.0, (memory, d_hat, d_u)


def test_em_prior_scale_is_the_em_prior_apart_from_the_disturbance_scale():
    """``em.prior_scale`` sets the M-step's prior σ on û; unset, that prior is the disturbance's σ_u."""
    default = Estimator.create(MODEL, {"method": "coupling_aware"}, n_particles=50, disturbance_scale=0.2, seed=1)
    apart = Estimator.create(MODEL, {"method": "coupling_aware", "em": {"prior_scale": 0.05}}, n_particles=50,
                             disturbance_scale=0.2, seed=1)
    assert default.method.em.prior_precision == pytest.approx(1 / 0.2**2)
    assert apart.method.em.prior_precision == pytest.approx(1 / 0.05**2)
    assert apart.method.sigma_u == 0.2


@pytest.mark.parametrize("memory", [None, 2000.0])
def test_em_prior_scale_keeps_em_and_woa_without_a_fluctuation(memory):
    """σ_u = 0 with an EM prior scale: û is estimated (and WOA may move particles) while the particles'
    deviations get no random kick (without the prior scale the same settings are ``pf``:
    ``test_zero_disturbance_scale_reduces_to_pf``)."""
    cfg = {"method": "coupling_aware", "em": {"prior_scale": 0.1}, "disturbance_memory_cycles": memory,
           "woa": {"trigger_ess": 1.0}}
    est = Estimator.create(MODEL, cfg, n_particles=500, disturbance_scale=0.0, seed=3)
    pf = _run("pf")
    for c, y in DATA:
        est.update(c, y)
    d = est.state()["disturbance"]
    assert d["u"] == est.method.em.u != 0.0
    assert d["se"] == pytest.approx(1 / math.sqrt(est.method.em.curvature)) and d["se"] < 0.1
    assert not np.array_equal(est.cloud.m, pf.cloud.m)  # not pf: û and the migrations changed the cloud
    # no fluctuation: one more transition only decays the deviations (and re-adds û), it draws no spread
    du = est.cloud.extras["du"].copy()
    u_step = est.method.transition_disturbance(100.0)
    decay = math.exp(-100.0 / memory) if memory else est.estimator_cfg.em.forgetting
    assert np.allclose(u_step, decay * du + est.method.em.u, rtol=0, atol=1e-15)


def test_em_prior_scale_survives_a_snapshot_bit_for_bit():
    cfg = {"method": "coupling_aware", "em": {"prior_scale": 0.1}, "disturbance_memory_cycles": 2000.0}
    est = Estimator.create(MODEL, cfg, n_particles=300, disturbance_scale=0.0, seed=4)
    for c, y in DATA[:4]:
        est.update(c, y)
    copy = Estimator.from_bytes(est.to_bytes())
    assert copy.method.em is not None and copy.method.em.u == est.method.em.u
    for c, y in DATA[4:]:
        est.update(c, y)
        copy.update(c, y)
        assert copy.state() == est.state()
    assert copy.rul() == est.rul()


def test_em_prior_scale_must_be_positive():
    from pydantic import ValidationError

    from app.estimation.estimator_config import EstimatorConfig

    for bad in (0.0, -0.1, "x"):
        with pytest.raises(ValidationError, match="prior_scale"):
            EstimatorConfig.model_validate({"em": {"prior_scale": bad}})
