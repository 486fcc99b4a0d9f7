"""Renewals over HTTP: a repair or replacement starts a new life (SPEC §8.2; docs/reconfiguration.md)."""

from __future__ import annotations

import math

import pytest

from tests.factories import ACK_A0, asset_body, plate_measurements
from tests.helpers import assert_problem, clear_caches

READINGS = plate_measurements(10)  # every 100 cycles to 1,000
RENEWAL = {"cycles": 1050.0, "kind": "repair", "crack_m": {"mean": ACK_A0, "sd": 0.0001}, "note": "weld repair"}


def _asset(client, method: str = "pf", **kw) -> str:
    r = client.post("/v1/assets", json=asset_body(method=method, **kw))
    assert r.status_code == 201, r.text
    return r.json()["id"]


def _measure(client, aid, ms, status=200):
    r = client.post(f"/v1/assets/{aid}/measurements", json={"measurements": ms})
    assert r.status_code == status, r.text
    return r.json()


def _renew(client, aid, body=RENEWAL, status=201, component="c1"):
    r = client.post(f"/v1/assets/{aid}/components/{component}/renewals", json=body)
    assert r.status_code == status, r.text
    return r.json()


def second_life(offset: float = 1050.0, n: int = 4) -> list[dict]:
    """Readings of the new life: the same growth again from the fresh crack, from the renewal on."""
    return [{**m, "cycles": m["cycles"] + offset} for m in plate_measurements(n)]


def _state(client, aid):
    return client.get(f"/v1/assets/{aid}/state").json()["components"][0]


def test_a_renewal_starts_a_new_life_that_takes_readings_of_a_fresh_crack(client):
    aid = _asset(client)
    _measure(client, aid, READINGS)
    old = _state(client, aid)
    body = _renew(client, aid)
    assert body["duplicate"] is False
    record = body["record"]
    assert record["kind"] == "renewal" and record["renewal"] == "repair" and record["life"] == 2
    assert record["cycles"] == 1050.0 and record["after_cycles"] == 1000.0 and record["note"] == "weld repair"
    state = body["state"]
    assert state["life"] == 2 and state["life_start_cycles"] == 1050.0
    # the fresh crack (sd 0.1 mm over 400 particles), not the old one
    assert abs(state["crack_m"]["mean"] - ACK_A0) < 4 * 0.0001 / 20 < old["crack_m"]["mean"] - ACK_A0
    assert state["log10_c"] == old["log10_c"] and state["m"] == old["m"]  # a repair keeps the constants
    # a reading at the renewal's cycles belongs to the new life, and the old crack's size would be refused
    answer = _measure(client, aid, [{"component": "c1", "cycles": 1050.0, "value": ACK_A0}] + second_life(1050.0)[:3])
    assert answer["applied"] == 4
    assert _state(client, aid)["life"] == 2


def test_a_reading_before_the_latest_renewal_is_a_409_that_names_it_and_changes_nothing(client):
    aid = _asset(client)
    _measure(client, aid, READINGS)
    _renew(client, aid)
    before = client.get(f"/v1/assets/{aid}/state").json()
    r = client.post(f"/v1/assets/{aid}/measurements",
                    json={"measurements": [{"component": "c1", "cycles": 1020.0, "value": 0.002}]})
    body = assert_problem(r, 409, ["body", "measurements", 0, "cycles"])
    assert "renewal at 1050" in body["detail"]
    assert client.get(f"/v1/assets/{aid}/state").json() == before


def test_the_same_renewal_again_is_a_duplicate_and_other_content_is_a_409(client):
    aid = _asset(client)
    _measure(client, aid, READINGS)
    first = _renew(client, aid)
    again = _renew(client, aid, status=200)
    assert again["duplicate"] is True and again["record"]["record_id"] == first["record"]["record_id"]
    r = client.post(f"/v1/assets/{aid}/components/c1/renewals", json={**RENEWAL, "kind": "replace"})
    assert_problem(r, 409, ["body", "cycles"])
    assert client.get(f"/v1/assets/{aid}/components/c1/renewals").json()["total"] == 1


@pytest.mark.parametrize("cycles", [1000.0, 500.0])
def test_a_renewal_at_or_before_the_last_reading_is_a_409(client, cycles):
    aid = _asset(client)
    _measure(client, aid, READINGS)
    r = client.post(f"/v1/assets/{aid}/components/c1/renewals", json={**RENEWAL, "cycles": cycles})
    assert_problem(r, 409, ["body", "cycles"])
    assert client.get(f"/v1/assets/{aid}/components/c1/renewals").json()["total"] == 0


@pytest.mark.parametrize(("body", "loc"), [
    ({**RENEWAL, "kind": "weld"}, ["body", "kind"]),
    ({**RENEWAL, "crack_m": {"mean": -0.001, "sd": 0.0}}, ["body", "crack_m", "mean"]),
    ({**RENEWAL, "crack_m": {"mean": 0.2, "sd": 0.0}}, ["body", "crack_m", "mean"]),
    ({**RENEWAL, "cycles": -5}, ["body", "cycles"]),
    ({k: v for k, v in RENEWAL.items() if k != "crack_m"}, ["body", "crack_m"]),
])
def test_an_invalid_renewal_is_a_422_at_its_field_and_stores_nothing(client, body, loc):
    aid = _asset(client)
    _measure(client, aid, READINGS)
    before = client.get(f"/v1/assets/{aid}/state").json()
    assert_problem(client.post(f"/v1/assets/{aid}/components/c1/renewals", json=body), 422, loc)
    assert client.get(f"/v1/assets/{aid}/state").json() == before


def test_lives_are_isolated_and_the_log_replays_to_the_same_session(client):
    """Measurements and history carry their life; ?life= picks one; a replay and a restart agree."""
    aid = _asset(client)
    _measure(client, aid, READINGS)
    _renew(client, aid)
    _measure(client, aid, second_life())
    ms = client.get(f"/v1/assets/{aid}/measurements").json()["items"]
    assert [m["life"] for m in ms] == [1] * 10 + [2] * 4
    second = client.get(f"/v1/assets/{aid}/measurements", params={"life": 2}).json()
    assert second["total"] == 4 and all(m["cycles"] >= 1050.0 for m in second["items"])
    history = client.get(f"/v1/assets/{aid}/history", params={"life": 1}).json()
    assert history["total"] == 10 and {h["life"] for h in history["items"]} == {1}
    assert {h["life"] for h in client.get(f"/v1/assets/{aid}/history", params={"life": 2}).json()["items"]} == {2}
    rul = client.get(f"/v1/assets/{aid}/rul").json()["components"][0]
    assert rul["life"] == 2
    state = client.get(f"/v1/assets/{aid}/state").json()
    clear_caches()  # a restart: the snapshot stored with the renewal and the readings after it
    assert client.get(f"/v1/assets/{aid}/state").json() == state
    assert client.post(f"/v1/assets/{aid}/replay").status_code == 200  # the whole log from scratch
    assert client.get(f"/v1/assets/{aid}/state").json() == state


def test_a_late_correction_in_the_old_life_replays_across_the_renewal(client):
    """Correcting an old-life reading rebuilds the component through its renewal: the new life is the same
    session a component that got the corrected reading in the first place has."""
    fixed = [dict(m) for m in READINGS]
    fixed[3]["value"] = round(fixed[3]["value"] + 0.0002, 7)
    straight, corrected = _asset(client), _asset(client)
    for aid, readings in ((straight, fixed), (corrected, READINGS)):
        _measure(client, aid, readings)
        _renew(client, aid)
        _measure(client, aid, second_life())
    seq = client.get(f"/v1/assets/{corrected}/measurements").json()["items"][3]["seq"]
    r = client.patch(f"/v1/assets/{corrected}/measurements/{seq}", json={"value": fixed[3]["value"]})
    assert r.status_code == 200, r.text
    a = client.get(f"/v1/assets/{straight}/state").json()["components"]
    b = client.get(f"/v1/assets/{corrected}/state").json()["components"]
    assert a == b


def test_the_last_renewal_deletes_while_its_life_is_empty_and_the_component_is_restored(client):
    aid = _asset(client)
    _measure(client, aid, READINGS)
    before = client.get(f"/v1/assets/{aid}/state").json()
    record = _renew(client, aid)["record"]
    r = client.delete(f"/v1/assets/{aid}/components/c1/renewals/{record['record_id']}")
    assert r.status_code == 200, r.text
    assert client.get(f"/v1/assets/{aid}/state").json() == before
    assert client.get(f"/v1/assets/{aid}/components/c1/renewals").json()["total"] == 0
    # with readings in its life, the renewal stays
    record = _renew(client, aid)["record"]
    _measure(client, aid, second_life(n=2))
    r = client.delete(f"/v1/assets/{aid}/components/c1/renewals/{record['record_id']}")
    assert "retract them" in assert_problem(r, 409)["detail"]
    assert_problem(client.delete(f"/v1/assets/{aid}/components/c1/renewals/999"), 404)


def test_a_replace_draws_the_constants_from_the_prior(client):
    aid = _asset(client)
    _measure(client, aid, READINGS)
    learned = _state(client, aid)
    body = _renew(client, aid, {**RENEWAL, "kind": "replace"})
    assert body["state"]["log10_c"]["sd"] > 2 * learned["log10_c"]["sd"]


def test_renewals_are_tenant_scoped(keyed_client):
    acme, zeta = {"X-API-Key": "k-acme"}, {"X-API-Key": "k-zeta"}
    aid = keyed_client.post("/v1/assets", json=asset_body(), headers=acme).json()["id"]
    keyed_client.post(f"/v1/assets/{aid}/measurements", json={"measurements": READINGS}, headers=acme)
    url = f"/v1/assets/{aid}/components/c1/renewals"
    assert_problem(keyed_client.post(url, json=RENEWAL, headers=zeta), 404)
    assert_problem(keyed_client.get(url, headers=zeta), 404)
    assert keyed_client.get(url, headers=acme).json()["total"] == 0
    assert_problem(keyed_client.post(f"/v1/assets/{aid}/components/nope/renewals", json=RENEWAL, headers=acme), 404)


def _events(client):
    r = client.get("/v1/events", params={"limit": 200})
    assert r.status_code == 200, r.text
    return r.json()["items"]


def test_a_renewal_closes_the_open_alerts_and_the_rules_fire_again_in_the_new_life(client):
    aid = _asset(client)
    rule = client.post("/v1/alert-rules", json={"asset_id": aid, "condition": {"crack_mean_m": {"at_least": 0.0112}}})
    assert rule.status_code == 201, rule.text
    _measure(client, aid, plate_measurements(8))
    assert [e["type"] for e in _events(client)] == ["raised"]
    _renew(client, aid, {**RENEWAL, "cycles": 850.0})
    events = _events(client)
    assert [e["type"] for e in events] == ["raised", "cleared"]
    closed = events[1]
    assert closed["values"]["renewal"] is True and closed["values"]["life"] == 2 and closed["cycles"] == 850.0
    assert client.get("/v1/alerts").json()["total"] == 0
    # the new life grows past the threshold again: the rule raises again
    _measure(client, aid, second_life(850.0, n=8))
    events = _events(client)
    assert [e["type"] for e in events] == ["raised", "cleared", "raised"]
    assert client.get("/v1/alerts").json()["total"] == 1
    assert client.post(f"/v1/assets/{aid}/replay").status_code == 200
    assert _events(client) == events  # a replay derives the same events, with the same ids


def test_deleting_a_renewal_takes_its_closing_event_back(client):
    aid = _asset(client)
    client.post("/v1/alert-rules", json={"asset_id": aid, "condition": {"crack_mean_m": {"at_least": 0.0112}}})
    _measure(client, aid, plate_measurements(8))
    record = _renew(client, aid, {**RENEWAL, "cycles": 850.0})["record"]
    assert client.get("/v1/alerts").json()["total"] == 0
    assert client.delete(f"/v1/assets/{aid}/components/c1/renewals/{record['record_id']}").status_code == 200
    events = _events(client)
    assert [(e["type"], e["superseded_at"] is None) for e in events] == [("raised", True), ("cleared", False)]
    assert client.get("/v1/alerts").json()["total"] == 1


def test_a_fleet_fit_takes_each_life_of_a_renewed_member_as_its_own_path(client):
    from tests.helpers import build_fleet

    fleet = build_fleet(client, "rotors", n=4, per_asset=1, readings=12)
    key = next(iter(fleet["members"]))
    aid, _ = key.split("/")
    _, path = fleet["members"][key]
    end = path[-1][0]
    _renew(client, aid, {"cycles": end + 100.0, "kind": "repair", "crack_m": {"mean": path[0][1], "sd": 0.0001}},
           component="c0")
    second = [{"component": "c0", "cycles": end + 100.0 + x, "value": v} for x, v in path]
    _measure(client, aid, second)
    r = client.post("/v1/fleets/rotors/prior", json={"tune_noise": False})
    assert r.status_code == 201, r.text
    members = {m["key"]: m for m in r.json()["members"]}
    assert {f"{key}/life-1", f"{key}/life-2"} <= members.keys() and key not in members
    assert members[f"{key}/life-1"]["n_measurements"] == len(path) == members[f"{key}/life-2"]["n_measurements"]
    assert members[f"{key}/life-2"]["life"] == 2
    fits = {f["key"]: f for f in r.json()["per_component"]}
    one, two = fits[f"{key}/life-1"], fits[f"{key}/life-2"]
    # the same readings again: the two lives fit the same constants
    assert two["log10_c"] == pytest.approx(one["log10_c"], abs=1e-6) and two["m"] == pytest.approx(one["m"], abs=1e-6)


def test_a_replace_of_a_fleet_component_draws_from_the_fit_it_was_created_with(client):
    from tests.helpers import build_fleet, from_fleet_component

    build_fleet(client, "rotors", n=4, per_asset=2, readings=12)
    first = client.post("/v1/fleets/rotors/prior", json={"tune_noise": False}).json()
    component = from_fleet_component("c1", "rotors")
    component["estimator"]["n_particles"] = 4000
    r = client.post("/v1/assets", json={"name": "new", "seed": 5, "components": [component]})
    assert r.status_code == 201, r.text
    aid = r.json()["id"]
    build_fleet(client, "rotors", n=4, seed=9, per_asset=2, readings=12)  # more members: a later fit differs
    later = client.post("/v1/fleets/rotors/prior", json={"tune_noise": False}).json()
    assert later["mean"] != first["mean"]
    _measure(client, aid, plate_measurements(6))
    body = _renew(client, aid, {**RENEWAL, "cycles": 700.0, "kind": "replace"})
    asset = client.get(f"/v1/assets/{aid}").json()["components"][0]
    assert asset["prior_source"]["fit_id"] == first["id"]  # never silently refitted
    mean, sd = first["mean"], math.sqrt(first["cov"][0][0])
    drawn = body["state"]["log10_c"]
    tolerance = 4 * sd / math.sqrt(4000)  # 4,000 particles from the first fit's prior
    assert abs(drawn["mean"] - mean[0]) < tolerance < abs(drawn["mean"] - later["mean"][0])
