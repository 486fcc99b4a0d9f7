"""The disturbance carried into the RUL (SPEC §4.3, §6) and the mean-reverting disturbance of the methods.

- :func:`rul.forecast.reverting_time_change` against an independent quad + brentq solution;
- :class:`rul.DisturbanceForecast` semantics and the stochastic RUL with OU / random-walk disturbances,
  against first-order theory for the spread of the hitting time;
- ``pf_upi``'s u and ``coupling_aware``'s δ as exact Ornstein–Uhlenbeck processes, and every
  method's ``rul_forecast``.

Statistical checks use fixed seeds; tolerances are K standard errors (K = 5) plus any
stated deterministic allowance.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.optimize import brentq

from app.estimation import Estimator
from app.estimation.config import ModelConfig
from app.estimation.paris import ParisModel
from app.estimation.rul.forecast import (
    DisturbanceForecast,
    expected_hitting_times,
    fluctuation_build_up,
    reverting_time_change,
)
from app.estimation.rul.hitting import hitting_cycles_quadrature, hitting_cycles_stochastic
from tests.factories import ACK_A0, ACK_DELTA_SIGMA, ACK_TRUE_C, ACK_TRUE_M, plate_model

pytestmark = pytest.mark.filterwarnings("error")

K = 5.0
LC0 = math.log10(ACK_TRUE_C)


# ------------------------------------------------------------------ reverting_time_change
def _reference_time_change(t_held: float, delta: float, memory: float) -> float:
    """T with ∫_0^T exp(δ·e^{−s/M}) ds = t_held, by scipy quad (in x = s/M) and brentq."""
    def tau(t: float) -> float:
        val, _ = quad(lambda x: math.exp(delta * math.exp(-x)), 0.0, t / memory,
                      epsabs=0.0, epsrel=2e-14, limit=200)
        return memory * val

    # the rate factor lies between e^{−|δ|} and e^{|δ|}, so T is bracketed by t·e^{∓|δ|}
    lo, hi = t_held * math.exp(-abs(delta)) * (1 - 1e-9), t_held * math.exp(abs(delta)) * (1 + 1e-9)
    return brentq(lambda t: tau(t) - t_held, lo, hi, xtol=1e-14 * t_held, rtol=1e-15, maxiter=200)


MEMORY = 1234.5
DELTAS = np.linspace(-1.5, 1.5, 13)            # includes 0 exactly
RATIOS = np.geomspace(0.01, 50.0, 9)           # t_held / M


def test_time_change_matches_quad_and_brentq_on_a_grid():
    """Vectorised over a grid of mixed-sign δ and t_held/M ∈ [0.01, 50]: relative error ≤ 1e-9."""
    d, r = np.meshgrid(DELTAS, RATIOS)
    t_held = (r * MEMORY).ravel()
    got = reverting_time_change(t_held, d.ravel(), MEMORY)
    ref = np.array([_reference_time_change(t, dd, MEMORY) for t, dd in zip(t_held, d.ravel(), strict=True)])
    np.testing.assert_allclose(got, ref, rtol=1e-9, atol=0.0)


@pytest.mark.parametrize("delta, ratio", [(1.5, 0.01), (-1.5, 50.0), (0.3, 2.0), (-0.01, 0.5)])
def test_time_change_scalar_inputs(delta, ratio):
    """Scalars work too and agree with the reference (a few corners of the grid)."""
    t = ratio * 800.0
    got = float(reverting_time_change(t, delta, 800.0))
    assert got == pytest.approx(_reference_time_change(t, delta, 800.0), rel=1e-9)


def test_time_change_special_values():
    """δ = 0 gives t_held exactly; +inf stays +inf; 0 stays 0 whatever δ."""
    t = np.array([0.0, 5.0, 1234.5678, np.inf, 0.0, np.inf, 321.0])
    d = np.array([0.7, 0.0, 0.0, 0.9, -1.2, -0.4, 0.0])
    out = reverting_time_change(t, d, 400.0)
    assert out[0] == 0.0 and out[4] == 0.0
    assert out[3] == np.inf and out[5] == np.inf
    assert out[1] == 5.0 and out[2] == 1234.5678 and out[6] == 321.0
    # δ = 0 everywhere: the input comes back unchanged (a copy, not the same array)
    t2 = np.array([1.0, 2.0, 3.0])
    out2 = reverting_time_change(t2, 0.0, 10.0)
    assert np.array_equal(out2, t2) and out2 is not t2


def test_time_change_direction_and_limits():
    """A positive deviation speeds growth (T < t_held), a negative one slows it; a long life
    spends the whole deviation: T − t_held → −M·Σ δⁿ/(n·n!) = −M·(Ei(δ) − γ − ln|δ|) for t ≫ M."""
    from scipy.special import expi

    m = 100.0
    t = np.array([5000.0, 5000.0])
    d = np.array([0.8, -0.8])
    out = reverting_time_change(t, d, m)
    assert out[0] < t[0] < out[1]
    spent = m * (expi(d) - np.euler_gamma - np.log(np.abs(d)))  # M·Σ δⁿ/(n·n!)
    # e^{−T/M} ≈ e^{−50}: the reversion is complete to double precision
    np.testing.assert_allclose(out, t - spent, rtol=1e-12)


@pytest.mark.parametrize("memory", [0.0, -10.0, math.inf, math.nan])
def test_time_change_rejects_bad_memory(memory):
    with pytest.raises(ValueError):
        reverting_time_change(np.array([100.0]), np.array([0.5]), memory)


# ------------------------------------------------------------------ DisturbanceForecast
def test_forecast_held_and_reverting():
    """held(): the level plus a deviation that never reverts (no memory), else the level alone."""
    lv, dv = np.array([0.1, -0.2]), np.array([0.3, 0.0])
    fc = DisturbanceForecast(level=lv, deviation=dv)
    np.testing.assert_array_equal(fc.held(), lv + dv)
    assert not fc.reverting()
    fc = DisturbanceForecast(level=lv, deviation=dv, memory_cycles=500.0)
    np.testing.assert_array_equal(fc.held(), lv)
    assert fc.reverting()
    assert not DisturbanceForecast(level=lv, deviation=np.zeros(2), memory_cycles=500.0).reverting()
    assert DisturbanceForecast(level=0.25).held() == 0.25
    assert DisturbanceForecast(deviation=0.25).held() == 0.25
    assert DisturbanceForecast().held() == 0.0 and not DisturbanceForecast().reverting()


# ------------------------------------------------------------------ stochastic RUL with a forecast
def _plate(**extra) -> ParisModel:
    return ParisModel(ModelConfig.model_validate(plate_model(process_noise=0.0, **extra)))


def _cloud(n: int):
    return np.full(n, ACK_A0), np.full(n, LC0), np.full(n, ACK_TRUE_M)


MDL = _plate()
T_HELD = float(hitting_cycles_quadrature(MDL, *(v[:1] for v in _cloud(1)))[0])  # ≈ 3045 cycles


@pytest.mark.parametrize("delta", [0.5, -0.5])
def test_stochastic_ou_with_tiny_scale_follows_the_mean_path(delta):
    """No process noise, τ = 1e-4: simulated hitting times ≈ reverting_time_change(t_held, δ, M).

    The simulation holds u constant over a step (left end), which shifts the operational time by
    at most (dt/2)·|e^{δ} − 1| cycles: that plus K s.e. of the mean is the tolerance.
    """
    n, memory = 2000, 1000.0
    horizon = 1.2 * T_HELD * math.exp(abs(delta))
    dt = horizon / 2000  # the smallest step the simulator allows
    fc = DisturbanceForecast(deviation=np.full(n, delta), memory_cycles=memory, stationary_sd=1e-4)
    t = hitting_cycles_stochastic(MDL, *_cloud(n), fc, np.random.default_rng(3), horizon, step_cycles=1.0)
    expected = float(reverting_time_change(np.array([T_HELD]), np.array([delta]), memory)[0])
    assert np.all(np.isfinite(t))
    assert abs(expected - T_HELD) > 100  # the reversion matters here
    tol = 0.5 * dt * abs(math.expm1(delta)) + K * t.std() / math.sqrt(n) + 1e-9 * expected
    assert abs(t.mean() - expected) < tol


def _ou_integral_variance(t: float, memory: float) -> float:
    """Var ∫_0^t x ds / τ² for an OU x started at 0 (stationary sd τ, memory M):
    ∫∫ (e^{−|s−r|/M} − e^{−(s+r)/M}) ds dr = 2M²(t/M − 1 + e^{−t/M}) − M²(1 − e^{−t/M})²."""
    q = math.exp(-t / memory)
    return 2 * memory**2 * (t / memory - 1 + q) - memory**2 * (1 - q) ** 2


def test_stochastic_ou_spread_grows_with_the_stationary_sd():
    """Zero process noise, deviation 0: to first order T ≈ t_held − ∫_0^{t_held} u ds, so
    sd(T) ≈ τ·√Var(∫u) (O(τ²) relative corrections); τ = 0 gives no spread at all."""
    n, memory, horizon = 4000, 1000.0, 2.0 * T_HELD
    sds = {}
    for tau in (0.0, 0.01, 0.04):
        fc = DisturbanceForecast(memory_cycles=memory, stationary_sd=tau)
        t = hitting_cycles_stochastic(MDL, *_cloud(n), fc, np.random.default_rng(11), horizon, step_cycles=1.0)
        sds[tau] = t.std()
        if tau == 0.0:
            np.testing.assert_allclose(t, T_HELD, rtol=1e-9)
        else:
            theory = tau * math.sqrt(_ou_integral_variance(T_HELD, memory))
            # s.e. of a sample sd ≈ sd/√(2n); 2% allowance for the step discretisation and O(τ)
            assert abs(sds[tau] / theory - 1) < K / math.sqrt(2 * n) + 0.02
    assert sds[0.0] < 1e-6 * T_HELD < sds[0.01] < sds[0.04]
    # the quadrature RUL's three-point spread (same first-order theory) agrees with the simulation
    from app.estimation.rul.forecast import spread_by_disturbance

    fc = DisturbanceForecast(memory_cycles=memory, stationary_sd=0.04)
    t3, w3 = spread_by_disturbance(np.array([T_HELD]), np.array([1.0]), fc, MDL.reference_cycles)
    sd3 = math.sqrt(float(w3 @ (t3 - w3 @ t3) ** 2))
    assert abs(sds[0.04] / sd3 - 1) < K / math.sqrt(2 * n) + 0.02


def test_stochastic_random_walk_level_widens_the_spread():
    """A random-walk level (walk_scale s per ΔN_ref): sd(T) ≈ s·√(t³/(3ΔN_ref)) (Var ∫_0^t W = s²t³/(3ΔN_ref))."""
    n, horizon = 4000, 2.0 * T_HELD
    base = hitting_cycles_stochastic(MDL, *_cloud(n), DisturbanceForecast(level=0.0), np.random.default_rng(5),
                                     horizon, step_cycles=1.0)
    assert base.std() < 1e-6 * T_HELD
    for s in (0.005, 0.02):
        fc = DisturbanceForecast(level=np.zeros(n), walk_scale=s)
        t = hitting_cycles_stochastic(MDL, *_cloud(n), fc, np.random.default_rng(5), horizon, step_cycles=1.0)
        theory = s * math.sqrt(T_HELD**3 / (3 * MDL.reference_cycles))
        assert abs(t.std() / theory - 1) < K / math.sqrt(2 * n) + 0.02


def test_stochastic_with_forecast_is_reproducible_and_a_constant_level_is_a_plain_u():
    """Same seed → identical times; a held DisturbanceForecast(level=u) is the plain constant-u path."""
    mdl = ParisModel(ModelConfig.model_validate(plate_model()))  # with process noise
    n = 500
    a, lc, m = _cloud(n)
    fc = DisturbanceForecast(level=0.1, deviation=np.linspace(-0.5, 0.5, n), memory_cycles=800.0,
                             stationary_sd=0.2, walk_scale=0.05)
    t1 = hitting_cycles_stochastic(mdl, a, lc, m, fc, np.random.default_rng(8), 2 * T_HELD)
    t2 = hitting_cycles_stochastic(mdl, a, lc, m, fc, np.random.default_rng(8), 2 * T_HELD)
    t3 = hitting_cycles_stochastic(mdl, a, lc, m, fc, np.random.default_rng(9), 2 * T_HELD)
    assert np.array_equal(t1, t2) and not np.array_equal(t1, t3)
    u = np.linspace(-0.3, 0.3, n)
    plain = hitting_cycles_stochastic(mdl, a, lc, m, u, np.random.default_rng(4), 2 * T_HELD)
    held = hitting_cycles_stochastic(mdl, a, lc, m, DisturbanceForecast(level=u), np.random.default_rng(4),
                                     2 * T_HELD)
    assert np.array_equal(plain, held)


def test_stochastic_a_crit_override_matches_the_plate_closed_form():
    """Zero process noise, held u = 0.1, a_crit = 0.03 instead of the model's 0.05: every simulated time is
    the closed-form plate time (a_c^k − a0^k)/(k·C e^u (Δσ√π)^m), k = 1 − m/2, to 1e-9 (the crossing inside
    the last step is the exact deterministic time when there is no noise)."""
    n, u, a_c = 50, 0.1, 0.03
    k = 1.0 - ACK_TRUE_M / 2.0
    exact = (a_c**k - ACK_A0**k) / (k * ACK_TRUE_C * math.exp(u) * (ACK_DELTA_SIGMA * math.sqrt(math.pi)) ** ACK_TRUE_M)
    t = hitting_cycles_stochastic(MDL, *_cloud(n), DisturbanceForecast(level=u), np.random.default_rng(0),
                                  2 * T_HELD, a_crit=a_c)
    np.testing.assert_allclose(t, exact, rtol=1e-9)
    assert exact < 0.8 * T_HELD  # a real difference from the time to the model's own a_crit


# ------------------------------------------------------------------ methods: OU disturbances
MODEL = plate_model()
VAGUE = 10.0  # a measurement sd of 10 m: the likelihood is flat, weights stay uniform, no resampling


def _run_vague(method: str, n: int, scale: float, gaps: int, gap: float, seed: int = 1, **estimator):
    """Run ``gaps`` steps of ``gap`` cycles with uninformative readings; return the estimator and the
    per-step snapshots of the method's disturbance array."""
    est = Estimator.create(MODEL, {"method": method, **estimator}, n_particles=n, disturbance_scale=scale, seed=seed)
    key = "u" if method == "pf_upi" else "du"
    snaps = []
    for k in range(1, gaps + 1):
        est.update(k * gap, 0.012, sigma_m=VAGUE)
        snaps.append(est.cloud.extras[key].copy())
    assert est.cloud.ess > 0.999 * n  # weights uniform: the cloud is the unconditioned process
    return est, snaps


def _assert_var(x: np.ndarray, expected: float) -> None:
    """Sample variance of ~normal x within K s.e. (√(2/n)·var) of ``expected``; mean within K s.e. of 0."""
    n = x.size
    assert abs(x.mean()) < K * math.sqrt(expected / n)
    assert abs(x.var() - expected) < K * math.sqrt(2.0 / n) * expected


def _assert_slope(prev: np.ndarray, nxt: np.ndarray, phi: float, innovation_var: float) -> None:
    """Least-squares slope of nxt on prev ≈ φ, with s.e. √(innovation var / Σ prev²)."""
    slope = float(prev @ nxt / (prev @ prev))
    assert abs(slope - phi) < K * math.sqrt(innovation_var / float(prev @ prev))


def test_reverting_step_is_an_exact_ou_transition():
    """Method.reverting_step: x' = φx + σ_u√(1−φ²)z, φ = e^{−gap/M}: slope φ, residual variance τ²(1−φ²)."""
    n, tau, memory, gap = 200_000, 0.3, 2000.0, 700.0
    est = Estimator.create(MODEL, {"method": "pf_upi", "disturbance_memory_cycles": memory}, n_particles=n,
                           disturbance_scale=tau, seed=2)
    x = np.random.default_rng(0).normal(0.0, 0.5, n)
    out = est.method.reverting_step(x, gap)
    phi = math.exp(-gap / memory)
    _assert_var(out - phi * x, tau**2 * (1 - phi**2))
    _assert_slope(x, out, phi, tau**2 * (1 - phi**2))


@pytest.mark.parametrize("method", ["pf_upi", "coupling_aware"])
def test_disturbance_with_memory_is_an_ou_process(method):
    """With disturbance_memory_cycles = M: from 0, Var u(t) = τ²(1 − e^{−2t/M}) (not the random walk's
    τ²·t/ΔN_ref), and successive values regress on each other with slope φ = e^{−gap/M}."""
    n, tau, memory, gap, steps = 20_000, 0.3, 2000.0, 100.0, 10
    est, snaps = _run_vague(method, n, tau, steps, gap, disturbance_memory_cycles=memory)
    t = steps * gap
    _assert_var(snaps[-1], tau**2 * (1 - math.exp(-2 * t / memory)))
    phi = math.exp(-gap / memory)
    _assert_slope(snaps[-2], snaps[-1], phi, tau**2 * (1 - phi**2))


def test_pf_upi_without_memory_is_a_random_walk():
    """No memory: u_i += σ_u√(gap/ΔN_ref)·z, so Var u(t) = σ_u²·t/ΔN_ref and the slope is 1."""
    n, tau, gap, steps = 20_000, 0.3, 100.0, 10
    _, snaps = _run_vague("pf_upi", n, tau, steps, gap)
    _assert_var(snaps[-1], tau**2 * steps * gap / 1000.0)
    _assert_slope(snaps[-2], snaps[-1], 1.0, tau**2 * gap / 1000.0)


def test_coupling_aware_without_memory_decays_with_rho():
    """No memory: δ_i ← ρδ_i + τ_s z, τ_s = σ_u√(gap/ΔN_ref): Var after k steps τ_s²(1 − ρ^{2k})/(1 − ρ²)."""
    n, tau, gap, steps, rho = 20_000, 0.3, 100.0, 10, 0.95
    _, snaps = _run_vague("coupling_aware", n, tau, steps, gap)
    ts2 = tau**2 * gap / 1000.0
    _assert_var(snaps[-1], ts2 * (1 - rho ** (2 * steps)) / (1 - rho**2))
    _assert_slope(snaps[-2], snaps[-1], rho, ts2)


# ------------------------------------------------------------------ methods: rul_forecast
DATA = [(100.0 * k, 0.01 + 0.00035 * k + 0.00003 * k * k) for k in range(1, 7)]


def _run(method: str, scale: float = 0.2, **estimator) -> Estimator:
    est = Estimator.create(MODEL, {"method": method, **estimator}, n_particles=300, disturbance_scale=scale, seed=4)
    for c, y in DATA:
        est.update(c, y)
    return est


def _is_null(fc: DisturbanceForecast) -> bool:
    return (np.ndim(fc.level) == 0 and fc.level == 0.0 and np.ndim(fc.deviation) == 0 and fc.deviation == 0.0
            and fc.memory_cycles is None and fc.stationary_sd == 0.0 and fc.walk_scale == 0.0)


@pytest.mark.parametrize("method", ["pf", "pf_mh", "resample_move"])
def test_methods_without_disturbance_forecast_zero(method):
    """pf, pf_mh and resample_move have u = 0 throughout the remaining life."""
    assert _is_null(_run(method).method.rul_forecast())


def test_coupling_aware_with_zero_scale_forecasts_zero():
    assert _is_null(_run("coupling_aware", scale=0.0).method.rul_forecast())


def test_pf_upi_forecasts():
    """Random walk: u_i held as the level, innovations σ_u; OU: u_i is a deviation reverting to 0."""
    est = _run("pf_upi")
    fc, u = est.method.rul_forecast(), est.cloud.extras["u"]
    assert np.array_equal(fc.level, u) and fc.deviation == 0.0
    assert fc.memory_cycles is None and fc.walk_scale == 0.2 and fc.stationary_sd == 0.0
    est = _run("pf_upi", disturbance_memory_cycles=1500.0)
    fc, u = est.method.rul_forecast(), est.cloud.extras["u"]
    assert fc.level == 0.0 and np.array_equal(fc.deviation, u)
    assert fc.memory_cycles == 1500.0 and fc.stationary_sd == 0.2 and fc.walk_scale == 0.0


def test_coupling_aware_forecasts():
    """With memory the whole u = û + δ_i is mean-reverting about 0 (methods/coupling_aware.py: "û is its current mean,
    not a lasting bias"): deviation û + δ_i, memory M, stationary sd σ_u.  ρ = 1 without memory holds
    û + δ_i for the whole life."""
    est = _run("coupling_aware", disturbance_memory_cycles=1500.0)
    fc = est.method.rul_forecast()
    assert est.method.em.u != 0.0  # the EM has learnt something, so level vs deviation matters
    assert np.ndim(fc.level) == 0 and fc.level == 0.0
    np.testing.assert_array_equal(fc.deviation, est.cloud.extras["du"] + est.method.em.u)
    assert fc.memory_cycles == 1500.0 and fc.stationary_sd == 0.2 and fc.walk_scale == 0.0
    est = _run("coupling_aware", em={"forgetting": 1.0})
    fc = est.method.rul_forecast()
    assert fc.memory_cycles is None and fc.walk_scale == 0.0 and not fc.fluctuates()
    np.testing.assert_array_equal(fc.held(), est.method.em.u + est.cloud.extras["du"])


@pytest.mark.parametrize("window", [3, 2])
def test_coupling_aware_forecast_memory_uses_the_gaps_between_readings(window):
    """Without memory δ decays by ρ per reading; readings every 100 cycles starting at cycle 0 must give
    memory = 100/(−ln ρ) and stationary sd σ_u·√(100/ΔN_ref)/√(1 − ρ²), whatever the WOA window."""
    est = Estimator.create(MODEL, {"method": "coupling_aware", "woa": {"window": window}}, n_particles=200,
                           disturbance_scale=0.2, seed=1)
    for k in range(6):
        est.update(100.0 * k, 0.01 + 0.0004 * k)
    fc, rho = est.method.rul_forecast(), 0.95
    assert fc.memory_cycles == pytest.approx(100.0 / -math.log(rho), rel=1e-12)
    assert fc.stationary_sd == pytest.approx(0.2 * math.sqrt(0.1) / math.sqrt(1 - rho**2), rel=1e-12)



def test_one_reading_window_forecast_memory_is_the_mean_gap_since_cycle_0():
    """A one-reading window keeps no gap: the documented fallback is cycles / updates (here the
    readings at 0, 100, …, 500 give 500/6 cycles), so memory = (500/6)/(−ln ρ)."""
    est = Estimator.create(MODEL, {"method": "coupling_aware", "woa": {"window": 1}}, n_particles=200,
                           disturbance_scale=0.2, seed=1)
    for k in range(6):
        est.update(100.0 * k, 0.01 + 0.0004 * k)
    fc = est.method.rul_forecast()
    assert fc.memory_cycles == pytest.approx((500.0 / 6.0) / -math.log(0.95), rel=1e-12)

def _dblquad_ou_variance(t: float, memory: float, tau: float) -> float:
    """Var ∫_0^t x ds for an OU x started at a known value: ∫∫ Cov(x_s, x_r) by scipy dblquad,
    Cov(x_s, x_r) = τ²(e^{−|s−r|/M} − e^{−(s+r)/M})."""
    from scipy.integrate import dblquad

    # symmetric in (s, r): twice the integral over r < s, where the integrand is smooth (no kink)
    val, _ = dblquad(lambda r, s: math.exp(-(s - r) / memory) - math.exp(-(s + r) / memory),
                     0.0, t, 0.0, lambda s: s, epsabs=0.0, epsrel=1e-10)
    return 2.0 * tau**2 * val


@pytest.mark.parametrize("t", [10.0, 900.0, 20_000.0])
def test_integrated_disturbance_sd_matches_double_integral(t):
    """OU part against a numerical double integral of the covariance; random-walk part against
    Var ∫_0^t W = σ²t³/(3ΔN_ref); both present: the variances add."""
    from app.estimation.rul.forecast import integrated_disturbance_sd

    memory, tau, walk, ref = 1000.0, 0.15, 0.05, 1000.0
    ou = DisturbanceForecast(memory_cycles=memory, stationary_sd=tau)
    rw = DisturbanceForecast(walk_scale=walk)
    both = DisturbanceForecast(memory_cycles=memory, stationary_sd=tau, walk_scale=walk)
    v_ou = _dblquad_ou_variance(t, memory, tau)
    v_rw = walk**2 * t**3 / (3 * ref)
    assert float(integrated_disturbance_sd(np.array([t]), ou, ref)[0]) == pytest.approx(math.sqrt(v_ou), rel=1e-7)
    assert float(integrated_disturbance_sd(np.array([t]), rw, ref)[0]) == pytest.approx(math.sqrt(v_rw), rel=1e-12)
    assert float(integrated_disturbance_sd(np.array([t]), both, ref)[0]) == pytest.approx(
        math.sqrt(v_ou + v_rw), rel=1e-7)
    assert float(integrated_disturbance_sd(np.array([t]), DisturbanceForecast(), ref)[0]) == 0.0


# ------------------------------------------------------------------ the fluctuation in the mean rate
def _reference_expected_time(t_held: float, delta: float, memory: float, sd: float) -> float:
    """T with ∫_0^T exp(δe^{−s/M} + ½σ²(1 − e^{−2s/M})) ds = t_held (E e^{u(s)} of the OU), by quad + brentq."""
    c = 0.5 * sd * sd

    def tau(t: float) -> float:
        val, _ = quad(lambda x: math.exp(delta * math.exp(-x) + c * (1.0 - math.exp(-2.0 * x))), 0.0, t / memory,
                      epsabs=0.0, epsrel=2e-14, limit=200)
        return memory * val

    bound = math.exp(abs(delta) + c)
    return brentq(lambda t: tau(t) - t_held, t_held / bound * (1 - 1e-9), t_held * bound * (1 + 1e-9),
                  xtol=1e-14 * t_held, rtol=1e-15, maxiter=200)


@pytest.mark.parametrize("delta", [-1.5, -0.3, 0.0, 0.4, 2.0])
@pytest.mark.parametrize("ratio", [0.05, 1.0, 7.0])
def test_fluctuation_build_up_matches_quad(delta, ratio):
    t = ratio * MEMORY
    want, _ = quad(lambda s: math.exp(delta * math.exp(-s / MEMORY) - 2.0 * s / MEMORY), 0.0, t,
                   epsabs=0.0, epsrel=1e-13, limit=200)
    assert float(fluctuation_build_up(np.array([t]), np.array([delta]), MEMORY)[0]) == pytest.approx(want, rel=1e-11)


@pytest.mark.parametrize("delta", [-0.8, 0.0, 0.5])
@pytest.mark.parametrize("ratio", [0.1, 1.0, 3.0, 20.0])
def test_expected_hitting_times_solve_the_mean_operational_time(delta, ratio):
    """With the fluctuation: the root of E τ(T) = t_held to O(σ⁴) (first order in σ² for the build-up);
    σ = 0.2 moves T by up to 2 %, far beyond the tolerance.  Without it: the time change, bit for bit."""
    sd, t_held = 0.2, ratio * MEMORY
    fc = DisturbanceForecast(deviation=np.array([delta]), memory_cycles=MEMORY, stationary_sd=sd)
    got = float(expected_hitting_times(np.array([t_held]), fc, with_fluctuation=True)[0])
    want = _reference_expected_time(t_held, delta, MEMORY, sd)
    assert got == pytest.approx(want, rel=2e-4)
    plain = expected_hitting_times(np.array([t_held]), fc, with_fluctuation=False)
    reverted = reverting_time_change(np.array([t_held]), np.array([delta]), MEMORY) if delta else np.array([t_held])
    np.testing.assert_array_equal(plain, reverted)
    if ratio >= 1.0:
        assert abs(got / float(plain[0]) - 1) > 0.005


def test_expected_hitting_times_keep_zero_and_infinity():
    fc = DisturbanceForecast(deviation=np.array([0.3, -0.2, 0.1]), memory_cycles=MEMORY, stationary_sd=0.3)
    got = expected_hitting_times(np.array([0.0, np.inf, 500.0]), fc, with_fluctuation=True)
    assert got[0] == 0.0 and math.isinf(got[1]) and 0.0 < got[2] < np.inf


def test_quadrature_median_follows_the_simulated_ou_with_its_convexity():
    """σ = 0.2, M = 1000 cycles, t_held ≈ 3 M, zero process noise: the simulated hitting times' median
    and quartiles sit at the quadrature's (the expected-operational-time root, spread by the
    log-normal factor with its median above 1), within K s.e. of a quantile plus 0.2 % for the
    simulation's step; the mean path's t_held (0.9 % too long) and the root alone (0.8 % too
    short) are both off by more than that."""
    from app.estimation.rul.distribution import RulDistribution
    from app.estimation.rul.forecast import spread_by_disturbance

    n, memory, sd = 40_000, 1000.0, 0.2
    fc = DisturbanceForecast(deviation=np.zeros(n), memory_cycles=memory, stationary_sd=sd)
    sim = hitting_cycles_stochastic(MDL, *_cloud(n), fc, np.random.default_rng(21), 2.0 * T_HELD, step_cycles=1.0)
    one = DisturbanceForecast(memory_cycles=memory, stationary_sd=sd)
    root = expected_hitting_times(np.array([T_HELD]), one, with_fluctuation=True)
    t3, w3 = spread_by_disturbance(root, np.array([1.0]), one, MDL.reference_cycles)
    quad3 = RulDistribution(t3, w3)
    median = float(np.median(sim))
    se = 1.2533 * sim.std() / math.sqrt(n)
    tol = K * se + 0.002 * T_HELD
    assert abs(median - float(t3[1])) < tol, "the middle node is the median"
    assert abs(median - T_HELD) > tol and abs(median - float(root[0])) > tol
    # the three-point mixture's mean and sd against the simulation's
    mean3 = float(quad3.weights @ quad3.times)
    sd3 = math.sqrt(float(quad3.weights @ (quad3.times - mean3) ** 2))
    assert abs(sim.mean() - mean3) < K * sim.std() / math.sqrt(n) + 0.002 * T_HELD
    assert abs(sim.std() / sd3 - 1) < K / math.sqrt(2 * n) + 0.03


def test_estimator_quadrature_rul_applies_the_forecast():
    """Estimator quadrature RUL (estimator.rul_distribution docstring), pf_upi with memory: held-u (= 0)
    hitting times, time-changed by the reverting u_i and the fluctuation's mean effect
    (:func:`expected_hitting_times`), then each particle split into three at the
    Gauss–Hermite nodes of T·exp(−I/T), I ~ N(0, sd²) with the OU integral's sd."""
    memory, tau = 1500.0, 0.2
    est = _run("pf_upi", disturbance_memory_cycles=memory)
    c, n = est.cloud, est.cloud.n
    dist = est.rul_distribution()
    assert dist.times.size == 3 * n
    times, w = dist.times.reshape(n, 3), dist.weights.reshape(n, 3)
    t0 = hitting_cycles_quadrature(est.model, c.a, c.log10_c, c.m, 0.0)
    # the middle node is the median: the root of the expected operational time (the fluctuation's
    # convexity included; one particle against quad + brentq), times e^{r²/2} of the spread
    fc = DisturbanceForecast(deviation=c.extras["u"], memory_cycles=memory, stationary_sd=tau)
    i = int(np.argmax(np.abs(c.extras["u"])))
    assert float(expected_hitting_times(t0, fc, with_fluctuation=True)[i]) == pytest.approx(
        _reference_expected_time(float(t0[i]), float(c.extras["u"][i]), memory, tau), rel=2e-4)
    # per particle: weights 1/6, 2/3, 1/6 of its own weight; log-times with mean 0 and sd sd/T about the middle
    np.testing.assert_allclose(w / w.sum(axis=1, keepdims=True), np.tile([1 / 6, 2 / 3, 1 / 6], (n, 1)), rtol=1e-12)
    np.testing.assert_allclose(w.sum(axis=1), c.weights(), rtol=1e-12)
    roots = expected_hitting_times(t0, fc, with_fluctuation=True)
    rel = np.array([math.sqrt(_ou_integral_variance(t, memory)) * tau / t for t in roots])
    np.testing.assert_allclose(times[:, 1], roots * np.exp(0.5 * rel**2), rtol=1e-12)
    logs = np.log(times / times[:, 1:2])
    np.testing.assert_allclose(logs @ np.array([1 / 6, 2 / 3, 1 / 6]), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.sqrt((logs**2) @ np.array([1 / 6, 2 / 3, 1 / 6])), rel, rtol=1e-9)


def test_random_walk_quadrature_rul_holds_u_and_spreads_like_the_simulation():
    """pf_upi random walk: the quadrature holds u_i for the life and does not spread it (a random walk
    per ΔN_ref has no fitted time scale, docs/rul.md); zero process noise and one particle state, the
    three-point spread's sd still matches the stochastic simulation's (both first order in σ_u)."""
    est = _run("pf_upi")
    c = est.cloud
    assert not est.method.rul_forecast().spread_in_quadrature
    np.testing.assert_allclose(est.rul_distribution().times,
                               hitting_cycles_quadrature(est.model, c.a, c.log10_c, c.m, c.extras["u"]), rtol=1e-12)
    from app.estimation.rul.forecast import spread_by_disturbance

    n, s = 4000, 0.01
    fc = DisturbanceForecast(level=np.zeros(n), walk_scale=s)
    sim = hitting_cycles_stochastic(MDL, *_cloud(n), fc, np.random.default_rng(6), 2 * T_HELD, step_cycles=1.0)
    t3, w3 = spread_by_disturbance(np.array([T_HELD]), np.array([1.0]), fc, MDL.reference_cycles)
    mean3 = float(w3 @ t3)
    sd3 = math.sqrt(float(w3 @ (t3 - mean3) ** 2))
    assert abs(sim.std() / sd3 - 1) < K / math.sqrt(2 * n) + 0.02
