"""Merging a fleet fit under a component's explicit fields (SPEC §6, app/services/fleet_priors.py)."""

from __future__ import annotations

import pytest

from app.estimation.config import ModelConfig
from app.estimation.estimator_config import EstimatorConfig
from app.estimation.fleet.member import component_defaults
from app.schemas.component_model import ModelIn
from app.services.errors import Invalid
from app.services.fleet_priors import merged_estimator, merged_model, plain_model
from tests.factories import plate_model

FIT = {"mean": [-9.8, 3.8], "cov": [[0.0064, -0.0029], [-0.0029, 0.0016]],
       "noise": {"measurement_noise_m": 1.2e-4, "process_noise": 0.08, "reference_cycles": 500.0,
                 "disturbance_scale": 0.2, "disturbance_memory_cycles": 300.0}}
DEFAULTS = component_defaults(FIT)


def fleet_model(**extra) -> ModelIn:
    body = plate_model()
    del body["measurement_noise_m"]
    body["prior"] = {"from_fleet": "f", "crack_m": {"mean": 0.01}}
    body.update(extra)
    return ModelIn.model_validate(body)


def test_the_fleet_fills_what_the_request_leaves_out():
    model = merged_model(fleet_model(), DEFAULTS, ["m"])
    assert isinstance(model, ModelConfig) and type(model) is ModelConfig
    assert model.prior.paris.mean == FIT["mean"] and model.prior.paris.cov == FIT["cov"]
    assert (model.measurement_noise_m, model.process_noise, model.reference_cycles) == (1.2e-4, 0.08, 500.0)
    assert model.prior.crack_m.mean == 0.01 and model.critical_crack_m == plate_model()["critical_crack_m"]


def test_explicit_model_fields_win():
    model = merged_model(fleet_model(process_noise=0.05, measurement_noise_m=3e-4), DEFAULTS, ["m"])
    assert model.process_noise == 0.05, "explicit, although equal to the engine's default"
    assert model.measurement_noise_m == 3e-4 and model.reference_cycles == 500.0


def test_explicit_estimator_fields_win_and_nested_ones_are_kept():
    explicit = EstimatorConfig.model_validate({"method": "pf_upi", "liu_west": "marginal", "em": {"forgetting": 0.9}})
    est = merged_estimator(explicit, DEFAULTS, ["e"])
    assert (est.disturbance_scale, est.disturbance_memory_cycles) == (0.2, 300.0)
    assert est.liu_west == "marginal" and est.method == "pf_upi" and est.em.forgetting == 0.9
    assert merged_estimator(EstimatorConfig(), DEFAULTS, ["e"]).liu_west == "joint"
    assert merged_estimator(EstimatorConfig(disturbance_scale=0.0), DEFAULTS, ["e"]).disturbance_scale == 0.0


def test_a_refused_merge_is_422_at_the_component_location():
    bad = component_defaults({**FIT, "noise": {**FIT["noise"], "disturbance_memory_cycles": -1.0}})
    with pytest.raises(Invalid) as info:
        merged_estimator(EstimatorConfig(), bad, ["body", "components", 2, "estimator"])
    assert info.value.errors[0]["loc"] == ["body", "components", 2, "estimator", "disturbance_memory_cycles"]


def test_a_model_without_a_fleet_is_the_engine_model_unchanged():
    body = plate_model()
    assert plain_model(ModelIn.model_validate(body), ["m"]) == ModelConfig.model_validate(body)
    assert plain_model(ModelIn.model_validate(body), ["m"]).model_dump(exclude_none=True) == \
        ModelConfig.model_validate(body).model_dump(exclude_none=True)
