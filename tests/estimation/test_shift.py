"""Undeclared shifts (issue 39, app.estimation.shift): the opt-in ``estimator.shift``.

Paths from bench/undeclared_shifts.py (the plate, σ_v = 0.2 mm, a correct prior, read every 1/40
of the path's nominal life, the load stepping at 40 % of the constant-load life).  Seeds here are
not the bench's.
"""

from __future__ import annotations

import numpy as np
import pytest

from app.estimation import Estimator
from app.estimation.config import ModelConfig
from app.estimation.paris import ParisModel
from bench.undeclared_shifts import STEP_AT, model_dict, new_estimator, simulate

SEED = 77
N = 1000
#: a detection within this many readings after the step
K = 6
ON = {"shift": {}}  # the opt-in with its defaults (the jump mode)


@pytest.fixture(scope="module")
def plate() -> ParisModel:
    return ParisModel(ModelConfig.model_validate(model_dict()))


def _run(est: Estimator, path, upto: int | None = None) -> Estimator:
    for c, y in list(zip(path.cycles, path.measured, strict=True))[:upto]:
        est.update(float(c), float(y), force=True)
    return est


@pytest.mark.parametrize("i", [0, 1, 2])
def test_a_30_percent_step_is_detected_within_k_readings(plate, i):
    path = simulate(1, i, 1.3, plate, SEED)
    first = int(np.flatnonzero(path.cycles > STEP_AT)[0])
    est = new_estimator("coupling_aware", i, N, ON)
    _run(est, path, first + K)
    events = est.shift_events
    assert events, "no rate_shift event within K readings of the step"
    event = events[0]
    assert event["kind"] == "rate_shift" and event["direction"] == "up"
    assert path.cycles[first] <= event["cycles"] <= path.cycles[first + K - 1]
    assert event["ratio"] > 1.0 and event["ratio_interval"][0] <= event["ratio"] <= event["ratio_interval"][1]
    assert est.last_shift == events[-1] and est.state()["shift"]["last"] == events[-1]


@pytest.mark.xfail(strict=True, reason="known miss (docs/estimation.md 'Undeclared shifts'): the jump mode "
                   "places the change one gap late on 2 of these 3 paths, the gap holding the step having "
                   "only a quarter of its cycles at the new rate")
def test_the_event_places_the_change_between_the_readings_around_the_step(plate):
    for i in range(3):
        path = simulate(1, i, 1.3, plate, SEED)
        first = int(np.flatnonzero(path.cycles > STEP_AT)[0])
        event = _run(new_estimator("coupling_aware", i, N, ON), path, first + K).shift_events[0]
        lo, hi = event["change_between_cycles"]
        assert lo <= STEP_AT <= hi and hi - lo <= 4 * path.gap


@pytest.mark.parametrize("i", [0, 1, 2])
def test_no_event_on_a_constant_path(plate, i):
    path = simulate(0, i, 1.0, plate, SEED)
    est = _run(new_estimator("coupling_aware", i, N, ON), path)
    assert est.shift_events == [] and est.last_shift is None
    assert est.state()["shift"]["events"] == 0


@pytest.mark.parametrize("mode", ["jump", "cusum"])
def test_a_restored_session_continues_bit_for_bit_through_a_detection(plate, mode):
    path = simulate(1, 0, 1.3, plate, SEED)
    first = int(np.flatnonzero(path.cycles > STEP_AT)[0])
    settings = {"shift": {"mode": mode}}
    whole = _run(new_estimator("coupling_aware", 3, N, settings), path)
    assert whole.shift_events, "the path must hold a detection for this test to mean anything"
    for cut in (first - 2, whole_detection_index(whole, path)):
        part = _run(new_estimator("coupling_aware", 3, N, settings), path, cut)
        restored = Estimator.from_bytes(part.to_bytes())
        for c, y in list(zip(path.cycles, path.measured, strict=True))[cut:]:
            restored.update(float(c), float(y), force=True)
        assert restored.to_bytes() == whole.to_bytes()
        assert restored.shift_events == whole.shift_events
        assert restored.state() == whole.state()
        assert restored.rul() == whole.rul()


def whole_detection_index(est: Estimator, path) -> int:
    """The reading of the first detection: a cut there restores the detector right after it fired."""
    return int(np.flatnonzero(path.cycles == est.shift_events[0]["cycles"])[0]) + 1


@pytest.mark.parametrize("method", ["coupling_aware", "pf"])
def test_off_is_today_and_an_unfired_detector_changes_nothing(plate, method):
    """Off: no ``shift`` key in the state or the stored configuration, the same bits whether the field is
    absent or null.  A CUSUM that never fires (threshold 100) leaves the filter exactly as it is off."""
    path = simulate(0, 1, 1.0, plate, SEED)
    off = _run(new_estimator(method, 5, N, {}), path)
    null = _run(new_estimator(method, 5, N, {"shift": None}), path)
    quiet = _run(new_estimator(method, 5, N, {"shift": {"mode": "cusum", "threshold": 100.0}}), path)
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
    """After a +30 % step the opt-in's median RUL is nearer the truth than without it: the median error
    over twelve seeded paths, K readings after the step, at most half the error without it. Measured:
    0.05 against 0.29 here, 0.05 against 0.17 with AVX-512 off, where every path's resampling takes
    other turns (one path alone can go either way)."""
    errs: dict[str, list[float]] = {"off": [], "on": []}
    for i in range(12):
        path = simulate(1, i, 1.3, plate, SEED)
        cut = int(np.flatnonzero(path.cycles > STEP_AT)[0]) + K
        true_rul = path.eol - float(path.cycles[cut - 1])
        for name, settings in (("off", {}), ("on", ON)):
            est = _run(new_estimator("coupling_aware", i, N, settings), path, cut)
            errs[name].append(abs(est.rul()["rul_cycles"]["quantiles"]["0.5"] - true_rul) / true_rul)
    assert np.median(errs["on"]) < 0.5 * np.median(errs["off"]), errs
