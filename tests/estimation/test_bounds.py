"""The bounds of the inputs (app/estimation/bounds.py): what they refuse, what they keep, and that
the engine is safe everywhere inside them.

The property test draws component configurations across the whole allowed range, its edges
included (log-uniform between each bound, and the bounds themselves), and runs what the service
runs: creation, a reading, state, both RULs, a later reading, a snapshot round trip.  Nothing may
raise but the documented refusal of a reading (``ReadingRefused``), and no RuntimeWarning from the
engine may escape (the suite turns those into errors).
"""

from __future__ import annotations

import math
from typing import Any
from unittest.mock import patch

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from app.estimation import Estimator
from app.estimation import bounds as b
from app.estimation.config import ModelConfig
from app.estimation.estimator_config import EstimatorConfig
from app.estimation.guard import ReadingRefused
from app.estimation.rul import hitting as rul_hitting
from tests.factories import plate_model


def log_uniform(lo: float, hi: float) -> st.SearchStrategy[float]:
    """Values between two positive bounds, spread evenly in their logarithm, the bounds themselves often."""
    inner = st.floats(math.log10(lo), math.log10(hi)).map(lambda x: min(max(10.0**x, lo), hi))
    return st.one_of(st.sampled_from([lo, hi]), inner)


def zero_or(lo: float, hi: float) -> st.SearchStrategy[float]:
    return st.one_of(st.just(0.0), log_uniform(lo, hi))


def in_support(name: str) -> st.SearchStrategy[float]:
    lo, hi = b.PARAMETER_BOUNDS[name]
    return st.one_of(st.sampled_from([lo, hi]), st.floats(lo, hi))


@st.composite
def models(draw: st.DrawFn) -> dict[str, Any]:
    """A component model anywhere inside the bounds (the initial crack below the failure crack)."""
    kind = draw(st.sampled_from(["ct", "mt", "infinite_plate"]))
    model: dict[str, Any] = {"geometry": {"type": kind}}
    if kind == "infinite_plate":
        limit = 1.0
        model["load"] = {"delta_sigma_mpa": draw(log_uniform(b.MIN_STRESS_RANGE_MPA, b.MAX_STRESS_RANGE_MPA))}
    else:
        width = draw(log_uniform(b.MIN_LENGTH_M / 0.2, b.MAX_LENGTH_M))
        model["geometry"] |= {"width_m": width, "thickness_m": draw(log_uniform(b.MIN_LENGTH_M, b.MAX_LENGTH_M))}
        limit = 0.95 * width if kind == "ct" else 0.475 * width
        if kind == "mt" and draw(st.booleans()):
            model["load"] = {"delta_sigma_mpa": draw(log_uniform(b.MIN_STRESS_RANGE_MPA, b.MAX_STRESS_RANGE_MPA))}
        else:
            model["load"] = {"delta_p_n": draw(log_uniform(b.MIN_FORCE_RANGE_N, b.MAX_FORCE_RANGE_N))}
    a0 = draw(log_uniform(b.MIN_LENGTH_M, min(limit, b.MAX_LENGTH_M) * 0.9))
    if draw(st.booleans()):
        model["critical_crack_m"] = draw(log_uniform(min(a0 * 1.0001, b.MAX_LENGTH_M), b.MAX_LENGTH_M))
    else:
        model["fracture_toughness_mpa_sqrt_m"] = draw(log_uniform(b.MIN_TOUGHNESS_MPA_SQRT_M,
                                                                  b.MAX_TOUGHNESS_MPA_SQRT_M))
        model["stress_ratio"] = draw(st.sampled_from([0.0, 0.5, 0.99]))
    prior: dict[str, Any] = {"crack_m": {"mean": a0, "sd": draw(zero_or(b.MIN_LENGTH_M, b.MAX_LENGTH_M))}}
    if draw(st.booleans()):
        prior["log10_c"] = {"mean": draw(in_support("log10_c")), "sd": draw(zero_or(1e-6, b.MAX_PARIS_SD))}
        prior["m"] = {"mean": draw(in_support("m")), "sd": draw(zero_or(1e-6, b.MAX_PARIS_SD))}
    else:
        s0, s1 = draw(log_uniform(1e-6, b.MAX_PARIS_SD)), draw(log_uniform(1e-6, b.MAX_PARIS_SD))
        rho = draw(st.floats(-0.999, 0.999))
        prior["paris"] = {"mean": [draw(in_support("log10_c")), draw(in_support("m"))],
                          "cov": [[s0 * s0, rho * s0 * s1], [rho * s0 * s1, s1 * s1]]}
    model["prior"] = prior
    model["process_noise"] = draw(zero_or(1e-6, b.MAX_LOG_SD))
    model["reference_cycles"] = draw(log_uniform(b.MIN_REFERENCE_CYCLES, b.MAX_REFERENCE_CYCLES))
    model["measurement_noise_m"] = draw(log_uniform(b.MIN_NOISE_M, b.MAX_NOISE_M))
    model["likelihood"] = draw(st.sampled_from(["gaussian", "student_t"]))
    if draw(st.booleans()):
        model["rate_correction"] = {"knots_m": [a0, min(a0 * 3, b.MAX_LENGTH_M)],
                                    "values": [draw(st.floats(-10, 10)), draw(st.floats(-10, 10))]}
    return model


@st.composite
def estimators(draw: st.DrawFn) -> dict[str, Any]:
    est: dict[str, Any] = {
        "method": draw(st.sampled_from(["pf", "pf_mh", "pf_upi", "coupling_aware", "resample_move"])),
        "resampler": draw(st.sampled_from(["multinomial", "systematic", "stratified", "residual", "metropolis"])),
        "disturbance_scale": draw(zero_or(1e-6, b.MAX_LOG_SD)),
        "outliers": draw(st.sampled_from(["reject", "robust", "accept"])),
        "metropolis_rounds": draw(st.sampled_from([1, 32])),
        "em": {"learning_rate": draw(log_uniform(1e-6, b.MAX_LEARNING_RATE))},
        "woa": {"iterations": 2, "window": 2, "trigger_ess": draw(st.sampled_from([0.5, 1.0]))},
    }
    if draw(st.booleans()):
        est["disturbance_memory_cycles"] = draw(log_uniform(b.MIN_MEMORY_CYCLES, b.MAX_CYCLES))
    return est


def _finite_or_none(block: Any) -> None:
    """Every number of a JSON-able answer is finite (an undefined one is None)."""
    if isinstance(block, dict):
        for value in block.values():
            _finite_or_none(value)
    elif isinstance(block, list):
        for value in block:
            _finite_or_none(value)
    elif isinstance(block, float):
        assert math.isfinite(block), block


def _reading(est: Estimator, cycles: float, value: float, sigma_m: float | None, force: bool) -> None:
    try:
        est.update(cycles, value, sigma_m, force=force)
    except ReadingRefused:  # the documented refusal: the session is left as it was
        pass


@pytest.mark.slow  # property-based, over 3 s of CPU (6.5 s measured)
@settings(max_examples=150, deadline=None, derandomize=True, suppress_health_check=list(HealthCheck))
@given(model=models(), estimator=estimators(), gap=log_uniform(1.0, b.MAX_CYCLES / 2), growth=st.floats(0.0, 1.0),
       sigma_m=st.one_of(st.none(), log_uniform(b.MIN_NOISE_M, b.MAX_NOISE_M)), force=st.booleans(),
       horizon=log_uniform(1.0, b.MAX_CYCLES))
def test_the_engine_is_safe_everywhere_inside_the_bounds(model, estimator, gap, growth, sigma_m, force, horizon):
    try:
        cfg, est_cfg = ModelConfig.model_validate(model), EstimatorConfig.model_validate(estimator)
    except ValidationError:  # drawn inside the bounds, a rule across fields may still refuse it
        assume(False)
    est = Estimator.create(cfg, est_cfg, n_particles=40, seed=1)
    limit = est.model.upper_limit_m
    a0 = cfg.prior.crack_m.mean
    _reading(est, gap, a0 + growth * (limit - a0) * 0.5, sigma_m, force)
    _finite_or_none(est.state())
    assert np.all(np.isfinite(est.cloud.a)) and np.all((est.cloud.a >= 0) & (est.cloud.a <= limit))
    # few long steps: the regime of a far horizon, at a fraction of the simulation's cost
    with patch.object(rul_hitting, "MAX_STOCHASTIC_STEPS", 20):
        ruls = (est.rul(), est.rul(horizon_cycles=horizon, mode="stochastic"))
    for rul in ruls:
        _finite_or_none(rul)
        assert 0.0 <= rul["censored_fraction"] <= 1.0
    _reading(est, min(2 * gap, b.MAX_CYCLES), a0 + growth * (limit - a0) * 0.9, sigma_m, force)
    _finite_or_none(est.state())
    again = Estimator.from_bytes(est.to_bytes())
    assert again.state() == est.state()


# ------------------------------------------------------------------ what the bounds refuse
PLATE = plate_model()


def _refused_at(body: dict[str, Any], loc: tuple[str | int, ...]) -> str:
    with pytest.raises(ValidationError) as info:
        ModelConfig.model_validate(body)
    assert [e["loc"] for e in info.value.errors()] == [loc], info.value.errors()
    return info.value.errors()[0]["msg"]


@pytest.mark.parametrize("field, value", [
    (("prior", "m", "sd"), 1e308), (("prior", "log10_c", "sd"), b.MAX_PARIS_SD * 1.01),
    (("prior", "crack_m", "sd"), 11.0), (("load", "delta_sigma_mpa"), 1e308), (("load", "delta_sigma_mpa"), 1e-4),
    (("measurement_noise_m",), 1e308), (("measurement_noise_m",), 1e-10), (("process_noise",), 1e308),
    (("reference_cycles",), 0.5), (("critical_crack_m",), 1e-300), (("max_plausible_m",), 20.0),
])
def test_a_value_beyond_its_bound_is_refused_at_its_field(field, value):
    body = {**PLATE, "prior": {k: dict(v) for k, v in PLATE["prior"].items()}}
    target: dict[str, Any] = body
    for part in field[:-1]:
        target[part] = dict(target.get(part, {}))
        target = target[part]
    target[field[-1]] = value
    msg = _refused_at(body, field)
    assert "greater than" in msg or "less than" in msg


def test_a_ct_of_vanishing_size_is_refused_at_its_dimensions():
    body = {**PLATE, "geometry": {"type": "ct", "width_m": 1e-300, "thickness_m": 1e-300},
            "load": {"delta_p_n": 1000.0}}
    with pytest.raises(ValidationError) as info:
        ModelConfig.model_validate(body)
    assert {e["loc"] for e in info.value.errors()} == {("geometry", "width_m"), ("geometry", "thickness_m")}


@pytest.mark.parametrize("critical", [0.005, 0.01])
def test_a_critical_crack_not_longer_than_the_initial_crack_is_refused(critical):
    msg = _refused_at({**PLATE, "critical_crack_m": critical}, ("critical_crack_m",))
    assert "longer than the initial crack" in msg


def test_an_initial_crack_at_the_geometry_limit_is_refused():
    body = {**PLATE, "geometry": {"type": "ct", "width_m": 0.05, "thickness_m": 0.01}, "load": {"delta_p_n": 4000.0},
            "prior": {**PLATE["prior"], "crack_m": {"mean": 0.048, "sd": 0.0}}}
    assert "limit" in _refused_at(body, ("prior", "crack_m", "mean"))


def test_a_toughness_whose_critical_crack_is_the_initial_one_is_refused():
    """K_IC reached below the initial crack: born failed, refused at the toughness."""
    plate = {k: v for k, v in PLATE.items() if k != "critical_crack_m"}
    # K_max(a0 = 10 mm) = 75·√(π·0.01) ≈ 13.3 MPa·√m
    assert "not longer than the initial crack" in _refused_at(
        {**plate, "fracture_toughness_mpa_sqrt_m": 12.0}, ("fracture_toughness_mpa_sqrt_m",))
    ModelConfig.model_validate({**plate, "fracture_toughness_mpa_sqrt_m": 14.0})


@pytest.mark.parametrize("field, value", [
    (("measurement_noise_m",), "0.001"), (("measurement_noise_m",), True), (("process_noise",), "0.05"),
    (("prior", "m", "mean"), "4"), (("stress_ratio",), False),
])
def test_a_string_or_a_boolean_is_not_a_number(field, value):
    body = {**PLATE, "prior": {k: dict(v) for k, v in PLATE["prior"].items()}}
    target: dict[str, Any] = body
    for part in field[:-1]:
        target = target[part]
    target[field[-1]] = value
    _refused_at(body, field)


@pytest.mark.parametrize("field, value", [(("n_particles",), 100.0), (("n_particles",), "100"),
                                          (("metropolis_rounds",), True), (("woa", "iterations"), "5"),
                                          (("em", "learning_rate"), "0.05")])
def test_estimator_numbers_are_strict(field, value):
    body: dict[str, Any] = {"woa": {}, "em": {}}
    target = body
    for part in field[:-1]:
        target = target[part]
    target[field[-1]] = value
    with pytest.raises(ValidationError) as info:
        EstimatorConfig.model_validate(body)
    assert [e["loc"] for e in info.value.errors()] == [field]


def test_an_integer_is_a_number():
    cfg = ModelConfig.model_validate({**PLATE, "load": {"delta_sigma_mpa": 75}, "reference_cycles": 1000})
    assert cfg.load.delta_sigma_mpa == 75.0 and isinstance(cfg.reference_cycles, float)


# ------------------------------------------------------------------ what the bounds keep
def test_a_stored_configuration_beyond_a_bound_is_read_back_as_stored():
    """A configuration stored before a bound existed loads unchanged (its session and replays with it);
    only the bound is waived: types and the older rules still hold."""
    old = {**PLATE, "measurement_noise_m": 1e-12, "reference_cycles": 0.5, "critical_crack_m": 0.005}
    with pytest.raises(ValidationError):
        ModelConfig.model_validate(old)
    cfg = ModelConfig.model_validate(old, context=b.STORED)
    assert (cfg.measurement_noise_m, cfg.reference_cycles, cfg.critical_crack_m) == (1e-12, 0.5, 0.005)
    for broken in ({**old, "measurement_noise_m": -1.0}, {**old, "measurement_noise_m": "0.001"},
                   {**old, "measurement_noise_m": math.inf}):
        with pytest.raises(ValidationError):
            ModelConfig.model_validate(broken, context=b.STORED)


def test_a_stored_session_beyond_a_bound_restores_bit_for_bit():
    cfg = ModelConfig.model_validate({**PLATE, "measurement_noise_m": 2.0}, context=b.STORED)
    est = Estimator.create(cfg, {"method": "pf"}, n_particles=200, seed=3)
    est.update(100.0, 0.0102, sigma_m=0.001)
    again = Estimator.from_bytes(est.to_bytes())
    np.testing.assert_array_equal(again.cloud.a, est.cloud.a)
    assert again.state() == est.state()
