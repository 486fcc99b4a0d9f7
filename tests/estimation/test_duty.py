"""Changing duty: blocks, spectra, propagation through loads, hitting times (SPEC §7)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad
from scipy.optimize import brentq

from app.estimation.config import ModelConfig
from app.estimation.duty import (
    MAX_DUTY_BLOCKS,
    MAX_SPECTRUM_LOADS,
    Duty,
    DutyBlock,
    equivalent_load_factor,
    reference_load,
)
from app.estimation.load_history import (
    effective_reference_cycles,
    growth_over_reference_cycles,
    load_rate_factor,
    propagate_through_loads,
)
from app.estimation.paris import ParisModel
from app.estimation.rul.forecast import DisturbanceForecast
from app.estimation.rul.hitting import cycles_between_cracks, hitting_cycles_quadrature, hitting_cycles_stochastic
from app.estimation.rul.under_duty import (
    critical_crack_under_load,
    hitting_cycles_stochastic_under_duty,
    hitting_cycles_under_duty,
    stochastic_steps_under_duty,
)
from tests.estimation.paths import grow, plate_rate
from tests.factories import paris_model_body

pytestmark = pytest.mark.filterwarnings("error")

DSIG = 100.0
W_MT, B_MT, DSIG_MT = 0.1524, 0.00254, 48.26
K_IC, R = 30.0, 0.1


def model(geometry: dict, load: dict, **extra) -> ParisModel:
    return ParisModel(ModelConfig.model_validate(paris_model_body(geometry, load, 0.002, 0.02, **extra)))


def plate(**extra) -> ParisModel:
    return model({"type": "infinite_plate"}, {"delta_sigma_mpa": DSIG}, **extra)


def mt(**extra) -> ParisModel:
    extra.setdefault("critical_crack_m", 0.05)
    return model({"type": "mt", "width_m": W_MT, "thickness_m": B_MT}, {"delta_sigma_mpa": DSIG_MT}, **extra)


def mt_rate(load: float):
    """da/dN of the middle-tension panel (secant form) under the stress range ``load``, written out."""
    return lambda a, lc, m: 10.0**lc * (load * math.sqrt(math.pi * a / math.cos(math.pi * a / W_MT))) ** m


def cycles_between(rate, a0: float, a1: float, lc: float, m: float, points=None) -> float:
    """Cycles to grow from a0 to a1 at ``rate``: ∫ da / rate by scipy quad (``points``: kinks inside)."""
    inside = None if points is None else [p for p in points if a0 < p < a1] or None
    return quad(lambda a: 1.0 / rate(a, lc, m), a0, a1, epsabs=0.0, epsrel=1e-13, limit=200, points=inside)[0]


#: A model-form correction g(a) of the log rate (SPEC §6), kinks inside the particles' lives.
CORRECTION = {"knots_m": [0.0015, 0.006, 0.012], "values": [0.0, 0.4, -0.3]}

PARTICLES = {
    "a": np.array([0.001, 0.002, 0.004, 0.003]),
    "log10_c": np.array([-11.0, -10.7, -11.3, -10.2]),
    "m": np.array([3.0, 2.6, 3.4, 3.1]),
}


# ------------------------------------------------------------------ propagation (§7.1)

def test_two_segment_propagation_matches_hand_integration_on_the_plate():
    mdl = plate()
    p = PARTICLES
    # creation load until 30,000 cycles, then 120 MPa; the interval starts at 10,000 and ends at 50,000
    got = propagate_through_loads(mdl, p["a"], p["log10_c"], p["m"], 0.0, 1e4, 5e4, [(3e4, 120.0)])
    for i in range(4):
        a1 = grow(plate_rate(DSIG), p["a"][i], p["log10_c"][i], p["m"][i], 2e4)
        want = grow(plate_rate(120.0), a1, p["log10_c"][i], p["m"][i], 2e4)
        assert want > 1.05 * p["a"][i]  # the crack really grows
        assert got[i] == pytest.approx(want, rel=1e-9)


def test_propagation_takes_the_load_holding_at_the_start_and_several_changes():
    mdl = plate()
    p = PARTICLES
    schedule = [(0.0, 90.0), (5e3, 120.0), (2e4, 60.0), (9e4, 200.0)]  # the last is after the interval
    got = propagate_through_loads(mdl, p["a"], p["log10_c"], p["m"], 0.0, 1e4, 5e4, schedule)
    for i in range(4):
        a1 = grow(plate_rate(120.0), p["a"][i], p["log10_c"][i], p["m"][i], 1e4)
        want = grow(plate_rate(60.0), a1, p["log10_c"][i], p["m"][i], 3e4)
        assert got[i] == pytest.approx(want, rel=1e-9)


def test_two_segment_propagation_on_mt_within_its_integration_accuracy():
    mdl = mt()
    a, lc, m = np.array([0.01, 0.02]), np.array([-10.0, -10.1]), np.array([3.0, 2.8])
    # an inspection gap of 3,000 cycles with a load change after 1,000 (a few % growth)
    got = propagate_through_loads(mdl, a, lc, m, 0.0, 0.0, 3e3, [(1e3, 60.0)])
    for i in range(2):
        a1 = grow(mt_rate(DSIG_MT), a[i], lc[i], m[i], 1e3)
        want = grow(mt_rate(60.0), a1, lc[i], m[i], 2e3)
        assert want > 1.02 * a[i]
        # midpoint sub-steps in Y: the bound of the constant-load mt growth (test_paris, docs/degradation_model.md)
        assert got[i] == pytest.approx(want, rel=2e-6)


def test_effective_reference_cycles_by_hand():
    m = np.array([2.0, 3.5])
    got = effective_reference_cycles(0.0, 100.0, [(40.0, 50.0), (70.0, 200.0)], m, 100.0)
    want = [40.0 + 30.0 * 0.5**mi + 30.0 * 2.0**mi for mi in m]
    np.testing.assert_allclose(got, want, rtol=1e-15)
    # wholly at the creation load: exactly the interval, and a factor of exactly 1
    np.testing.assert_array_equal(effective_reference_cycles(10.0, 110.0, [(200.0, 50.0)], m, 100.0), 100.0)
    np.testing.assert_array_equal(load_rate_factor(10.0, 110.0, [], m, 100.0), 1.0)
    np.testing.assert_array_equal(effective_reference_cycles(5.0, 5.0, [(1.0, 50.0)], m, 100.0), 0.0)


def test_growth_over_per_particle_reference_cycles_is_growth_particle_by_particle():
    mdl = plate()
    p = PARTICLES
    k = np.array([0.0, 1e4, 3e4, 2.5e4])
    got = growth_over_reference_cycles(mdl, p["a"], p["log10_c"], p["m"], 0.0, k)
    assert got[0] == p["a"][0]
    for i in range(1, 4):
        one = mdl.deterministic_growth(p["a"][i:i + 1], p["log10_c"][i], p["m"][i], 0.0, k[i])[0]
        assert got[i] == pytest.approx(one, rel=1e-12)
    with pytest.raises(ValueError, match="reference_cycles must be finite and non-negative"):
        growth_over_reference_cycles(mdl, p["a"], p["log10_c"], p["m"], 0.0, np.array([1.0, -1.0, 0.0, 0.0]))


# -------------------------------------------------------------- equivalent load (§7.2)

def test_spectrum_factor_and_equivalent_load_by_hand():
    block = DutyBlock(1e4, spectrum=((0.25, 80.0), (0.75, 120.0)))
    m = np.array([2.0, 3.5, 5.0])
    got = equivalent_load_factor(block, m, 100.0)
    want = np.array([0.25 * 0.8**mi + 0.75 * 1.2**mi for mi in m])
    np.testing.assert_allclose(got, want, rtol=1e-15)
    # m = 2: L_eq = √(0.25·80² + 0.75·120²) = √12400
    assert 100.0 * got[0] ** (1 / 2.0) == pytest.approx(math.sqrt(12400.0), rel=1e-15)
    assert block.max_load == 120.0


def test_one_share_spectrum_is_bit_identical_to_the_single_load():
    mdl = plate()
    p = PARTICLES
    m = np.linspace(1.0, 6.0, 11)
    single, spectrum = DutyBlock(500.0, load=137.0), DutyBlock(500.0, spectrum=((1.0, 137.0),))
    np.testing.assert_array_equal(equivalent_load_factor(spectrum, m, DSIG), equivalent_load_factor(single, m, DSIG))
    np.testing.assert_array_equal(equivalent_load_factor(DutyBlock(None, load=DSIG), m, DSIG), 1.0)
    d1 = Duty((DutyBlock(2e4, load=80.0), DutyBlock(None, load=137.0)), "delta_sigma_mpa")
    d2 = Duty((DutyBlock(2e4, spectrum=((1.0, 80.0),)), DutyBlock(None, spectrum=((1.0, 137.0),))), "delta_sigma_mpa")
    np.testing.assert_array_equal(hitting_cycles_under_duty(mdl, p["a"], p["log10_c"], p["m"], 0.0, d1),
                                  hitting_cycles_under_duty(mdl, p["a"], p["log10_c"], p["m"], 0.0, d2))


# ----------------------------------------------------------------- hitting times (§7.4)

@pytest.mark.parametrize("make", [
    lambda: plate(),
    lambda: plate(critical_crack_m=None, fracture_toughness_mpa_sqrt_m=K_IC, stress_ratio=R),
    lambda: mt(),
    lambda: plate(rate_correction=CORRECTION),
    lambda: model({"type": "ct", "width_m": 0.05, "thickness_m": 0.0125}, {"delta_p_n": 5000.0},
                  prior={"crack_m": {"mean": 0.012}, "log10_c": {"mean": -10.6}, "m": {"mean": 3.0}},
                  critical_crack_m=0.035),
])
def test_open_ended_duty_at_the_creation_load_is_the_quadrature_exactly(make):
    mdl = make()
    kind = "delta_p_n" if mdl.cfg.load.delta_p_n is not None else "delta_sigma_mpa"
    rng = np.random.default_rng(1)
    n = 50
    a = mdl.cfg.prior.crack_m.mean * rng.uniform(0.8, 1.5, n)
    lc, m, u = rng.uniform(-10.8, -10.3, n), rng.uniform(2.5, 3.5, n), rng.normal(0.0, 0.3, n)
    a[0] = mdl.a_crit  # failed already
    duty = Duty.constant(reference_load(mdl, kind), kind)
    np.testing.assert_array_equal(hitting_cycles_under_duty(mdl, a, lc, m, u, duty),
                                  hitting_cycles_quadrature(mdl, a, lc, m, u))
    np.testing.assert_array_equal(hitting_cycles_under_duty(mdl, a, lc, m, 0.2, duty, a_crit=0.9 * mdl.a_crit),
                                  hitting_cycles_quadrature(mdl, a, lc, m, 0.2, a_crit=0.9 * mdl.a_crit))


def _two_block_hand(rate_1, rate_2, n1: float, a0: float, a_c1: float, a_c2: float, lc: float, m: float
                    ) -> tuple[float, bool]:
    """Hitting time under n1 cycles at rate_1 (critical crack a_c1) then rate_2 (a_c2) until failure,
    and whether it falls in the first block."""
    first = cycles_between(rate_1, a0, a_c1, lc, m)
    if first <= n1:
        return first, True
    a1 = grow(rate_1, a0, lc, m, n1)
    if a1 >= a_c2:
        return n1, False
    return n1 + cycles_between(rate_2, a1, a_c2, lc, m), False


def test_two_block_hitting_time_matches_hand_integration_on_the_plate():
    mdl = plate()
    p = PARTICLES
    duty = Duty((DutyBlock(2e5, load=80.0), DutyBlock(None, load=130.0)), "delta_sigma_mpa")
    got = hitting_cycles_under_duty(mdl, p["a"], p["log10_c"], p["m"], 0.0, duty)
    in_first = []
    for i in range(4):
        want, first = _two_block_hand(plate_rate(80.0), plate_rate(130.0), 2e5, p["a"][i], 0.02, 0.02,
                                      p["log10_c"][i], p["m"][i])
        in_first.append(first)
        assert got[i] == pytest.approx(want, rel=1e-6)
    assert any(in_first) and not all(in_first)  # both cases are exercised


def test_two_block_hitting_time_with_a_rate_correction_against_hand_integration():
    mdl = plate(rate_correction=CORRECTION)
    knots, values = CORRECTION["knots_m"], CORRECTION["values"]

    def corrected(load):
        return lambda a, lc, m: plate_rate(load)(a, lc, m) * math.exp(float(np.interp(a, knots, values)))

    p = PARTICLES
    duty = Duty((DutyBlock(2e5, load=80.0), DutyBlock(None, load=130.0)), "delta_sigma_mpa")
    got = hitting_cycles_under_duty(mdl, p["a"], p["log10_c"], p["m"], 0.0, duty)
    in_first = []
    for i in range(4):
        lc, m = p["log10_c"][i], p["m"][i]
        first = cycles_between(corrected(80.0), p["a"][i], 0.02, lc, m, knots)
        if first <= 2e5:
            want = first
        else:  # the crack after the first block, by the cycles the hand integral takes to reach it
            a1 = brentq(lambda x, i=i, lc=lc, m=m: cycles_between(corrected(80.0), p["a"][i], x, lc, m, knots) - 2e5,
                        p["a"][i], 0.02, xtol=1e-16, rtol=1e-14)
            want = 2e5 + cycles_between(corrected(130.0), a1, 0.02, lc, m, knots)
        in_first.append(first <= 2e5)
        assert got[i] == pytest.approx(want, rel=1e-6)
    assert any(in_first) and not all(in_first)


def test_two_block_hitting_time_on_mt_against_hand_integration():
    mdl = mt()
    a, lc, m = np.array([0.01, 0.015, 0.012]), np.array([-10.0, -9.0, -10.2]), np.array([3.0, 3.0, 3.2])
    duty = Duty((DutyBlock(3e4, load=40.0), DutyBlock(None, load=60.0)), "delta_sigma_mpa")
    got = hitting_cycles_under_duty(mdl, a, lc, m, 0.0, duty)
    in_first = []
    for i in range(3):
        want, first = _two_block_hand(mt_rate(40.0), mt_rate(60.0), 3e4, a[i], 0.05, 0.05, lc[i], m[i])
        in_first.append(first)
        assert got[i] == pytest.approx(want, rel=1e-6)
    assert any(in_first) and not all(in_first)


def test_a_force_range_duty_on_a_stress_range_mt_is_the_same_duty():
    mdl = mt()
    a, lc, m = np.array([0.01, 0.015]), np.array([-10.0, -9.8]), np.array([3.0, 3.1])
    to_newtons = B_MT * W_MT * 1e6
    in_sigma = Duty((DutyBlock(3e4, load=40.0), DutyBlock(None, load=60.0)), "delta_sigma_mpa")
    in_force = Duty((DutyBlock(3e4, load=40.0 * to_newtons), DutyBlock(None, load=60.0 * to_newtons)), "delta_p_n")
    assert reference_load(mdl, "delta_p_n") == pytest.approx(DSIG_MT * to_newtons, rel=1e-15)
    np.testing.assert_allclose(hitting_cycles_under_duty(mdl, a, lc, m, 0.0, in_force),
                               hitting_cycles_under_duty(mdl, a, lc, m, 0.0, in_sigma), rtol=1e-12)


def test_rul_at_constant_load_shrinks_by_the_elapsed_cycles():
    mdl = plate()
    p = PARTICLES
    for load, schedule in ((DSIG, []), (130.0, [(0.0, 130.0)])):
        duty = Duty.constant(load, "delta_sigma_mpa")
        before = hitting_cycles_under_duty(mdl, p["a"], p["log10_c"], p["m"], 0.0, duty)
        elapsed = 0.4 * float(before.min())
        a_now = propagate_through_loads(mdl, p["a"], p["log10_c"], p["m"], 0.0, 0.0, elapsed, schedule)
        after = hitting_cycles_under_duty(mdl, a_now, p["log10_c"], p["m"], 0.0, duty)
        np.testing.assert_allclose(after, before - elapsed, rtol=1e-6)


def test_a_spectrum_block_runs_at_its_equivalent_load():
    mdl = plate()
    p = PARTICLES
    block = DutyBlock(None, spectrum=((0.3, 60.0), (0.7, 120.0)))
    got = hitting_cycles_under_duty(mdl, p["a"], p["log10_c"], p["m"], 0.0, Duty((block,), "delta_sigma_mpa"))
    for i in range(4):
        lc, m = p["log10_c"][i], p["m"][i]
        load_eq = (0.3 * 60.0**m + 0.7 * 120.0**m) ** (1.0 / m)
        assert got[i] == pytest.approx(cycles_between(plate_rate(load_eq), p["a"][i], 0.02, lc, m), rel=1e-6)


def test_a_finite_duty_censors_what_it_does_not_fail():
    mdl = plate()
    p = PARTICLES
    t_ref = hitting_cycles_quadrature(mdl, p["a"], p["log10_c"], p["m"])
    horizon = float(np.median(t_ref))
    duty = Duty((DutyBlock(horizon / 2, load=DSIG), DutyBlock(horizon / 2, load=DSIG)), "delta_sigma_mpa")
    assert duty.total_cycles == horizon and not duty.open_ended
    got = hitting_cycles_under_duty(mdl, p["a"], p["log10_c"], p["m"], 0.0, duty)
    fails = t_ref <= horizon
    assert fails.any() and (~fails).any()
    np.testing.assert_allclose(got[fails], t_ref[fails], rtol=1e-12)
    assert np.isinf(got[~fails]).all()


# ---------------------------------------------------------------- toughness (§7.2)

def toughness_plate() -> ParisModel:
    return plate(critical_crack_m=None, fracture_toughness_mpa_sqrt_m=K_IC, stress_ratio=R)


def plate_critical_crack(load: float) -> float:
    """K_max = L√(πa)/(1−R) = K_IC solved for a."""
    return (K_IC * (1.0 - R) / (load * math.sqrt(math.pi))) ** 2


def test_a_higher_load_fails_at_the_smaller_critical_crack():
    mdl = toughness_plate()
    assert mdl.a_crit == pytest.approx(plate_critical_crack(DSIG), rel=1e-10)
    high = critical_crack_under_load(mdl, 1.5)
    assert high == pytest.approx(plate_critical_crack(1.5 * DSIG), rel=1e-10) and high < mdl.a_crit
    p = PARTICLES
    got = hitting_cycles_under_duty(mdl, p["a"], p["log10_c"], p["m"], 0.0, Duty.constant(150.0, "delta_sigma_mpa"))
    # a spectrum is judged at its largest load: the same critical crack, at its equivalent rate
    mixed = Duty((DutyBlock(None, spectrum=((0.9, DSIG), (0.1, 150.0))),), "delta_sigma_mpa")
    got_mixed = hitting_cycles_under_duty(mdl, p["a"], p["log10_c"], p["m"], 0.0, mixed)
    for i in range(4):
        lc, m = p["log10_c"][i], p["m"][i]
        assert got[i] == pytest.approx(cycles_between(plate_rate(150.0), p["a"][i], high, lc, m), rel=1e-6)
        load_eq = (0.9 * DSIG**m + 0.1 * 150.0**m) ** (1.0 / m)
        assert got_mixed[i] == pytest.approx(cycles_between(plate_rate(load_eq), p["a"][i], high, lc, m), rel=1e-6)


def test_a_crack_past_the_next_blocks_critical_crack_fails_when_it_starts():
    mdl = toughness_plate()
    a_high = plate_critical_crack(1.5 * DSIG)
    lc, m = np.array([-11.0, -11.0]), np.array([3.0, 3.0])
    a = np.array([0.002, 0.5 * (a_high + mdl.a_crit)])  # the second is between the two critical cracks
    n1 = 1000.0
    duty = Duty((DutyBlock(n1, load=DSIG), DutyBlock(None, load=1.5 * DSIG)), "delta_sigma_mpa")
    got = hitting_cycles_under_duty(mdl, a, lc, m, 0.0, duty)
    assert got[1] == n1
    want, _ = _two_block_hand(plate_rate(DSIG), plate_rate(1.5 * DSIG), n1, 0.002, mdl.a_crit, a_high, -11.0, 3.0)
    assert got[0] == pytest.approx(want, rel=1e-6)


@pytest.mark.parametrize("first_load,then_load,n1", [(80.0, 130.0, 2e5), (130.0, 80.0, 3e4)])
def test_each_block_fails_at_its_own_critical_crack_against_hand_integration(first_load, then_load, n1):
    mdl = toughness_plate()
    p = PARTICLES
    duty = Duty((DutyBlock(n1, load=first_load), DutyBlock(None, load=then_load)), "delta_sigma_mpa")
    got = hitting_cycles_under_duty(mdl, p["a"], p["log10_c"], p["m"], 0.0, duty)
    in_first = []
    for i in range(4):
        want, first = _two_block_hand(plate_rate(first_load), plate_rate(then_load), n1, p["a"][i],
                                      plate_critical_crack(first_load), plate_critical_crack(then_load),
                                      p["log10_c"][i], p["m"][i])
        in_first.append(first)
        assert got[i] == pytest.approx(want, rel=1e-6)
    assert any(in_first) and not all(in_first)  # the second block's crack is computed for the survivors only


def test_a_load_no_crack_carries_fails_every_particle_when_its_block_starts():
    mdl = toughness_plate()
    assert critical_crack_under_load(mdl, 1e4) == 0.0
    p = PARTICLES
    duty = Duty((DutyBlock(500.0, load=DSIG), DutyBlock(None, load=1e6)), "delta_sigma_mpa")
    np.testing.assert_array_equal(hitting_cycles_under_duty(mdl, p["a"], p["log10_c"], p["m"], 0.0, duty), 500.0)


def test_a_given_critical_crack_holds_under_every_load():
    mdl = plate()
    assert critical_crack_under_load(mdl, 3.0) == mdl.a_crit == 0.02
    p = PARTICLES
    got = hitting_cycles_under_duty(mdl, p["a"], p["log10_c"], p["m"], 0.0, Duty.constant(150.0, "delta_sigma_mpa"))
    want = hitting_cycles_quadrature(mdl, p["a"], p["log10_c"], p["m"]) / 1.5 ** p["m"]
    np.testing.assert_allclose(got, want, rtol=1e-12)


def test_cycles_between_two_cracks_by_hand():
    p = PARTICLES
    u = np.array([0.0, 0.3, -0.2, 0.1])
    mdl = plate()
    got = cycles_between_cracks(mdl, 0.005, 0.02, p["log10_c"], p["m"], u)
    for i in range(4):
        rate = lambda a, lc, m, i=i: plate_rate(DSIG)(a, lc, m) * math.exp(u[i])  # noqa: E731
        assert got[i] == pytest.approx(cycles_between(rate, 0.005, 0.02, p["log10_c"][i], p["m"][i]), rel=1e-9)
    np.testing.assert_array_equal(cycles_between_cracks(mdl, 0.02, 0.005, p["log10_c"], p["m"]), 0.0)
    np.testing.assert_allclose(cycles_between_cracks(mdl, 0.005, 0.02, p["log10_c"], p["m"], u),
                               hitting_cycles_quadrature(mdl, np.full(4, 0.005), p["log10_c"], p["m"], u, 0.02),
                               rtol=1e-13)
    corrected, on_mt = plate(rate_correction=CORRECTION), mt()
    for mdl in (corrected, on_mt):
        np.testing.assert_allclose(cycles_between_cracks(mdl, 0.012, 0.04, p["log10_c"], p["m"], u),
                                   hitting_cycles_quadrature(mdl, np.full(4, 0.012), p["log10_c"], p["m"], u, 0.04),
                                   rtol=1e-13)
    with pytest.raises(ValueError, match="lo must be a positive length"):
        cycles_between_cracks(mdl, 0.0, 0.04, p["log10_c"], p["m"])


# -------------------------------------------------------------------- stochastic mode

def test_stochastic_duty_without_noise_agrees_with_the_quadrature():
    mdl = plate(process_noise=0.0)
    p = PARTICLES
    duty = Duty((DutyBlock(2e5, load=80.0), DutyBlock(3e3, load=130.0), DutyBlock(None, load=110.0)),
                "delta_sigma_mpa")
    want = hitting_cycles_under_duty(mdl, p["a"], p["log10_c"], p["m"], 0.0, duty)
    got = hitting_cycles_stochastic_under_duty(mdl, p["a"], p["log10_c"], p["m"], 0.0, duty,
                                               np.random.default_rng(0), horizon_cycles=2.0 * float(want.max()))
    np.testing.assert_allclose(got, want, rtol=1e-6)


def test_stochastic_duty_at_the_creation_load_is_the_constant_load_simulation():
    mdl = plate(process_noise=0.05)
    rng = np.random.default_rng(5)
    n = 300
    a, lc, m = rng.uniform(0.001, 0.004, n), rng.uniform(-11.2, -10.4, n), rng.uniform(2.6, 3.4, n)
    a[0] = mdl.a_crit
    forecast = DisturbanceForecast(level=0.1, deviation=rng.normal(0.0, 0.2, n), memory_cycles=5e3,
                                   stationary_sd=0.1)
    horizon = 50 * mdl.reference_cycles  # whole steps, so both take the same steps
    got = hitting_cycles_stochastic_under_duty(mdl, a, lc, m, forecast, Duty.constant(DSIG, "delta_sigma_mpa"),
                                               np.random.default_rng(11), horizon)
    want = hitting_cycles_stochastic(mdl, a, lc, m, forecast, np.random.default_rng(11), horizon)
    assert np.isfinite(want).any() and np.isinf(want).any()
    np.testing.assert_array_equal(got, want)


def test_the_stochastic_duty_takes_the_steps_it_announces(monkeypatch):
    mdl = plate(process_noise=0.05)
    calls = []
    transition = mdl.transition
    monkeypatch.setattr(mdl, "transition", lambda *args: calls.append(args[4]) or transition(*args))
    duty = Duty((DutyBlock(2.5e3, load=90.0), DutyBlock(10.0, load=120.0), DutyBlock(7.3e3, load=80.0),
                 DutyBlock(None, load=DSIG)), "delta_sigma_mpa")
    a, lc, m = np.full(5, 0.001), np.full(5, -14.0), np.full(5, 3.0)  # far from failure: every step runs
    got = hitting_cycles_stochastic_under_duty(mdl, a, lc, m, 0.0, duty, np.random.default_rng(0), 2e4)
    assert np.isinf(got).all()
    steps = stochastic_steps_under_duty(mdl, duty, 2e4)
    assert len(calls) == steps == 3 + 1 + 8 + 11  # ⌈2.5⌉, 1, ⌈7.3⌉ and ⌈10.19⌉ for the open block to the horizon
    assert math.fsum(calls) == pytest.approx(2e4, rel=1e-12) and max(calls) <= mdl.reference_cycles
    assert stochastic_steps_under_duty(mdl, Duty.constant(DSIG, "delta_sigma_mpa"), 2e4) == 20


def test_stochastic_duty_is_reproducible_and_censored_by_the_duty_end():
    mdl = plate(process_noise=0.1)
    rng = np.random.default_rng(3)
    n = 400
    a, lc, m = rng.uniform(0.001, 0.004, n), rng.uniform(-11.2, -10.4, n), rng.uniform(2.6, 3.4, n)
    t_ref = hitting_cycles_quadrature(mdl, a, lc, m)
    end = float(np.median(t_ref))
    duty = Duty((DutyBlock(end / 3, load=90.0), DutyBlock(2 * end / 3, load=110.0)), "delta_sigma_mpa")
    one = hitting_cycles_stochastic_under_duty(mdl, a, lc, m, 0.0, duty, np.random.default_rng(9), 10 * end)
    two = hitting_cycles_stochastic_under_duty(mdl, a, lc, m, 0.0, duty, np.random.default_rng(9), 10 * end)
    np.testing.assert_array_equal(one, two)
    finite = np.isfinite(one)
    assert finite.any() and (~finite).any() and one[finite].max() <= end
    shorter = hitting_cycles_stochastic_under_duty(mdl, a, lc, m, 0.0, duty, np.random.default_rng(9), end / 2)
    cut = np.isfinite(shorter)
    assert 0 < cut.sum() < finite.sum() and shorter[cut].max() <= end / 2


# -------------------------------------------------------------------------- validation

@pytest.mark.parametrize("kwargs,message", [
    ({"cycles": 10.0, "load": -5.0}, "load must be a positive finite number"),
    ({"cycles": 10.0, "load": math.nan}, "load must be a positive finite number"),
    ({"cycles": 10.0, "load": math.inf}, "load must be a positive finite number"),
    ({"cycles": 10.0, "load": True}, "load must be a number"),
    ({"cycles": 0.0, "load": 5.0}, "cycles must be a positive finite number"),
    ({"cycles": -3.0, "load": 5.0}, "cycles must be a positive finite number"),
    ({"cycles": math.inf, "load": 5.0}, "cycles must be a positive finite number"),
    ({"cycles": "10", "load": 5.0}, "cycles must be a number"),
    ({"cycles": 10.0}, "give exactly one of load or spectrum"),
    ({"cycles": 10.0, "load": 5.0, "spectrum": ((1.0, 5.0),)}, "give exactly one of load or spectrum"),
    ({"cycles": 10.0, "spectrum": ()}, "spectrum must have at least one"),
    ({"cycles": 10.0, "spectrum": ((0.5, 5.0), (0.4, 6.0))}, "shares must sum to 1"),
    ({"cycles": 10.0, "spectrum": ((1.5, 5.0), (-0.5, 6.0))}, r"spectrum\[1\].share must be a positive"),
    ({"cycles": 10.0, "spectrum": ((0.5, 5.0), (0.5, -6.0))}, r"spectrum\[1\].load must be a positive"),
    ({"cycles": 10.0, "spectrum": ((1.0,),)}, r"spectrum\[0\] must be a \(share, load\) pair"),
    ({"cycles": 10.0, "spectrum": ((1.0 / (MAX_SPECTRUM_LOADS + 1), 5.0),) * (MAX_SPECTRUM_LOADS + 1)},
     f"at most {MAX_SPECTRUM_LOADS} loads"),
])
def test_a_bad_block_is_refused_naming_the_problem(kwargs, message):
    with pytest.raises(ValueError, match=message):
        DutyBlock(**kwargs)


def test_a_bad_duty_is_refused_naming_the_problem():
    with pytest.raises(ValueError, match="at least one block"):
        Duty((), "delta_sigma_mpa")
    with pytest.raises(ValueError, match=r"duty\[0\].cycles is missing: only the last block may be open-ended"):
        Duty((DutyBlock(None, load=5.0), DutyBlock(10.0, load=5.0)), "delta_sigma_mpa")
    with pytest.raises(ValueError, match=f"at most {MAX_DUTY_BLOCKS} blocks, got {MAX_DUTY_BLOCKS + 1}"):
        Duty((DutyBlock(1.0, load=5.0),) * (MAX_DUTY_BLOCKS + 1), "delta_sigma_mpa")
    assert len(Duty((DutyBlock(1.0, load=5.0),) * MAX_DUTY_BLOCKS, "delta_sigma_mpa").blocks) == MAX_DUTY_BLOCKS
    with pytest.raises(ValueError, match="load kind must be one of"):
        Duty((DutyBlock(1.0, load=5.0),), "delta_k")
    with pytest.raises(ValueError, match=r"duty\[1\] must be a DutyBlock"):
        Duty((DutyBlock(1.0, load=5.0), {"cycles": 1.0}), "delta_sigma_mpa")


SPECTRUM = [{"cycles": 1e4, "load": {"delta_sigma_mpa": 90.0}},
            {"cycles": 5e3, "spectrum": [{"share": 0.25, "load": {"delta_sigma_mpa": 80.0}},
                                         {"share": 0.75, "load": {"delta_sigma_mpa": 120.0}}]},
            {"cycles": None, "load": {"delta_sigma_mpa": 100.0}}]


def test_duty_dicts_round_trip():
    duty = Duty.from_dicts(SPECTRUM, "infinite_plate")
    assert duty.kind == "delta_sigma_mpa" and duty.open_ended and math.isinf(duty.total_cycles)
    assert duty.blocks[1].spectrum == ((0.25, 80.0), (0.75, 120.0))
    assert duty.as_dicts() == SPECTRUM
    assert Duty.from_dicts(duty.as_dicts(), "infinite_plate") == duty
    # the last block may leave cycles out; mt takes a force range as well as a stress range
    assert Duty.from_dicts([{"load": {"delta_sigma_mpa": 5.0}}], "infinite_plate").open_ended
    assert Duty.from_dicts([{"cycles": 5, "load": {"delta_p_n": 4e3}}], "mt").kind == "delta_p_n"


@pytest.mark.parametrize("items,geometry,message", [
    ([{"cycles": 10, "load": {"delta_p_n": 5e3}}], "infinite_plate",
     r"duty\[0\].load.delta_p_n does not fit geometry 'infinite_plate'"),
    ([{"cycles": 10, "load": {"delta_p_n": 5e3}}, {"load": {"delta_sigma_mpa": 5.0}}], "ct",
     r"duty\[1\].load.delta_sigma_mpa does not fit geometry 'ct'"),
    ([{"cycles": 10, "load": {"delta_p_n": 5e3}}, {"load": {"delta_sigma_mpa": 5.0}}], "mt",
     r"duty\[1\].load.delta_sigma_mpa: every load of a duty has the same kind"),
    ([{"cycles": 10, "load": {"delta_sigma_mpa": -1.0}}], "infinite_plate",
     r"duty\[0\].load.delta_sigma_mpa must be a positive finite number"),
    ([{"cycles": 10, "load": {"delta_sigma_mpa": "90"}}], "infinite_plate",
     r"duty\[0\].load.delta_sigma_mpa must be a number"),
    ([{"cycles": 10, "load": {"delta_k": 5.0}}], "infinite_plate", r"duty\[0\].load has unknown load kind 'delta_k'"),
    ([{"cycles": 10, "load": {"delta_sigma_mpa": 5.0, "delta_p_n": 5.0}}], "mt", r"duty\[0\].load must be an object"),
    ([{"cycles": 10, "load": {"delta_sigma_mpa": 5.0}, "ratio": 0.1}], "infinite_plate",
     r"duty\[0\] has unknown field\(s\) ratio"),
    ([{"cycles": -10, "load": {"delta_sigma_mpa": 5.0}}], "infinite_plate",
     r"duty\[0\]: cycles must be a positive finite number"),
    ([{"load": {"delta_sigma_mpa": 5.0}}, {"cycles": 10, "load": {"delta_sigma_mpa": 5.0}}], "infinite_plate",
     r"duty\[0\].cycles is missing"),
    ([{"cycles": 10, "spectrum": [{"share": 0.5, "load": {"delta_sigma_mpa": 5.0}}]}], "infinite_plate",
     r"duty\[0\]: spectrum shares must sum to 1"),
    ([{"cycles": 10, "spectrum": [{"share": 0.0, "load": {"delta_sigma_mpa": 5.0}}]}], "infinite_plate",
     r"duty\[0\].spectrum\[0\].share must be a positive"),
    ([{"cycles": 10, "spectrum": [{"load": {"delta_sigma_mpa": 5.0}}]}], "infinite_plate",
     r"duty\[0\].spectrum\[0\] must be an object with exactly share and load"),
    ([{"cycles": 10, "spectrum": [{"share": 1.0, "load": {"delta_p_n": 5.0}}]}], "infinite_plate",
     r"duty\[0\].spectrum\[0\].load.delta_p_n does not fit geometry"),
    ([{"cycles": 10, "spectrum": {"share": 1.0}}], "infinite_plate", r"duty\[0\].spectrum must be a list"),
    ([{"cycles": 10}], "infinite_plate", r"duty\[0\]: give exactly one of load or spectrum"),
    ([], "infinite_plate", "at least one block"),
    ({"cycles": 10}, "infinite_plate", "a duty must be a list of blocks"),
    ([5.0], "infinite_plate", r"duty\[0\] must be an object"),
    ([{"cycles": 1, "load": {"delta_sigma_mpa": 5.0}}] * (MAX_DUTY_BLOCKS + 1), "infinite_plate",
     f"at most {MAX_DUTY_BLOCKS} blocks"),
    ([{"cycles": 1, "load": {"delta_sigma_mpa": 5.0}}], "hexagon", "unknown geometry 'hexagon'"),
])
def test_a_bad_duty_dict_is_refused_naming_the_place(items, geometry, message):
    with pytest.raises(ValueError, match=message):
        Duty.from_dicts(items, geometry)


def test_a_load_kind_the_geometry_does_not_take_is_refused_by_the_engine():
    mdl = plate()
    p = PARTICLES
    with pytest.raises(ValueError, match="load kind 'delta_p_n' does not fit geometry 'infinite_plate'"):
        hitting_cycles_under_duty(mdl, p["a"], p["log10_c"], p["m"], 0.0, Duty.constant(5e3, "delta_p_n"))
    with pytest.raises(TypeError, match="duty must be a Duty"):
        hitting_cycles_under_duty(mdl, p["a"], p["log10_c"], p["m"], 0.0, [{"load": 5.0}])
    with pytest.raises(ValueError, match="load_ref must be a positive finite number"):
        equivalent_load_factor(DutyBlock(1.0, load=5.0), p["m"], 0.0)


@pytest.mark.parametrize("start,end,schedule,message", [
    (0.0, 10.0, [(5.0, 50.0), (5.0, 60.0)], r"schedule\[1\].start_cycles \(5.0\) must be after"),
    (0.0, 10.0, [(5.0, -50.0)], r"schedule\[0\].load must be positive"),
    (0.0, 10.0, [(math.nan, 50.0)], r"schedule\[0\].start_cycles must be finite"),
    (0.0, 10.0, [(5.0,)], r"schedule\[0\] must be a \(start_cycles, load\) pair"),
    (10.0, 5.0, [], r"cycles_to \(5.0\) must not be before cycles_from \(10.0\)"),
    (0.0, math.inf, [], "cycles_to must be finite"),
])
def test_a_bad_load_history_is_refused_naming_the_problem(start, end, schedule, message):
    with pytest.raises(ValueError, match=message):
        effective_reference_cycles(start, end, schedule, np.array([3.0]), 100.0)
