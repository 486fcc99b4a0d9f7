"""The filter under a declared load history, the clock and the assumed duty (SPEC §7.1, §7.3, §7.4)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.estimation import Estimator
from app.estimation.duty import Duty, DutyBlock, load_ratio, reference_load
from app.estimation.window_fitness import WindowFitness, window_log_likelihood
from tests.estimation.paths import METHODS, STEP, STEP_AT, TRUE_M, estimator, grow, plate_rate, readings


@pytest.mark.parametrize("method", METHODS)
def test_records_at_the_creation_load_leave_every_step_bit_identical(method):
    """A usage report (the creation load again) only moves the clock: the filter is untouched."""
    cycles, ys, _ = readings(3, stop=1200.0)
    plain, reported = estimator(method), estimator(method)
    reported.set_loads([(250.0, 1.0), (700.0, 1.0)])
    for c, y in zip(cycles, ys, strict=True):
        plain.update(c, y)
        reported.update(c, y)
    assert reported.to_bytes() == plain.to_bytes()
    assert reported.rul() == plain.rul()


def test_propagation_across_a_declared_load_change_inside_the_gap_matches_hand_integration():
    """Noise-free transition over one gap with a load change inside it (SPEC §7.1)."""
    est = Estimator.create({"geometry": {"type": "infinite_plate"}, "load": {"delta_sigma_mpa": 100.0},
                            "prior": {"crack_m": {"mean": 0.002, "sd": 0.0002}, "log10_c": {"mean": -11.0, "sd": 0.1},
                                      "m": {"mean": 3.0, "sd": 0.1}},
                            "measurement_noise_m": 1e-4, "process_noise": 0.0, "critical_crack_m": 0.05},
                           {"method": "pf"}, n_particles=20, seed=5)
    c = est.cloud
    a0, lc, m = c.a.copy(), c.log10_c.copy(), c.m.copy()
    est.set_loads([(6000.0, 1.25)])
    a_prev, _ = c.propagate(30000.0, 0.0, c.log_load_factor(0.0, 30000.0))
    assert np.array_equal(a_prev, a0)
    for i in range(5):
        a1 = grow(plate_rate(100.0), a0[i], lc[i], m[i], 6000.0)
        want = grow(plate_rate(125.0), a1, lc[i], m[i], 24000.0)
        assert want > 1.05 * a0[i]
        assert c.a[i] == pytest.approx(want, rel=1e-9)


def test_window_fitness_closed_form_and_back_prediction_agree_under_loads():
    """The plate's closed form and the general back-prediction give one fitness through a load change."""
    est = estimator("coupling_aware", n=50)
    c, model = est.cloud, est.model
    window = np.array([[200.0, 0.0105, 5e-4], [600.0, 0.0112, 5e-4], [1000.0, 0.012, 5e-4], [1400.0, 0.0131, 5e-4]])
    loads = ((500.0, 1.3), (1200.0, 0.9))
    closed = WindowFitness(model, c.a, 0.0, window, "gaussian", loads=loads).full(c.log10_c, c.m)
    general = window_log_likelihood(model, c.a, c.log10_c, c.m, 0.0, window, "gaussian", loads)
    np.testing.assert_allclose(closed, general, rtol=1e-9)
    without = window_log_likelihood(model, c.a, c.log10_c, c.m, 0.0, window, "gaussian")
    assert not np.allclose(general, without)


def _after_the_step(method: str, declared: bool, sets: int = 6, at: float = 1300.0):
    """Median |relative RUL error| and mean û at ``at`` (3 readings after the step), over ``sets`` paths."""
    errors, us = [], []
    for s in range(sets):
        cycles, ys, eol = readings(77 + s, shift=TRUE_M * math.log(STEP))
        est = estimator(method, seed=s, n=1000)
        if declared:
            est.set_loads([(STEP_AT, STEP)])
        for c, y in zip(cycles, ys, strict=True):
            if c > at:
                break
            est.update(c, y)
        truth = eol - at
        errors.append(abs(est.rul()["rul_cycles"]["median"] - truth) / truth)
        us.append(est.state()["disturbance"].get("u") or 0.0)
    return float(np.median(errors)), float(np.mean(us))


@pytest.mark.parametrize("method", ["coupling_aware", "pf_upi"])
def test_a_declared_load_step_is_explained_by_the_loads_not_by_the_disturbance(method):
    """SPEC §7.3: the EM (and pf_upi's walk) must not have to learn a declared change."""
    err_declared, u_declared = _after_the_step(method, True)
    err_undeclared, u_undeclared = _after_the_step(method, False)
    assert abs(u_declared) < 0.03
    assert u_undeclared > 0.05
    assert err_declared < 0.5 * err_undeclared


def test_the_plain_filter_tracks_a_declared_step():
    err_declared, _ = _after_the_step("pf", True)
    err_undeclared, _ = _after_the_step("pf", False)
    assert err_declared < 0.25
    assert err_declared < 0.5 * err_undeclared


def test_the_clock_advances_with_usage_and_the_rul_shrinks_by_the_elapsed_cycles():
    cycles, ys, _ = readings(4, stop=900.0)
    est = estimator("pf")
    for c, y in zip(cycles, ys, strict=True):
        est.update(c, y)
    before = est.rul()
    assert before["as_of_cycles"] == est.cycles == 900.0
    est.set_loads([(1000.0, 1.0), (1050.0, 1.0)])  # usage reports: 150 cycles run since the reading
    assert est.as_of_cycles == 1050.0
    after = est.rul()
    assert after["as_of_cycles"] == 1050.0
    assert after["rul_cycles"]["median"] == pytest.approx(before["rul_cycles"]["median"] - 150.0, rel=1e-6)
    assert est.cycles == 900.0  # the filter itself has not moved


def test_the_default_duty_is_the_latest_load_until_failure():
    cycles, ys, _ = readings(5, stop=900.0)
    est = estimator("coupling_aware")
    est.set_loads([(500.0, 1.3)])
    for c, y in zip(cycles, ys, strict=True):
        est.update(c, y)
    ref = reference_load(est.model, "delta_sigma_mpa")
    stated = Duty.constant(1.3 * ref, "delta_sigma_mpa")
    default = est.rul()
    assert default["assumed_duty"] == [{"cycles": None, "load": {"delta_sigma_mpa": 1.3 * ref}}]
    assert default == est.rul(duty=stated) | {"assumed_duty": stated.as_dicts()}
    creation = est.rul(duty=Duty.constant(ref, "delta_sigma_mpa"))
    assert creation["rul_cycles"]["median"] > 1.5 * default["rul_cycles"]["median"]  # 1.3^3.8 ≈ 2.7× slower


def test_a_future_duty_in_blocks_lies_between_its_two_loads():
    cycles, ys, _ = readings(6, stop=900.0)
    est = estimator("pf")
    for c, y in zip(cycles, ys, strict=True):
        est.update(c, y)
    ref = reference_load(est.model, "delta_sigma_mpa")
    light = est.rul(duty=Duty.constant(ref, "delta_sigma_mpa"))["rul_cycles"]["median"]
    heavy = est.rul(duty=Duty.constant(1.1 * ref, "delta_sigma_mpa"))["rul_cycles"]["median"]
    mixed = est.rul(duty=Duty((DutyBlock(0.3 * light, load=ref), DutyBlock(None, load=1.1 * ref)), "delta_sigma_mpa"))
    assert heavy < mixed["rul_cycles"]["median"] < light
    assert mixed["assumed_duty"][0] == {"cycles": 0.3 * light, "load": {"delta_sigma_mpa": ref}}


def test_stochastic_rul_from_the_clock_agrees_with_the_quadrature():
    cycles, ys, _ = readings(7, stop=900.0)
    est = estimator("pf")
    for c, y in zip(cycles, ys, strict=True):
        est.update(c, y)
    est.set_loads([(950.0, 1.2), (1000.0, 1.2)])
    quad = est.rul()["rul_cycles"]["median"]
    stoch = est.rul(mode="stochastic")
    assert stoch["as_of_cycles"] == 1000.0
    assert stoch["rul_cycles"]["median"] == pytest.approx(quad, rel=0.1)


def test_load_ratio_is_exactly_one_at_the_creation_load_and_checks_its_input():
    est = estimator()
    ref = reference_load(est.model, "delta_sigma_mpa")
    assert load_ratio(est.model, "delta_sigma_mpa", ref) == 1.0
    assert load_ratio(est.model, "delta_sigma_mpa", 1.5 * ref) == pytest.approx(1.5, rel=1e-15)
    for bad in (0.0, -1.0, math.inf, math.nan):
        with pytest.raises(ValueError, match="delta_sigma_mpa"):
            load_ratio(est.model, "delta_sigma_mpa", bad)
    with pytest.raises(ValueError, match="does not fit geometry"):
        load_ratio(est.model, "delta_p_n", 1000.0)


def test_set_loads_refuses_a_schedule_out_of_order_or_with_a_bad_ratio():
    est = estimator()
    with pytest.raises(ValueError, match="must be after"):
        est.set_loads([(500.0, 1.1), (500.0, 1.2)])
    with pytest.raises(ValueError, match="positive"):
        est.set_loads([(500.0, 0.0)])
    with pytest.raises(ValueError, match="finite"):
        est.set_loads([(math.nan, 1.0)])
    assert est.loads == ()


def test_an_interval_finds_its_records_by_bisection_as_a_scan_would():
    """LoadHistory.segments (bisection over the change points) against a plain scan of every record."""
    from app.estimation.load_history import check_schedule, cycles_by_load

    rng = np.random.default_rng(11)
    starts = np.cumsum(rng.uniform(1.0, 30.0, 400))
    loads = np.round(rng.choice([0.9, 1.0, 1.2], 400), 2)  # runs of one load: usage reports among changes
    history = check_schedule(list(zip(starts.tolist(), loads.tolist(), strict=True)))
    assert len(history.starts) < len(history)  # the usage reports are no split points
    for lo, hi in rng.uniform(0.0, float(starts[-1]) + 50.0, (60, 2)):
        lo, hi = min(lo, hi), max(lo, hi)
        edges = [lo] + [float(x) for x in starts if lo < x < hi] + [hi]  # every record, scanned
        scan: dict[float, float] = {}
        for p, q in zip(edges[:-1], edges[1:], strict=True):
            load = 1.0
            for x, value in zip(starts, loads, strict=True):
                if x <= p:
                    load = float(value)
            scan[load] = scan.get(load, 0.0) + (q - p)
        scan = {load: n for load, n in scan.items() if n > 0.0}
        got = cycles_by_load(lo, hi, history, 1.0)
        assert set(got) == set(scan)
        for load, n in got.items():
            assert n == pytest.approx(scan[load], rel=1e-12)
        assert sum(got.values()) == pytest.approx(hi - lo, rel=1e-12)
