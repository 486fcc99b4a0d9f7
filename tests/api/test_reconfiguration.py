"""Online re-identification: a system revision reconfigures the components bound to it (SPEC §8.1)."""

from __future__ import annotations

import copy

import pytest

from app.fram.allocation import allocate_particles, disturbance_scales
from app.fram.analysis import analyse
from app.fram.definition import SystemDefinition
from app.fram.network import build_network
from tests.factories import (
    electric_oil_pump,
    plate_measurements,
    plate_model,
    steam_turbine,
    without_tank,
    without_tank_coupling,
)
from tests.helpers import assert_problem, clear_caches

READINGS = plate_measurements(6)
BOUND = {"rotor": "f4", "tank": "f11", "pump": "f9", "pinned": "f1"}


def _losses(definition: dict) -> dict[str, float]:
    """Coupling losses computed here from the definition (SPEC §2), not read from the service."""
    parsed = SystemDefinition.model_validate(definition)
    return {u["id"]: u["coupling_loss"] for u in analyse(parsed, build_network(parsed))["units"]}


def _turbine(client, budget: int | None = 4000, **estimators) -> tuple[str, str]:
    system = client.post("/v1/systems", json=steam_turbine()).json()
    comps = [{"id": cid, "unit_id": unit, "model": plate_model(),
              "estimator": {"method": "coupling_aware", **estimators.get(cid, {})}} for cid, unit in BOUND.items()]
    comps[-1]["estimator"]["n_particles"] = 321  # pinned: an explicit count wins
    r = client.post("/v1/assets", json={"name": "turbine-7", "system_id": system["id"], "particle_budget": budget,
                                        "seed": 3, "components": comps})
    assert r.status_code == 201, r.text
    aid = r.json()["id"]
    ms = [{**m, "component": cid} for cid in BOUND for m in READINGS]
    assert client.post(f"/v1/assets/{aid}/measurements", json={"measurements": ms}).status_code == 200
    return system["id"], aid


def _components(client, aid) -> dict[str, dict]:
    return {c["id"]: c for c in client.get(f"/v1/assets/{aid}").json()["components"]}


def _expected(definition: dict, budget: int) -> tuple[dict[str, int], dict[str, float]]:
    losses = _losses(definition)
    units = [BOUND[c] for c in ("rotor", "tank", "pump", "pinned")]
    return allocate_particles(budget, units, losses), disturbance_scales(0.1, units, losses)


def test_a_revision_reconfigures_the_bound_components_to_the_new_allocation(client):
    sid, aid = _turbine(client)
    before = _components(client, aid)
    revised = without_tank_coupling()
    r = client.put(f"/v1/systems/{sid}", json=revised)
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["revision"] == 2
    alloc, scales = _expected(revised, 4000)
    plans = {p["component"]: p for p in body["reidentified"]}
    after = _components(client, aid)
    for cid in ("rotor", "tank", "pump"):
        unit = BOUND[cid]
        assert after[cid]["n_particles"] == alloc[unit], cid
        assert after[cid]["disturbance_scale"] == pytest.approx(scales[unit]), cid
        assert plans[cid]["n_particles"] == {"before": before[cid]["n_particles"], "after": alloc[unit]}
    assert after["pinned"]["n_particles"] == 321 and plans["pinned"]["kept"] is True
    assert after["pinned"]["disturbance_scale"] == pytest.approx(scales["f1"])  # the base σ_u, scaled anew
    losses_before = _losses(steam_turbine())
    assert _losses(revised)["f11"] < losses_before["f11"]  # the tank lost its coupling to the rotor
    assert after["tank"]["n_particles"] < before["tank"]["n_particles"]
    state = {c["id"]: c for c in client.get(f"/v1/assets/{aid}/state").json()["components"]}
    assert all(state[cid]["n_particles"] == after[cid]["n_particles"] for cid in BOUND)
    records = client.get(f"/v1/assets/{aid}/components/tank/life-records").json()["items"]
    assert len(records) == 1 and records[0]["cause"] == "revision" and records[0]["revision"] == 2
    assert records[0]["system_id"] == sid and records[0]["cycles"] == 600.0


def test_the_revision_s_per_unit_deltas_match_section_2(client):
    """The answer's coupling losses before and after are §2's, computed here from both definitions."""
    sid, _ = _turbine(client)
    body = client.put(f"/v1/systems/{sid}", json=without_tank_coupling()).json()
    per_unit = {u["id"]: u for u in body["changes"]["per_unit"]}
    before, after = _losses(steam_turbine()), _losses(without_tank_coupling())
    for unit in before:
        assert per_unit[unit]["coupling_loss"]["before"] == pytest.approx(before[unit])
        assert per_unit[unit]["coupling_loss"]["after"] == pytest.approx(after[unit])
    assert {(e["source"], e["target"]) for e in body["changes"]["couplings"]["removed"]} == {("f4", "f11")}


def test_a_reconfigured_asset_replays_and_restarts_bit_for_bit(client):
    sid, aid = _turbine(client)
    client.put(f"/v1/systems/{sid}", json=electric_oil_pump())
    later = [{**m, "cycles": m["cycles"] + 600.0, "value": m["value"] + 0.0004, "component": cid}
             for cid in BOUND for m in plate_measurements(3)]
    assert client.post(f"/v1/assets/{aid}/measurements", json={"measurements": later}).status_code == 200
    state = client.get(f"/v1/assets/{aid}/state").json()
    rul = client.get(f"/v1/assets/{aid}/rul").json()["components"]  # the system's draws follow the version
    clear_caches()
    assert client.get(f"/v1/assets/{aid}/state").json() == state
    assert client.post(f"/v1/assets/{aid}/replay").status_code == 200
    assert client.get(f"/v1/assets/{aid}/state").json() == state
    assert client.get(f"/v1/assets/{aid}/rul").json()["components"] == rul


def test_a_removed_unit_leaves_its_component_with_its_settings_and_a_flag(client):
    sid, aid = _turbine(client)
    before = _components(client, aid)
    revised = without_tank()
    r = client.put(f"/v1/systems/{sid}", json=revised)
    assert r.status_code == 200, r.text
    plans = {p["component"]: p for p in r.json()["reidentified"]}
    assert plans["tank"]["unit_removed"] is True
    after = _components(client, aid)
    assert after["tank"]["unit_removed"] is True and after["tank"]["unit_id"] == "f11"
    assert after["tank"]["n_particles"] == before["tank"]["n_particles"]
    state = {c["id"]: c for c in client.get(f"/v1/assets/{aid}/state").json()["components"]}
    assert state["tank"]["unit_removed"] is True and state["rotor"]["unit_removed"] is False
    # the budget is shared by the three coupled components left
    units = ["f4", "f9", "f1"]
    alloc = allocate_particles(4000, units, _losses(revised))
    assert after["rotor"]["n_particles"] == alloc["f4"] and after["pump"]["n_particles"] == alloc["f9"]
    # the unit back in a later revision: the flag goes, the component is re-identified
    assert client.put(f"/v1/systems/{sid}", json=steam_turbine()).status_code == 200
    assert _components(client, aid)["tank"]["unit_removed"] is False


def test_an_invalid_revision_is_a_422_and_changes_no_component(client):
    sid, aid = _turbine(client)
    before, state = _components(client, aid), client.get(f"/v1/assets/{aid}/state").json()
    bad = copy.deepcopy(steam_turbine())
    bad["couplings"].append({"source": "f4", "target": "f99", "weight": 1.0})
    assert_problem(client.put(f"/v1/systems/{sid}", json=bad), 422)
    assert _components(client, aid) == before
    assert client.get(f"/v1/assets/{aid}/state").json() == state
    assert client.get(f"/v1/systems/{sid}").json()["revision"] == 1


def test_a_revision_past_a_particle_limit_is_a_422_naming_the_component_and_stores_nothing(client, monkeypatch):
    sid, aid = _turbine(client)
    before = _components(client, aid)
    alloc, _ = _expected(without_tank_coupling(), 4000)
    grows = max(("rotor", "pump"), key=lambda cid: alloc[BOUND[cid]] - before[cid]["n_particles"])
    assert alloc[BOUND[grows]] > before[grows]["n_particles"]
    monkeypatch.setenv("MAX_PARTICLES_PER_COMPONENT", str(alloc[BOUND[grows]] - 1))
    clear_caches()
    body = assert_problem(client.put(f"/v1/systems/{sid}", json=without_tank_coupling()), 422)
    assert f"component {grows!r}" in body["detail"] and "MAX_PARTICLES_PER_COMPONENT" in body["detail"]
    assert client.get(f"/v1/systems/{sid}").json()["revision"] == 1
    assert client.get(f"/v1/systems/{sid}/revisions").json()["total"] == 1
    assert _components(client, aid) == before
    assert client.get(f"/v1/assets/{aid}/components/rotor/life-records").json()["total"] == 0


def test_a_revision_past_the_tenant_s_particle_quota_is_a_422_and_stores_nothing(client, monkeypatch):
    """Without a budget the coupled components share 5000 each: a unit removed keeps its count while the
    others share the rest, so the unit's return adds particles, which the quota counts."""
    sid, aid = _turbine(client, budget=None)
    assert client.put(f"/v1/systems/{sid}", json=without_tank()).status_code == 200
    now = _components(client, aid)
    total = sum(c["n_particles"] for c in now.values())
    alloc, _ = _expected(steam_turbine(), 5000 * 4)
    back = sum(alloc[BOUND[c]] for c in ("rotor", "tank", "pump")) + 321
    assert back > total  # computed here: the revision back would add particles
    monkeypatch.setenv("TENANT_QUOTAS", '{"*": {"particles": %d}}' % total)
    clear_caches()
    body = assert_problem(client.put(f"/v1/systems/{sid}", json=steam_turbine()), 422)
    assert "TENANT_QUOTAS" in body["detail"] and f"+{back - total:,}" in body["detail"]
    assert client.get(f"/v1/systems/{sid}").json()["revision"] == 2
    assert _components(client, aid) == now
    monkeypatch.setenv("TENANT_QUOTAS", '{"*": {"particles": %d}}' % back)
    clear_caches()
    assert client.put(f"/v1/systems/{sid}", json=steam_turbine()).status_code == 200
    assert sum(c["n_particles"] for c in _components(client, aid).values()) == back


def test_the_xfmv_import_with_system_id_reconfigures_too(client):
    sid, aid = _turbine(client)
    other = client.post("/v1/systems", json=without_tank_coupling()).json()
    data = client.get(f"/v1/systems/{other['id']}/export").content
    r = client.post("/v1/systems/import", params={"system_id": sid}, content=data,
                    headers={"Content-Type": "application/xml"})
    assert r.status_code == 200, r.text
    assert {p["component"] for p in r.json()["reidentified"]} == set(BOUND)
    assert client.get(f"/v1/assets/{aid}/components/rotor/life-records").json()["total"] == 1


def test_a_revision_racing_a_new_binding_is_a_409_and_stores_nothing(client, monkeypatch):
    """An asset bound to the system after the revision read its bound assets, before it held their locks:
    the revision cannot leave it on the old allocation, so it is refused and retried by its caller."""
    from app.services import reconfiguration

    sid, aid = _turbine(client)
    before = _components(client, aid)
    real, reads = reconfiguration.bound_assets, []

    def first_read_misses_the_asset(session, tenant, system_id):
        reads.append(system_id)
        return [] if len(reads) == 1 else real(session, tenant, system_id)

    monkeypatch.setattr(reconfiguration, "bound_assets", first_read_misses_the_asset)
    assert "retry" in assert_problem(client.put(f"/v1/systems/{sid}", json=without_tank_coupling()), 409)["detail"]
    assert client.get(f"/v1/systems/{sid}").json()["revision"] == 1
    assert _components(client, aid) == before
    monkeypatch.setattr(reconfiguration, "bound_assets", real)
    assert client.put(f"/v1/systems/{sid}", json=without_tank_coupling()).status_code == 200
