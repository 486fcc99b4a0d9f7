"""Operations: database outages answer 503 with Retry-After, large answers are compressed, and
resource limits refuse with a problem naming the limit (docs/operations.md)."""

from __future__ import annotations

import json
import sqlite3

import pytest
from sqlalchemy.exc import OperationalError

from app.services import measurements
from tests.factories import asset_body, plate_measurements
from tests.helpers import assert_problem


def _asset(client, **kw):
    r = client.post("/v1/assets", json=asset_body(**kw))
    assert r.status_code == 201, r.text
    return r.json()["id"]


def _outage(*_args, **_kwargs):
    raise OperationalError("SELECT 1", {}, sqlite3.OperationalError("disk I/O error"))


@pytest.mark.parametrize("raw", [False, True])
def test_a_database_outage_is_a_503_with_retry_after_and_stores_nothing(client, monkeypatch, caplog, raw):
    aid = _asset(client)
    ms = plate_measurements(4)
    client.post(f"/v1/assets/{aid}/measurements", json={"measurements": ms[:2]})
    before = client.get(f"/v1/assets/{aid}/measurements").json()["total"]
    failure = ((lambda *a, **k: (_ for _ in ()).throw(sqlite3.OperationalError("database is locked")))
               if raw else _outage)
    monkeypatch.setattr(measurements, "load_trackers_for_write", failure)
    monkeypatch.setattr(measurements.tracker_cache(), "latest", lambda *a, **k: None)
    for _ in range(3):
        r = client.post(f"/v1/assets/{aid}/measurements", json={"measurements": ms[2:]})
        body = assert_problem(r, 503)
        assert r.headers["Retry-After"] == "5"
        assert body["type"] == "urn:resonance:problem:database-unavailable"
    # NDJSON: a 503 problem for the line, and the stream goes on
    lines = "".join(json.dumps(m) + "\n" for m in ms[2:])
    r = client.post(f"/v1/assets/{aid}/measurements", content=lines, headers={"content-type": "application/x-ndjson"})
    assert [json.loads(line)["status"] for line in r.text.splitlines()] == [503, 503]
    monkeypatch.undo()
    assert client.get(f"/v1/assets/{aid}/measurements").json()["total"] == before
    # back: the same request is applied
    assert client.post(f"/v1/assets/{aid}/measurements", json={"measurements": ms[2:]}).json()["applied"] == 2
    assert "resonance_database_unavailable_total" in client.get("/metrics").text


def test_large_answers_are_gzipped_for_clients_that_ask(database_url, monkeypatch):
    """At or above GZIP_MINIMUM_BYTES (here 2,000) an answer is gzip-compressed when the client
    accepts it, below it or without Accept-Encoding it is not; the JSON is the same either way."""
    import gzip

    from fastapi.testclient import TestClient

    from app.main import create_app
    from tests.helpers import clear_caches

    monkeypatch.setenv("GZIP_MINIMUM_BYTES", "2000")
    clear_caches()
    with TestClient(create_app()) as client:
        aid = _asset(client)
        client.post(f"/v1/assets/{aid}/measurements", json={"measurements": plate_measurements(10)})
        path = f"/v1/assets/{aid}/history"
        plain = client.get(path, headers={"accept-encoding": "identity"})
        assert "content-encoding" not in plain.headers and len(plain.content) > 2000
        raw = client.stream("GET", path, headers={"accept-encoding": "gzip"})
        with raw as r:
            body = b"".join(r.iter_raw())
            assert r.headers["content-encoding"] == "gzip" and "accept-encoding" in r.headers["vary"].lower()
        assert json.loads(gzip.decompress(body)) == plain.json()
        assert len(body) < len(plain.content) / 3
        small = client.get("/healthz", headers={"accept-encoding": "gzip"})
        assert "content-encoding" not in small.headers
    clear_caches()


def test_particle_limits_are_refused_naming_the_limit(client, monkeypatch):
    monkeypatch.setenv("MAX_PARTICLES_PER_COMPONENT", "1000")
    monkeypatch.setenv("MAX_PARTICLES_PER_ASSET", "1500")
    from app.config import get_settings

    get_settings.cache_clear()
    try:
        r = client.post("/v1/assets", json=asset_body(n_particles=1200))
        body = assert_problem(r, 422, ["body", "components", 0, "estimator", "n_particles"])
        assert "1,200 particles exceed the limit of 1,000 per component (MAX_PARTICLES_PER_COMPONENT)" in body["detail"]
        r = client.post("/v1/assets", json=asset_body(n_particles=800, components=["a", "b"]))
        body = assert_problem(r, 422, ["body", "components"])
        assert "1,600 particles in all exceed the limit of 1,500 per asset" in body["detail"]
        assert client.get("/v1/assets").json()["total"] == 0
        assert client.post("/v1/assets", json=asset_body(n_particles=700, components=["a", "b"])).status_code == 201
    finally:
        get_settings.cache_clear()
