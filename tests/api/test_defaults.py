"""Defaults resolved at creation: a component stores every setting, so a later default reaches new
components only (docs/estimation.md, "Defaults by version")."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from pydantic import BaseModel

from app.estimation.config import ModelConfig
from app.estimation.defaults import (
    DEFAULTS_VERSION,
    NEW_COMPONENT_LIU_WEST_DELTA,
    NEW_COMPONENT_SHIFT,
    new_component_estimator,
    resolved_estimator,
)
from app.estimation.estimator_config import EstimatorConfig, ShiftConfig
from app.schemas.assets import AssetCreate, ComponentCreate
from app.schemas.component_model import ModelIn
from tests.factories import asset_body, plate_measurements


def _asset(client, body) -> str:
    r = client.post("/v1/assets", json=body)
    assert r.status_code == 201, r.text
    return r.json()["id"]


def _component(client, aid) -> dict:
    return client.get(f"/v1/assets/{aid}").json()["components"][0]


def test_every_default_appears_resolved_in_the_asset_read(client):
    aid = _asset(client, asset_body(method="coupling_aware"))
    comp = _component(client, aid)
    assert comp["defaults_version"] == DEFAULTS_VERSION
    # the particle count is the one asked for; the scale, not asked for, is the component's own field
    assert set(comp["estimator"]) == set(EstimatorConfig.model_fields) - {"disturbance_scale"}
    assert set(comp["estimator"]["em"]) == set(EstimatorConfig.model_fields["em"].annotation.model_fields)
    assert comp["estimator"]["n_particles"] == comp["n_particles"] == 400 and comp["disturbance_scale"] == 0.1
    assert comp["estimator"]["disturbance_memory_cycles"] == 10 * comp["model"]["reference_cycles"]
    assert comp["estimator"]["em"]["prior_scale"] is None  # a null is a setting too: the EM's prior at σ_u
    for key in ("stress_ratio", "process_noise", "reference_cycles", "likelihood"):
        assert comp["model"][key] == ModelConfig.model_fields[key].default
    assert comp["model"]["max_plausible_m"] is None and comp["model"]["rate_correction"] is None
    assert comp["model"]["prior"]["paris"] is None
    # version 2: the undeclared-shift option, every setting of it, the gate of a new component
    shift = comp["estimator"]["shift"]
    assert set(shift) == set(ShiftConfig.model_fields)
    assert shift == ShiftConfig(**NEW_COMPONENT_SHIFT).model_dump(mode="json")
    assert shift["jump_gate"] == 1.0 and shift["jump_probability"] == 0.1 and shift["mode"] == "jump"
    # version 3: the kernel's discount of the default method with independent priors
    assert comp["estimator"]["liu_west_delta"] == NEW_COMPONENT_LIU_WEST_DELTA == 0.995


@pytest.mark.parametrize(("method", "given", "joint_prior", "expected"), [
    ("coupling_aware", {}, False, 0.995),  # version 3's creation default
    ("coupling_aware", {"liu_west_delta": 0.97}, False, 0.97),  # what the request gives is kept
    ("coupling_aware", {"shift": {"mode": "cusum"}}, False, 0.995),  # any shift option takes up the steps
    ("coupling_aware", {"shift": None}, False, 0.98),  # without the option the kernel follows a step
    ("coupling_aware", {}, True, 0.98),  # a fleet member (a joint prior) keeps the engine's
    ("pf", {}, False, 0.98),  # the other methods keep the engine's
    ("pf", {"shift": {}}, False, 0.98),
    ("pf_upi", {}, False, 0.98),
])
def test_the_kernel_discount_of_a_new_component(method, given, joint_prior, expected):
    body = asset_body(method=method)["components"][0]
    model = dict(body["model"])
    if joint_prior:
        model["prior"] = {"crack_m": model["prior"]["crack_m"],
                          "paris": {"mean": [-10.0, 4.0], "cov": [[0.04, -0.0018], [-0.0018, 0.0001]]}}
    cfg = new_component_estimator(EstimatorConfig.model_validate({"method": method, **given}),
                                  ModelConfig.model_validate(model))
    assert cfg.liu_west_delta == expected
    assert EstimatorConfig().liu_west_delta == 0.98  # the engine's own default does not move


@pytest.mark.parametrize(("method", "shift", "expected"), [
    ("coupling_aware", None, None),  # an explicit null keeps the option off
    ("pf", "unset", None),  # the option is a creation default of the default method only
    ("pf", {}, {"jump_gate": 1.0, "jump_probability": 0.1}),  # asked for: the gated jumps of a new component
    ("coupling_aware", {"jump_probability": 0.03}, {"jump_gate": 1.0, "jump_probability": 0.03}),
    ("coupling_aware", {"jump_gate": None}, {"jump_gate": None, "jump_probability": 0.1}),  # no gate, asked for
    ("coupling_aware", {"mode": "cusum"}, {"jump_gate": None, "jump_probability": 0.02}),  # the gate is the jump mode's
])
def test_the_shift_option_of_a_new_component(client, method, shift, expected):
    body = asset_body(method=method)
    if shift != "unset":
        body["components"][0]["estimator"]["shift"] = shift
    comp = _component(client, _asset(client, body))
    if expected is None:
        assert "shift" not in comp["estimator"]
        return
    for key, value in expected.items():
        assert comp["estimator"]["shift"][key] == value


def test_a_shift_stored_before_the_gate_existed_keeps_its_ungated_jumps():
    """A version-1 component stored its shift without ``jump_gate``: the engine reads it as no gate
    (the jumps at every reading it had), not as a new component's gate."""
    stored = {"mode": "jump", "detect_log_ratio": 0.7, "detect_probability": 0.8, "detect_readings": 2,
              "settle_readings": 6, "threshold": 8.0, "jump_fraction": 0.5, "jump_sd": 1.0, "jump_probability": 0.02}
    cfg = EstimatorConfig.model_validate({"method": "coupling_aware", "shift": stored})
    assert cfg.shift is not None and cfg.shift.jump_gate is None and cfg.shift.jump_probability == 0.02


def _set_defaults(changes: dict[type[BaseModel], dict[str, object]]) -> None:
    for cls, fields in changes.items():
        for name, value in fields.items():
            cls.model_fields[name].default = value
    for cls in (*changes, ModelIn, ComponentCreate, AssetCreate):
        cls.model_rebuild(force=True)


@pytest.fixture
def changed_defaults() -> Iterator[None]:
    """The engine's defaults moved (as a later release might): the disturbance memory, the ESS
    threshold and the process noise; put back afterwards."""
    changes = {EstimatorConfig: {"disturbance_memory_cycles": 4000.0, "ess_threshold": 0.9},
               ModelConfig: {"process_noise": 0.2}, ModelIn: {"process_noise": 0.2}}
    before = {cls: {name: cls.model_fields[name].default for name in fields} for cls, fields in changes.items()}
    _set_defaults(changes)
    try:
        yield
    finally:
        _set_defaults(before)


@pytest.mark.parametrize("method", ["pf_upi", "coupling_aware"])
def test_a_component_stored_before_a_default_changes_replays_bit_for_bit_after_it(client, method, request):
    body = asset_body(method=method)
    body["components"][0]["estimator"]["disturbance_memory_cycles"] = None  # the random walk, explicitly
    aid = _asset(client, body)
    r = client.post(f"/v1/assets/{aid}/measurements", json={"measurements": plate_measurements(8)})
    assert r.status_code == 200, r.text
    before = client.get(f"/v1/assets/{aid}/state").json()
    request.getfixturevalue("changed_defaults")
    assert EstimatorConfig().ess_threshold == 0.9  # the change holds
    replayed = client.post(f"/v1/assets/{aid}/replay")
    assert replayed.status_code == 200, replayed.text
    assert replayed.json() == before
    assert _component(client, aid)["estimator"]["ess_threshold"] == 0.5
    # what a component created now stores (the app's request validators were built before the change)
    stored = resolved_estimator(EstimatorConfig.model_validate({"method": method}))
    assert stored["ess_threshold"] == 0.9 and stored["disturbance_memory_cycles"] == 4000.0


def test_a_component_keeps_its_kernel_discount_when_the_creation_default_moves(client, monkeypatch):
    """Version 3's change is a creation default (the discount of a new coupling_aware component): moving
    it, and the engine's field default with it, leaves a stored component's replay bit for bit."""
    import app.estimation.defaults as defaults

    aid = _asset(client, asset_body(method="coupling_aware"))
    r = client.post(f"/v1/assets/{aid}/measurements", json={"measurements": plate_measurements(8)})
    assert r.status_code == 200, r.text
    before = client.get(f"/v1/assets/{aid}/state").json()
    engine_default = EstimatorConfig.model_fields["liu_west_delta"].default
    monkeypatch.setattr(defaults, "NEW_COMPONENT_LIU_WEST_DELTA", 0.9)
    _set_defaults({EstimatorConfig: {"liu_west_delta": 0.9}})
    try:
        fresh = new_component_estimator(EstimatorConfig.model_validate({"method": "coupling_aware"}),
                                        ModelConfig.model_validate(asset_body()["components"][0]["model"]))
        assert fresh.liu_west_delta == 0.9 and EstimatorConfig().liu_west_delta == 0.9  # the change holds
        replayed = client.post(f"/v1/assets/{aid}/replay")
        assert replayed.status_code == 200, replayed.text
        assert replayed.json() == before
        assert _component(client, aid)["estimator"]["liu_west_delta"] == 0.995
    finally:
        _set_defaults({EstimatorConfig: {"liu_west_delta": engine_default}})
