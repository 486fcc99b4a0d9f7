"""Rebinding a component to another unit: the asset's coupled components take the new allocation (SPEC §8.1)."""

from __future__ import annotations

import pytest

from app.fram.allocation import allocate_particles, disturbance_scales
from tests.factories import plate_measurements, plate_model, steam_turbine, turbine_components
from tests.helpers import assert_problem, clear_caches

READINGS = plate_measurements(6)


def _turbine_asset(client, **extra) -> tuple[str, dict, dict[str, float]]:
    system = client.post("/v1/systems", json=steam_turbine()).json()
    losses = {u["id"]: u["coupling_loss"] for u in system["coupling"]["units"]}
    body = {"name": "turbine-7", "system_id": system["id"], "particle_budget": 3000, "seed": 1,
            "components": turbine_components(), **extra}
    r = client.post("/v1/assets", json=body)
    assert r.status_code == 201, r.text
    aid = r.json()["id"]
    ms = [{**m, "component": cid} for cid in ("rotor", "tank", "pinned") for m in READINGS]
    assert client.post(f"/v1/assets/{aid}/measurements", json={"measurements": ms}).status_code == 200
    return aid, system, losses


def _components(client, aid) -> dict[str, dict]:
    return {c["id"]: c for c in client.get(f"/v1/assets/{aid}").json()["components"]}


def test_a_rebinding_moves_the_asset_s_allocation_to_the_new_unit(client):
    aid, _, losses = _turbine_asset(client)
    before = _components(client, aid)
    r = client.patch(f"/v1/assets/{aid}/components/tank", json={"unit_id": "f7"})
    assert r.status_code == 200, r.text
    plans = {p["component"]: p for p in r.json()["reidentified"]}
    alloc = allocate_particles(3000, ["f4", "f7", "f1"], losses)  # independently, by SPEC §2.4
    relative = disturbance_scales(1.0, ["f4", "f7", "f1"], losses)
    after = _components(client, aid)
    assert after["tank"]["unit_id"] == "f7" and after["tank"]["n_particles"] == alloc["f7"]
    assert after["tank"]["disturbance_scale"] == pytest.approx(0.2 * relative["f7"])
    assert after["rotor"]["n_particles"] == alloc["f4"]
    assert after["rotor"]["disturbance_scale"] == pytest.approx(0.1 * relative["f4"])
    assert after["pinned"]["n_particles"] == 321 and plans["pinned"]["kept"] is True
    assert plans["tank"]["n_particles"] == {"before": before["tank"]["n_particles"], "after": alloc["f7"]}
    assert after["tank"]["initial"] == {"n_particles": before["tank"]["n_particles"],
                                        "disturbance_scale": before["tank"]["disturbance_scale"], "unit_id": "f11"}
    state = {c["id"]: c for c in client.get(f"/v1/assets/{aid}/state").json()["components"]}
    assert state["tank"]["n_particles"] == alloc["f7"] and state["rotor"]["n_particles"] == alloc["f4"]
    records = client.get(f"/v1/assets/{aid}/components/tank/life-records").json()["items"]
    assert [r["kind"] for r in records] == ["reconfiguration"] and records[0]["cause"] == "rebinding"
    assert records[0]["cycles"] == 600.0 and records[0]["after_cycles"] == 600.0 and records[0]["revision"] == 1


def test_a_reconfigured_component_replays_and_restarts_to_the_same_session(client):
    aid, _, _ = _turbine_asset(client)
    client.patch(f"/v1/assets/{aid}/components/tank", json={"unit_id": "f7"})
    later = [{**m, "cycles": m["cycles"] + 600.0, "value": m["value"] + 0.0005, "component": cid}
             for cid in ("rotor", "tank") for m in plate_measurements(3)]
    assert client.post(f"/v1/assets/{aid}/measurements", json={"measurements": later}).status_code == 200
    state = client.get(f"/v1/assets/{aid}/state").json()
    history = client.get(f"/v1/assets/{aid}/history").json()
    clear_caches()
    assert client.get(f"/v1/assets/{aid}/state").json() == state
    assert client.post(f"/v1/assets/{aid}/replay").status_code == 200
    assert client.get(f"/v1/assets/{aid}/state").json() == state
    assert client.get(f"/v1/assets/{aid}/history").json() == history


def test_a_reading_at_or_before_a_reconfiguration_s_place_is_refused_after_a_retraction(client):
    """Retracting the reading a reconfiguration follows cannot let a new one slip in before the record."""
    aid, _, _ = _turbine_asset(client)
    client.patch(f"/v1/assets/{aid}/components/tank", json={"unit_id": "f7"})
    seq = [m for m in client.get(f"/v1/assets/{aid}/measurements", params={"component": "tank"}).json()["items"]][-1]
    assert client.delete(f"/v1/assets/{aid}/measurements/{seq['seq']}").status_code == 200
    r = client.post(f"/v1/assets/{aid}/measurements",
                    json={"measurements": [{"component": "tank", "cycles": 550.0, "value": 0.0105}]})
    assert "reconfiguration" in assert_problem(r, 409, ["body", "measurements", 0, "cycles"])["detail"]


@pytest.mark.parametrize(("body", "status", "loc"), [
    ({"unit_id": "f99"}, 422, ["body", "unit_id"]),
    ({"unit_id": "f4"}, 422, ["body", "unit_id"]),  # the rotor's unit already
    ({}, 422, ["body", "unit_id"]),
    ({"unit_id": "f7", "extra": 1}, 422, ["body", "extra"]),
])
def test_an_invalid_rebinding_changes_nothing(client, body, status, loc):
    aid, _, _ = _turbine_asset(client)
    before, state = _components(client, aid), client.get(f"/v1/assets/{aid}/state").json()
    assert_problem(client.patch(f"/v1/assets/{aid}/components/tank", json=body), status, loc)
    assert _components(client, aid) == before
    assert client.get(f"/v1/assets/{aid}/state").json() == state


def test_a_rebinding_past_a_particle_limit_is_a_422_naming_the_component(client, monkeypatch):
    aid, _, losses = _turbine_asset(client)
    before = _components(client, aid)
    # unbinding "pinned" leaves the rotor and the tank to share the budget of 3,000: their counts grow
    alloc = allocate_particles(3000, ["f4", "f11"], losses)
    assert alloc["f4"] > before["rotor"]["n_particles"]
    monkeypatch.setenv("MAX_PARTICLES_PER_COMPONENT", str(alloc["f4"] - 1))
    clear_caches()
    body = assert_problem(client.patch(f"/v1/assets/{aid}/components/pinned", json={"unit_id": None}), 422)
    assert "component 'rotor'" in body["detail"] and "MAX_PARTICLES_PER_COMPONENT" in body["detail"]
    assert _components(client, aid) == before
    monkeypatch.setenv("MAX_PARTICLES_PER_COMPONENT", str(alloc["f4"]))
    clear_caches()
    assert client.patch(f"/v1/assets/{aid}/components/pinned", json={"unit_id": None}).status_code == 200
    assert _components(client, aid)["rotor"]["n_particles"] == alloc["f4"]


def test_an_asset_moves_to_another_system_only_with_its_other_components_unbound(client):
    aid, _, _ = _turbine_asset(client)
    other = client.post("/v1/systems", json={**steam_turbine(), "name": "turbine B"}).json()
    r = client.patch(f"/v1/assets/{aid}/components/tank", json={"unit_id": "f7", "system_id": other["id"]})
    assert_problem(r, 409, ["body", "system_id"])
    for cid in ("rotor", "pinned"):
        assert client.patch(f"/v1/assets/{aid}/components/{cid}", json={"unit_id": None}).status_code == 200
    r = client.patch(f"/v1/assets/{aid}/components/tank", json={"unit_id": "f7", "system_id": other["id"]})
    assert r.status_code == 200, r.text
    assert client.get(f"/v1/assets/{aid}").json()["system_id"] == other["id"]
    assert_problem(client.patch(f"/v1/assets/{aid}/components/tank", json={"unit_id": "f7", "system_id": "nope"}),
                   422, ["body", "system_id"])


def test_rebinding_is_tenant_scoped(keyed_client):
    acme, zeta = {"X-API-Key": "k-acme"}, {"X-API-Key": "k-zeta"}
    system = keyed_client.post("/v1/systems", json=steam_turbine(), headers=acme).json()
    theirs = keyed_client.post("/v1/systems", json=steam_turbine(), headers=zeta).json()
    body = {"name": "t", "system_id": system["id"], "seed": 1, "components": [
        {"id": "rotor", "unit_id": "f4", "model": plate_model(), "estimator": {"method": "coupling_aware"}}]}
    aid = keyed_client.post("/v1/assets", json=body, headers=acme).json()["id"]
    assert_problem(keyed_client.patch(f"/v1/assets/{aid}/components/rotor", json={"unit_id": "f7"},
                                      headers=zeta), 404)
    r = keyed_client.patch(f"/v1/assets/{aid}/components/rotor", json={"unit_id": "f7", "system_id": theirs["id"]},
                           headers=acme)
    assert_problem(r, 422, ["body", "system_id"])
    assert keyed_client.get(f"/v1/assets/{aid}", headers=acme).json()["components"][0]["unit_id"] == "f4"
