"""Metrics across worker processes (prometheus-client multi-process mode), and logs that never
hold a key: the redaction of keys and tokens in URLs and logged scopes, checked on a real server's
log too."""

from __future__ import annotations

import json
import logging
import math
import os
import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

from app import serve
from app.observability import MULTIPROCESS_ENV, RedactSecretsFilter, redact_query
from tests.factories import asset_body, plate_measurements
from tests.processes import Served

REPO = Path(__file__).resolve().parents[1]


def _python(code: str, metrics_dir: Path) -> str:
    env = {**os.environ, MULTIPROCESS_ENV: str(metrics_dir)}
    done = subprocess.run([sys.executable, "-c", code], cwd=REPO, env=env, capture_output=True, text=True,
                          check=True, timeout=60)
    return done.stdout


def _sample(text: str, name: str) -> float:
    values = [line.split()[-1] for line in text.splitlines() if line.split(" ")[0] == name]
    assert len(values) == 1, f"{name} appears {len(values)} times in\n{text}"
    return float(values[0])


def test_metrics_sum_the_counters_of_every_process(tmp_path: Path):
    for applied, seconds in ((3, 0.002), (4, 0.03)):
        _python("from app.observability import ESTIMATOR_UPDATE_SECONDS as h, MEASUREMENTS_APPLIED as m\n"
                f"m.inc({applied}); h.observe({seconds})", tmp_path)
    text = _python("import sys\nfrom app.observability import ACTIVE_ASSETS, metrics_text\n"
                   "ACTIVE_ASSETS.count = lambda: 5.0\nsys.stdout.write(metrics_text().decode())", tmp_path)
    assert _sample(text, "resonance_measurements_applied_total") == 7
    assert _sample(text, "resonance_estimator_update_seconds_count") == 2
    assert abs(_sample(text, "resonance_estimator_update_seconds_sum") - 0.032) < 1e-12
    assert _sample(text, 'resonance_estimator_update_seconds_bucket{le="0.0025"}') == 1
    assert _sample(text, "resonance_active_assets") == 5


def test_the_stored_assets_gauge_is_nan_until_the_application_sets_its_count(tmp_path: Path):
    text = _python("import sys\nfrom app.observability import metrics_text\n"
                   "sys.stdout.write(metrics_text().decode())", tmp_path)
    assert math.isnan(_sample(text, "resonance_active_assets"))


@pytest.mark.parametrize(("url", "logged"), [
    ("/ui/assets/a1/events?api_key=s3cret", "/ui/assets/a1/events?api_key=[redacted]"),
    ("/v1/assets?limit=5&API_KEY=s3cret&offset=0", "/v1/assets?limit=5&API_KEY=[redacted]&offset=0"),
    ("/x?token=s3cret&access_token=s3cret&x-api-key=s3cret;apikey=s3cret",
     "/x?token=[redacted]&access_token=[redacted]&x-api-key=[redacted];apikey=[redacted]"),
    ("/x?api%5Fkey=s3cret", "/x?api%5Fkey=[redacted]"),  # the name as the application decodes it
    ("/x?keyword=1&tokens=2&limit=3", "/x?keyword=1&tokens=2&limit=3"),  # other parameters are kept
    ("/v1/assets/a1", "/v1/assets/a1"),
])
def test_keys_and_tokens_in_a_url_are_redacted(url: str, logged: str):
    assert redact_query(url) == logged


def test_the_filter_redacts_a_record_s_arguments_and_a_logged_scope():
    scope = {"type": "http", "query_string": b"api_key=s3cret&limit=1",
             "headers": [(b"host", b"h"), (b"x-api-key", b"s3cret"), (b"Authorization", b"Bearer s3cret")]}
    record = logging.LogRecord("uvicorn.access", logging.INFO, __file__, 1, '%s - "%s %s HTTP/%s" %d',
                               ("127.0.0.1:5", "GET", "/a?token=s3cret", "1.1", 200), None)
    scoped = logging.LogRecord("uvicorn.asgi", 5, __file__, 1, "ASGI [%d] Started scope=%s", (1, scope), None)
    for r in (record, scoped):
        assert RedactSecretsFilter().filter(r) is True  # rewritten, never dropped
    assert record.getMessage() == '127.0.0.1:5 - "GET /a?token=[redacted] HTTP/1.1" 200'
    text = scoped.getMessage()
    assert "s3cret" not in text and "limit=1" in text and "(b'host', b'h')" in text
    assert scope["headers"][1] == (b"x-api-key", b"s3cret")  # the application's own scope is not touched


@pytest.mark.slow  # starts the service as a real process
@pytest.mark.skipif(not serve.can_hand_off(), reason="no descriptor passing on this platform")
def test_a_real_server_logs_no_key_at_its_most_verbose(tmp_path: Path):
    """``python -m app.serve`` with its access log at the trace level: the dashboard's events
    stream (key in a header), a key and tokens in query strings, a WebSocket keyed by the URL."""
    from websockets.sync.client import connect

    secret = uuid.uuid4().hex
    srv = Served(tmp_path, workers=2, keys=f"acme:{secret}", access_log=True, log_level="trace")
    try:
        srv.wait_started(2)
        keyed = {"X-API-Key": secret}
        conn = srv.connect()
        conn.request("POST", "/v1/assets", json.dumps(asset_body()), {**keyed, "Content-Type": "application/json"})
        created = conn.getresponse()
        asset_id = json.loads(created.read())["id"]
        assert created.status == 201
        conn.request("GET", f"/ui/assets/{asset_id}/events", headers=keyed)  # the dashboard's way
        events = conn.getresponse()
        assert events.status == 200 and b"event: version" in events.readline() + events.readline()
        conn.close()
        for path, status in ((f"/ui/assets/{asset_id}/events?api_key={secret}", 401),  # not taken from a URL
                             (f"/v1/assets?token={secret}&access_token={secret}", 200),
                             (f"/v1/assets?api%5Fkey={secret}", 200)):
            conn = srv.connect()
            conn.request("GET", path, headers=keyed if status == 200 else {})
            answer = conn.getresponse()
            answer.read()
            assert answer.status == status, path
            conn.close()
        with connect(f"ws://127.0.0.1:{srv.port}/v1/assets/{asset_id}/stream?api_key={secret}") as sock:
            sock.send(json.dumps(plate_measurements(1)[0]))
            assert json.loads(sock.recv(timeout=30))["applied"] is True
        expected = [f'"WebSocket /v1/assets/{asset_id}/stream?api_key=[redacted]"',
                    f'"GET /ui/assets/{asset_id}/events?api_key=[redacted] HTTP/1.1" 401',
                    '"GET /v1/assets?token=[redacted]&access_token=[redacted] HTTP/1.1" 200',
                    '"GET /v1/assets?api%5Fkey=[redacted] HTTP/1.1" 200',
                    f'"GET /ui/assets/{asset_id}/events HTTP/1.1" 200']
        deadline = time.monotonic() + 20
        while not all(line in _messages(srv.log) for line in expected) and time.monotonic() < deadline:
            time.sleep(0.1)
    finally:
        srv.stop()
    log, messages = srv.log.read_text(), _messages(srv.log)
    assert [line for line in expected if line not in messages] == []
    assert "scope=" in messages  # the trace level wrote whole scopes, headers and all
    assert secret not in log


def _messages(log: Path) -> str:
    """The messages of a server's log, one per line: every line of it is a JSON object."""
    lines = [line for line in log.read_text().splitlines() if line.strip()]
    return "\n".join(json.loads(line)["msg"] for line in lines)


@pytest.mark.slow  # starts the service as a real process
def test_every_line_a_real_server_writes_is_json(tmp_path: Path):
    """uvicorn's own lines (start, stop, access lines when asked for) come as the application's
    JSON lines, so a log shipper reads one format."""
    srv = Served(tmp_path, workers=1, access_log=True)
    try:
        srv.wait_started(1)
        conn = srv.connect()
        conn.request("GET", "/healthz")
        assert conn.getresponse().status == 200
        conn.close()
    finally:
        srv.stop()
    entries = [json.loads(line) for line in srv.log.read_text().splitlines() if line.strip()]
    loggers = {e["logger"] for e in entries}
    assert {"uvicorn.error", "uvicorn.access", "app.access"} <= loggers
    assert any("Application startup complete" in e["msg"] for e in entries)
    assert all({"ts", "level", "logger", "msg", "pid"} <= set(e) for e in entries)


def test_uvicorn_access_lines_are_off_unless_asked_for():
    from app.serve import build_parser

    assert build_parser().parse_args([]).access_log is False
    assert build_parser().parse_args(["--access-log"]).access_log is True
