"""Load records, the clock and forecasts over HTTP (SPEC §7; docs/duty.md)."""

from __future__ import annotations

import json

import pytest

from tests.factories import ACK_DELTA_SIGMA, asset_body, plate_measurements
from tests.helpers import assert_problem, clear_caches

READINGS = plate_measurements(10)  # every 100 cycles to 1,000


def _asset(client, method: str = "coupling_aware", **kw) -> str:
    r = client.post("/v1/assets", json=asset_body(method=method, **kw))
    assert r.status_code == 201, r.text
    return r.json()["id"]


def _measure(client, aid, ms):
    r = client.post(f"/v1/assets/{aid}/measurements", json={"measurements": ms})
    assert r.status_code == 200, r.text
    return r.json()


def _loads(client, aid, records, status=200):
    r = client.post(f"/v1/assets/{aid}/loads", json={"loads": records})
    assert r.status_code == status, r.text
    return r.json()


def _record(cycles, sigma=ACK_DELTA_SIGMA * 1.2, component="c1", **kw):
    return {"component": component, "cycles": cycles, "load": {"delta_sigma_mpa": sigma}, **kw}


def _without_clock(body):
    """A state or RUL answer without what names the asset."""
    body = dict(body)
    body.pop("asset_id", None)
    return body


def test_a_late_record_replays_to_the_state_of_in_order_arrival(client):
    """The record at 450 cycles arrives after the readings to 1,000: the replay equals in-order arrival."""
    in_order, late = _asset(client), _asset(client)
    _measure(client, in_order, READINGS[:4])
    _loads(client, in_order, [_record(450.0)])
    _measure(client, in_order, READINGS[4:])
    _measure(client, late, READINGS)
    answer = _loads(client, late, [_record(450.0)])
    assert answer["applied"] == 1 and answer["replayed"] == ["c1"]
    for path in ("state", "rul", "history"):
        a = _without_clock(client.get(f"/v1/assets/{in_order}/{path}").json())
        b = _without_clock(client.get(f"/v1/assets/{late}/{path}").json())
        assert a == b, path
    clear_caches()  # and again after a restart: the snapshot and the records give the same session
    assert (_without_clock(client.get(f"/v1/assets/{late}/state").json())
            == _without_clock(client.get(f"/v1/assets/{in_order}/state").json()))


def test_the_declared_load_changes_the_posterior_and_deleting_it_restores_the_plain_one(client):
    plain, loaded = _asset(client), _asset(client)
    _measure(client, plain, READINGS)
    _measure(client, loaded, READINGS)
    before = client.get(f"/v1/assets/{loaded}/state").json()
    _loads(client, loaded, [_record(450.0)])
    after = client.get(f"/v1/assets/{loaded}/state").json()
    assert after["components"][0]["m"] != before["components"][0]["m"]
    record_id = client.get(f"/v1/assets/{loaded}/loads").json()["items"][0]["record_id"]
    r = client.delete(f"/v1/assets/{loaded}/loads/{record_id}")
    assert r.status_code == 200, r.text
    assert r.json()["replayed"] == ["c1"]
    assert (_without_clock(client.get(f"/v1/assets/{loaded}/state").json())
            == _without_clock(client.get(f"/v1/assets/{plain}/state").json()))


def test_patching_a_record_equals_posting_the_patched_one(client):
    patched, posted = _asset(client), _asset(client)
    for aid in (patched, posted):
        _measure(client, aid, READINGS)
    _loads(client, patched, [_record(450.0)])
    _loads(client, posted, [_record(650.0, sigma=ACK_DELTA_SIGMA * 0.9)])
    record_id = client.get(f"/v1/assets/{patched}/loads").json()["items"][0]["record_id"]
    r = client.patch(f"/v1/assets/{patched}/loads/{record_id}",
                     json={"cycles": 650.0, "load": {"delta_sigma_mpa": ACK_DELTA_SIGMA * 0.9}})
    assert r.status_code == 200, r.text
    assert (_without_clock(client.get(f"/v1/assets/{patched}/state").json())
            == _without_clock(client.get(f"/v1/assets/{posted}/state").json()))


def test_usage_records_advance_the_clock_and_the_rul_shrinks_by_the_elapsed_cycles(client):
    aid = _asset(client, method="pf")
    _measure(client, aid, READINGS)
    rul = client.get(f"/v1/assets/{aid}/rul").json()["components"][0]
    assert rul["as_of_cycles"] == 1000.0
    answer = _loads(client, aid, [_record(1050.0, sigma=ACK_DELTA_SIGMA), _record(1100.0, sigma=ACK_DELTA_SIGMA)])
    assert answer["replayed"] == []
    state = answer["state"]["components"][0]
    assert state["cycles"] == 1000.0 and state["as_of_cycles"] == 1100.0
    later = client.get(f"/v1/assets/{aid}/rul").json()["components"][0]
    assert later["as_of_cycles"] == 1100.0
    assert later["rul_cycles"]["median"] == pytest.approx(rul["rul_cycles"]["median"] - 100.0, rel=1e-6)
    assert later["assumed_duty"] == [{"cycles": None, "load": {"delta_sigma_mpa": ACK_DELTA_SIGMA}, "spectrum": None}]


def test_the_next_reading_after_an_in_order_record_integrates_through_it(client):
    """A record after the last reading changes no posterior now, and the next reading sees it."""
    a, b = _asset(client), _asset(client)
    _measure(client, a, READINGS[:5])
    _measure(client, b, READINGS[:5])
    _loads(client, b, [_record(520.0)])
    assert (client.get(f"/v1/assets/{b}/state").json()["components"][0]["m"]
            == client.get(f"/v1/assets/{a}/state").json()["components"][0]["m"])
    _measure(client, a, READINGS[5:6])
    _measure(client, b, READINGS[5:6])
    assert (client.get(f"/v1/assets/{b}/state").json()["components"][0]["crack_m"]
            != client.get(f"/v1/assets/{a}/state").json()["components"][0]["crack_m"])


def test_records_are_idempotent_by_id_and_by_content(client):
    aid = _asset(client)
    _measure(client, aid, READINGS[:3])
    first = _loads(client, aid, [_record(500.0, id="h-1"), _record(800.0)])
    assert (first["applied"], first["duplicates"]) == (2, 0)
    again = _loads(client, aid, [_record(500.0, id="h-1"), _record(800.0)])
    assert (again["applied"], again["duplicates"]) == (0, 2)
    body = assert_problem(client.post(f"/v1/assets/{aid}/loads", json={"loads": [_record(900.0, id="h-1")]}), 409)
    assert "h-1" in body["detail"]
    assert_problem(client.post(f"/v1/assets/{aid}/loads", json={"loads": [_record(800.0, sigma=95.0)]}), 409)
    listed = client.get(f"/v1/assets/{aid}/loads").json()
    assert listed["total"] == 2
    assert [i["cycles"] for i in listed["items"]] == [500.0, 800.0]
    assert listed["items"][0]["id"] == "h-1" and listed["items"][0]["load"] == {"delta_sigma_mpa": 90.0}
    page = client.get(f"/v1/assets/{aid}/loads", params={"limit": 1, "offset": 1}).json()
    assert page["total"] == 2 and [i["cycles"] for i in page["items"]] == [800.0]


def test_a_batch_is_all_or_nothing(client):
    aid = _asset(client)
    _measure(client, aid, READINGS[:3])
    before = client.get(f"/v1/assets/{aid}/state").json()
    r = client.post(f"/v1/assets/{aid}/loads", json={"loads": [_record(500.0), _record(600.0, component="nope")]})
    assert_problem(r, 422, ["body", "loads", 1, "component"])
    assert client.get(f"/v1/assets/{aid}/loads").json()["total"] == 0
    assert client.get(f"/v1/assets/{aid}/state").json() == before


@pytest.mark.parametrize(("record", "loc"), [
    (_record(500.0, sigma=-1.0), ["body", "loads", 0, "load", "delta_sigma_mpa"]),
    (_record(500.0, sigma=0.0), ["body", "loads", 0, "load", "delta_sigma_mpa"]),
    ({"component": "c1", "cycles": 500.0, "load": {"delta_p_n": 1000.0}}, ["body", "loads", 0, "load"]),
    ({"component": "c1", "cycles": 500.0, "load": {}}, ["body", "loads", 0, "load"]),
    (_record(-1.0), ["body", "loads", 0, "cycles"]),
    (_record(500.0, stress_ratio=1.0), ["body", "loads", 0, "stress_ratio"]),
    ({**_record(500.0), "extra": 1}, ["body", "loads", 0, "extra"]),
])
def test_bad_records_are_refused_naming_the_field(client, record, loc):
    aid = _asset(client)
    r = client.post(f"/v1/assets/{aid}/loads", json={"loads": [record]})
    assert_problem(r, 422, loc)
    assert client.get(f"/v1/assets/{aid}/loads").json()["total"] == 0


def test_more_than_5000_records_per_batch_are_refused(client):
    aid = _asset(client)
    r = client.post(f"/v1/assets/{aid}/loads", json={"loads": [_record(float(i)) for i in range(5001)]})
    assert_problem(r, 422, ["body", "loads"])


def test_a_forecast_under_a_heavier_duty_is_shorter_and_stores_nothing(client):
    aid = _asset(client)
    _measure(client, aid, READINGS)
    state = client.get(f"/v1/assets/{aid}/state").json()
    default = client.get(f"/v1/assets/{aid}/rul").json()
    same = client.post(f"/v1/assets/{aid}/forecasts",
                       json={"future_duty": [{"load": {"delta_sigma_mpa": ACK_DELTA_SIGMA}}]})
    assert same.status_code == 200, same.text
    assert same.json()["components"] == default["components"]
    harder = client.post(f"/v1/assets/{aid}/forecasts", json={
        "future_duty": [{"cycles": 100.0, "load": {"delta_sigma_mpa": ACK_DELTA_SIGMA}},
                        {"spectrum": [{"share": 0.5, "load": {"delta_sigma_mpa": ACK_DELTA_SIGMA}},
                                      {"share": 0.5, "load": {"delta_sigma_mpa": 1.1 * ACK_DELTA_SIGMA}}]}],
        "quantiles": [0.1, 0.9]}).json()
    block = harder["components"][0]
    assert block["rul_cycles"]["median"] < default["components"][0]["rul_cycles"]["median"]
    assert set(block["rul_cycles"]["quantiles"]) == {"0.1", "0.9"}
    assert block["assumed_duty"][1]["spectrum"][1]["load"] == {"delta_sigma_mpa": 1.1 * ACK_DELTA_SIGMA}
    assert harder["system"]["assumed_duty"] == block["assumed_duty"]
    assert client.get(f"/v1/assets/{aid}/state").json() == state


@pytest.mark.parametrize(("duty", "where"), [
    ([{"cycles": 10.0, "load": {"delta_sigma_mpa": 80.0}}, {"load": {"delta_sigma_mpa": 80.0}},
      {"load": {"delta_sigma_mpa": 80.0}}], "future_duty[1].cycles"),
    ([{"spectrum": [{"share": 0.5, "load": {"delta_sigma_mpa": 80.0}},
                    {"share": 0.4, "load": {"delta_sigma_mpa": 90.0}}]}], "sum to 1"),
    ([{"load": {"delta_p_n": 1000.0}}], "does not fit"),
    ([{"cycles": 10.0}], "exactly one of load or spectrum"),
])
def test_bad_duties_are_refused_naming_the_field(client, duty, where):
    aid = _asset(client)
    body = assert_problem(client.post(f"/v1/assets/{aid}/forecasts", json={"future_duty": duty}), 422,
                          ["body", "future_duty"])
    assert where in body["detail"]


@pytest.mark.parametrize("bad", [{"future_duty": []}, {"future_duty": [{"cycles": 1.0, "load": {}}] * 1001},
                                 {"future_duty": [{"cycles": -5.0, "load": {"delta_sigma_mpa": 80.0}}]},
                                 {"future_duty": [{"load": {"delta_sigma_mpa": float("nan")}}]}])
def test_forecast_bodies_out_of_bounds_are_refused(client, bad):
    aid = _asset(client)
    r = client.post(f"/v1/assets/{aid}/forecasts", content=json.dumps(bad, allow_nan=True),
                    headers={"content-type": "application/json"})
    assert_problem(r, 422, ["body"])


def test_every_rul_answer_states_its_assumed_duty(client):
    aid = _asset(client, components=["c1", "c2"])
    _measure(client, aid, READINGS)
    _loads(client, aid, [_record(300.0, component="c2")])
    rul = client.get(f"/v1/assets/{aid}/rul").json()
    duties = {b["id"]: b["assumed_duty"] for b in rul["components"]}
    assert duties["c1"][0]["load"] == {"delta_sigma_mpa": ACK_DELTA_SIGMA}
    assert duties["c2"][0]["load"] == {"delta_sigma_mpa": pytest.approx(1.2 * ACK_DELTA_SIGMA)}
    assert rul["system"]["assumed_duty"] is None  # each component states its own


def test_load_routes_are_tenant_scoped(keyed_client):
    client = keyed_client
    r = client.post("/v1/assets", json=asset_body(), headers={"X-API-Key": "k-acme"})
    aid = r.json()["id"]
    assert _loads_as(client, aid, "k-acme").status_code == 200
    other = {"X-API-Key": "k-zeta"}
    assert_problem(client.post(f"/v1/assets/{aid}/loads", json={"loads": [_record(10.0)]}, headers=other), 404)
    assert_problem(client.get(f"/v1/assets/{aid}/loads", headers=other), 404)
    assert_problem(client.delete(f"/v1/assets/{aid}/loads/1", headers=other), 404)
    assert_problem(client.patch(f"/v1/assets/{aid}/loads/1", json={"cycles": 5.0}, headers=other), 404)
    assert_problem(client.post(f"/v1/assets/{aid}/forecasts",
                               json={"future_duty": [{"load": {"delta_sigma_mpa": 80.0}}]}, headers=other), 404)


def _loads_as(client, aid, key):
    return client.post(f"/v1/assets/{aid}/loads", json={"loads": [_record(10.0)]}, headers={"X-API-Key": key})


def test_unknown_record_ids_are_404(client):
    aid = _asset(client)
    assert_problem(client.delete(f"/v1/assets/{aid}/loads/99"), 404)
    assert_problem(client.patch(f"/v1/assets/{aid}/loads/99", json={"cycles": 5.0}), 404)
    assert_problem(client.patch(f"/v1/assets/{aid}/loads/1", json={}), 422)


def test_patch_errors_name_the_field_and_change_nothing(client):
    aid = _asset(client)
    _measure(client, aid, READINGS[:3])
    _loads(client, aid, [_record(500.0), _record(800.0)])
    first, second = (i["record_id"] for i in client.get(f"/v1/assets/{aid}/loads").json()["items"])
    before = client.get(f"/v1/assets/{aid}/loads").json()
    r = client.patch(f"/v1/assets/{aid}/loads/{first}", json={"load": {"delta_p_n": 1000.0}})
    assert "does not fit" in assert_problem(r, 422, ["body", "load"])["detail"]
    assert_problem(client.patch(f"/v1/assets/{aid}/loads/{first}", json={"cycles": 800.0}), 409)
    assert_problem(client.patch(f"/v1/assets/{aid}/loads/{second}", json={"stress_ratio": -0.5}), 422,
                   ["body", "stress_ratio"])
    assert client.get(f"/v1/assets/{aid}/loads").json() == before


def test_a_stochastic_rul_counts_from_the_clock_too(client):
    aid = _asset(client, method="pf")
    _measure(client, aid, READINGS)
    _loads(client, aid, [_record(1000.0), _record(1200.0)])
    quad = client.get(f"/v1/assets/{aid}/rul").json()["components"][0]
    stoch = client.get(f"/v1/assets/{aid}/rul", params={"mode": "stochastic"}).json()["components"][0]
    assert stoch["as_of_cycles"] == quad["as_of_cycles"] == 1200.0
    assert stoch["assumed_duty"] == quad["assumed_duty"]
    assert stoch["rul_cycles"]["median"] == pytest.approx(quad["rul_cycles"]["median"], rel=0.15)
    forecast = client.post(f"/v1/assets/{aid}/forecasts", json={
        "future_duty": [{"load": {"delta_sigma_mpa": 1.2 * ACK_DELTA_SIGMA}}], "mode": "stochastic"})
    assert forecast.status_code == 200, forecast.text
    assert forecast.json()["components"][0]["rul_cycles"]["median"] == pytest.approx(
        quad["rul_cycles"]["median"], rel=0.15)


def test_a_forecast_for_one_component_of_a_mixed_asset_takes_that_component_s_load_kind(client):
    body = asset_body(components=["plate"])
    body["components"].append({"id": "rotor", "model": {
        "geometry": {"type": "ct", "width_m": 0.05, "thickness_m": 0.0125}, "load": {"delta_p_n": 12000},
        "critical_crack_m": 0.035, "measurement_noise_m": 0.0002,
        "prior": {"crack_m": {"mean": 0.0125, "sd": 0.0002}, "log10_c": {"mean": -11.3, "sd": 0.2},
                  "m": {"mean": 3.0, "sd": 0.1}}}, "estimator": {"method": "pf", "n_particles": 400}})
    r = client.post("/v1/assets", json=body)
    assert r.status_code == 201, r.text
    aid = r.json()["id"]
    duty = {"future_duty": [{"load": {"delta_p_n": 13200}}]}
    refused = assert_problem(client.post(f"/v1/assets/{aid}/forecasts", json=duty), 422, ["body", "future_duty"])
    assert "component 'plate'" in refused["detail"]
    answer = client.post(f"/v1/assets/{aid}/forecasts", json=duty | {"component": "rotor"})
    assert answer.status_code == 200, answer.text
    block = answer.json()["components"]
    assert [b["id"] for b in block] == ["rotor"]
    assert block[0]["assumed_duty"] == [{"cycles": None, "load": {"delta_p_n": 13200.0}, "spectrum": None}]
    assert answer.json()["system"]["assumed_duty"] is None
