"""The guards against bad readings (app.estimation.guard; docs/estimation.md "Bad readings")."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.estimation import Estimator
from app.estimation.config import ModelConfig
from app.estimation.guard import (
    DEGENERATE_ESS_FRACTION,
    GROWTH_UNCERTAINTY,
    REJUVENATION_FRACTION,
    ReadingRefused,
)
from app.estimation.paris import ParisModel
from tests.factories import plate_crack, plate_model

METHODS = ["pf", "pf_mh", "pf_upi", "coupling_aware", "resample_move"]
#: The README's rotor: a CT specimen, W = 0.05 m, so readings of 0.0475 m (0.95 W) or more are impossible.
ROTOR = {
    "geometry": {"type": "ct", "width_m": 0.05, "thickness_m": 0.01}, "load": {"delta_p_n": 4000.0},
    "critical_crack_m": 0.035, "measurement_noise_m": 0.0002,
    "prior": {"crack_m": {"mean": 0.012, "sd": 0.0005}, "log10_c": {"mean": -11.0, "sd": 0.3},
              "m": {"mean": 3.0, "sd": 0.2}},
}
READINGS = [(0, 0.0120), (4000, 0.0121), (8000, 0.0123)]


def rotor(method: str = "pf", seed: int = 3, n: int = 1000, **estimator) -> Estimator:
    est = Estimator.create(ROTOR, {"method": method, **estimator}, n_particles=n, seed=seed)
    for cycles, value in READINGS:
        est.update(cycles, value)
    return est


def predictive(est: Estimator, cycles: float) -> tuple[float, float]:
    """The predicted crack (mean, sd) a step to ``cycles`` computes, from a copy that applies a reading there."""
    twin = Estimator.from_bytes(est.to_bytes())
    twin.update(cycles, 0.0125, treatment="normal")
    pred = twin.state()["predicted_crack_m"]
    return pred["mean"], pred["sd"]


@pytest.mark.parametrize("method", METHODS)
def test_a_reading_in_millimetres_is_refused_and_changes_nothing(method):
    est = rotor(method)
    before = est.to_bytes()
    with pytest.raises(ReadingRefused) as refused:
        est.update(12000, 13.1)
    assert str(refused.value) == "13.1 m exceeds the specimen's 0.0475 m limit; values are in metres"
    assert refused.value.check.verdict == "impossible" and refused.value.check.limit_m == pytest.approx(0.0475)
    assert est.to_bytes() == before
    # even forced: the model cannot represent a crack beyond its geometry
    with pytest.raises(ReadingRefused):
        est.update(12000, 13.1, force=True)
    assert est.to_bytes() == before


def test_limits_of_the_plate_and_of_max_plausible():
    plate = Estimator.create(plate_model(), {"method": "pf"}, n_particles=100, seed=1)
    check = plate.check(100, 1.0)
    assert check.verdict == "impossible" and check.limit_m == 1.0
    assert "reaches the infinite plate's 1 m limit" in check.message
    capped = Estimator.create({**plate_model(), "max_plausible_m": 0.06}, {"method": "pf"}, n_particles=100, seed=1)
    check = capped.check(100, 0.07)
    assert check.verdict == "impossible" and check.limit_kind == "max_plausible_m"
    assert check.message == "0.07 m exceeds the component's max_plausible_m of 0.06 m limit; values are in metres"
    assert capped.check(100, 0.06).verdict != "impossible"  # the plausible maximum itself is allowed
    with pytest.raises(ValueError, match="greater than or equal to 0.000001"):
        ModelConfig.model_validate({**plate_model(), "max_plausible_m": 0})


@pytest.mark.parametrize("likelihood, factor", [("gaussian", 1.0), ("student_t", math.sqrt(2.0))])
def test_the_predictive_sd_adds_noise_growth_and_lag_to_the_predicted_crack(likelihood, factor):
    """s = √(sd_a² + sd_v² + (γ·Δ)² + ℓ²), each part computed here from the sessions' own summaries."""
    model = {**ROTOR, "likelihood": likelihood}
    est = Estimator.create(model, {"method": "coupling_aware"}, n_particles=800, seed=5)
    for cycles, value in READINGS:
        est.update(cycles, value)
    before = est.state()["crack_m"]["mean"]
    mean, sd = predictive(est, 12000)
    check = est.check(12000, 0.0126)
    growth, lag, noise = mean - before, abs(READINGS[-1][1] - before), factor * 0.0002
    assert check.predicted_mean_m == mean
    assert check.growth_m == pytest.approx(growth, rel=1e-12) and check.lag_m == pytest.approx(lag, rel=1e-12)
    assert check.predicted_sd_m == pytest.approx(
        math.sqrt(sd * sd + noise * noise + (GROWTH_UNCERTAINTY * growth) ** 2 + lag * lag), rel=1e-12)
    assert check.sigmas == pytest.approx(abs(0.0126 - mean) / check.predicted_sd_m, rel=1e-12)
    low, high = check.band_m
    assert low == pytest.approx(mean - 8 * check.predicted_sd_m)
    assert high == pytest.approx(mean + 8 * check.predicted_sd_m)
    # the first reading is checked against the prior: no growth and no lag yet
    first = Estimator.create(model, {"method": "pf"}, n_particles=400, seed=5).check(0, 0.0125)
    assert first.growth_m == 0.0 and first.lag_m == 0.0
    assert first.predicted_sd_m == pytest.approx(math.sqrt(first.crack_sd_m ** 2 + noise * noise), rel=1e-12)


@pytest.mark.parametrize("method", METHODS)
def test_check_leaves_the_session_and_its_random_stream_as_they_were(method):
    checked, plain = rotor(method), rotor(method)
    before = checked.to_bytes()
    for value in (0.0124, 0.02, 13.1):
        checked.check(12000, value)
    assert checked.to_bytes() == before
    checked.update(12000, 0.0125)
    plain.update(12000, 0.0125)
    assert checked.to_bytes() == plain.to_bytes()


@pytest.mark.parametrize("method", METHODS)
def test_a_reading_nine_predictive_sds_away(method):
    """Refused under reject (session unchanged), applied without collapse under robust, applied when forced."""
    est = rotor(method)
    mean, _ = predictive(est, 12000)
    sd = est.check(12000, mean).predicted_sd_m
    outlier = mean + 9.0 * sd
    assert est.check(12000, outlier).verdict == "outlier"
    before = est.to_bytes()
    with pytest.raises(ReadingRefused) as refused:
        est.update(12000, outlier)
    assert refused.value.check.sigmas == pytest.approx(9.0)
    assert "9 predictive sds" in str(refused.value) and "force" in str(refused.value)
    assert est.to_bytes() == before
    # a reading within the band passes and is applied as usual
    assert est.check(12000, mean + 7.0 * sd).verdict == "ok"

    robust = rotor(method, outliers="robust")
    assert robust.update(12000, outlier) == "robust"
    st = robust.state()
    assert not st["degenerate"] and st["ess"] > 0.2 * robust.n_particles
    assert st["crack_m"]["sd"] > 1e-5

    forced = rotor(method)
    assert forced.update(12000, outlier, force=True) == "forced"
    assert forced.updates == 4

    accepted = rotor(method, outliers="accept")
    assert accepted.update(12000, outlier) == "normal"


def test_outlier_sigma_is_configurable():
    est = rotor("pf", outlier_sigma=3.0)
    mean, _ = predictive(est, 12000)
    sd = est.check(12000, mean).predicted_sd_m
    with pytest.raises(ReadingRefused, match="within 3 sds"):
        est.update(12000, mean + 4.0 * sd)
    assert est.update(12000, mean + 2.0 * sd) == "normal"


@pytest.mark.parametrize("method", METHODS)
def test_a_degenerate_update_is_flagged_and_the_cloud_rejuvenated(method):
    est = rotor(method, outliers="accept", n=2000)
    est.update(12000, 0.030)  # 17 mm above the prediction: every particle but one is implausible
    st = est.state()
    assert st["degenerate"] is True
    c = est.cloud
    # the cloud is spread again: the crack by σ_v, each parameter by a tenth of its prior sd
    assert np.std(c.a) == pytest.approx(0.0002, rel=0.15)
    assert np.std(c.log10_c) >= 0.5 * REJUVENATION_FRACTION * 0.3
    assert np.std(c.m) >= 0.5 * REJUVENATION_FRACTION * 0.2
    # later readings are learned from: one where the cloud now expects the crack is a healthy update
    expected = est.check(16000, 0.03).predicted_mean_m
    est.update(16000, expected)
    assert est.state()["degenerate"] is False and est.cloud.ess > 0.2 * est.n_particles
    # readings still far above the cloud keep it degenerate, but each one moves it up
    means = []
    for cycles in (20000, 24000, 28000):
        est.update(cycles, 0.030)
        means.append(est.state()["crack_m"]["mean"])
    assert est.state()["degenerate"] is True and means[0] < means[1] < means[2]
    # the flag survives a snapshot
    assert Estimator.from_bytes(est.to_bytes()).state()["degenerate"] == est.state()["degenerate"]


def test_a_healthy_run_is_never_degenerate():
    est = Estimator.create(plate_model(), {"method": "pf"}, n_particles=2000, seed=11)
    rng = np.random.default_rng(4)
    for k in range(1, 16):
        est.update(100.0 * k, plate_crack(100.0 * k) + 0.001 * rng.standard_normal())
        assert est.state()["degenerate"] is False
        assert est.cloud.ess >= DEGENERATE_ESS_FRACTION * est.n_particles


@pytest.mark.parametrize("method", METHODS)
def test_a_replay_with_the_stored_treatments_is_bit_identical(method):
    live = rotor(method, outliers="robust")
    mean, _ = predictive(live, 12000)
    sd = live.check(12000, mean).predicted_sd_m
    treatments = [("normal", c, v) for c, v in READINGS]
    treatments.append((live.update(12000, mean + 12 * sd), 12000, mean + 12 * sd))
    treatments.append((live.update(16000, 0.0140, force=True), 16000, 0.0140))
    assert [t for t, _, _ in treatments[-2:]] == ["robust", "forced"]
    again = Estimator.create(ROTOR, {"method": method, "outliers": "robust"}, n_particles=1000, seed=3)
    for treatment, cycles, value in treatments:
        assert again.update(cycles, value, treatment=treatment) == treatment
    assert again.to_bytes() == live.to_bytes()
    with pytest.raises(ValueError, match="unknown treatment"):
        again.update(20000, 0.015, treatment="maybe")


def test_the_filters_prediction_is_calibrated_and_the_guard_refuses_none_of_the_models_own_data():
    """On 30 simulated paths × 15 readings from the model itself: the filter's own predictive
    distribution (sd_a and sd_v only) covers about 90 % at ±1.645 sds, the guard's wider band never
    refuses, and its s is never below the filter's own.  Tolerance: 450 readings, binomial sd of
    the fraction 1.4 points; the readings of one path are dependent, so the band is [0.84, 0.96]."""
    cfg = plate_model(measurement_noise_m=0.001)
    model = ParisModel(ModelConfig.model_validate(cfg))
    own, guard = [], []
    for s in range(30):
        rng = np.random.default_rng(700 + s)
        a = np.array([0.01])
        est = Estimator.create(cfg, {"method": "pf"}, n_particles=2000, seed=s)
        for k in range(1, 16):
            a, _ = model.transition(a, math.log10(1.5e-10), 3.8, 0.0, 100.0, rng)
            y = float(a[0] + 0.001 * rng.standard_normal())
            check = est.check(100.0 * k, y)
            dev = abs(y - check.predicted_mean_m)
            own.append(dev / math.hypot(check.crack_sd_m, check.noise_sd_m))
            guard.append(check.sigmas)
            est.update(100.0 * k, y)
    own, guard = np.array(own), np.array(guard)
    assert 0.84 <= float(np.mean(own <= 1.645)) <= 0.96, np.mean(own <= 1.645)
    assert np.all(guard <= own + 1e-12)
    assert guard.max() < 8.0
