"""Recursive EM for the disturbance (SPEC §4.1)."""

import math

import numpy as np
import pytest

from app.estimation.em import (
    RecursiveEM,
    adam_maximise,
    closed_form_disturbance,
    q_statistics_update,
    q_value,
)
from app.estimation.estimator_config import EMConfig


def test_two_step_forgetting_by_hand():
    """ρ = 0.5; step 1: r = (0.1, 0.3), w = ½, s = 0.2; step 2: r = 0.5, s = τ = 0.1."""
    st = q_statistics_update((0.0, 0.0, 0.0), np.array([0.1, 0.3]), np.array([0.5, 0.5]), 0.2, 0.0, 0.5)
    assert st == pytest.approx((25.0, 5.5, 1.46))
    st = q_statistics_update(st, np.array([0.5]), np.array([1.0]), 0.1, 0.1, 0.5)
    # A = 0.5·25 + 1/0.02, B = 0.5·5.5 + 0.505/0.02, C = 0.5·1.46 + 0.505²/0.02
    assert st == pytest.approx((62.5, 28.0, 13.48125))
    assert closed_form_disturbance(st, 0.0) == pytest.approx(28.0 / 62.5)


def test_q_value_matches_forgotten_gaussian_log_densities():
    """Q(u1) − Q(u2) equals ρ·ΔQ1 + ΔΣ w ln N(r; u − s²/2, v) computed directly."""
    rho, steps = 0.8, [(np.array([0.05, 0.2, -0.1]), np.array([0.2, 0.5, 0.3]), 0.15, 0.05),
                       (np.array([0.3, 0.1]), np.array([0.6, 0.4]), 0.1, 0.0)]

    def direct(u):
        q = 0.0
        for r, w, s, tau in steps:
            v = s * s + tau * tau
            q = rho * q + float(np.sum(w * (-(r - u + s * s / 2) ** 2 / (2 * v) - 0.5 * math.log(2 * math.pi * v))))
        return q

    st = (0.0, 0.0, 0.0)
    for r, w, s, tau in steps:
        st = q_statistics_update(st, r, w, s, tau, rho)
    assert q_value(st, 0.3) - q_value(st, -0.2) == pytest.approx(direct(0.3) - direct(-0.2))


def test_adam_maximises_a_simple_quadratic():
    assert adam_maximise(lambda x: 0.02 - x, 0.0, 0.05, 200) == pytest.approx(0.02, abs=1e-3)


def _synthetic_run(u_true, steps, seed, s=0.0158, tau=0.0316, n=500, prior=0.1, cfg=EMConfig()):
    rng = np.random.default_rng(seed)
    em = RecursiveEM(cfg, prior)
    a = b = 0.0
    history = []
    for k in range(steps):
        ut = u_true(k)
        r = rng.normal(ut - s * s / 2, math.sqrt(s * s + tau * tau), n)
        w = rng.random(n)
        em.step(r, w, s, tau)
        v = s * s + tau * tau
        wn = w / w.sum()
        a = cfg.forgetting * a + 1.0 / v
        b = cfg.forgetting * b + float(wn @ (r + s * s / 2)) / v
        history.append((em.u, b / (a + 1 / prior**2), em.standard_error, 1 / math.sqrt(a + 1 / prior**2)))
    return history


def test_adam_reaches_closed_form_at_defaults():
    """Every M-step of a default run (lr 0.05, 50 iterations, warm start) is within 1e-3 of B/(A+1/σ_u²)."""
    for u_hat, exact, se, se_exact in _synthetic_run(lambda k: 0.3 if k > 20 else 0.0, 60, seed=1):
        assert abs(u_hat - exact) < 1e-3
        assert se == pytest.approx(se_exact)


@pytest.mark.parametrize("stats, u0", [((40.0, 3.0, 0.0), 0.0), ((400.0, -30.0, 0.0), 0.02), ((1e-3, 1e-6, 0.0), 0.5)])
def test_m_step_equals_adam_on_the_literal_gradient(stats, u0):
    """The cached normalised run gives what Adam on ∂/∂u of the penalised Q (Newton-scaled) gives."""
    cfg = EMConfig()
    em = RecursiveEM(cfg, prior_scale=0.1)
    em.stats, em.u = stats, u0
    a, b, _ = stats
    curv = a + em.prior_precision
    newton = (b - curv * u0) / curv
    length = abs(newton) / (5.0 * cfg.learning_rate)
    z = adam_maximise(lambda z: (b - curv * (u0 + length * z)) / curv / length, 0.0, cfg.learning_rate, cfg.iterations)
    assert em.m_step() == pytest.approx(u0 + length * z, rel=1e-12, abs=1e-15)
    assert em.u == pytest.approx(b / curv, abs=1e-6 * max(1.0, abs(b / curv)))


def test_tracks_a_known_bias_and_a_jump():
    hist = _synthetic_run(lambda k: 0.25 if k < 100 else -0.15, 200, seed=2)
    u100, _, se100, _ = hist[99]
    u200, _, se200, _ = hist[199]
    assert abs(u100 - 0.25) < 4 * se100 + 0.01
    assert abs(u200 + 0.15) < 4 * se200 + 0.01


def test_no_data_keeps_the_estimate_and_validation():
    em = RecursiveEM(EMConfig(), 0.1)
    assert em.step(np.empty(0), np.empty(0), 0.1, 0.0) == 0.0
    with pytest.raises(ValueError):
        RecursiveEM(EMConfig(), 0.0)
    with pytest.raises(ValueError):
        q_statistics_update((0, 0, 0), np.ones(1), np.ones(1), 0.0, 0.0, 0.9)
    em.load_array(np.array([1.0, 2.0, 3.0, 0.4]))
    assert np.array_equal(em.to_array(), [1.0, 2.0, 3.0, 0.4])


def test_message_update_and_forgetting_by_hand():
    from app.estimation.em import q_message_update

    st = q_message_update((0.0, 0.0, 0.0), 0.2, 0.04, 0.5)
    assert st == pytest.approx((25.0, 5.0, 1.0))
    st = q_message_update(st, 0.4, 0.01, 0.5)
    assert st == pytest.approx((12.5 + 100.0, 2.5 + 40.0, 0.5 + 16.0))
    em = RecursiveEM(EMConfig(forgetting=0.5), 0.1)
    em.stats = (100.0, 20.0, 5.0)
    em.step_message(None)  # no information: Q is only forgotten
    assert em.stats == pytest.approx((50.0, 10.0, 2.5))
    assert em.u == pytest.approx(10.0 / (50.0 + 100.0), abs=1e-3)


def test_residual_message_divides_the_prior_out():
    """Prior r ~ N(μ0, v0) re-weighted by a Gaussian likelihood N(m; r, 1/λ): the message is N(m + s²/2, 1/λ + s²)."""
    from app.estimation.em import residual_message

    rng = np.random.default_rng(4)
    n, mu0, v0, m, lam, s = 400_000, 0.1, 0.02, 0.35, 80.0, 0.03
    r = rng.normal(mu0, math.sqrt(v0), n)
    w_prior = rng.uniform(0.5, 1.5, n)  # prior weights need not be equal
    w_post = w_prior * np.exp(-0.5 * lam * (r - m) ** 2)
    mean, var = residual_message(r, w_prior, w_post, s)
    # posterior precision 1/v0 + λ, so the likelihood recovered has precision λ and mean m
    assert mean == pytest.approx(m + s * s / 2, abs=0.01)
    assert var == pytest.approx(1 / lam + s * s, rel=0.05)
    assert residual_message(r, w_prior, w_prior, s) is None  # the measurement said nothing
