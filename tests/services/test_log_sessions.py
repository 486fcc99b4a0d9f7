"""Log-structured sessions (docs/sessions.md, "Persistence"): a reading's transaction commits the
record, not the cloud; a session is its latest snapshot and the records after it, replayed, and is
bit for bit the session that applied them one by one, across snapshots, evictions and reloads.

Every comparison is between two runs on this machine in this test (never with stored numbers).
"""

from __future__ import annotations

import re
import sqlite3
import time
from typing import Any

import pytest
from sqlalchemy import create_engine, text

from app.config import get_settings
from app.db import asset_writes
from app.db.driver import DriverStatement
from app.db.session import get_engine
from app.estimation import platform
from app.services import session_store
from tests.factories import asset_body, plate_measurements
from tests.helpers import settle_snapshots

READINGS = plate_measurements(14, step=70.0)


def _settings(monkeypatch: pytest.MonkeyPatch, **values: Any) -> None:
    for name, value in values.items():
        monkeypatch.setenv(name.upper(), str(value))
    get_settings.cache_clear()


def _asset(client, name: str, method: str = "pf") -> str:
    r = client.post("/v1/assets", json=asset_body(name, method=method, n_particles=300))
    assert r.status_code == 201, r.text
    return r.json()["id"]


def _post(client, aid: str, ms: list[dict]) -> None:
    r = client.post(f"/v1/assets/{aid}/measurements", json={"measurements": ms})
    assert r.status_code == 200 and r.json()["applied"] == len(ms), r.text


def _readout(client, aid: str) -> tuple[Any, ...]:
    state = client.get(f"/v1/assets/{aid}/state").json()["components"]
    rul = client.get(f"/v1/assets/{aid}/rul").json()
    history = [{k: v for k, v in item.items()} for item in client.get(f"/v1/assets/{aid}/history").json()["items"]]
    rul.pop("asset_id")
    return state, rul, history


def _session_bytes(aid: str) -> dict[str, bytes]:
    """The asset's sessions as this process holds them now (loaded if not cached), whole."""
    with get_engine().connect() as conn:
        _, sessions, _ = session_store.load(conn, "default", aid)
    return {cid: est.to_bytes() for cid, est in sessions.items()}


def _stored(database_url: str, aid: str) -> dict[str, tuple[int, int]]:
    """Component → (snapshot_seq, records after it), read past the service."""
    engine = create_engine(database_url)
    try:
        with engine.connect() as conn:
            rows = conn.execute(text(
                "SELECT c.id, c.snapshot_seq, (SELECT count(*) FROM measurements m WHERE m.asset_id = c.asset_id "
                "AND m.component_id = c.id AND m.retracted_at IS NULL AND m.seq > c.snapshot_seq) "
                "FROM components c WHERE c.asset_id = :a"), {"a": aid}).all()
    finally:
        engine.dispose()
    return {r[0]: (int(r[1]), int(r[2])) for r in rows}


def _metric(client, name: str, labels: str = "") -> float:
    pattern = rf"^{re.escape(name)}{re.escape('{' + labels + '}') if labels else ''}\s+(\S+)$"
    found = re.search(pattern, client.get("/metrics").text, re.M)
    return float(found.group(1)) if found else 0.0


@pytest.mark.parametrize("method", ["pf", "coupling_aware"])
def test_bit_for_bit_across_snapshot_boundaries_and_reloads(client, database_url, monkeypatch, method):
    """Readings one by one, a snapshot every 3 and the cache emptied now and then (so the next
    request loads snapshot + tail), against one batch, a replay, and the snapshot-per-write design."""
    _settings(monkeypatch, snapshot_every=3, snapshot_interval_s=3600)
    streamed = _asset(client, "streamed", method)
    for i, m in enumerate(READINGS):
        _post(client, streamed, [m])
        settle_snapshots()
        if i in (4, 8, 9, 12):
            session_store.session_cache().clear()  # the next request starts as another process would
    assert _stored(database_url, streamed) == {"c1": (12, 2)}, "the snapshots were not written every 3 records"
    batch = _asset(client, "batch", method)
    _post(client, batch, READINGS)
    _settings(monkeypatch, session_write_mode="snapshot")
    whole = _asset(client, "snapshot-per-write", method)
    for m in READINGS:
        _post(client, whole, [m])
    assert _stored(database_url, whole) == {"c1": (len(READINGS), 0)}
    _settings(monkeypatch, session_write_mode="log")

    reference = _readout(client, batch)
    assert _readout(client, streamed) == reference
    assert _readout(client, whole) == reference
    session_store.session_cache().clear()
    loaded = _session_bytes(streamed)  # snapshot at 12 and the 2 records after it, replayed
    assert loaded == _session_bytes(batch) == _session_bytes(whole)
    replayed = client.post(f"/v1/assets/{streamed}/replay").json()["components"]
    assert replayed == reference[0]
    assert _stored(database_url, streamed) == {"c1": (len(READINGS), 0)}, "a replay stores its snapshot"


def test_bit_for_bit_across_eviction_and_reload(client, database_url, monkeypatch):
    """A cache of one asset and two assets streamed in turn: every request evicts the other one
    (its snapshot is written at eviction) and reloads its own (snapshot + tail)."""
    _settings(monkeypatch, snapshot_every=1000, snapshot_interval_s=3600, session_cache_size=1)
    monkeypatch.setattr(session_store, "_cache", None)  # a new cache of the new size
    left, right = _asset(client, "left"), _asset(client, "right")
    evictions = _metric(client, "resonance_snapshots_written_total", 'trigger="eviction"')
    replayed = _metric(client, "resonance_session_records_replayed_count")
    for m in READINGS:
        for aid in (left, right):
            _post(client, aid, [m])
    settle_snapshots()
    assert _metric(client, "resonance_snapshots_written_total", 'trigger="eviction"') - evictions >= len(READINGS)
    assert _metric(client, "resonance_session_records_replayed_count") - replayed >= 2 * len(READINGS) - 2
    for aid in (left, right):
        seq, tail = _stored(database_url, aid)["c1"]
        assert seq > 0 and tail <= 1, "the evicted asset's snapshot was not written"
    monkeypatch.setattr(session_store, "_cache", None)
    _settings(monkeypatch, session_cache_size=64)
    reference = _asset(client, "reference")
    _post(client, reference, READINGS)
    expected = _readout(client, reference)
    assert _readout(client, left) == expected
    assert _readout(client, right)[0] == expected[0]


def test_a_load_replays_no_more_than_the_bound(client, database_url, monkeypatch):
    """SNAPSHOT_EVERY records at most stand after a component's snapshot once the snapshotter has
    written what was due, so a load (another process, a restart) replays fewer than that."""
    every = 4
    _settings(monkeypatch, snapshot_every=every, snapshot_interval_s=3600)
    aid = client.post("/v1/assets", json=asset_body("two", components=["a", "b"], n_particles=200)).json()["id"]
    worst = 0
    for i, m in enumerate(READINGS + plate_measurements(8, step=70.0, component="b")):
        component = "a" if i % 3 else "b"
        _post(client, aid, [{**m, "component": component, "cycles": 70.0 * (i + 1)}])
        settle_snapshots()
        worst = max([worst, *(tail for _, tail in _stored(database_url, aid).values())])
    assert 0 < worst < every, f"{worst} records after a snapshot"
    before_count = _metric(client, "resonance_session_records_replayed_count")
    before_sum = _metric(client, "resonance_session_records_replayed_sum")
    session_store.session_cache().clear()
    client.get(f"/v1/assets/{aid}/state")
    loads = _metric(client, "resonance_session_records_replayed_count") - before_count
    replayed = _metric(client, "resonance_session_records_replayed_sum") - before_sum
    assert loads == 2 and replayed == sum(tail for _, tail in _stored(database_url, aid).values()) < 2 * every


def test_records_older_than_the_interval_are_snapshotted_by_the_timer(client, database_url, monkeypatch):
    _settings(monkeypatch, snapshot_every=1000, snapshot_interval_s=0.4)
    aid = _asset(client, "quiet")
    _post(client, aid, READINGS[:3])
    deadline = time.monotonic() + 20
    while _stored(database_url, aid)["c1"] != (3, 0) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert _stored(database_url, aid)["c1"] == (3, 0), "no snapshot after SNAPSHOT_INTERVAL_S"
    assert _metric(client, "resonance_snapshots_written_total", 'trigger="interval"') >= 1


def test_a_snapshot_that_cannot_be_written_loses_nothing(client, database_url, monkeypatch):
    """The disk fills up where snapshots are written (inside the group committer's transaction, which
    requests' writes share): the readings are all stored and acknowledged, the failure is counted,
    and a load replays every record from the last snapshot that was written, bit for bit."""
    _settings(monkeypatch, snapshot_every=2, snapshot_interval_s=3600)
    aid = _asset(client, "full-disk")
    real_run = DriverStatement.run

    def disk_full(self, cursor, parameters):
        if self.sql.startswith("UPDATE components SET state"):
            raise sqlite3.OperationalError("database or disk is full")
        return real_run(self, cursor, parameters)

    failures = _metric(client, "resonance_snapshot_failures_total")
    monkeypatch.setattr(DriverStatement, "run", disk_full)
    for m in READINGS[:9]:
        _post(client, aid, [m])
        settle_snapshots()
    assert _metric(client, "resonance_snapshot_failures_total") > failures
    assert _stored(database_url, aid) == {"c1": (0, 9)}, "nothing was stored over the last good snapshot"
    assert client.get(f"/v1/assets/{aid}/measurements").json()["total"] == 9
    session_store.session_cache().clear()
    monkeypatch.setattr(DriverStatement, "run", real_run)
    reference = _asset(client, "reference")
    _post(client, reference, READINGS[:9])
    assert _session_bytes(aid) == _session_bytes(reference)  # 9 records replayed after the creation snapshot
    _post(client, aid, READINGS[9:])  # the disk has room again: the next trigger writes the snapshot
    settle_snapshots()
    assert _stored(database_url, aid)["c1"][1] < 2
    _post(client, reference, READINGS[9:])
    assert _readout(client, aid) == _readout(client, reference)


def test_a_snapshot_from_another_platform_is_rebuilt_from_the_log_and_flagged(client, database_url, monkeypatch):
    _settings(monkeypatch, snapshot_every=2, snapshot_interval_s=3600)
    aid = _asset(client, "moved", method="coupling_aware")
    _post(client, aid, READINGS[:7])
    settle_snapshots()
    expected = _readout(client, aid)
    assert client.get(f"/v1/assets/{aid}").json()["components"][0]["rebuilt_on_other_platform"] is False
    elsewhere = platform.describe("1.26.4", "aarch64", ["NEON", "ASIMD"])
    engine = create_engine(database_url)
    with engine.begin() as conn:
        conn.execute(text("UPDATE components SET snapshot_platform = :p WHERE asset_id = :a"),
                     {"p": __import__("json").dumps(elsewhere), "a": aid})
    rebuilt = _metric(client, "resonance_sessions_rebuilt_on_other_platform_total")
    session_store.session_cache().clear()
    # rebuilt from the seed and all 7 records: on this machine, bit for bit what it was
    assert _readout(client, aid) == expected
    assert _metric(client, "resonance_sessions_rebuilt_on_other_platform_total") == rebuilt + 1
    assert client.get(f"/v1/assets/{aid}").json()["components"][0]["rebuilt_on_other_platform"] is True
    with engine.connect() as conn:
        stored, seq = conn.execute(text("SELECT snapshot_platform, snapshot_seq FROM components WHERE asset_id = :a"),
                                   {"a": aid}).one()
    engine.dispose()
    assert __import__("json").loads(stored) == platform.current() and seq == 7
    session_store.session_cache().clear()  # this platform's snapshot now: loaded, not rebuilt again
    assert _readout(client, aid) == expected
    assert _metric(client, "resonance_sessions_rebuilt_on_other_platform_total") == rebuilt + 1


def _record_statements(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """The kinds of statement ("INSERT INTO measurements", "UPDATE components", …) the changes' transactions
    run from now on, in a list that grows as they run."""
    statements: list[str] = []
    real_write = asset_writes.write

    def recording(cursor, writes):
        statements.extend(part.statement.sql.split(" (")[0].split(" SET")[0]
                          for part in writes.writes if isinstance(part, asset_writes.Rows) and part.rows)
        return real_write(cursor, writes)

    monkeypatch.setattr(asset_writes, "write", recording)
    return statements


@pytest.mark.parametrize("mode", ["log", "snapshot"])
def test_a_readings_transaction_stores_the_cloud_only_in_snapshot_mode(client, monkeypatch, mode):
    _settings(monkeypatch, session_write_mode=mode, snapshot_every=1000)
    aid = _asset(client, f"written-{mode}")
    statements = _record_statements(monkeypatch)
    _post(client, aid, READINGS[:2])
    assert "INSERT INTO measurements" in statements and "INSERT INTO history" in statements
    assert ("UPDATE components" in statements) is (mode == "snapshot")


def test_the_platform_of_a_snapshot():
    here = platform.current()
    assert set(here) == set(platform.KEYS) and here["simd"] == list(here["simd"])
    assert platform.same(here) and platform.same(None), "a snapshot from before platforms were recorded is trusted"
    for key, other in (("numpy", "0.0.0"), ("machine", "elsewhere"), ("simd", ["NONE"])):
        assert not platform.same({**here, key: other})
