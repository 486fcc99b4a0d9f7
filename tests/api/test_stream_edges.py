"""The edges of the streaming routes: an outage when a WebSocket opens, a client that hangs up
mid-NDJSON, and how WebSocket sessions are counted in the request metrics."""

from __future__ import annotations

import asyncio
import json
import sqlite3

import pytest
from sqlalchemy.exc import OperationalError
from starlette.websockets import WebSocketDisconnect

from app.api.routes import measurements as routes
from tests.factories import asset_body, plate_measurements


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


def test_a_client_hanging_up_mid_ndjson_keeps_what_was_answered_and_is_no_error(client, caplog):
    """Driven at the ASGI level: one line arrives, then the client disconnects."""
    aid = client.post("/v1/assets", json=asset_body()).json()["id"]
    first = (json.dumps(plate_measurements(1)[0]) + "\n").encode()
    incoming = [{"type": "http.request", "body": first, "more_body": True}, {"type": "http.disconnect"}]
    sent: list[dict] = []

    async def receive():
        return incoming.pop(0) if incoming else {"type": "http.disconnect"}

    async def send(message):
        sent.append(message)

    scope = {"type": "http", "asgi": {"version": "3.0"}, "http_version": "1.1", "method": "POST",
             "scheme": "http", "path": f"/v1/assets/{aid}/measurements", "raw_path": b"", "root_path": "",
             "query_string": b"", "headers": [(b"content-type", b"application/x-ndjson"), (b"host", b"test")],
             "client": ("127.0.0.1", 1), "server": ("test", 80)}
    asyncio.run(client.app(scope, receive, send))
    start = next(m for m in sent if m["type"] == "http.response.start")
    assert start["status"] == 200
    lines = [json.loads(line) for m in sent if m["type"] == "http.response.body"
             for line in m.get("body", b"").decode().splitlines() if line]
    assert len(lines) == 1 and lines[0]["applied"] is True
    assert not [r for r in caplog.records if r.levelname == "ERROR"]
    assert client.get(f"/v1/assets/{aid}/measurements").json()["total"] == 1
