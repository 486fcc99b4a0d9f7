"""A stored session that cannot be read is rebuilt from the raw measurements within the request
(app.services.rebuild.heal): never a 500, bit-identical to an uninterrupted run, written back."""

from __future__ import annotations

import logging

import pytest

from app.services.session_store import session_cache
from tests.factories import asset_body, plate_measurements
from tests.helpers import settle_snapshots, store_state, stored_state

MAGIC_AND_VERSION = 10  # 8 bytes of magic, then the format version (uint16)


def _damage(blob: bytes, how: str) -> bytes:
    if how == "flipped byte":
        i = len(blob) // 2
        return blob[:i] + bytes([blob[i] ^ 0xFF]) + blob[i + 1:]
    if how == "truncated":
        return blob[: len(blob) // 3]
    if how == "unknown version":
        return blob[:8] + (999).to_bytes(2, "big") + blob[MAGIC_AND_VERSION:]
    raise ValueError(how)


@pytest.fixture(autouse=True)
def snapshot_every_record(monkeypatch):
    """Every record's snapshot is stored (off the request path), so a stored snapshot is the whole
    session, and a damaged one is rebuilt from all of its records."""
    monkeypatch.setenv("SNAPSHOT_EVERY", "1")


@pytest.mark.parametrize("how", ["flipped byte", "truncated", "unknown version"])
@pytest.mark.parametrize("method", ["pf", "coupling_aware"])
def test_a_damaged_session_is_rebuilt_in_the_request(client, database_url, caplog, how, method):
    ms = plate_measurements(8)
    damaged = client.post("/v1/assets", json=asset_body(name="damaged", method=method)).json()["id"]
    healthy = client.post("/v1/assets", json=asset_body(name="healthy", method=method)).json()["id"]
    for aid in (damaged, healthy):
        assert client.post(f"/v1/assets/{aid}/measurements", json={"measurements": ms[:5]}).status_code == 200
    settle_snapshots()
    good = stored_state(database_url, damaged)
    store_state(database_url, damaged, _damage(good, how))
    session_cache().clear()

    with caplog.at_level(logging.WARNING, logger="app.services.rebuild"):
        for path in ("state", "rul"):
            r = client.get(f"/v1/assets/{damaged}/{path}")
            assert r.status_code == 200, r.text
            body, twin = r.json(), client.get(f"/v1/assets/{healthy}/{path}").json()
            body.pop("asset_id"), twin.pop("asset_id")
            assert body == twin
    warnings = [rec for rec in caplog.records if rec.levelno == logging.WARNING]
    assert warnings and damaged in warnings[0].getMessage() and "c1" in warnings[0].getMessage()
    message = warnings[0].getMessage()
    assert len(message) < 400 and repr(good[16:48])[2:-1] not in message  # no blob in the log

    # written back: readable again, and the asset goes on exactly like its twin
    assert stored_state(database_url, damaged) == good
    session_cache().clear()
    for aid in (damaged, healthy):
        assert client.post(f"/v1/assets/{aid}/measurements", json={"measurements": ms[5:]}).status_code == 200
    states = [client.get(f"/v1/assets/{aid}/state").json()["components"] for aid in (damaged, healthy)]
    assert states[0] == states[1]
    metrics = client.get("/metrics").text
    assert "resonance_sessions_rebuilt_total" in metrics


def test_a_damaged_session_heals_on_the_write_path_too(client, database_url):
    ms = plate_measurements(6)
    damaged = client.post("/v1/assets", json=asset_body(name="d")).json()["id"]
    healthy = client.post("/v1/assets", json=asset_body(name="h")).json()["id"]
    for aid in (damaged, healthy):
        client.post(f"/v1/assets/{aid}/measurements", json={"measurements": ms[:3]})
    settle_snapshots()
    store_state(database_url, damaged, _damage(stored_state(database_url, damaged), "flipped byte"))
    session_cache().clear()
    for aid in (damaged, healthy):
        r = client.post(f"/v1/assets/{aid}/measurements", json={"measurements": ms[3:]})
        assert r.status_code == 200, r.text
    states = [client.get(f"/v1/assets/{aid}/history").json()["items"] for aid in (damaged, healthy)]
    assert states[0] == states[1]
