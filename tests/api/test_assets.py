"""``/v1/assets``: creation, allocation from a stored system, reads, deletion."""

from __future__ import annotations

import pytest

from app.estimation.config import ModelConfig
from app.estimation.estimator_config import EstimatorConfig
from tests.factories import asset_body, plate_measurements, plate_model, steam_turbine, turbine_components
from tests.helpers import assert_problem


def _create(client, body, status=201):
    r = client.post("/v1/assets", json=body)
    assert r.status_code == status, r.text
    return r.json()


def test_create_read_list_delete(client):
    r = client.post("/v1/assets", json=asset_body(components=["c1", "c2"]))
    assert r.status_code == 201, r.text
    created = r.json()
    assert r.headers["location"] == f"/v1/assets/{created['id']}"
    assert [c["id"] for c in created["components"]] == ["c1", "c2"]
    body = asset_body(components=["c1", "c2"])
    first = created["components"][0]
    assert {k: first[k] for k in ("id", "unit_id", "n_particles", "disturbance_scale", "method")} == {
        "id": "c1", "unit_id": None, "n_particles": 400, "disturbance_scale": 0.1, "method": "pf"}
    assert first["fleet"] is None and first["prior_source"] is None and created["fleet"] is None
    assert ModelConfig.model_validate(first["model"]) == ModelConfig.model_validate(body["components"][0]["model"])
    assert EstimatorConfig.model_validate(first["estimator"]) == EstimatorConfig.model_validate(
        body["components"][0]["estimator"]), "the stored model and estimator are the posted ones"
    assert client.get(f"/v1/assets/{created['id']}").json() == created
    listed = client.get("/v1/assets").json()
    assert listed["total"] == 1 and listed["items"][0]["id"] == created["id"]
    assert client.delete(f"/v1/assets/{created['id']}").status_code == 204
    assert_problem(client.get(f"/v1/assets/{created['id']}"), 404)
    assert_problem(client.get(f"/v1/assets/{created['id']}/state"), 404)


def test_default_particle_count_is_5000(client):
    body = asset_body()
    del body["components"][0]["estimator"]["n_particles"]
    assert _create(client, body)["components"][0]["n_particles"] == 5000


def test_coupling_aware_counts_come_from_the_system_allocation(client):
    system = client.post("/v1/systems", json=steam_turbine()).json()
    losses = {u["id"]: u["coupling_loss"] for u in system["coupling"]["units"]}
    body = {
        "name": "turbine-7", "system_id": system["id"], "particle_budget": 3000, "seed": 1,
        "components": turbine_components(),
    }
    created = _create(client, body)
    comps = {c["id"]: c for c in created["components"]}
    alloc = client.get(f"/v1/systems/{system['id']}/allocation",
                       params={"budget": 3000, "units": "f4,f11,f1"}).json()["allocation"]
    assert comps["rotor"]["n_particles"] == alloc["f4"]
    assert comps["tank"]["n_particles"] == alloc["f11"]
    assert comps["pinned"]["n_particles"] == 321, "an explicit n_particles wins over the allocation"
    top = max(losses["f4"], losses["f11"], losses["f1"])
    assert comps["rotor"]["disturbance_scale"] == pytest.approx(0.1 * losses["f4"] / top)
    assert comps["tank"]["disturbance_scale"] == pytest.approx(0.2 * losses["f11"] / top)


@pytest.mark.parametrize("mutate,loc", [
    (lambda b: b.update(system_id="nope"), ["body", "system_id"]),
    (lambda b: b["components"][0].update(unit_id="f4"), ["body", "components", 0, "unit_id"]),
    (lambda b: b["components"].append(dict(b["components"][0])), ["body", "components"]),
    (lambda b: b["components"][0]["model"].update(measurement_noise_m=-1), ["body", "components", 0, "model"]),
    (lambda b: b["components"][0]["model"].pop("critical_crack_m"), ["body", "components", 0, "model"]),
    (lambda b: b["components"][0]["estimator"].update(method="magic"), ["body", "components", 0, "estimator"]),
    (lambda b: b["components"][0]["estimator"].update(resampler="nope"), ["body", "components", 0, "estimator"]),
    (lambda b: b.update(components=[]), ["body", "components"]),
    (lambda b: b.update(seed=-1), ["body", "seed"]),
    (lambda b: b.update(seed=2**53), ["body", "seed"]),
])
def test_invalid_assets_are_422_and_store_nothing(client, mutate, loc):
    body = asset_body()
    mutate(body)
    assert_problem(client.post("/v1/assets", json=body), 422, loc)
    assert client.get("/v1/assets").json()["total"] == 0


def test_seeds_are_exact_in_every_json_reader(client):
    """Seeds are at most 2^53 − 1, the largest integer a double holds exactly (JavaScript, jq):
    the service's own choices, the largest explicit one, and the document's maximum."""
    import json

    body = asset_body()
    body.pop("seed", None)
    chosen = [_create(client, dict(body, name=f"a{i}"))["seed"] for i in range(40)]
    assert all(0 <= s <= 2**53 - 1 for s in chosen)
    assert max(chosen) > 2**48, "the service's seeds use the whole 53-bit range"
    assert all(float(s) == s and json.loads(json.dumps(float(s))) == s for s in chosen)
    assert _create(client, dict(asset_body(), seed=2**53 - 1))["seed"] == 2**53 - 1
    schema = client.get("/openapi.json").json()["components"]["schemas"]["AssetCreate"]["properties"]["seed"]
    maxima = [branch.get("maximum") for branch in schema.get("anyOf", [schema])]
    assert 2**53 - 1 in maxima and all(type(m) is int for m in maxima if m is not None)


def test_unit_of_a_system_must_exist(client):
    sid = client.post("/v1/systems", json=steam_turbine()).json()["id"]
    body = asset_body(system_id=sid)
    body["components"][0]["unit_id"] = "f99"
    assert_problem(client.post("/v1/assets", json=body), 422, ["body", "components", 0, "unit_id"])


def test_budget_too_small_for_the_coupled_units(client):
    sid = client.post("/v1/systems", json=steam_turbine()).json()["id"]
    body = asset_body(system_id=sid, particle_budget=150, method="coupling_aware", components=["a", "b"])
    body["components"][0]["unit_id"], body["components"][1]["unit_id"] = "f4", "f11"
    for c in body["components"]:
        del c["estimator"]["n_particles"]
    assert_problem(client.post("/v1/assets", json=body), 422, ["body", "particle_budget"])


def test_system_in_use_cannot_be_deleted(client):
    sid = client.post("/v1/systems", json=steam_turbine()).json()["id"]
    aid = _create(client, asset_body(system_id=sid))["id"]
    assert_problem(client.delete(f"/v1/systems/{sid}"), 409)
    client.delete(f"/v1/assets/{aid}")
    assert client.delete(f"/v1/systems/{sid}").status_code == 204


def test_state_rul_and_history_after_measurements(client):
    aid = _create(client, asset_body())["id"]
    ms = plate_measurements(8)
    r = client.post(f"/v1/assets/{aid}/measurements", json={"measurements": ms})
    assert r.status_code == 200, r.text
    assert r.json()["applied"] == 8 and r.json()["duplicates"] == 0
    state = client.get(f"/v1/assets/{aid}/state").json()
    assert r.json()["state"] == state, "the POST answer is the state as stored"
    block = state["components"][0]
    assert state["asset_id"] == aid and block["id"] == "c1" and block["cycles"] == 800
    assert abs(block["crack_m"]["mean"] - ms[-1]["value"]) < 0.003
    assert block["crack_m"]["q025"] <= block["crack_m"]["q50"] <= block["crack_m"]["q975"]
    rul = client.get(f"/v1/assets/{aid}/rul", params={"quantiles": "0.1,0.5,0.9"}).json()
    comp = rul["components"][0]
    assert set(comp["rul_cycles"]["quantiles"]) == {"0.1", "0.5", "0.9"}
    assert comp["rul_cycles"]["median"] > 0
    assert rul["system"]["rul_cycles"]["median"] == pytest.approx(comp["rul_cycles"]["median"], rel=0.05)
    hist = client.get(f"/v1/assets/{aid}/history").json()
    assert hist["total"] == 8 and [h["cycles"] for h in hist["items"]] == [m["cycles"] for m in ms]
    assert hist["items"][-1]["crack_m"] == block["crack_m"]
    raw = client.get(f"/v1/assets/{aid}/measurements", params={"limit": 3, "offset": 2}).json()
    assert raw["total"] == 8 and [m["cycles"] for m in raw["items"]] == [300, 400, 500]


def test_series_system_fails_no_later_than_any_component(client):
    aid = _create(client, asset_body(components=["c1", "c2"]))["id"]
    ms = plate_measurements(6) + plate_measurements(6, component="c2")
    client.post(f"/v1/assets/{aid}/measurements", json={"measurements": ms})
    rul = client.get(f"/v1/assets/{aid}/rul").json()
    medians = [c["rul_cycles"]["median"] for c in rul["components"]]
    assert rul["system"]["rul_cycles"]["median"] <= min(medians) * 1.02


@pytest.mark.parametrize("params,loc", [
    ({"quantiles": "0.5,1.5"}, ["query", "quantiles"]),
    ({"quantiles": "a"}, ["query", "quantiles"]),
    ({"mode": "guess"}, ["query", "mode"]),
    ({"component": "nope"}, ["query", "component"]),
    ({"horizon_cycles": -5}, ["query", "horizon_cycles"]),
])
def test_rul_query_errors(client, params, loc):
    aid = _create(client, asset_body())["id"]
    assert_problem(client.get(f"/v1/assets/{aid}/rul", params=params), 422, loc)


def test_stochastic_rul_and_horizon(client):
    aid = _create(client, asset_body())["id"]
    client.post(f"/v1/assets/{aid}/measurements", json={"measurements": plate_measurements(5)})
    params = {"mode": "stochastic", "horizon_cycles": 100}
    first = client.get(f"/v1/assets/{aid}/rul", params=params).json()
    assert first == client.get(f"/v1/assets/{aid}/rul", params=params).json(), "reads are reproducible"
    comp = first["components"][0]
    assert comp["failure_probability"]["horizon_cycles"] == 100
    assert comp["censored_fraction"] > 0.5


def test_tenants_cannot_see_each_others_assets(keyed_client):
    acme, zeta = {"X-API-Key": "k-acme"}, {"X-API-Key": "k-zeta"}
    aid = keyed_client.post("/v1/assets", json=asset_body(), headers=acme).json()["id"]
    for path in ("", "/state", "/rul", "/history", "/measurements"):
        assert_problem(keyed_client.get(f"/v1/assets/{aid}{path}", headers=zeta), 404)
    assert_problem(keyed_client.post(f"/v1/assets/{aid}/measurements", headers=zeta,
                                      json={"measurements": plate_measurements(1)}), 404)
    assert keyed_client.get(f"/v1/assets/{aid}/state", headers=acme).status_code == 200


def _engine_crack(model: dict, estimator: dict, n: int, asset_seed: int, readings: list[dict]) -> dict:
    """The crack summary the engine gives the first component of an asset with ``asset_seed``."""
    from app.estimation import Estimator
    from app.services.assets import component_seed

    est = Estimator.create(model, estimator, n_particles=n, seed=component_seed(asset_seed, 0))
    for m in readings:
        est.update(m["cycles"], m["value"])
    return est.state()["crack_m"]


@pytest.mark.parametrize(("method", "given", "stored"), [
    ("coupling_aware", {}, 10_000.0),                                   # a new component: 10·ΔN_ref
    ("pf_upi", {}, 10_000.0),
    ("coupling_aware", {"disturbance_memory_cycles": 4000.0}, 4000.0),  # named: kept
    ("coupling_aware", {"disturbance_memory_cycles": None}, None),      # null: the per-reading decay
    ("pf_upi", {"disturbance_memory_cycles": None}, None),              # null: the random walk
])
def test_a_new_component_with_a_disturbance_is_created_with_a_memory(client, method, given, stored):
    body = asset_body(method=method)
    body["components"][0]["estimator"] |= given
    created = _create(client, body)
    est = created["components"][0]["estimator"]
    assert est.get("disturbance_memory_cycles") == stored
    assert client.get(f"/v1/assets/{created['id']}").json()["components"][0]["estimator"] == est

    readings = plate_measurements(8)
    r = client.post(f"/v1/assets/{created['id']}/measurements", json={"measurements": readings})
    assert r.status_code == 200, r.text
    block = r.json()["state"]["components"][0]
    # the stored configuration is what the filter runs: with the memory, or the engine's dynamics without one
    assert block["crack_m"] == _engine_crack(plate_model(), est, 400, body["seed"], readings)
    other = est | {"disturbance_memory_cycles": 10_000.0 if stored is None else None}
    assert block["crack_m"] != _engine_crack(plate_model(), other, 400, body["seed"], readings)
    replayed = client.post(f"/v1/assets/{created['id']}/replay")
    assert replayed.status_code == 200, replayed.text
    assert replayed.json()["components"][0]["crack_m"] == block["crack_m"], "a replay runs the stored configuration"


@pytest.mark.parametrize("method", ["pf", "pf_mh", "resample_move"])
def test_the_memory_follows_the_reference_gap_and_methods_without_a_disturbance_get_none(client, method):
    body = asset_body(method="coupling_aware", components=["c1", "c2"])
    body["components"][0]["model"]["reference_cycles"] = 250.0
    body["components"][1]["estimator"]["method"] = method
    comps = _create(client, body)["components"]
    assert comps[0]["estimator"]["disturbance_memory_cycles"] == 2500.0
    assert comps[1]["estimator"]["disturbance_memory_cycles"] is None  # stored: none, not "the default"


def test_a_null_from_fleet_means_no_fleet(client):
    """The document allows ``"from_fleet": null``; a complete model with it is the model without it."""
    body = asset_body(components=["c1"])
    body["components"][0]["model"]["prior"]["from_fleet"] = None
    created = _create(client, body)
    assert created["components"][0]["prior_source"] is None and created["components"][0]["fleet"] is None
    plain = asset_body(components=["c1"])["components"][0]["model"]
    assert ModelConfig.model_validate(created["components"][0]["model"]) == ModelConfig.model_validate(plain)


def test_a_422_detail_gives_each_field_its_own_message(client):
    body = asset_body(components=["c1"])
    model = body["components"][0]["model"]
    model["critical_crack_m"] = -1.0
    model["prior"]["crack_m"]["sd"] = "wide"
    problem = assert_problem(client.post("/v1/assets", json=body), 422)
    by_field = {".".join(map(str, e["loc"])): e["msg"] for e in problem["errors"]}
    assert len(set(by_field.values())) == len(by_field) >= 2, by_field
    for field, msg in by_field.items():
        assert f"{field}: {msg}" in problem["detail"], problem["detail"]
    assert client.get("/v1/assets").json()["total"] == 0


# ------------------------------------------------------------------ bounded, strictly typed values
def _model(b):
    return b["components"][0]["model"]


@pytest.mark.parametrize("mutate, loc", [
    # overflowed sd**2 (an OverflowError, a 500) before it was bounded
    (lambda b: _model(b)["prior"]["m"].update(sd=1e308), ["prior", "m", "sd"]),
    (lambda b: _model(b).update(geometry={"type": "ct", "width_m": 1e-300, "thickness_m": 0.01},
                                load={"delta_p_n": 1000.0}), ["geometry", "width_m"]),
    (lambda b: _model(b).update(geometry={"type": "ct", "width_m": 0.05, "thickness_m": 1e-300},
                                load={"delta_p_n": 1000.0}), ["geometry", "thickness_m"]),
    (lambda b: _model(b).update(critical_crack_m=0.005), ["critical_crack_m"]),
    (lambda b: _model(b).update(critical_crack_m=0.01), ["critical_crack_m"]),  # equal to the initial crack
    (lambda b: _model(b)["load"].update(delta_sigma_mpa=1e308), ["load", "delta_sigma_mpa"]),
    (lambda b: _model(b).update(measurement_noise_m=1e308), ["measurement_noise_m"]),
    (lambda b: _model(b).update(process_noise=1e308), ["process_noise"]),
    (lambda b: b["components"][0]["estimator"].update(disturbance_scale=1e308), ["estimator", "disturbance_scale"]),
    (lambda b: _model(b).update(measurement_noise_m="0.001"), ["measurement_noise_m"]),
    (lambda b: _model(b).update(measurement_noise_m=True), ["measurement_noise_m"]),
    (lambda b: b["components"][0]["estimator"].update(n_particles="400"), ["estimator", "n_particles"]),
    (lambda b: b["components"][0]["estimator"].update(n_particles=True), ["estimator", "n_particles"]),
])
def test_values_out_of_bounds_or_of_the_wrong_type_are_422_at_their_field_and_store_nothing(client, mutate, loc):
    body = asset_body()
    mutate(body)
    r = client.post("/v1/assets", json=body)
    assert_problem(r, 422, ["body", "components", 0, "model" if loc[0] != "estimator" else "estimator",
                            *(loc if loc[0] != "estimator" else loc[1:])])
    assert client.get("/v1/assets").json()["total"] == 0


@pytest.mark.parametrize("field, value", [("seed", "7"), ("seed", True), ("particle_budget", 5000.0)])
def test_asset_numbers_are_strict(client, field, value):
    assert_problem(client.post("/v1/assets", json=asset_body(**{field: value})), 422, ["body", field])
    assert client.get("/v1/assets").json()["total"] == 0


def test_a_component_at_the_bounds_answers_every_read(client):
    """At the edges of every bound a component is created, takes a reading and answers state, both RULs
    and its history: no 500 anywhere inside the bounds (the engine's side: tests/estimation/test_bounds.py)."""
    from app.estimation import bounds

    body = asset_body()
    model = _model(body)
    model.update(geometry={"type": "ct", "width_m": bounds.MAX_LENGTH_M, "thickness_m": bounds.MIN_LENGTH_M},
                 load={"delta_p_n": bounds.MAX_FORCE_RANGE_N}, critical_crack_m=bounds.MAX_LENGTH_M,
                 measurement_noise_m=bounds.MIN_NOISE_M, process_noise=bounds.MAX_LOG_SD,
                 reference_cycles=bounds.MIN_REFERENCE_CYCLES)
    model["prior"] = {"crack_m": {"mean": bounds.MIN_LENGTH_M, "sd": bounds.MAX_LENGTH_M},
                      "log10_c": {"mean": -2.0, "sd": bounds.MAX_PARIS_SD}, "m": {"mean": 10.0, "sd": 0.0}}
    aid = _create(client, body)["id"]
    r = client.post(f"/v1/assets/{aid}/measurements", json={"measurements": [
        {"component": "c1", "cycles": bounds.MAX_CYCLES, "value": 0.001, "sigma_m": bounds.MAX_NOISE_M}]})
    assert r.status_code in (200, 422), r.text  # applied, or refused as impossible
    for path, params in (("state", {}), ("rul", {}), ("rul", {"mode": "stochastic", "horizon_cycles": 1e12}),
                         ("history", {})):
        assert client.get(f"/v1/assets/{aid}/{path}", params=params).status_code == 200


def test_the_undeclared_shift_option_is_stored_resolved_and_shown(client):
    """``estimator.shift`` is stored with every setting resolved (a new component's gate included), and
    shown in the asset read."""
    from app.estimation.defaults import NEW_COMPONENT_SHIFT
    from app.estimation.estimator_config import ShiftConfig
    from tests.factories import asset_body

    body = asset_body(method="coupling_aware")
    body["components"][0]["estimator"]["shift"] = {"jump_sd": 0.5}
    r = client.post("/v1/assets", json=body)
    assert r.status_code == 201, r.text
    shown = r.json()["components"][0]["estimator"]["shift"]
    assert shown == {**ShiftConfig(**NEW_COMPONENT_SHIFT).model_dump(mode="json"), "jump_sd": 0.5}
    state = client.get(f"/v1/assets/{r.json()['id']}/state").json()["components"][0]
    assert state["shift"]["events"] == 0
