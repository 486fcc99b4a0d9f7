"""Optimistic writes that lose to another writer are recomputed, never interleaved,
and after OPTIMISTIC_ATTEMPTS losses the exclusive attempt cannot lose.

"Another process" is simulated by bumping ``assets.version`` through a
connection of its own at the worst moment: after the attempt read the
version and computed, just before its version-checked write.
"""

from __future__ import annotations

import threading
from typing import Any

import pytest
from sqlalchemy import create_engine, text
from sqlalchemy.dialects import postgresql

from app.db import asset_writes
from app.db.session import get_engine, make_engine, write_turn
from app.schemas.measurements import MeasurementIn
from app.services import measurements, session_store, write_unit
from app.services.errors import Conflict
from tests.factories import asset_body, plate_measurements

TENANT = "default"  # the open service's tenant
N = 6


def _new_asset(client, name: str) -> str:
    r = client.post("/v1/assets", json=asset_body(name, method="pf", n_particles=300))
    assert r.status_code == 201, r.text
    return r.json()["id"]


def _items() -> list[MeasurementIn]:
    return [MeasurementIn(**m) for m in plate_measurements(N)]


def _readout(client, aid: str) -> tuple[dict, dict]:
    state = client.get(f"/v1/assets/{aid}/state").json()
    rul = client.get(f"/v1/assets/{aid}/rul").json()
    state.pop("asset_id")
    rul.pop("asset_id")
    return state, rul


def _stored(client, aid: str) -> list[float]:
    listed = client.get(f"/v1/assets/{aid}/measurements", params={"limit": 100}).json()
    assert listed["total"] == len(listed["items"])
    return [m["cycles"] for m in listed["items"]]


def _version(url: str, aid: str) -> int:
    engine = create_engine(url)
    try:
        with engine.connect() as conn:
            return conn.execute(text("SELECT version FROM assets WHERE id = :id"), {"id": aid}).scalar_one()
    finally:
        engine.dispose()


class Rival:
    """Another writer: bumps the asset's version through its own engine and commits."""

    def __init__(self, url: str, aid: str) -> None:
        self.engine = make_engine(url)
        self.aid = aid
        self.bumps = 0

    def bump(self) -> None:
        with self.engine.begin() as conn:
            conn.execute(text("UPDATE assets SET version = version + 1 WHERE id = :id"), {"id": self.aid})
        self.bumps += 1

    def bump_in_turn(self) -> None:
        """A well-behaved writer: it takes the write turn like every writer of the service."""
        with write_turn(self.engine):
            self.bump()


def _reference(client) -> tuple[tuple[dict, dict], measurements.BatchResult]:
    ref = _new_asset(client, "reference")
    result = measurements.apply_measurements(get_engine(), TENANT, ref, _items())
    return _readout(client, ref), result


def _states(result: measurements.BatchResult) -> Any:
    return result.applied, result.duplicates, result.states


def test_an_attempt_that_loses_the_race_is_recomputed_and_applied_once(client, database_url, monkeypatch):
    aid = _new_asset(client, "raced")
    before = _readout(client, aid)
    rival = Rival(database_url, aid)
    real_write = asset_writes.write
    versions: list[int] = []
    outcomes: list[bool] = []

    def racing_write(cursor, writes):
        versions.append(writes.version)
        if len(versions) == 1:
            rival.bump()  # the other process commits first
        ok = real_write(cursor, writes)
        outcomes.append(ok)
        return ok

    monkeypatch.setattr(asset_writes, "write", racing_write)
    result = measurements.apply_measurements(get_engine(), TENANT, aid, _items())
    monkeypatch.setattr(asset_writes, "write", real_write)

    assert versions == [0, 1] and outcomes == [False, True], "the lost write was not retried from the new version"
    assert _version(database_url, aid) == 2
    assert result.applied == N and result.duplicates == 0
    assert _stored(client, aid) == [m.cycles for m in _items()], "not applied exactly once"
    assert client.get(f"/v1/assets/{aid}/history").json()["total"] == N
    reference, ref_result = _reference(client)
    assert reference != before, "the series did not change the state; the comparison would prove nothing"
    assert _readout(client, aid) == reference, "the retry started from a half-updated session"
    assert _states(result) == _states(ref_result)
    rival.engine.dispose()


def test_after_the_optimistic_attempts_lose_the_exclusive_attempt_cannot(client, database_url, monkeypatch):
    aid = _new_asset(client, "contended")
    rival = Rival(database_url, aid)
    real_attempt, real_write, real_load = (write_unit._attempt, asset_writes.write, session_store.load)
    attempts: list[bool] = []
    lock_rows: list[bool] = []
    versions: list[int] = []
    rival_done = threading.Event()
    rival_threads: list[threading.Thread] = []

    def recording_attempt(engine, tenant, asset_id, change, exclusive=False):
        attempts.append(exclusive)
        return real_attempt(engine, tenant, asset_id, change, exclusive)

    def recording_load(conn, tenant, asset_id, lock_row=False):
        lock_rows.append(lock_row)
        loaded = real_load(conn, tenant, asset_id, lock_row=lock_row)
        if attempts[-1]:
            # Right after the exclusive read, the other writer tries to get in.
            def rival_write() -> None:
                rival.bump_in_turn()
                rival_done.set()
            rival_threads.append(threading.Thread(target=rival_write, daemon=True))
            rival_threads[-1].start()
        return loaded

    def racing_write(cursor, writes):
        versions.append(writes.version)
        if attempts[-1]:
            # Give the rival every chance: it must still be waiting for the turn.
            assert not rival_done.wait(0.5), "another writer got in between the exclusive read and write"
        else:
            rival.bump()  # every optimistic attempt loses
        return real_write(cursor, writes)

    monkeypatch.setattr(write_unit, "_attempt", recording_attempt)
    monkeypatch.setattr(session_store, "load", recording_load)
    monkeypatch.setattr(asset_writes, "write", racing_write)
    result = measurements.apply_measurements(get_engine(), TENANT, aid, _items())
    assert rival_done.wait(10), "the rival never got the turn after the exclusive commit"
    for thread in rival_threads:
        thread.join(10)
    monkeypatch.setattr(write_unit, "_attempt", real_attempt)
    monkeypatch.setattr(session_store, "load", real_load)
    monkeypatch.setattr(asset_writes, "write", real_write)

    k = write_unit.OPTIMISTIC_ATTEMPTS
    assert attempts == [False] * k + [True]
    assert lock_rows == [False] * k + [True]
    assert versions == list(range(k + 1)), "an attempt did not read the version the rival left"
    # k rival bumps, the exclusive write, then the rival that waited for the turn
    assert _version(database_url, aid) == k + 2 and rival.bumps == k + 1
    assert result.applied == N
    assert _stored(client, aid) == [m.cycles for m in _items()]
    reference, ref_result = _reference(client)
    assert _readout(client, aid) == reference
    assert _states(result) == _states(ref_result)
    rival.engine.dispose()


def test_a_writer_that_always_wins_yields_a_conflict_and_nothing_stored(client, database_url, monkeypatch):
    """Without the turn the rival can beat even the exclusive attempt; then the request
    gives up after MAX_ATTEMPTS with a 409-type error and stores nothing."""
    aid = _new_asset(client, "hopeless")
    before = _readout(client, aid)
    rival = Rival(database_url, aid)
    real_write = asset_writes.write
    calls: list[int] = []

    def always_beaten(cursor, writes):
        calls.append(writes.version)
        # Bypasses the turn (a misbehaving writer) through its own engine; in the
        # exclusive attempts this thread holds the turn, so the turn-less bump is the only way in.
        rival.bump()
        return real_write(cursor, writes)

    monkeypatch.setattr(asset_writes, "write", always_beaten)
    with pytest.raises(Conflict):
        measurements.apply_measurements(get_engine(), TENANT, aid, _items())
    monkeypatch.setattr(asset_writes, "write", real_write)
    assert calls == list(range(write_unit.MAX_ATTEMPTS))
    assert _stored(client, aid) == []
    assert _readout(client, aid) == before
    # The in-memory sessions the attempts updated were dropped: the next request starts clean.
    measurements.apply_measurements(get_engine(), TENANT, aid, _items())
    reference, _ = _reference(client)
    assert _readout(client, aid) == reference
    rival.engine.dispose()


def _recording(monkeypatch) -> tuple[list[int], list[bool]]:
    """Record the version every write checks and every read of the sessions from the database."""
    versions: list[int] = []
    reads: list[bool] = []
    real_write, real_load = asset_writes.write, session_store.load

    def recording_write(cursor, writes):
        versions.append(writes.version)
        return real_write(cursor, writes)

    def recording_load(conn, tenant, asset_id, lock_row=False):
        reads.append(lock_row)
        return real_load(conn, tenant, asset_id, lock_row=lock_row)

    monkeypatch.setattr(asset_writes, "write", recording_write)
    monkeypatch.setattr(session_store, "load", recording_load)
    return versions, reads


def test_the_usual_stream_starts_from_the_sessions_cached_after_the_last_write(client, monkeypatch):
    aid = _new_asset(client, "streamed")
    items = _items()
    measurements.apply_measurements(get_engine(), TENANT, aid, items[:3])
    versions, reads = _recording(monkeypatch)
    for m in items[3:]:
        measurements.apply_measurements(get_engine(), TENANT, aid, [m])
    assert versions == [1, 2, 3] and reads == [], "a new measurement after the last one read the database"
    # A re-sent measurement needs the stored ones: that request reads.
    again = measurements.apply_measurements(get_engine(), TENANT, aid, [items[-1]])
    assert again.applied == 0 and again.duplicates == 1 and reads == [False]
    assert _readout(client, aid) == _reference(client)[0]


def test_a_write_from_a_stale_cached_session_is_recomputed_from_the_database(client, database_url, monkeypatch):
    """Another process wrote the asset after this one cached it: the cached start loses its
    version-checked write, and the retry reads the asset again."""
    aid = _new_asset(client, "stale")
    items = _items()
    measurements.apply_measurements(get_engine(), TENANT, aid, items[:3])
    rival = Rival(database_url, aid)
    rival.bump()
    versions, reads = _recording(monkeypatch)
    result = measurements.apply_measurements(get_engine(), TENANT, aid, items[3:])
    assert versions == [1, 2], "the stale start was not retried from the stored version"
    assert reads == [False], "the retry did not read the asset from the database"
    assert result.applied == N - 3
    assert _stored(client, aid) == [m.cycles for m in items]
    reference, ref_result = _reference(client)
    assert _readout(client, aid) == reference, "the retry started from the half-updated cached session"
    assert result.states == ref_result.states
    rival.engine.dispose()


def test_the_exclusive_read_locks_the_asset_row_on_other_databases():
    """On PostgreSQL (no file turn) the exclusive attempt reads the asset FOR UPDATE."""
    issued: list[str] = []

    class Stop(Exception):
        pass

    class FakeConn:
        dialect = postgresql.dialect()

        def execute(self, statement, parameters=None):
            issued.append(str(statement.compile(dialect=self.dialect)))
            raise Stop

    for lock_row in (False, True):
        with pytest.raises(Stop):
            session_store.load(FakeConn(), TENANT, "a1", lock_row=lock_row)
    assert "FOR UPDATE" not in issued[0]
    assert issued[1].rstrip().endswith("FOR UPDATE")
