"""Reconfiguration and renewal of an estimator (SPEC §8; app.estimation.lifecycle)."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from app.estimation import Estimator
from app.estimation.lifecycle import BeforeLifeRecord
from app.estimation.resamplers import systematic_resample
from tests.estimation.paths import METHODS, estimator, readings


def fed(method: str = "coupling_aware", upto: int = 8, **kwargs) -> tuple[Estimator, list, list]:
    cycles, ys, _ = readings(3, stop=1500.0)
    est = estimator(method, **kwargs)
    for c, y in zip(cycles[:upto], ys[:upto], strict=True):
        est.update(c, y)
    return est, list(cycles[upto:]), list(ys[upto:])


@pytest.mark.parametrize("method", METHODS)
def test_a_new_count_is_a_systematic_resample_from_the_components_stream(method):
    est, _, _ = fed(method)
    c = est.cloud
    w, a, lc = c.weights().copy(), c.a.copy(), c.log10_c.copy()
    extras = {k: v.copy() for k, v in c.extras.items()}
    rng = copy.deepcopy(c.rng)
    est.reconfigure(n_particles=650)
    idx = systematic_resample(w, rng, 650)
    assert est.n_particles == 650 and c.a.shape == (650,)
    assert np.array_equal(c.a, a[idx]) and np.array_equal(c.log10_c, lc[idx])
    for key, arr in extras.items():
        assert np.array_equal(c.extras[key], arr[idx])
    assert np.all(c.logw == 0.0) and c.ess == 650.0
    assert c.rng.bit_generator.state == rng.bit_generator.state  # one uniform drawn, no more
    assert est.state()["n_particles"] == 650


def test_the_same_count_draws_nothing():
    est, _, _ = fed()
    before = est.to_bytes()
    est.reconfigure(n_particles=est.n_particles, disturbance_scale=est.disturbance_scale)
    assert est.to_bytes() == before


@pytest.mark.parametrize("method", METHODS)
def test_a_reconfigured_estimator_replays_and_restores_bit_for_bit(method):
    """Two runs of the same log agree, and a snapshot taken after the record continues like the original."""
    runs = []
    for _ in range(2):
        est, cycles, ys = fed(method)
        est.reconfigure(n_particles=700, disturbance_scale=0.3)
        restored = Estimator.from_bytes(est.to_bytes())
        for c, y in zip(cycles, ys, strict=True):
            est.update(c, y)
            restored.update(c, y)
        assert restored.to_bytes() == est.to_bytes()
        runs.append(est.to_bytes())
    assert runs[0] == runs[1]


def test_a_new_scale_restarts_the_em_window_and_keeps_its_estimate():
    est, cycles, ys = fed("coupling_aware")
    em = est.method.em
    assert em is not None and em.stats != (0.0, 0.0, 0.0)
    u, du = em.u, est.cloud.extras["du"].copy()
    old = est.disturbance_scale
    est.reconfigure(disturbance_scale=old * 2)
    em = est.method.em
    assert em is not None and em.stats == (0.0, 0.0, 0.0) and em.u == u
    assert em.prior_precision == pytest.approx(1 / (old * 2) ** 2)
    assert np.allclose(est.cloud.extras["du"], du * 2)
    est.update(cycles[0], ys[0])
    assert est.method.em.stats != (0.0, 0.0, 0.0)


def test_a_scale_of_zero_turns_the_em_off_and_back_on():
    est, cycles, ys = fed("coupling_aware")
    est.reconfigure(disturbance_scale=0.0)
    assert est.method.em is None and "du" not in est.cloud.extras
    restored = Estimator.from_bytes(est.to_bytes())
    est.update(cycles[0], ys[0])
    restored.update(cycles[0], ys[0])
    assert restored.to_bytes() == est.to_bytes()
    est.reconfigure(disturbance_scale=0.2)
    assert est.method.em is not None and est.method.em.u == 0.0
    assert np.all(est.cloud.extras["du"] == 0.0)
    restored = Estimator.from_bytes(est.to_bytes())
    est.update(cycles[1], ys[1])
    restored.update(cycles[1], ys[1])
    assert restored.to_bytes() == est.to_bytes()


@pytest.mark.parametrize("bad", [9, 2.5, True, -1])
def test_a_count_below_ten_or_not_an_integer_is_refused(bad):
    est, _, _ = fed()
    with pytest.raises(ValueError, match="n_particles"):
        est.reconfigure(n_particles=bad)


def test_a_negative_scale_is_refused_and_changes_nothing():
    est, _, _ = fed()
    before = est.to_bytes()
    with pytest.raises(ValueError, match="disturbance_scale"):
        est.reconfigure(n_particles=500, disturbance_scale=-0.1)
    assert est.to_bytes() == before


# ---------------------------------------------------------------- renewal
CRACK = {"mean": 0.001, "sd": 0.0001}


def test_a_repair_keeps_the_constants_and_their_weights_and_draws_a_fresh_crack():
    est, cycles, ys = fed("pf", upto=12)
    c = est.cloud
    lc, m, logw = c.log10_c.copy(), c.m.copy(), c.logw.copy()
    at = c.cycles + 100.0
    est.renew(at, "repair", CRACK)
    assert np.array_equal(c.log10_c, lc) and np.array_equal(c.m, m) and np.array_equal(c.logw, logw)
    # the fresh crack: its sample mean within 4 standard errors of the prior's
    assert abs(c.a.mean() - CRACK["mean"]) < 4 * CRACK["sd"] / np.sqrt(c.n)
    assert c.window.shape == (0, 3) and c.predicted is None
    state = est.state()
    assert state["life"] == 2 and state["life_start_cycles"] == at and state["cycles"] == at


def test_a_replace_draws_the_constants_from_the_prior_with_equal_weights():
    est, _, _ = fed("pf", upto=12, n=4000)
    narrowed = float(np.std(est.cloud.log10_c))
    est.renew(est.cycles, "replace", CRACK)
    c, prior = est.cloud, est.model_cfg.prior
    log10_c_prior, _ = prior.independent()
    assert np.all(c.logw == 0.0)
    assert abs(c.log10_c.mean() - log10_c_prior.mean) < 4 * log10_c_prior.sd / np.sqrt(c.n)
    assert abs(np.std(c.log10_c) - log10_c_prior.sd) < 0.05 * log10_c_prior.sd
    assert narrowed < 0.9 * log10_c_prior.sd  # the old life had learned: the replace forgot it


def test_a_new_life_takes_a_reading_at_its_start_and_refuses_one_before():
    est, cycles, ys = fed("pf")
    at = est.cycles + 50.0
    est.renew(at, "repair", CRACK)
    with pytest.raises(ValueError, match="before the renewal"):
        est.update(at - 1.0, 0.001)
    est.update(at, 0.00105)
    assert est.state()["updates"] == 9 and est.readings_in_life == 1
    with pytest.raises(ValueError, match="greater than"):
        est.update(at, 0.0011)


def test_a_renewal_before_the_last_reading_or_with_a_failed_crack_is_refused():
    est, _, _ = fed("pf")
    before = est.to_bytes()
    with pytest.raises(ValueError, match="before the last reading"):
        est.renew(est.cycles - 1.0, "repair", CRACK)
    with pytest.raises(ValueError, match="shorter than the critical crack"):
        est.renew(est.cycles, "repair", {"mean": 1.0, "sd": 0.0})
    with pytest.raises(ValueError, match="unknown renewal kind"):
        est.renew(est.cycles, "weld", CRACK)  # type: ignore[arg-type]
    assert est.to_bytes() == before


@pytest.mark.parametrize("method", METHODS)
def test_a_renewed_estimator_replays_and_restores_bit_for_bit(method):
    runs = []
    for _ in range(2):
        est, cycles, ys = fed(method)
        est.renew(cycles[0] - 1.0, "replace" if method == "resample_move" else "repair", CRACK)
        restored = Estimator.from_bytes(est.to_bytes())
        assert restored.state() == est.state()
        # the new life's readings: the old path's increments from a fresh 1 mm crack
        for c, y in zip(cycles[:4], ys[:4], strict=True):
            reading = CRACK["mean"] + (y - ys[0]) * 0.2
            est.update(c, reading)
            restored.update(c, reading)
        assert restored.to_bytes() == est.to_bytes()
        runs.append(est.to_bytes())
    assert runs[0] == runs[1]


def test_a_snapshot_from_before_lives_existed_reads_as_the_first_life():
    est, _, _ = fed("pf")
    meta, arrays = est.snapshot()
    del meta["life"]
    old = Estimator.from_snapshot(meta, arrays)
    assert old.life == 1 and old.readings_in_life == est.updates and old.state() == est.state()


def test_a_reconfiguration_keeps_its_place_a_later_reading_at_or_before_its_floor_is_refused():
    est, cycles, ys = fed("pf")
    last = est.cycles
    est.reconfigure(n_particles=500, after_cycles=last)
    restored = Estimator.from_bytes(est.to_bytes())
    for each in (est, restored):
        with pytest.raises(BeforeLifeRecord, match="reconfiguration"):
            each.update(last, 0.01)
    est.update(cycles[0], ys[0])
    assert est.updates == 9


def test_a_reading_before_a_renewal_is_a_life_record_refusal():
    est, _, _ = fed("pf")
    est.renew(est.cycles + 10.0, "repair", CRACK)
    with pytest.raises(BeforeLifeRecord, match="life 2"):
        est.update(est.cycles - 5.0, 0.001)
