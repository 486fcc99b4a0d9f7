"""A damaged session whose rebuild outlasts REBUILD_BUDGET_S: 503 with Retry-After, finished in
the background, then answered normally and written back bit for bit (app.services.rebuild)."""

from __future__ import annotations

import threading
import time

import pytest

from app.config import get_settings
from app.services import rebuild
from app.services.session_store import session_cache
from tests.factories import asset_body, plate_measurements
from tests.helpers import assert_problem, settle_snapshots, store_state, stored_state


@pytest.fixture
def gated_replay(monkeypatch: pytest.MonkeyPatch):
    """Rebuilds wait for ``gate`` before they replay; ``started`` counts the rebuilds begun."""
    gate, started = threading.Event(), []
    real = rebuild.replay_readings

    def slow(est, readings):
        started.append(time.monotonic())
        gate.wait(timeout=60)
        return real(est, readings)

    monkeypatch.setattr(rebuild, "replay_readings", slow)
    monkeypatch.setenv("REBUILD_BUDGET_S", "0.2")
    monkeypatch.setenv("SNAPSHOT_EVERY", "1")  # the stored snapshot holds every record: its rebuild is all of them
    monkeypatch.setenv("OUTAGE_RETRY_AFTER_S", "2")
    get_settings.cache_clear()
    yield gate, started
    gate.set()
    get_settings.cache_clear()


def test_a_slow_rebuild_answers_503_then_finishes_in_the_background(client, database_url, gated_replay):
    gate, started = gated_replay
    ms = plate_measurements(8)
    aid = client.post("/v1/assets", json=asset_body(method="coupling_aware")).json()["id"]
    assert client.post(f"/v1/assets/{aid}/measurements", json={"measurements": ms[:6]}).status_code == 200
    settle_snapshots()
    expected_state = client.get(f"/v1/assets/{aid}/state").json()
    good = stored_state(database_url, aid)
    store_state(database_url, aid, good[: len(good) // 2])
    session_cache().clear()

    for path in ("state", "rul", "state"):
        r = client.get(f"/v1/assets/{aid}/{path}")
        body = assert_problem(r, 503)
        assert body["type"] == "urn:resonance:problem:session-rebuilding"
        assert r.headers["Retry-After"] == "2"
    # a write meanwhile is refused the same way and stores nothing
    r = client.post(f"/v1/assets/{aid}/measurements", json={"measurements": ms[6:]})
    assert_problem(r, 503)
    assert len(started) == 1, "every request waited for the one rebuild"

    gate.set()
    deadline = time.monotonic() + 30
    while stored_state(database_url, aid) != good and time.monotonic() < deadline:
        time.sleep(0.02)
    assert stored_state(database_url, aid) == good, "the rebuild was written back bit for bit"
    r = client.get(f"/v1/assets/{aid}/state")
    assert r.status_code == 200 and r.json() == expected_state
    assert client.get(f"/v1/assets/{aid}/measurements").json()["total"] == 6
    assert client.post(f"/v1/assets/{aid}/measurements", json={"measurements": ms[6:]}).json()["applied"] == 2
    assert len(started) == 1


def test_a_rebuild_within_the_budget_answers_normally(client, database_url, gated_replay, monkeypatch):
    gate, started = gated_replay
    gate.set()
    monkeypatch.setenv("REBUILD_BUDGET_S", "30")
    ms = plate_measurements(5)
    aid = client.post("/v1/assets", json=asset_body()).json()["id"]
    assert client.post(f"/v1/assets/{aid}/measurements", json={"measurements": ms}).status_code == 200
    settle_snapshots()
    good = stored_state(database_url, aid)
    expected = client.get(f"/v1/assets/{aid}/rul").json()
    store_state(database_url, aid, good[:100])
    session_cache().clear()
    get_settings.cache_clear()
    r = client.get(f"/v1/assets/{aid}/rul")
    assert r.status_code == 200 and r.json() == expected
    assert stored_state(database_url, aid) == good and len(started) == 1
