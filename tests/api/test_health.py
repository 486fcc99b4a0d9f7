"""Liveness, readiness, metrics, request ids and problem+json for framework errors."""

from __future__ import annotations

from sqlalchemy import create_engine, text


def test_healthz(client):
    assert client.get("/healthz").json() == {"status": "ok"}


def test_readyz_at_head(client):
    r = client.get("/readyz")
    assert r.status_code == 200
    assert r.json()["migrations"] == "at head" and r.json()["database"] is True


def test_readyz_reports_a_database_behind_head(client, database_url):
    engine = create_engine(database_url)
    with engine.begin() as conn:
        conn.execute(text("UPDATE alembic_version SET version_num = 'old'"))
    engine.dispose()
    r = client.get("/readyz")
    assert r.status_code == 503
    assert r.json()["migrations"] == "behind" and r.json()["current_revision"] == "old"


def test_metrics_count_requests_by_route(client):
    client.get("/v1/systems")
    body = client.get("/metrics").text
    assert 'resonance_http_requests_total{method="GET",route="/v1/systems",status="200"}' in body
    assert "resonance_http_request_duration_seconds_bucket" in body


def test_request_id_is_echoed_or_made(client):
    assert client.get("/healthz", headers={"X-Request-ID": "abc-123"}).headers["x-request-id"] == "abc-123"
    made = client.get("/healthz").headers["x-request-id"]
    assert len(made) == 32


def test_unknown_route_and_method_are_problems(client):
    r = client.get("/v1/nothing-here")
    assert r.status_code == 404 and r.headers["content-type"].startswith("application/problem+json")
    r = client.put("/v1/systems")
    assert r.status_code == 405 and r.json()["status"] == 405
    assert r.headers["allow"] == "GET, POST", "Allow names every method served at the path"
    r = client.patch("/v1/systems/some-id")
    assert r.headers["allow"] == "DELETE, GET, PUT"


def test_oversized_body_is_413(client):
    r = client.post("/v1/systems", content=b"x" * (6 * 1024 * 1024), headers={"content-type": "application/json"})
    assert r.status_code == 413 and r.json()["status"] == 413


def test_oversized_streamed_body_without_length_is_413(client):
    def chunks():
        for _ in range(6):
            yield b" " * (1024 * 1024)

    r = client.post("/v1/systems", content=chunks(), headers={"content-type": "application/json"})
    assert "content-length" not in r.request.headers
    assert r.status_code == 413 and r.headers["content-type"].startswith("application/problem+json")
    assert client.get("/v1/systems").json()["total"] == 0


def test_small_streamed_body_is_accepted(client):
    import json

    from tests.factories import chain_system

    body = json.dumps(chain_system()).encode()
    r = client.post("/v1/systems", content=iter([body[:10], body[10:]]),
                    headers={"content-type": "application/json"})
    assert r.status_code == 201, r.text


def test_metrics_count_assets_and_measurements(client):
    from tests.factories import asset_body, plate_measurements

    aid = client.post("/v1/assets", json=asset_body()).json()["id"]
    client.post(f"/v1/assets/{aid}/measurements", json={"measurements": plate_measurements(2)})
    body = client.get("/metrics").text
    assert "resonance_active_assets 1.0" in body
    applied = [line for line in body.splitlines() if line.startswith("resonance_measurements_applied_total")]
    assert applied and float(applied[0].split()[-1]) >= 2
    assert "resonance_estimator_update_seconds_count" in body
