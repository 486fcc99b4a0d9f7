"""Alert rules, their evaluation on every applied measurement, and the event feed (docs/alerts.md)."""

from __future__ import annotations

import json

import pytest

from tests.factories import asset_body, plate_measurements
from tests.helpers import assert_problem

#: P(failure within 1000 cycles) of the An–Choi–Kim plate (200 particles, seed 7) first reaches 0.2 at
#: its 19th reading (1900 cycles), is about 0.5 at the 20th and 0.8 at the 21st.
RISK = {"failure_probability": {"horizon_cycles": 1000, "at_least": 0.2}}
READINGS = plate_measurements(22, step=100)


def _asset(client, headers=None, **extra) -> str:
    r = client.post("/v1/assets", json=asset_body(n_particles=200, **extra), headers=headers)
    assert r.status_code == 201, r.text
    return r.json()["id"]


def _rule(client, body, headers=None, status=201):
    r = client.post("/v1/alert-rules", json=body, headers=headers)
    assert r.status_code == status, r.text
    return r.json()


def _post(client, aid, ms, headers=None):
    r = client.post(f"/v1/assets/{aid}/measurements", json={"measurements": ms}, headers=headers)
    assert r.status_code == 200, r.text
    return r.json()


def _events(client, headers=None, **params):
    items, after = [], None
    while True:
        r = client.get("/v1/events", params={**params, **({"after": after} if after else {})}, headers=headers)
        assert r.status_code == 200, r.text
        page = r.json()
        items += page["items"]
        assert page["next"] is not None  # every page says where to read on
        if not page["more"]:
            return items
        after = page["next"]


@pytest.mark.parametrize("body, loc", [
    ({"condition": {}}, ["body", "condition"]),
    ({"condition": {"failure_probability": {"horizon_cycles": 5000, "at_least": 1.5}}},
     ["body", "condition", "failure_probability", "at_least"]),
    ({"condition": {"failure_probability": {"horizon_cycles": -1, "at_least": 0.1}}},
     ["body", "condition", "failure_probability", "horizon_cycles"]),
    ({"condition": {"rul_quantile": {"q": 1.2, "at_most": 100}}}, ["body", "condition", "rul_quantile", "q"]),
    ({"condition": {"crack_mean_m": {"at_least": 0.02}, "rul_quantile": {"q": 0.05, "at_most": 1}}},
     ["body", "condition"]),
    ({"condition": {"engine_event": "exploded"}}, ["body", "condition", "engine_event"]),
    ({"condition": {"crack_mean_m": {"at_least": 0.02}}, "hysteresis": 0.9}, ["body", "hysteresis"]),
    ({"condition": {"crack_mean_m": {"at_least": 0.02}}, "asset_id": "nope"}, ["body", "asset_id"]),
    ({"condition": {"crack_mean_m": {"at_least": 0.02}}, "colour": "red"}, ["body", "colour"]),
])
def test_an_invalid_rule_is_a_422_naming_the_field(client, body, loc):
    r = client.post("/v1/alert-rules", json=body)
    assert r.status_code == 422, r.text
    assert r.headers["content-type"].startswith("application/problem+json")
    assert loc in [e["loc"] for e in r.json()["errors"]]
    assert client.get("/v1/alert-rules").json()["total"] == 0


def test_a_rule_on_an_unknown_component_or_with_asset_and_fleet_is_refused(client):
    aid = _asset(client)
    r = client.post("/v1/alert-rules", json={"asset_id": aid, "component": "nope", "condition": RISK})
    assert r.status_code == 422 and r.json()["errors"][0]["loc"] == ["body", "component"]
    r = client.post("/v1/alert-rules", json={"asset_id": aid, "fleet": "f1", "condition": RISK})
    assert r.status_code == 422


def test_a_risk_rule_fires_once_as_the_risk_crosses_and_clears_when_relaxed(client):
    aid = _asset(client)
    rule = _rule(client, {"asset_id": aid, "component": "c1", "condition": RISK})
    assert client.get(f"/v1/alert-rules/{rule['id']}").json()["condition"] == {
        "failure_probability": {"horizon_cycles": 1000.0, "at_least": 0.2}}
    for m in READINGS[:20]:  # one at a time, as a stream would
        _post(client, aid, [m])
    events = _events(client)
    assert [(e["type"], e["cycles"], e["seq"]) for e in events] == [("raised", 1900.0, 19)]
    raised = events[0]
    assert raised["rule"] == rule["id"] and raised["asset"] == aid and raised["component"] == "c1"
    assert raised["values"]["failure_probability"] >= 0.2 and raised["values"]["at_least"] == 0.2
    rul = client.get(f"/v1/assets/{aid}/rul", params={"horizon_cycles": 1000}).json()
    assert rul["components"][0]["failure_probability"]["p"] >= 0.2
    assert [a["since"]["id"] for a in client.get("/v1/alerts").json()["items"]] == [raised["id"]]

    r = client.patch(f"/v1/alert-rules/{rule['id']}", json={"condition": {
        "failure_probability": {"horizon_cycles": 1000, "at_least": 0.99}}})
    assert r.status_code == 200, r.text
    _post(client, aid, READINGS[20:21])
    events = _events(client)
    assert [e["type"] for e in events] == ["raised", "cleared"]
    assert events[1]["values"]["at_least"] == 0.99 and events[1]["values"]["failure_probability"] < 0.99 * 0.9
    assert client.get("/v1/alerts").json() == {"items": [], "total": 0}
    assert [e["type"] for e in _events(client, type="cleared")] == ["cleared"]


def test_the_feed_pages_by_cursor_and_filters_by_asset(client):
    first, second = _asset(client, name="a"), _asset(client, name="b")
    _rule(client, {"condition": {"crack_mean_m": {"at_least": 0.0101}}})  # every asset of the tenant
    for aid in (first, second):
        _post(client, aid, plate_measurements(3))
    page = client.get("/v1/events", params={"limit": 1}).json()
    assert len(page["items"]) == 1 and page["more"] and page["next"] == str(page["items"][0]["position"])
    rest = client.get("/v1/events", params={"after": page["next"], "limit": 100}).json()
    assert not rest["more"] and len(rest["items"]) == 1 and rest["next"] == str(rest["items"][0]["position"])
    assert {e["asset"] for e in page["items"] + rest["items"]} == {first, second}
    assert [e["asset"] for e in _events(client, asset=second)] == [second]
    r = client.get("/v1/events", params={"after": "not-a-cursor"})
    assert r.status_code == 422 and r.json()["errors"][0]["loc"] == ["query", "after"]


def test_a_reader_polling_its_cursor_across_empty_pages_reads_every_event_once(client):
    """Every page, the last and an empty one too, says where to read on; polling that cursor
    later reads exactly the events written meanwhile, in order, none twice."""
    first, second = _asset(client, name="a"), _asset(client, name="b")
    _rule(client, {"condition": {"crack_mean_m": {"at_least": 0.0101}}})
    empty = client.get("/v1/events").json()
    assert empty == {"items": [], "next": "0", "more": False}
    cursor, seen = empty["next"], []
    for aid in (first, second):
        _post(client, aid, plate_measurements(3))
        page = client.get("/v1/events", params={"after": cursor, "limit": 1}).json()
        while True:
            seen += page["items"]
            cursor = page["next"]
            if not page["more"]:
                break
            page = client.get("/v1/events", params={"after": cursor, "limit": 1}).json()
        again = client.get("/v1/events", params={"after": cursor}).json()  # nothing new: stays put
        assert again["items"] == [] and again["next"] == cursor and not again["more"]
    assert [e["asset"] for e in seen] == [first, second]
    positions = [e["position"] for e in seen]
    assert positions == sorted(positions) and len(set(positions)) == 2
    assert [e["id"] for e in seen] == [e["id"] for e in _events(client)]


def test_the_feed_reads_on_after_an_event_given_by_its_id(client):
    """A webhook receiver knows events by id: after=<id> reads the events after that one."""
    aid = _asset(client)
    _rule(client, {"asset_id": aid, "condition": {"crack_mean_m": {"at_least": 0.0101}}})
    _rule(client, {"asset_id": aid, "condition": {"crack_mean_m": {"at_least": 0.0102}}})
    _post(client, aid, plate_measurements(6))
    events = _events(client)
    assert len(events) == 2
    after_first = client.get("/v1/events", params={"after": events[0]["id"]}).json()
    assert [e["id"] for e in after_first["items"]] == [events[1]["id"]]
    assert client.get("/v1/events", params={"after": events[1]["id"]}).json()["items"] == []
    unknown = assert_problem(client.get("/v1/events", params={"after": "00000000-0000-4000-8000-000000000000"}), 404)
    assert "00000000-0000-4000-8000-000000000000" in unknown["detail"]


def test_acknowledging_an_open_alert_records_who_and_when_once(keyed_client):
    acme = {"X-API-Key": "k-acme"}
    aid = _asset(keyed_client, headers=acme)
    _rule(keyed_client, {"asset_id": aid, "condition": {"crack_mean_m": {"at_least": 0.0101}}}, headers=acme)
    _post(keyed_client, aid, plate_measurements(2), headers=acme)
    (alert,) = keyed_client.get("/v1/alerts", headers=acme).json()["items"]
    assert alert["since"]["acknowledged"] is None
    event_id = alert["since"]["id"]
    r = keyed_client.post(f"/v1/alerts/{event_id}/ack", json={"note": "crew on it"}, headers=acme)
    assert r.status_code == 200, r.text
    ack = r.json()["since"]["acknowledged"]
    assert ack["by"].startswith("key-") and "k-acme" not in ack["by"] and ack["note"] == "crew on it"
    again = keyed_client.post(f"/v1/alerts/{event_id}/ack", headers=acme)  # no body; the first stands
    assert again.status_code == 200 and again.json()["since"]["acknowledged"] == ack
    (listed,) = keyed_client.get("/v1/alerts", headers=acme).json()["items"]
    assert listed["since"]["acknowledged"] == ack
    (event,) = _events(keyed_client, headers=acme)
    assert event["acknowledged"] == ack
    # another tenant cannot see or acknowledge it
    assert_problem(keyed_client.post(f"/v1/alerts/{event_id}/ack", headers={"X-API-Key": "k-zeta"}), 404)


def test_only_an_open_alert_can_be_acknowledged(client):
    aid = _asset(client)
    rule = _rule(client, {"asset_id": aid, "condition": {"crack_mean_m": {"at_least": 0.0101}}})
    _post(client, aid, plate_measurements(2))
    assert client.delete(f"/v1/alert-rules/{rule['id']}").status_code == 204
    raised, cleared = _events(client)
    for event in (raised, cleared):
        problem = assert_problem(client.post(f"/v1/alerts/{event['id']}/ack"), 409)
        assert event["id"] in problem["detail"]
    assert _events(client)[0]["acknowledged"] is None
    assert_problem(client.post("/v1/alerts/nope/ack"), 404)
    long_note = client.post(f"/v1/alerts/{raised['id']}/ack", json={"note": "x" * 501})
    assert_problem(long_note, 422, ["body", "note"])


def test_ndjson_and_websocket_measurements_raise_events_too(client):
    aid = _asset(client)
    _rule(client, {"asset_id": aid, "condition": {"crack_mean_m": {"at_least": 0.0101}}})
    body = "\n".join(json.dumps(m) for m in plate_measurements(2)) + "\n"
    r = client.post(f"/v1/assets/{aid}/measurements", content=body,
                    headers={"Content-Type": "application/x-ndjson"})
    assert r.status_code == 200
    other = _asset(client, name="other")
    _rule(client, {"asset_id": other, "condition": {"crack_mean_m": {"at_least": 0.0101}}})
    with client.websocket_connect(f"/v1/assets/{other}/stream") as ws:
        ws.send_text(json.dumps(plate_measurements(1)[0]))
        assert ws.receive_json()["applied"] is True
    assert sorted(e["asset"] for e in _events(client)) == sorted([aid, other])


def test_replay_reproduces_the_same_events(client):
    aid = _asset(client)
    _rule(client, {"asset_id": aid, "condition": RISK})
    _rule(client, {"asset_id": aid, "condition": {"rul_quantile": {"q": 0.05, "at_most": 800}}})
    _post(client, aid, READINGS[:20])
    before = _events(client)
    assert len(before) >= 2
    r = client.post(f"/v1/assets/{aid}/replay")
    assert r.status_code == 200, r.text
    assert _events(client) == before  # the same events, the same ids, none superseded


def test_a_retraction_rederives_the_events_from_the_retracted_measurement_on(client):
    aid = _asset(client)
    _rule(client, {"asset_id": aid, "condition": {"crack_mean_m": {"at_least": 0.0112}}})
    _post(client, aid, plate_measurements(8))
    raised = _events(client)
    assert [e["type"] for e in raised] == ["raised"]
    seq = raised[0]["seq"]
    r = client.delete(f"/v1/assets/{aid}/measurements/{seq}")
    assert r.status_code == 200, r.text
    events = _events(client)
    assert events[0]["id"] == raised[0]["id"] and events[0]["superseded_at"] is not None
    live = [e for e in events if e["superseded_at"] is None]
    assert [e["type"] for e in live] == ["raised"] and live[0]["seq"] > seq
    assert [a["since"]["id"] for a in client.get("/v1/alerts").json()["items"]] == [live[0]["id"]]


def test_deleting_a_rule_clears_what_it_holds_open(client):
    aid = _asset(client)
    rule = _rule(client, {"asset_id": aid, "condition": {"crack_mean_m": {"at_least": 0.0101}}})
    _post(client, aid, plate_measurements(2))
    assert client.delete(f"/v1/alert-rules/{rule['id']}").status_code == 204
    assert [e["type"] for e in _events(client)] == ["raised", "cleared"]
    assert client.get(f"/v1/alert-rules/{rule['id']}").status_code == 404
    _post(client, aid, plate_measurements(3)[2:])
    assert len(_events(client)) == 2


def test_a_fleet_rule_applies_to_the_fleet_only(client):
    inside = _asset(client, name="in", fleet="f1")
    outside = _asset(client, name="out")
    _rule(client, {"fleet": "f1", "condition": {"crack_mean_m": {"at_least": 0.0101}}})
    for aid in (inside, outside):
        _post(client, aid, plate_measurements(2))
    assert {e["asset"] for e in _events(client)} == {inside}


def test_another_tenant_sees_none_of_it(keyed_client):
    acme, zeta = {"Authorization": "Bearer k-acme"}, {"Authorization": "Bearer k-zeta"}
    aid = _asset(keyed_client, headers=acme)
    rule = _rule(keyed_client, {"asset_id": aid, "condition": {"crack_mean_m": {"at_least": 0.0101}}}, acme)
    _post(keyed_client, aid, plate_measurements(2), headers=acme)
    assert len(_events(keyed_client, headers=acme)) == 1
    assert _events(keyed_client, headers=zeta) == []
    assert keyed_client.get("/v1/alerts", headers=zeta).json() == {"items": [], "total": 0}
    assert keyed_client.get("/v1/alert-rules", headers=zeta).json()["total"] == 0
    assert keyed_client.get(f"/v1/alert-rules/{rule['id']}", headers=zeta).status_code == 404
    assert keyed_client.delete(f"/v1/alert-rules/{rule['id']}", headers=zeta).status_code == 404
    r = keyed_client.post("/v1/alert-rules", json={"asset_id": aid, "condition": RISK}, headers=zeta)
    assert r.status_code == 422  # acme's asset does not exist for zeta
    # zeta's own tenant-wide rule does not see acme's assets
    _rule(keyed_client, {"condition": {"crack_mean_m": {"at_least": 0.0101}}}, zeta)
    _post(keyed_client, aid, plate_measurements(3)[2:], headers=acme)
    assert _events(keyed_client, headers=zeta) == []
    assert keyed_client.get("/v1/events", headers={}).status_code == 401


def test_an_asset_without_rules_reads_nothing_more_per_measurement(client):
    """The hot path of an asset no rule applies to: no read beyond the ones it made before rules
    existed, and one indexed read of the tenant's rule generation in the write."""
    from sqlalchemy import event

    from app.db.session import get_engine

    aid = _asset(client)
    other = _asset(client, name="other")
    _rule(client, {"asset_id": other, "condition": RISK})
    _post(client, aid, plate_measurements(2))  # warm: sessions and the tenant's rules cached
    statements: list[str] = []

    def seen(conn, cursor, statement, *args):
        statements.append(statement)

    engine = get_engine()
    event.listen(engine, "before_cursor_execute", seen)
    try:
        _post(client, aid, plate_measurements(3)[2:])
    finally:
        event.remove(engine, "before_cursor_execute", seen)
    assert not any("alert_events" in s or "alert_rules" in s for s in statements), statements


def test_the_dashboard_shows_open_alerts_on_the_fleet_and_asset_pages(client):
    aid = _asset(client)
    _rule(client, {"asset_id": aid, "condition": {"crack_mean_m": {"at_least": 0.0101}}})
    _post(client, aid, plate_measurements(2))
    assert 'id="alerts"' in client.get("/ui/").text
    assert "asset-alerts" in client.get("/ui/static/ui.js").text
    script = client.get("/ui/static/alerts.js").text  # draws them, on the overview, the asset and the alerts pages
    assert "/v1/alerts" in script and "/v1/alert-rules" in script and "/v1/events" in script
    (alert,) = client.get("/v1/alerts", params={"asset": aid}).json()["items"]
    assert alert["asset"] == aid and alert["since"]["type"] == "raised"
    assert client.get("/v1/alerts", params={"asset": "someone-else"}).json()["items"] == []


@pytest.mark.slow  # starts the service as a real process
def test_a_rule_created_on_one_worker_is_evaluated_by_the_other(tmp_path):
    """Each worker caches the tenant's rules; a rule created through one worker reaches the other's
    next measurement (its write finds the tenant's rule generation changed and computes again)."""
    from app import serve
    from tests.processes import Served

    if not serve.can_hand_off():
        pytest.skip("no descriptor passing on this platform")
    srv = Served(tmp_path, workers=2)
    try:
        srv.wait_started(2)
        conns = [srv.connect() for _ in range(2)]
        for conn in conns:
            conn.connect()
        assert len({srv.worker_of(conn) for conn in conns}) == 2

        def call(conn, method, path, body=None):
            conn.request(method, path, None if body is None else json.dumps(body), {"Content-Type": "application/json"})
            response = conn.getresponse()
            return response.status, json.loads(response.read() or b"null")

        first, second = conns
        status, asset = call(first, "POST", "/v1/assets", asset_body(n_particles=200))
        assert status == 201
        readings = plate_measurements(3)
        # both workers have the asset and the (empty) rules cached
        for conn, m in zip(conns, readings[:2], strict=True):
            assert call(conn, "POST", f"/v1/assets/{asset['id']}/measurements", {"measurements": [m]})[0] == 200
        status, _ = call(first, "POST", "/v1/alert-rules",
                         {"asset_id": asset["id"], "condition": {"crack_mean_m": {"at_least": 0.0101}}})
        assert status == 201
        assert call(second, "POST", f"/v1/assets/{asset['id']}/measurements", {"measurements": readings[2:]})[0] == 200
        status, events = call(first, "GET", "/v1/events")
        assert [(e["type"], e["seq"]) for e in events["items"]] == [("raised", 3)]
        for conn in conns:
            conn.close()
    finally:
        srv.stop()


# --- limits: ALERT_RULES_PER_ASSET and ALERT_RULES_PER_TENANT -----------------------------------

@pytest.fixture
def rule_limits(monkeypatch):
    from app.config import get_settings

    def set_limits(per_asset: int, per_tenant: int) -> None:
        monkeypatch.setenv("ALERT_RULES_PER_ASSET", str(per_asset))
        monkeypatch.setenv("ALERT_RULES_PER_TENANT", str(per_tenant))
        get_settings.cache_clear()

    yield set_limits
    get_settings.cache_clear()


def _refused(client, body, loc, limit, headers=None) -> None:
    before = client.get("/v1/alert-rules", headers=headers).json()["total"]
    problem = assert_problem(client.post("/v1/alert-rules", json=body, headers=headers), 422, loc)
    assert limit in problem["detail"] and limit in problem["errors"][0]["msg"]
    assert client.get("/v1/alert-rules", headers=headers).json()["total"] == before  # nothing stored


def test_the_rules_that_may_apply_to_an_asset_are_limited(client, rule_limits):
    rule_limits(per_asset=3, per_tenant=100)
    a, b = _asset(client), _asset(client, name="b")
    crack = {"crack_mean_m": {"at_least": 0.02}}
    for _ in range(2):
        _rule(client, {"asset_id": a, "condition": crack})
    _rule(client, {"condition": crack})  # for every asset: it counts on a as on b
    _refused(client, {"asset_id": a, "component": "c1", "condition": crack}, ["body", "asset_id"],
             "ALERT_RULES_PER_ASSET")
    _refused(client, {"condition": crack}, ["body"], "ALERT_RULES_PER_ASSET")  # a would have 4
    _refused(client, {"fleet": "line-2", "condition": crack}, ["body"], "ALERT_RULES_PER_ASSET")
    for _ in range(2):  # b has the shared rule and room for two of its own
        _rule(client, {"asset_id": b, "condition": crack})
    _refused(client, {"asset_id": b, "condition": crack}, ["body", "asset_id"], "ALERT_RULES_PER_ASSET")
    own = next(r for r in client.get("/v1/alert-rules").json()["items"] if r["asset_id"] == a)
    assert client.delete(f"/v1/alert-rules/{own['id']}").status_code == 204  # a place again
    _rule(client, {"asset_id": a, "condition": crack})


def test_the_rules_of_a_tenant_are_limited_and_another_tenant_keeps_its_own_count(keyed_client, rule_limits):
    rule_limits(per_asset=50, per_tenant=3)
    acme, zeta = {"X-API-Key": "k-acme"}, {"X-API-Key": "k-zeta"}
    crack = {"crack_mean_m": {"at_least": 0.02}}
    aid = _asset(keyed_client, headers=acme)
    _rule(keyed_client, {"asset_id": aid, "condition": crack}, headers=acme)
    for _ in range(2):
        _rule(keyed_client, {"condition": crack}, headers=acme)
    _refused(keyed_client, {"asset_id": aid, "condition": crack}, ["body"], "ALERT_RULES_PER_TENANT", headers=acme)
    _refused(keyed_client, {"condition": crack}, ["body"], "ALERT_RULES_PER_TENANT", headers=acme)
    for _ in range(3):
        _rule(keyed_client, {"condition": crack}, headers=zeta)


def test_rule_creations_racing_for_the_last_places_cannot_all_get_them(client, rule_limits):
    import threading

    rule_limits(per_asset=3, per_tenant=100)
    aid = _asset(client)
    statuses: list[int] = []
    start = threading.Barrier(6)

    def create() -> None:
        start.wait()
        r = client.post("/v1/alert-rules", json={"asset_id": aid, "condition": {"crack_mean_m": {"at_least": 0.02}}})
        statuses.append(r.status_code)

    threads = [threading.Thread(target=create) for _ in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(statuses) == [201, 201, 201, 422, 422, 422]
    assert client.get("/v1/alert-rules").json()["total"] == 3


def test_a_reading_under_many_rules_computes_each_kind_of_value_once(client, monkeypatch):
    """Under rules of every kind with different levels, a reading sorts the RUL sample once per
    kind (not once per rule), and each rule still decides on its own value."""
    from app.services import alert_evaluator

    aid = _asset(client)
    conditions = ([{"failure_probability": {"horizon_cycles": 900 + 50 * i, "at_least": 0.2}} for i in range(10)]
                  + [{"rul_quantile": {"q": 0.05 + 0.05 * i, "at_most": 500}} for i in range(10)])
    for condition in conditions:
        _rule(client, {"asset_id": aid, "condition": condition})
    batches: dict[str, list[list[float]]] = {"probabilities": [], "quantiles": []}
    for name, key in (("failure_probabilities", "probabilities"), ("weighted_quantiles", "quantiles")):
        real = getattr(alert_evaluator, name)
        monkeypatch.setattr(alert_evaluator, name, lambda *a, real=real, key=key: batches[key].append(a[2]) or real(*a))
    _post(client, aid, READINGS[:21])
    # one batch of each kind per reading, holding the 10 rules' levels, not one computation per rule
    assert [len(levels) for levels in batches["probabilities"]] == [10] * 21
    assert [len(levels) for levels in batches["quantiles"]] == [10] * 21
    raised = {e["rule"]: e["values"] for e in _events(client) if e["type"] == "raised"}
    probabilities = [v["failure_probability"] for v in raised.values() if "failure_probability" in v]
    assert len(set(probabilities)) > 1  # each horizon its own value


def test_a_disabled_rule_clears_what_it_holds_open_and_decides_nothing_until_enabled(client):
    aid = _asset(client)
    rule = _rule(client, {"asset_id": aid, "condition": {"crack_mean_m": {"at_least": 0.0101}}})
    assert rule["enabled"] is True
    _post(client, aid, plate_measurements(2))
    assert [e["type"] for e in _events(client)] == ["raised"]
    r = client.patch(f"/v1/alert-rules/{rule['id']}", json={"enabled": False})
    assert r.status_code == 200, r.text
    assert r.json()["enabled"] is False and r.json()["condition"] == rule["condition"]
    events = _events(client)
    assert [e["type"] for e in events] == ["raised", "cleared"] and events[1]["seq"] == 0
    assert events[1]["values"] == {"rule_disabled": True}
    assert client.get("/v1/alerts").json()["total"] == 0
    # disabled: kept, listed as such, and a reading past its level raises nothing
    assert [x["enabled"] for x in client.get("/v1/alert-rules").json()["items"]] == [False]
    _post(client, aid, plate_measurements(3)[2:])
    assert len(_events(client)) == 2
    # disabling again changes nothing; enabling decides from the next reading on
    assert client.patch(f"/v1/alert-rules/{rule['id']}", json={"enabled": False}).status_code == 200
    assert len(_events(client)) == 2
    assert client.patch(f"/v1/alert-rules/{rule['id']}", json={"enabled": True}).json()["enabled"] is True
    assert len(_events(client)) == 2
    _post(client, aid, plate_measurements(4)[3:])
    assert [e["type"] for e in _events(client)] == ["raised", "cleared", "raised"]
    r = client.patch(f"/v1/alert-rules/{rule['id']}", json={"enabled": "sometimes"})
    assert r.status_code == 422 and ["body", "enabled"] in [e["loc"] for e in r.json()["errors"]]
