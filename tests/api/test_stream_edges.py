"""The edges of the streaming routes: an outage when a WebSocket opens, a client that hangs up
mid-NDJSON, how WebSocket sessions are counted in the request metrics, lines and messages that
cannot be read (each a problem of its own, the stream going on), the stream's total limit, and
a stream ended by a server that is stopping."""

from __future__ import annotations

import asyncio
import json
import sqlite3

import pytest
from sqlalchemy.exc import OperationalError
from starlette.websockets import WebSocketDisconnect

from app.api.routes import measurements as routes
from tests.factories import asset_body, plate_measurements
from tests.helpers import clear_caches

NDJSON = {"content-type": "application/x-ndjson"}


def _ws_counts(client) -> dict[str, float]:
    counts: dict[str, float] = {}
    for line in client.get("/metrics").text.splitlines():
        if line.startswith("resonance_http_requests_total{") and 'method="WS"' in line:
            status = line.split('status="')[1].split('"')[0]
            counts[status] = counts.get(status, 0.0) + float(line.split()[-1])
    return counts


def test_an_outage_when_a_websocket_opens_is_a_503_problem_and_close_1013(client, monkeypatch):
    aid = client.post("/v1/assets", json=asset_body()).json()["id"]

    def unreachable(*_args):
        raise OperationalError("SELECT 1", {}, sqlite3.OperationalError("unable to open database file"))

    monkeypatch.setattr(routes, "_check_asset", unreachable)
    with client.websocket_connect(f"/v1/assets/{aid}/stream") as sock:
        problem = sock.receive_json()
        assert problem["status"] == 503 and problem["type"] == "urn:resonance:problem:database-unavailable"
        with pytest.raises(WebSocketDisconnect) as closed:
            sock.receive_json()
    assert closed.value.code == 1013


def test_websocket_sessions_are_counted_as_101_or_403_never_500(client):
    aid = client.post("/v1/assets", json=asset_body()).json()["id"]
    before = _ws_counts(client)
    with client.websocket_connect(f"/v1/assets/{aid}/stream") as sock:
        sock.send_text(json.dumps(plate_measurements(1)[0]))
        assert sock.receive_json()["applied"] is True
    with client.websocket_connect("/v1/assets/no-such-asset/stream") as sock:
        assert sock.receive_json()["status"] == 404
    after = _ws_counts(client)
    delta = {k: after.get(k, 0.0) - before.get(k, 0.0) for k in after}
    assert delta.get("101") == 2 and delta.get("500", 0.0) == 0, delta


def _drive_ndjson(app, asset_id: str, receive) -> list[dict]:
    """POST an NDJSON body read through ``receive`` straight to the ASGI app; the answered lines."""
    sent: list[dict] = []

    async def send(message):
        sent.append(message)

    scope = {"type": "http", "asgi": {"version": "3.0"}, "http_version": "1.1", "method": "POST",
             "scheme": "http", "path": f"/v1/assets/{asset_id}/measurements", "raw_path": b"", "root_path": "",
             "query_string": b"", "headers": [(b"content-type", b"application/x-ndjson"), (b"host", b"test")],
             "client": ("127.0.0.1", 1), "server": ("test", 80)}
    asyncio.run(app(scope, receive, send))
    start = next(m for m in sent if m["type"] == "http.response.start")
    assert start["status"] == 200
    return [json.loads(line) for m in sent if m["type"] == "http.response.body"
            for line in m.get("body", b"").decode().splitlines() if line]


def test_a_client_hanging_up_mid_ndjson_keeps_what_was_answered_and_is_no_error(client, caplog):
    """Driven at the ASGI level: one line arrives, then the client disconnects."""
    aid = client.post("/v1/assets", json=asset_body()).json()["id"]
    first = (json.dumps(plate_measurements(1)[0]) + "\n").encode()
    incoming = [{"type": "http.request", "body": first, "more_body": True}, {"type": "http.disconnect"}]

    async def receive():
        return incoming.pop(0) if incoming else {"type": "http.disconnect"}

    lines = _drive_ndjson(client.app, aid, receive)
    assert len(lines) == 1 and lines[0]["applied"] is True
    assert not [r for r in caplog.records if r.levelname == "ERROR"]
    assert client.get(f"/v1/assets/{aid}/measurements").json()["total"] == 1


def test_ndjson_lines_that_cannot_be_read_are_problems_of_their_own_and_the_stream_goes_on(client):
    aid = client.post("/v1/assets", json=asset_body()).json()["id"]
    ms = [json.dumps(m).encode() for m in plate_measurements(3)]
    lines = [ms[0],
             b"[" * 60_000,  # nested past the decoder's recursion (it raised RecursionError and cut the stream)
             b'{"component": "c1", "cycles": 150, "value": "\xff"}',  # not UTF-8
             b"{oops",
             b"x" * (routes.MAX_LINE_BYTES + 1),
             ms[1],
             ms[2]]
    r = client.post(f"/v1/assets/{aid}/measurements", content=b"\n".join(lines) + b"\n", headers=NDJSON)
    assert r.status_code == 200
    out = [json.loads(line) for line in r.text.splitlines()]
    assert [o.get("status") for o in out] == [None, 422, 422, 422, 422, None, None]
    assert [o["errors"][0]["loc"] for o in out[1:5]] == [["body", "line", n] for n in (2, 3, 4, 5)]
    assert "nested too deeply" in out[1]["detail"] and out[2]["detail"] == "not UTF-8 text"
    assert f"longer than {routes.MAX_LINE_BYTES} bytes" in out[4]["detail"]
    assert out[0]["applied"] and out[5]["applied"] and out[6]["applied"]
    assert client.get(f"/v1/assets/{aid}/measurements").json()["total"] == 3


def test_an_ndjson_body_with_no_newline_is_one_overlong_line_and_stores_nothing(client):
    aid = client.post("/v1/assets", json=asset_body()).json()["id"]
    r = client.post(f"/v1/assets/{aid}/measurements", content=b"[" * (4 * 1024 * 1024), headers=NDJSON)
    out = [json.loads(line) for line in r.text.splitlines()]
    assert len(out) == 1 and out[0]["status"] == 422 and out[0]["errors"][0]["loc"] == ["body", "line", 1]
    assert client.get(f"/v1/assets/{aid}/measurements").json()["total"] == 0


def test_past_max_stream_bytes_the_stream_ends_with_a_413_line_and_keeps_what_it_answered(client, monkeypatch):
    aid = client.post("/v1/assets", json=asset_body()).json()["id"]
    monkeypatch.setenv("MAX_STREAM_BYTES", "2048")
    clear_caches()
    lines = [json.dumps(m).encode() + b"\n" for m in plate_measurements(40, step=10.0)]
    within = 0
    while sum(len(line) for line in lines[:within + 1]) <= 2048:
        within += 1
    r = client.post(f"/v1/assets/{aid}/measurements", content=b"".join(lines), headers=NDJSON)
    out = [json.loads(line) for line in r.text.splitlines()]
    assert len(out) == within + 1 and all(o["applied"] for o in out[:-1])
    last = out[-1]
    assert last["status"] == 413 and last["limit"] == "MAX_STREAM_BYTES" and last["max_bytes"] == 2048
    assert "MAX_STREAM_BYTES" in last["detail"]
    assert client.get(f"/v1/assets/{aid}/measurements").json()["total"] == within


def test_an_ndjson_stream_ends_with_a_503_line_when_the_server_stops(client, monkeypatch):
    """One line arrives, then the client sends nothing more; the server is asked to stop."""
    aid = client.post("/v1/assets", json=asset_body()).json()["id"]
    first = (json.dumps(plate_measurements(1)[0]) + "\n").encode()
    state = {"given": False, "stopping": False}

    async def receive():
        if not state["given"]:
            state["given"] = True
            return {"type": "http.request", "body": first, "more_body": True}
        state["stopping"] = True  # the stop arrives while the stream waits for the client
        await asyncio.Event().wait()

    monkeypatch.setattr(routes, "server_stopping", lambda: state["stopping"])
    lines = _drive_ndjson(client.app, aid, receive)
    assert [line.get("status") for line in lines] == [None, 503]
    assert lines[0]["applied"] is True and "stopping" in lines[1]["detail"]
    assert client.get(f"/v1/assets/{aid}/measurements").json()["total"] == 1


def test_websocket_messages_that_cannot_be_read_are_problems_and_the_socket_stays_open(client):
    aid = client.post("/v1/assets", json=asset_body()).json()["id"]
    ms = plate_measurements(2)
    with client.websocket_connect(f"/v1/assets/{aid}/stream") as sock:
        sock.send_text("[" * 60_000)  # closed the socket with 1006 before
        deep = sock.receive_json()
        assert deep["status"] == 422 and deep["errors"][0]["loc"] == ["message", 1]
        assert "nested too deeply" in deep["detail"]
        sock.send_bytes(b'{"component": "\xff"}')
        assert sock.receive_json()["detail"] == "not UTF-8 text"
        sock.send_bytes(b"x" * (routes.MAX_LINE_BYTES + 1))
        assert "longer than" in sock.receive_json()["detail"]
        sock.send_text(json.dumps(ms[0]))
        assert sock.receive_json()["applied"] is True
        sock.send_bytes(json.dumps(ms[1]).encode())  # a binary message of UTF-8 JSON is read as text
        assert sock.receive_json()["applied"] is True
    assert client.get(f"/v1/assets/{aid}/measurements").json()["total"] == 2
