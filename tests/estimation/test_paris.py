"""Paris-law growth, transition noise and priors (SPEC §3)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.estimation.config import ModelConfig
from app.estimation.paris import PARAMETER_BOUNDS, ParisModel

pytestmark = pytest.mark.filterwarnings("error")

DSIG = 100.0


def plate_model(**extra) -> ParisModel:
    body = {
        "geometry": {"type": "infinite_plate"},
        "load": {"delta_sigma_mpa": DSIG},
        "critical_crack_m": 0.05,
        "prior": {"crack_m": {"mean": 0.005, "sd": 0.0005}, "log10_c": {"mean": -11.0, "sd": 0.1},
                  "m": {"mean": 3.0, "sd": 0.1}},
        "measurement_noise_m": 1e-4,
    }
    body.update(extra)
    return ParisModel(ModelConfig.model_validate(body))


def ct_model(**extra) -> ParisModel:
    body = {
        "geometry": {"type": "ct", "width_m": 0.05, "thickness_m": 0.0125},
        "load": {"delta_p_n": 5000.0},
        "fracture_toughness_mpa_sqrt_m": 60.0,
        "prior": {"crack_m": {"mean": 0.015}, "log10_c": {"mean": -10.5}, "m": {"mean": 3.2}},
        "measurement_noise_m": 1e-4,
    }
    body.update(extra)
    return ParisModel(ModelConfig.model_validate(body))


def plate_closed_form(a0, log10_c, m, u, n_cycles):
    """a(N) of da/dN = C e^u (Δσ√(πa))^m: a^k = a0^k + k·C e^u (πΔσ²)^{m/2}·N, k = 1 − m/2 (m ≠ 2)."""
    k = 1.0 - m / 2.0
    base = a0**k + k * 10.0**log10_c * np.exp(u) * (math.pi * DSIG**2) ** (m / 2.0) * n_cycles
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(base > 0, base ** (1.0 / k), np.inf)  # base ≤ 0: the crack ran away


PARTICLES = {
    "a": np.array([0.002, 0.005, 0.01, 0.02]),
    "log10_c": np.array([-11.5, -11.0, -10.8, -11.2]),
    "m": np.array([2.6, 3.0, 3.4, 4.0]),
}


def test_growth_rate_formula_and_limit():
    mdl = plate_model()
    a, lc, m = PARTICLES["a"], PARTICLES["log10_c"], PARTICLES["m"]
    expected = 10.0**lc * math.exp(0.3) * (DSIG * np.sqrt(math.pi * a)) ** m
    np.testing.assert_allclose(mdl.growth_rate(a, lc, m, 0.3), expected, rtol=1e-12)
    at_limit = mdl.growth_rate(np.array([1.0, 2.0]), -11.0, 3.0, 0.0)
    assert np.isposinf(at_limit).all()


def test_deterministic_growth_one_cycle_matches_closed_form():
    mdl = plate_model()
    got = mdl.deterministic_growth(PARTICLES["a"], PARTICLES["log10_c"], PARTICLES["m"], 0.2, 1.0)
    exact = plate_closed_form(PARTICLES["a"], PARTICLES["log10_c"], PARTICLES["m"], 0.2, 1.0)
    np.testing.assert_allclose(got, exact, rtol=1e-10)  # closed form itself loses ~1e-12 to cancellation
    # the increment itself is right too (it is ~1e-8 of the crack)
    inc_exact = exact - PARTICLES["a"]
    np.testing.assert_allclose(got - PARTICLES["a"], inc_exact, rtol=1e-4)


@pytest.mark.parametrize("cycles", [2e4, 3e5, 1e7])
def test_deterministic_growth_long_gaps_match_closed_form(cycles):
    # C chosen so that 1e7 cycles grows the crack severalfold without failing
    mdl = plate_model()
    a0 = np.array([0.003, 0.004, 0.005, 0.006])
    lc = np.full(4, -14.0)
    m = np.array([2.6, 3.0, 3.2, 3.5])
    exact = plate_closed_form(a0, lc, m, 0.0, cycles)
    assert np.all(exact < 1.0)
    got = mdl.deterministic_growth(a0, lc, m, 0.0, cycles)
    np.testing.assert_allclose(got, exact, rtol=1e-4)


def test_runaway_particles_are_capped_at_the_limit():
    mdl = plate_model()
    a0 = np.array([0.003, 0.01, 0.05, 0.9, 1.0])
    lc = np.array([-14.0, -12.0, -12.0, -12.0, -12.0])
    m = np.full(5, 3.0)
    exact = plate_closed_form(a0, lc, m, 0.0, 1e7)
    got = mdl.deterministic_growth(a0, lc, m, 0.0, 1e7)
    assert np.all(np.isfinite(got)) and np.all(got <= 1.0)
    runaway = ~(exact < 1.0)
    assert runaway[1:].all()
    np.testing.assert_array_equal(got[runaway], 1.0)
    assert got[0] == pytest.approx(exact[0], rel=1e-4)
    assert np.all(mdl.margin(got[runaway]) <= 0) and mdl.failed(got[runaway]).all()


def test_substep_rule_follows_99th_percentile_of_shape_variation():
    """n = ceil(q99 / 1 %) of the change of m·ln F over the gap, live particles only, in [1, 200]."""
    from app.estimation.integration import substep_count

    rng = np.random.default_rng(3)
    v = rng.uniform(0.0, 0.5, 1000)
    q99 = np.sort(v)[math.ceil(0.99 * 999)]
    assert substep_count(v) == math.ceil(q99 / 0.01)
    assert substep_count(v * 1e6) == 200  # capped
    assert substep_count(v * 1e-9) == 1
    live = np.ones(1000, dtype=bool)
    live[:50] = False
    v_failed = v.copy()
    v_failed[:50] = 1e6
    q99_live = np.sort(v[50:])[math.ceil(0.99 * 949)]
    assert substep_count(v_failed, live) == math.ceil(q99_live / 0.01)
    v_nan = v.copy()
    v_nan[:5] = np.nan  # runaway particles count as no variation
    assert substep_count(v_nan) == math.ceil(np.sort(np.where(np.isnan(v_nan), 0.0, v))[math.ceil(0.99 * 999)] / 0.01)


def test_plate_is_exact_in_one_step_including_m_equal_two():
    """Plate: a' = a·(1 + k·z)^{1/k}, z = ΔN·rate/a, k = 1 − m/2; m = 2 gives a·e^z."""
    mdl = plate_model()
    a0 = np.array([0.004, 0.004, 0.004, 0.004])
    lc = np.full(4, -11.0)
    m = np.array([2.0, 2.0 + 1e-9, 1.5, 3.0])
    cycles = 2e4
    got = mdl.deterministic_growth(a0, lc, m, 0.0, cycles)
    rate0 = 10.0**lc * (DSIG * np.sqrt(math.pi * a0)) ** m
    assert got[0] == pytest.approx(a0[0] * math.exp(rate0[0] * cycles / a0[0]), rel=1e-13)
    assert got[1] == pytest.approx(got[0], rel=1e-7)
    np.testing.assert_allclose(got[2:], plate_closed_form(a0[2:], lc[2:], m[2:], 0.0, cycles), rtol=1e-12)


def test_mt_growth_agrees_with_fine_reference_integration():
    from scipy.integrate import solve_ivp

    w, b, dsig = 0.1524, 0.00254, 48.28
    mdl = ParisModel(ModelConfig.model_validate({
        "geometry": {"type": "mt", "width_m": w, "thickness_m": b}, "load": {"delta_sigma_mpa": dsig},
        "critical_crack_m": 0.0498,
        "prior": {"crack_m": {"mean": 0.009}, "log10_c": {"mean": -10.07}, "m": {"mean": 2.87}},
        "measurement_noise_m": 1e-4,
    }))

    def rate(a):  # Feddersen secant form written out independently
        return 10.0**-10.07 * (dsig * math.sqrt(math.pi * a / math.cos(math.pi * a / w))) ** 2.87

    for a0, cycles in ((0.009, 2000.0), (0.045, 2000.0), (0.02, 5e4)):
        got = mdl.deterministic_growth(np.array([a0]), -10.07, 2.87, 0.0, cycles)[0]
        ref = solve_ivp(lambda n, y: [rate(y[0])], (0.0, cycles), [a0], rtol=1e-12, atol=1e-16).y[0, -1]
        # midpoint in Y with ≤ 1 % change of m·ln F per sub-step: increment error ≲ 3e-5 relative
        assert got - a0 == pytest.approx(ref - a0, rel=1e-4)
        assert got == pytest.approx(ref, rel=2e-6)


def test_ct_growth_agrees_with_fine_reference_integration():
    from scipy.integrate import solve_ivp

    mdl = ct_model()
    a0, lc, m = np.array([0.012, 0.015, 0.02]), np.array([-10.6, -10.5, -10.7]), np.array([3.0, 3.2, 3.1])
    cycles = 4e4
    got = mdl.deterministic_growth(a0, lc, m, 0.0, cycles)
    def ct_rate(a, lc, m):  # E647 CT formula written out independently
        x = a / 0.05
        f = (2 + x) / (1 - x) ** 1.5 * (0.886 + 4.64 * x - 13.32 * x**2 + 14.72 * x**3 - 5.6 * x**4)
        return 10.0**lc * (5e-3 / (0.0125 * math.sqrt(0.05)) * f) ** m

    assert np.all(got < 0.04)
    for i in range(3):
        sol = solve_ivp(
            lambda n, y, lc_i=lc[i], m_i=m[i]: [ct_rate(y[0], lc_i, m_i)],
            (0.0, cycles), [a0[i]], rtol=1e-12, atol=1e-15,
        )
        assert got[i] == pytest.approx(sol.y[0, -1], rel=1e-6)


def test_transition_noise_is_mean_one_and_never_shrinks():
    mdl = plate_model(process_noise=0.1, reference_cycles=1000.0)
    n, cycles = 200_000, 4000.0
    a = np.full(n, 0.005)
    lc, m = np.full(n, -11.0), np.full(n, 3.0)
    det = mdl.deterministic_growth(a[:1], lc[:1], m[:1], 0.0, cycles)[0] - 0.005
    a_new, g = mdl.transition(a, lc, m, 0.0, cycles, np.random.default_rng(42))
    ratio = (a_new - a) / det
    s = 0.1 * math.sqrt(cycles / 1000.0)
    sd_ratio = math.sqrt(math.exp(s * s) - 1.0)  # sd of a mean-one log-normal
    assert abs(ratio.mean() - 1.0) < 4.0 * sd_ratio / math.sqrt(n)
    assert np.log(ratio).std() == pytest.approx(s, rel=0.01)
    assert np.all(a_new >= a)
    np.testing.assert_allclose(g, det, rtol=1e-12)


def test_transition_g_is_u_free_increment_so_residual_is_u_plus_noise():
    mdl = plate_model(process_noise=0.05)
    n, cycles, u = 100_000, 1000.0, 0.4
    a, lc, m = np.full(n, 0.005), np.full(n, -11.0), np.full(n, 3.0)
    a_new, g = mdl.transition(a, lc, m, u, cycles, np.random.default_rng(7))
    r = np.log((a_new - a) / g)
    s = 0.05
    assert r.mean() == pytest.approx(u - s * s / 2, abs=4 * s / math.sqrt(n))
    # g is close to the increment integrated at u = 0 (first order in the growth)
    det0 = mdl.deterministic_growth(a[:1], lc[:1], m[:1], 0.0, cycles)[0] - 0.005
    # relative error ≈ (e^u − 1)·(m/2)·(Δa/a)/2 ≈ 1.5e-3 here
    assert g[0] == pytest.approx(det0, rel=3e-3)


@pytest.mark.parametrize("cycles", [1.0, 10.0, 1e3, 1e5, 1e7])
def test_transition_any_gap_is_finite_monotone_and_capped(cycles):
    mdl = ct_model()
    rng = np.random.default_rng(1)
    n = 2000
    a = rng.uniform(0.011, mdl.upper_limit_m, n)
    a[:10] = mdl.upper_limit_m
    lc = rng.uniform(-11.0, -9.0, n)
    m = rng.uniform(2.5, 4.0, n)
    u = rng.normal(0.0, 0.3, n)  # per-particle disturbance
    a_new, g = mdl.transition(a, lc, m, u, cycles, rng)
    assert np.all(np.isfinite(a_new)) and np.all(np.isfinite(g))
    assert np.all(a_new >= a) and np.all(a_new <= mdl.upper_limit_m) and np.all(g >= 0)
    np.testing.assert_array_equal(a_new[:10], mdl.upper_limit_m)
    np.testing.assert_array_equal(g[:10], 0.0)


def test_transition_is_reproducible_and_validates():
    mdl = plate_model()
    p = mdl.initial_particles(100, np.random.default_rng(5))
    one = mdl.transition(p["a"], p["log10_c"], p["m"], 0.0, 500.0, np.random.default_rng(9))
    two = mdl.transition(p["a"], p["log10_c"], p["m"], 0.0, 500.0, np.random.default_rng(9))
    np.testing.assert_array_equal(one[0], two[0])
    for bad in (0.0, -1.0, math.inf, math.nan):
        with pytest.raises(ValueError):
            mdl.transition(p["a"], p["log10_c"], p["m"], 0.0, bad, np.random.default_rng(9))
    with pytest.raises(TypeError):
        mdl.transition(p["a"], p["log10_c"], p["m"], 0.0, 10.0, 42)


def test_zero_process_noise_is_deterministic():
    mdl = plate_model(process_noise=0.0)
    a, lc, m = PARTICLES["a"], PARTICLES["log10_c"], PARTICLES["m"]
    a_new, _ = mdl.transition(a, lc, m, 0.0, 3000.0, np.random.default_rng(0))
    np.testing.assert_array_equal(a_new, mdl.deterministic_growth(a, lc, m, 0.0, 3000.0))


def test_initial_particles_priors_truncation_and_constants():
    # crack prior with much mass below zero: truncated, not clipped
    mdl = plate_model(prior={"crack_m": {"mean": 0.001, "sd": 0.001}, "log10_c": {"mean": -11.0, "sd": 0.0},
                             "m": {"mean": 3.0, "sd": 4.0}})
    p = mdl.initial_particles(100_000, np.random.default_rng(11))
    assert set(p) == {"a", "log10_c", "m"}
    assert np.all(p["a"] > 0)
    # mean of N(μ, σ²) truncated below at 0: μ + σ·φ(z)/(1 − Φ(z)), z = −μ/σ = −1
    phi = math.exp(-0.5) / math.sqrt(2 * math.pi)
    tail = 0.5 * math.erfc(-1.0 / math.sqrt(2))
    expected = 0.001 + 0.001 * phi / tail
    assert p["a"].mean() == pytest.approx(expected, rel=0.01)
    np.testing.assert_array_equal(p["log10_c"], -11.0)
    lo, hi = PARAMETER_BOUNDS["m"]
    assert p["m"].min() >= lo and p["m"].max() <= hi
    again = mdl.initial_particles(100_000, np.random.default_rng(11))
    np.testing.assert_array_equal(again["a"], p["a"])


def test_initial_particles_normal_moments():
    mdl = plate_model()
    p = mdl.initial_particles(50_000, np.random.default_rng(2))
    assert p["log10_c"].mean() == pytest.approx(-11.0, abs=4 * 0.1 / math.sqrt(50_000))
    assert p["m"].std() == pytest.approx(0.1, rel=0.02)


def test_model_validation():
    with pytest.raises(ValueError, match="support"):
        plate_model(prior={"crack_m": {"mean": 0.001}, "log10_c": {"mean": -30.0}, "m": {"mean": 3.0}})
    with pytest.raises(TypeError):
        ParisModel({"geometry": "ct"})
    mdl = plate_model()
    np.testing.assert_allclose(mdl.margin([0.01, 0.05, 0.07]), [0.04, 0.0, -0.02])
    assert mdl.failed([0.01, 0.05]).tolist() == [False, True]
