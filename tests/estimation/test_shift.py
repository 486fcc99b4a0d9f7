"""Undeclared shifts (issue 39, app.estimation.shift): the opt-in ``estimator.shift``.

Paths from bench/undeclared_shifts.py (the plate, σ_v = 0.2 mm, a correct prior, read every 1/40 of the
path's own nominal life from a seeded phase, the load stepping at 45 % of that life).  Seeds here are not
the bench's, nor the ones the event rule was tuned on.
"""

from __future__ import annotations

import numpy as np
import pytest

from app.estimation import Estimator
from app.estimation.config import ModelConfig
from app.estimation.defaults import NEW_COMPONENT_LIU_WEST_DELTA
from app.estimation.filter import ParticleCloud
from app.estimation.paris import ParisModel
from app.estimation.shift import ShiftTracker
from bench import datasets
from bench.undeclared_shifts import SCENARIOS, model_dict, new_estimator, simulate

SEED = 77
N = 1000
#: a detection within this many readings after the step (the first reading after it counts 1)
K = 6
ON = {"shift": {}}  # the option as a new component gets it (the gated jumps and the event rule)
OFF = {"shift": None}  # a new component's option turned off
UP, DOWN, CONSTANT = 2, 5, 0  # "+30 % at 45%", "−30 % at 45%", "constant" in SCENARIOS


@pytest.fixture(scope="module")
def plate() -> ParisModel:
    return ParisModel(ModelConfig.model_validate(model_dict()))


def _path(plate, scenario: int, i: int):
    return simulate(SCENARIOS[scenario], scenario, i, plate, SEED)


def _run(est: Estimator, path, upto: int | None = None) -> Estimator:
    for c, y in list(zip(path.cycles, path.measured, strict=True))[:upto]:
        est.update(float(c), float(y), force=True)
    return est


@pytest.mark.parametrize("i", [1, 2, 3])
def test_a_30_percent_fall_is_detected_within_k_readings_between_the_readings_around_it(plate, i):
    """The event comes within K readings of the step, says which way the rate went and by how much, and its
    change interval holds the step's cycle: it begins at or before the reading before the step and ends at or
    after the one after it (the readings around the step).  (Path 0 is the one fall of the twelve below that
    is not reported.)"""
    path = _path(plate, DOWN, i)
    first = path.first_after
    est = _run(new_estimator("coupling_aware", i, N, ON), path, first + K)
    events = est.shift_events
    assert events, "no rate_shift event within K readings of the step"
    event = events[0]
    assert event["kind"] == "rate_shift" and event["direction"] == "down"
    assert path.cycles[first] <= event["cycles"] <= path.cycles[first + K - 1]
    lo, hi = event["change_between_cycles"]
    assert lo <= path.cycles[first - 1] and hi >= path.cycles[first]
    assert event["ratio_interval"][0] <= event["ratio"] <= event["ratio_interval"][1] < 1.0
    assert est.last_shift == events[-1] and est.state()["shift"]["last"] == events[-1]


def test_most_falls_are_reported_within_k_readings(plate):
    """Over 12 seeded paths at least 9 falls reported within K readings, every one downwards (measured here:
    11 of 12, after 3–5 readings)."""
    delays = []
    for i in range(12):
        path = _path(plate, DOWN, i)
        events = _run(new_estimator("coupling_aware", i, N, ON), path, path.first_after + K).shift_events
        if events:
            assert events[0]["direction"] == "down" and events[0]["ratio"] < 0.5
            delays.append(int(np.flatnonzero(path.cycles == events[0]["cycles"])[0]) - path.first_after + 1)
    assert len(delays) >= 9, delays


def test_a_30_percent_rise_is_reported_on_most_paths(plate):
    """A rise is reported later than a fall: part of it goes into the Paris constants (the marginal Liu–West
    kernel), so the level and the disturbance often settle near ×2 rather than ×2.7, against δ = 0.7 (×2.0),
    and the level may jump only once the gate's CUSUM has seen the rise.  Over 12 seeded paths: at least 2
    reported within K readings and 6 within 3K (measured here: 3 and 7), every one upwards with a ratio
    above 2."""
    delays = []
    for i in range(12):
        path = _path(plate, UP, i)
        events = _run(new_estimator("coupling_aware", i, N, ON), path, path.first_after + 3 * K).shift_events
        if events:
            assert events[0]["direction"] == "up" and events[0]["ratio"] > 2.0
            delays.append(int(np.flatnonzero(path.cycles == events[0]["cycles"])[0]) - path.first_after + 1)
    assert sum(d <= K for d in delays) >= 2 and len(delays) >= 6, delays


def test_the_change_interval_holds_the_step_and_is_a_few_gaps_wide(plate):
    """Over 24 seeded paths (12 rises, 12 falls, each tracked to 12 readings after the step): the first event's
    change interval holds the step on at least 90 % of the paths with an event (a 5–95 % interval of the jump
    gaps widened by a reading either side, starting no later than the gate's CUSUM last stood at 0: every one
    held here) and its median width is at most 10 gaps (measured here: 5 for falls, 9 for rises)."""
    held, widths = 0, []
    for scenario in (UP, DOWN):
        for i in range(12):
            path = _path(plate, scenario, i)
            events = _run(new_estimator("coupling_aware", i, N, ON), path, path.first_after + 12).shift_events
            if not events:
                continue
            lo, hi = events[0]["change_between_cycles"]
            held += lo <= path.change_at <= hi
            widths.append((hi - lo) / path.gap)
    assert len(widths) >= 15 and held >= 0.9 * len(widths), (held, widths)
    assert np.median(widths) <= 10.0, widths


@pytest.mark.parametrize("method", ["coupling_aware", "pf"])
@pytest.mark.parametrize("i", [0, 1, 2])
def test_no_event_on_a_constant_path(plate, method, i):
    path = _path(plate, CONSTANT, i)
    est = _run(new_estimator(method, i, N, ON), path)
    assert est.shift_events == [] and est.last_shift is None
    assert est.state()["shift"]["events"] == 0


@pytest.mark.skipif(not datasets.VIRKLER_CSV.is_file(), reason="the Virkler data (../shared/data) are absent")
def test_no_event_on_a_virkler_panel():
    """A real constant-amplitude life (Virkler panel 1, every 4th reading, the bench's leave-one-out prior)."""
    from bench.fleet_loo import independent_configs
    from bench.real_data import VIRKLER_SIGMA_V

    specs = datasets.virkler()
    prior = datasets.loo_priors([datasets.paris_fit(s, datasets.VIRKLER_MODEL) for s in specs])[0]
    spec = specs[0]
    model, est_cfg = independent_configs(datasets.VIRKLER_MODEL, float(spec.crack_m[0]), prior, VIRKLER_SIGMA_V,
                                         "coupling_aware")
    est = Estimator.create(model, est_cfg | ON, n_particles=N, seed=0)
    for c, y in zip(spec.cycles[::4], spec.crack_m[::4], strict=True):
        est.update(float(c), float(y), force=True)
    assert est.shift_events == []


@pytest.mark.parametrize("mode", ["jump", "cusum"])
def test_a_restored_session_continues_bit_for_bit_through_a_detection(plate, mode):
    # a fall with a rule eager enough to report it on every CPU's kernels: the rule moves no particle
    # (test_the_event_rule_moves_no_particle), and a restore through a detection is what is tested
    path = _path(plate, DOWN, 0)
    first = path.first_after
    rule = {"detect_log_ratio": 0.4} if mode == "cusum" else {"detect_log_ratio": 0.4, "detect_readings": 1}
    settings = {"shift": {"mode": mode} | rule}
    whole = _run(new_estimator("coupling_aware", 4, N, settings), path)
    assert whole.shift_events, "the path must hold a detection for this test to mean anything"
    detected = int(np.flatnonzero(path.cycles == whole.shift_events[0]["cycles"])[0])
    # before the step, right after the detection (the rule settling) and after it has settled
    for cut in (first - 2, detected + 1, detected + 8):
        part = _run(new_estimator("coupling_aware", 4, N, settings), path, cut)
        restored = Estimator.from_bytes(part.to_bytes())
        for c, y in list(zip(path.cycles, path.measured, strict=True))[cut:]:
            restored.update(float(c), float(y), force=True)
        assert restored.to_bytes() == whole.to_bytes()
        assert restored.shift_events == whole.shift_events
        assert restored.state() == whole.state()
        assert restored.rul() == whole.rul()


def test_the_event_rule_moves_no_particle(plate):
    """The rule decides what is reported, never the filter: two rules, the same cloud, bit for bit."""
    path = _path(plate, UP, 1)
    eager = {"shift": {"detect_log_ratio": 0.3, "detect_probability": 0.5, "detect_readings": 1, "settle_readings": 0}}
    a = _run(new_estimator("coupling_aware", 1, N, ON), path)
    b = _run(new_estimator("coupling_aware", 1, N, eager), path)
    assert b.shift_events and a.shift_events and b.shift_events[0]["cycles"] < a.shift_events[0]["cycles"]
    for key in ("a", "log10_c", "m", "logw"):
        np.testing.assert_array_equal(getattr(a.cloud, key), getattr(b.cloud, key))
    for key, arr in a.cloud.extras.items():
        np.testing.assert_array_equal(arr, b.cloud.extras[key])
    assert a.rul() == b.rul()


def _tracker(rule: dict) -> tuple[ShiftTracker, ParticleCloud]:
    """The jump-mode tracker of a small ``pf`` session, its cloud's level posterior then set by hand at every
    reading (:func:`_feed`; no filter runs)."""
    est = Estimator.create(model_dict(), {"method": "pf", "shift": rule}, n_particles=10, seed=0)
    tracker = est.method.shift
    assert tracker is not None
    est.cloud.predicted = (0.01, 0.001)
    return tracker, est.cloud


def _feed(tracker: ShiftTracker, cloud: ParticleCloud, rows: list[list[float]]) -> list[dict]:
    w = np.full(cloud.n, 1.0 / cloud.n)
    for k, row in enumerate(rows):
        cloud.extras["shift"] = np.resize(np.asarray(row, dtype=float), cloud.n)
        tracker.before_predict(0.0)
        tracker.after_update(100.0 * (k + 1), 0.01, 0.0002, False, w)
    return tracker.event_dicts()


def test_an_overshoot_corrected_within_the_settling_readings_is_not_a_second_event():
    """A rise to e^1.5, corrected to e^0.8 two readings later: without settling the correction is an opposite
    event; with it the reference follows the posterior (ends at 0.8) and the next change is measured from there."""
    rows = [[0.0]] * 3 + [[1.5]] * 3 + [[0.8]] * 6 + [[0.0]] * 3
    rule = {"detect_log_ratio": 0.6, "detect_probability": 0.8, "detect_readings": 2}
    t0, c0 = _tracker(rule | {"settle_readings": 0})
    eager = _feed(t0, c0, rows)
    assert [e["direction"] for e in eager] == ["up", "down", "down"]
    t6, c6 = _tracker(rule | {"settle_readings": 6})
    settled = _feed(t6, c6, rows)
    assert [e["direction"] for e in settled] == ["up", "down"]
    assert settled[0]["cycles"] == 500.0 and settled[0]["ratio"] == pytest.approx(np.exp(1.5))
    # the second event is the fall from the settled 0.8 to 0, not the overshoot's correction
    assert settled[1]["cycles"] == 1400.0 and settled[1]["ratio"] == pytest.approx(np.exp(-0.8))
    assert t6.level_summary(np.full(c6.n, 0.1))["reference_log_ratio"] == pytest.approx(0.0)


def test_one_reading_past_the_probability_is_not_an_event():
    """The condition has to hold on ``detect_readings`` consecutive readings: an isolated excursion is ignored."""
    rows = [[0.0]] * 3 + [[1.0]] + [[0.0]] * 3 + [[1.0]] * 2
    t, c = _tracker({"detect_readings": 2})
    events = _feed(t, c, rows)
    assert [e["cycles"] for e in events] == [900.0]


@pytest.mark.parametrize("method", ["coupling_aware", "pf"])
def test_off_is_today_and_an_unfired_detector_changes_nothing(plate, method):
    """Off: no ``shift`` key in the state or the stored configuration, the same bits whether the field is
    absent or null.  A CUSUM that never fires (threshold 100) leaves the filter exactly as it is off."""
    path = _path(plate, CONSTANT, 1)
    off = _run(Estimator.create(model_dict(), {"method": method}, n_particles=N, seed=5), path)
    null = _run(Estimator.create(model_dict(), {"method": method, "shift": None}, n_particles=N, seed=5), path)
    quiet = _run(Estimator.create(model_dict(), {"method": method, "shift": {"mode": "cusum", "threshold": 100.0}},
                                  n_particles=N, seed=5), path)
    assert "shift" not in off.state() and "shift" not in off.snapshot()[0]["estimator"]
    assert off.to_bytes() == null.to_bytes()
    assert quiet.shift_events == []
    for key in ("a", "log10_c", "m", "logw"):
        np.testing.assert_array_equal(getattr(quiet.cloud, key), getattr(off.cloud, key))
    state = quiet.state()
    state.pop("shift")
    assert state == off.state()
    assert quiet.rul() == off.rul()


def test_the_level_is_held_in_the_rul_and_helps_after_a_step(plate):
    """After a +30 % step a new component's median RUL is nearer the truth than with the option off: the
    median error over twelve seeded paths, 2K readings after the step, below 0.7 times the error without it
    (measured: 5.1 % against 15.6 %, and 5.5 % against 10.3 % with the SIMD kernels of a CPU without AVX-512;
    one path alone can go either way; the bench measures it on 24 paths per scenario), and more of its 90 %
    intervals hold the truth."""
    errs: dict[str, list[float]] = {"off": [], "on": []}
    held = {"off": 0, "on": 0}
    for i in range(12):
        path = _path(plate, UP, i)
        cut = path.first_after + 2 * K
        true_rul = path.eol - float(path.cycles[cut - 1])
        for name, settings in (("off", OFF), ("on", ON)):
            est = _run(new_estimator("coupling_aware", i, N, settings), path, cut)
            q = est.rul((0.05, 0.5, 0.95))["rul_cycles"]["quantiles"]
            errs[name].append(abs(q["0.5"] - true_rul) / true_rul)
            held[name] += q["0.05"] <= true_rul <= q["0.95"]
    assert np.median(errs["on"]) < 0.7 * np.median(errs["off"]), errs
    assert held["on"] > held["off"], held


def test_a_closed_gate_leaves_the_filter_as_it_is_off(plate):
    """Until the gate first opens no particle's level moves and no random number is drawn for it: with a gate
    that never opens the cloud is the option-off one bit for bit, while the event rule still reads it."""
    path = _path(plate, UP, 1)
    cut = path.first_after + 2  # a gate of 100 does not open on the readings before a step and just after it
    # off with the kernel discount an option-on component gets (defaults version 3), so only the option differs
    same_kernel = OFF | {"liu_west_delta": NEW_COMPONENT_LIU_WEST_DELTA}
    off = _run(new_estimator("coupling_aware", 1, N, same_kernel), path, cut)
    closed = _run(new_estimator("coupling_aware", 1, N, {"shift": {"jump_gate": 100.0}}), path, cut)
    assert closed.method.shift is not None and not closed.method.shift.active()  # it never opened
    opens = _run(new_estimator("coupling_aware", 1, N, ON), path)
    for key in ("a", "log10_c", "m", "logw"):
        np.testing.assert_array_equal(getattr(closed.cloud, key), getattr(off.cloud, key))
    assert not closed.cloud.extras["shift"].any() and "shift" in closed.state()
    assert closed.rul() == off.rul()
    assert opens.cloud.extras["shift"].any()  # the default gate opened on this step, and the levels jumped


def test_a_detector_state_stored_before_the_gate_restores_with_the_gate_closed(plate):
    """A snapshot of the ungated jump mode held one value fewer (no gate): it restores, the gate closed."""
    path = _path(plate, UP, 1)
    est = _run(new_estimator("coupling_aware", 1, N, {"shift": {"jump_gate": None}}), path, 10)
    tracker = est.method.shift
    assert tracker is not None
    arrays = tracker.state_arrays()
    arrays["shift"] = arrays["shift"][:-1]
    tracker.gate = 1.0
    tracker.load_state_arrays(arrays)
    assert tracker.gate == 0.0 and tracker.active()
    arrays["shift"] = arrays["shift"][:-1]
    with pytest.raises(ValueError, match="wrong shape"):
        tracker.load_state_arrays(arrays)


def test_a_renewal_starts_the_level_and_the_detector_again_and_keeps_the_events(plate):
    """A repair (SPEC §8.2) keeps the constants, not a level learnt on the old crack's path: every level,
    the gate and the detector's sums are back at 0, the events found so far stay, and the renewed session
    restores and continues bit for bit."""
    path = _path(plate, DOWN, 1)
    est = _run(new_estimator("coupling_aware", 1, N, ON), path)
    tracker = est.method.shift
    assert tracker is not None and est.shift_events and est.cloud.extras["shift"].any()
    events = est.shift_events
    est.renew(float(path.cycles[-1]), "repair", {"mean": 0.01, "sd": 0.0002})
    assert not est.cloud.extras["shift"].any() and tracker.gate == 0.0 and not tracker.active()
    assert not tracker.sums.any() and est.shift_events == events
    restored = Estimator.from_bytes(est.to_bytes())
    later = float(path.cycles[-1])
    for c, y in zip(path.cycles[:10], path.measured[:10], strict=True):
        for e in (est, restored):
            e.update(later + float(c), float(y), force=True)
    assert restored.to_bytes() == est.to_bytes()
