"""Measurement ingest: batch, one by one, NDJSON and WebSocket give bit-identical
sessions; duplicates are not applied twice; rejected requests change nothing."""

from __future__ import annotations

import json
import math
import threading

import pytest

from tests.factories import asset_body, plate_measurements
from tests.helpers import assert_problem

N_MEAS = 8


def _new_asset(client, **kw):
    r = client.post("/v1/assets", json=asset_body(**kw))
    assert r.status_code == 201, r.text
    return r.json()["id"]


def _post(client, aid, ms, status=200):
    r = client.post(f"/v1/assets/{aid}/measurements", json={"measurements": ms})
    assert r.status_code == status, r.text
    return r.json()


def _snapshot(client, aid):
    state = client.get(f"/v1/assets/{aid}/state").json()
    rul = client.get(f"/v1/assets/{aid}/rul").json()
    for body in (state, rul):
        body.pop("asset_id")
    return state, rul


@pytest.mark.parametrize("method", ["pf", "coupling_aware"])
def test_batch_equals_one_by_one_equals_ndjson_equals_websocket(client, method):
    ms = plate_measurements(N_MEAS)
    batch = _new_asset(client, name="batch", method=method)
    single = _new_asset(client, name="single", method=method)
    nd = _new_asset(client, name="ndjson", method=method)
    ws = _new_asset(client, name="ws", method=method)

    _post(client, batch, ms)
    for m in ms:
        _post(client, single, [m])
    lines = "".join(json.dumps(m) + "\n" for m in ms)
    r = client.post(f"/v1/assets/{nd}/measurements", content=lines,
                    headers={"content-type": "application/x-ndjson"})
    assert r.status_code == 200 and r.headers["content-type"].startswith("application/x-ndjson")
    estimates = [json.loads(line) for line in r.text.splitlines()]
    assert [e["cycles"] for e in estimates] == [m["cycles"] for m in ms]
    assert all(e["applied"] and not e["duplicate"] for e in estimates)
    with client.websocket_connect(f"/v1/assets/{ws}/stream") as sock:
        replies = []
        for m in ms:
            sock.send_text(json.dumps(m))
            replies.append(sock.receive_json())
    assert [e["state"] for e in replies] == [e["state"] for e in estimates]

    reference = _snapshot(client, batch)
    for other in (single, nd, ws):
        assert _snapshot(client, other) == reference


def test_split_batches_equal_one_batch(client):
    ms = plate_measurements(N_MEAS)
    whole, split = _new_asset(client, name="whole"), _new_asset(client, name="split")
    _post(client, whole, ms)
    _post(client, split, ms[:3])
    _post(client, split, ms[3:])
    assert _snapshot(client, whole) == _snapshot(client, split)


def test_resending_is_a_duplicate_not_applied_twice(client):
    aid = _new_asset(client)
    ms = plate_measurements(4)
    for m, key in zip(ms, "abcd", strict=True):
        m["id"] = key
    _post(client, aid, ms)
    before = _snapshot(client, aid)
    again = _post(client, aid, ms)
    assert again["applied"] == 0 and again["duplicates"] == 4
    assert _snapshot(client, aid) == before
    mixed = _post(client, aid, ms[2:] + plate_measurements(5)[4:])
    assert mixed["applied"] == 1 and mixed["duplicates"] == 2
    assert client.get(f"/v1/assets/{aid}/measurements").json()["total"] == 5


def test_duplicate_by_content_without_id(client):
    aid = _new_asset(client)
    ms = plate_measurements(3)
    _post(client, aid, ms)
    assert _post(client, aid, [ms[1]])["duplicates"] == 1


def test_duplicate_inside_one_batch(client):
    aid = _new_asset(client)
    m = plate_measurements(1)[0]
    result = _post(client, aid, [m, dict(m)])
    assert result["applied"] == 1 and result["duplicates"] == 1


def _rejects(client, aid, ms, status, loc=None):
    before = _snapshot(client, aid)
    count = client.get(f"/v1/assets/{aid}/measurements").json()["total"]
    r = client.post(f"/v1/assets/{aid}/measurements", json={"measurements": ms})
    body = assert_problem(r, status, loc)
    assert _snapshot(client, aid) == before
    assert client.get(f"/v1/assets/{aid}/measurements").json()["total"] == count
    assert client.get(f"/v1/assets/{aid}/history").json()["total"] == count
    return body


def test_conflicts_are_409_and_change_nothing(client):
    aid = _new_asset(client)
    ms = plate_measurements(4)
    ms[0]["id"] = "first"
    _post(client, aid, ms[:3])
    older = dict(ms[3], cycles=150.0)
    _rejects(client, aid, [ms[3], older], 409, ["body", "measurements", 1, "cycles"])
    changed = dict(ms[1], value=ms[1]["value"] + 0.001)
    _rejects(client, aid, [changed], 409, ["body", "measurements", 0, "value"])
    reused = dict(ms[3], id="first")
    _rejects(client, aid, [reused], 409, ["body", "measurements", 0, "id"])
    equal_cycles = [ms[3], dict(ms[3], value=ms[3]["value"] + 0.002)]
    _rejects(client, aid, equal_cycles, 409)


@pytest.mark.parametrize("bad,loc", [
    ({"value": -0.001}, ["body", "measurements", 1, "value"]),
    ({"cycles": -1}, ["body", "measurements", 1, "cycles"]),
    ({"value": "wide"}, ["body", "measurements", 1, "value"]),
    ({"component": "nope"}, ["body", "measurements", 1, "component"]),
    ({"sigma_m": 0}, ["body", "measurements", 1, "sigma_m"]),
    ({"extra": 1}, ["body", "measurements", 1, "extra"]),
])
def test_invalid_measurements_are_422_and_change_nothing(client, bad, loc):
    aid = _new_asset(client)
    _post(client, aid, plate_measurements(2))
    ms = plate_measurements(4)[2:]
    ms[1].update(bad)
    _rejects(client, aid, ms, 422, loc)


@pytest.mark.parametrize("token", ["NaN", "Infinity", "-Infinity"])
def test_non_finite_numbers_are_422(client, token):
    aid = _new_asset(client)
    raw = '{"measurements": [{"component": "c1", "cycles": 100, "value": %s}]}' % token
    r = client.post(f"/v1/assets/{aid}/measurements", content=raw, headers={"content-type": "application/json"})
    assert_problem(r, 422, ["body", "measurements", 0, "value"])
    assert client.get(f"/v1/assets/{aid}/measurements").json()["total"] == 0


def test_bad_bodies(client):
    aid = _new_asset(client)
    url = f"/v1/assets/{aid}/measurements"
    assert_problem(client.post(url, content=b"{", headers={"content-type": "application/json"}), 422)
    assert_problem(client.post(url, json={"measurements": []}), 422, ["body", "measurements"])
    assert_problem(client.post(url, content=b"x", headers={"content-type": "text/plain"}), 415)
    assert_problem(client.post("/v1/assets/none/measurements", json={"measurements": plate_measurements(1)}), 404)


def test_ndjson_to_an_unknown_or_foreign_asset_is_refused_before_streaming(keyed_client):
    acme, zeta = {"X-API-Key": "k-acme"}, {"X-API-Key": "k-zeta"}
    aid = keyed_client.post("/v1/assets", json=asset_body(), headers=acme).json()["id"]
    line = (json.dumps(plate_measurements(1)[0]) + "\n").encode()
    for asset, headers in (("none", acme), (aid, zeta)):
        r = keyed_client.post(f"/v1/assets/{asset}/measurements", content=line,
                              headers={**headers, "content-type": "application/x-ndjson"})
        assert_problem(r, 404)
    assert keyed_client.get(f"/v1/assets/{aid}/measurements", headers=acme).json()["total"] == 0


def test_ndjson_reports_bad_lines_and_keeps_going(client):
    aid = _new_asset(client)
    ms = plate_measurements(3)
    body = json.dumps(ms[0]) + "\n{oops\n" + json.dumps(dict(ms[1], value=-1)) + "\n" + json.dumps(ms[1]) + "\n"
    r = client.post(f"/v1/assets/{aid}/measurements", content=body,
                    headers={"content-type": "application/x-ndjson"})
    out = [json.loads(line) for line in r.text.splitlines()]
    assert out[0]["applied"] is True
    assert out[1]["status"] == 422 and out[1]["errors"][0]["loc"][:3] == ["body", "line", 2]
    assert out[2]["status"] == 422 and out[2]["errors"][0]["loc"] == ["body", "line", 3, "value"]
    assert out[3]["applied"] is True
    assert client.get(f"/v1/assets/{aid}/measurements").json()["total"] == 2


def test_websocket_errors_do_not_close_the_socket(client):
    aid = _new_asset(client)
    ms = plate_measurements(2)
    with client.websocket_connect(f"/v1/assets/{aid}/stream") as sock:
        sock.send_text("not json")
        assert sock.receive_json()["status"] == 422
        sock.send_text(json.dumps(ms[1]))
        assert sock.receive_json()["applied"] is True
        sock.send_text(json.dumps(ms[0]))
        assert sock.receive_json()["status"] == 409
        sock.send_text(json.dumps(ms[1]))
        assert sock.receive_json()["duplicate"] is True


def test_websocket_needs_a_key(keyed_client):
    aid = keyed_client.post("/v1/assets", json=asset_body(), headers={"X-API-Key": "k-acme"}).json()["id"]
    with keyed_client.websocket_connect(f"/v1/assets/{aid}/stream") as sock:
        assert sock.receive_json()["status"] == 401
    with keyed_client.websocket_connect(f"/v1/assets/{aid}/stream?api_key=k-acme") as sock:
        sock.send_text(json.dumps(plate_measurements(1)[0]))
        assert sock.receive_json()["applied"] is True


def test_replay_rebuilds_the_same_state(client):
    aid = _new_asset(client, method="coupling_aware")
    _post(client, aid, plate_measurements(6))
    before = _snapshot(client, aid)
    history = client.get(f"/v1/assets/{aid}/history").json()
    r = client.post(f"/v1/assets/{aid}/replay")
    assert r.status_code == 200, r.text
    assert _snapshot(client, aid) == before
    assert client.get(f"/v1/assets/{aid}/history").json() == history


def test_outliers_and_gaps_stay_finite(client):
    aid = _new_asset(client, method="pf_upi")
    ms = [{"component": "c1", "cycles": 1, "value": 0.01},
          {"component": "c1", "cycles": 2, "value": 0.0100001},
          {"component": "c1", "cycles": 500, "value": 0.5},
          {"component": "c1", "cycles": 10_000_000, "value": 0.02}]
    state = _post(client, aid, ms)["state"]["components"][0]
    flat = json.dumps(state)
    assert "NaN" not in flat and "Infinity" not in flat
    assert math.isfinite(state["crack_m"]["mean"])


def test_concurrent_posts_are_serialised_per_asset_and_parallel_across_assets(client):
    ms = plate_measurements(N_MEAS)
    shared = _new_asset(client, name="shared")
    sequential = _new_asset(client, name="sequential")
    own = [_new_asset(client, name=f"own-{i}") for i in range(8)]
    _post(client, sequential, ms)
    errors: list[str] = []

    applied = [0] * 8

    def shared_worker(i: int) -> None:
        # Every thread sends the whole series in order: each measurement is
        # applied by exactly one thread and answered as a duplicate to the rest.
        for m in ms:
            r = client.post(f"/v1/assets/{shared}/measurements", json={"measurements": [m]})
            if r.status_code != 200:
                errors.append(r.text)
                return
            applied[i] += r.json()["applied"]

    def own_worker(i: int) -> None:
        for m in ms:
            r = client.post(f"/v1/assets/{own[i]}/measurements", json={"measurements": [m]})
            if r.status_code != 200:
                errors.append(r.text)

    threads = [threading.Thread(target=shared_worker, args=(i,)) for i in range(8)]
    threads += [threading.Thread(target=own_worker, args=(i,)) for i in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    assert sum(applied) == N_MEAS
    reference = _snapshot(client, sequential)
    listed = client.get(f"/v1/assets/{shared}/measurements").json()
    assert [m["cycles"] for m in listed["items"]] == [m["cycles"] for m in ms]
    assert _snapshot(client, shared) == reference
    for aid in own:
        assert client.get(f"/v1/assets/{aid}/measurements").json()["total"] == N_MEAS
        assert _snapshot(client, aid) == reference


# ------------------------------------------------------------------ bounded, strictly typed readings
def _ndjson(client, aid, lines):
    r = client.post(f"/v1/assets/{aid}/measurements", content="".join(json.dumps(x) + "\n" for x in lines),
                    headers={"content-type": "application/x-ndjson"})
    assert r.status_code == 200, r.text
    return [json.loads(line) for line in r.text.splitlines()]


#: every reading here was once accepted: "700" read as 700 cycles, true as a 1 m noise, 1e308 cycles
#: (after which every later reading of the component was a 409 until it was retracted)
UNTYPED = [
    ({"cycles": "700"}, "cycles"), ({"value": "0.0102"}, "value"), ({"sigma_m": True}, "sigma_m"),
    ({"cycles": True}, "cycles"), ({"force": 1}, "force"), ({"force": "true"}, "force"),
    ({"cycles": 1e308}, "cycles"), ({"cycles": 1.0000001e12}, "cycles"), ({"sigma_m": 2.0}, "sigma_m"),
    ({"sigma_m": 1e-12}, "sigma_m"), ({"value": 1e308}, "value"),
]


@pytest.mark.parametrize("bad, field", UNTYPED)
def test_a_reading_out_of_bounds_or_of_the_wrong_type_is_422_on_every_path(client, bad, field):
    """JSON batch, NDJSON line and WebSocket message alike: 422 at the field, nothing stored, and the
    component takes the next good reading."""
    aid = _new_asset(client)
    good = plate_measurements(2)
    wrong = dict(good[0], **bad)
    _rejects(client, aid, [wrong], 422, ["body", "measurements", 0, field])
    out = _ndjson(client, aid, [wrong])
    assert out[0]["status"] == 422 and out[0]["errors"][0]["loc"] == ["body", "line", 1, field]
    with client.websocket_connect(f"/v1/assets/{aid}/stream") as sock:
        sock.send_text(json.dumps(wrong))
        answer = sock.receive_json()
        assert answer["status"] == 422 and answer["errors"][0]["loc"] == ["message", 1, field]
    assert client.get(f"/v1/assets/{aid}/measurements").json()["total"] == 0
    assert _post(client, aid, good)["applied"] == 2


def test_the_bound_on_cycles_is_inclusive(client):
    aid = _new_asset(client)
    _post(client, aid, [{"component": "c1", "cycles": 1e12, "value": 0.0101, "force": True}])
    assert client.get(f"/v1/assets/{aid}/measurements").json()["items"][0]["cycles"] == 1e12


@pytest.mark.parametrize("seq", [2**63, 2**64 + 5, 0, -1])
def test_a_seq_outside_int64_is_422_on_retraction_and_correction(client, seq):
    aid = _new_asset(client)
    _post(client, aid, plate_measurements(2))
    before = client.get(f"/v1/assets/{aid}/measurements").json()
    assert_problem(client.delete(f"/v1/assets/{aid}/measurements/{seq}"), 422, ["path", "seq"])
    assert_problem(client.patch(f"/v1/assets/{aid}/measurements/{seq}", json={"value": 0.011}), 422, ["path", "seq"])
    assert client.get(f"/v1/assets/{aid}/measurements").json() == before
    assert client.get(f"/v1/assets/{aid}/measurement-changes").json()["total"] == 0


def test_the_largest_seq_is_a_404_not_a_500(client):
    aid = _new_asset(client)
    assert_problem(client.delete(f"/v1/assets/{aid}/measurements/{2**63 - 1}"), 404)


@pytest.mark.parametrize("body, field", [({"value": "0.011"}, "value"), ({"sigma_m": True}, "sigma_m"),
                                         ({"value": 0.011, "force": 1}, "force"), ({"sigma_m": 5.0}, "sigma_m")])
def test_a_correction_of_the_wrong_type_is_422_and_changes_nothing(client, body, field):
    aid = _new_asset(client)
    _post(client, aid, plate_measurements(2))
    before = client.get(f"/v1/assets/{aid}/measurements").json()
    assert_problem(client.patch(f"/v1/assets/{aid}/measurements/2", json=body), 422, ["body", field])
    assert client.get(f"/v1/assets/{aid}/measurements").json() == before
    assert client.get(f"/v1/assets/{aid}/measurement-changes").json()["total"] == 0
