"""Real database outages mid-stream answer 503 problem+json with Retry-After, never 500.

A client streams readings while the database goes away — a PostgreSQL cluster
stopped with ``pg_ctl stop -m immediate`` and started again, a SQLite database
switched read-only, or a SQLite database that runs out of room — and retries
each refused batch with the same measurement ids, as the typed client does.
Afterwards every acknowledged reading is stored exactly once and the asset's
state is what a rebuild from its stored readings gives. The outage is logged
once, not once per request, and counted.

Under root, permission bits do not stop SQLite from writing, so "unwritable"
is made with SQLite's own switches: ``PRAGMA query_only`` (the library's
read-only database error) and ``PRAGMA max_page_count`` (its "database or disk
is full"); as another user the file is also made read-only with chmod.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import event

from app.db import session as db_session
from app.db.migrations import upgrade_to_head
from tests.factories import asset_body, plate_crack
from tests.helpers import assert_problem, clear_caches
from tests.pg_cluster import cluster_or_skip

BATCH = 2


def _batch(i: int) -> list[dict[str, Any]]:
    """Batch ``i``: two readings 25 cycles apart, each with its own client id."""
    out = []
    for k in range(BATCH):
        n = i * BATCH + k + 1
        out.append({"component": "c1", "cycles": 25.0 * n, "value": round(plate_crack(25.0 * n), 7),
                    "id": f"reading-{n}"})
    return out


class Streamer(threading.Thread):
    """Posts batch after batch, retrying a 503 batch as it is (same ids) until it is applied."""

    def __init__(self, client: TestClient, asset_id: str, batches: int) -> None:
        super().__init__(daemon=True)
        self.client, self.asset_id, self.batches = client, asset_id, batches
        self.acknowledged: list[str] = []
        self.statuses: list[int] = []
        self.refusals: list[Any] = []
        self.error: BaseException | None = None
        self.during: list[Any] = []
        self.ready: Any = None

    def run(self) -> None:
        try:
            for i in range(self.batches):
                while True:
                    r = self.client.post(f"/v1/assets/{self.asset_id}/measurements", json={"measurements": _batch(i)})
                    self.statuses.append(r.status_code)
                    if r.status_code == 200:
                        self.acknowledged += [m["id"] for m in _batch(i)]
                        break
                    self.refusals.append(r)
                    if r.status_code != 503:
                        return
                    time.sleep(0.05)
                time.sleep(0.01)
        except BaseException as exc:  # reported by the test
            self.error = exc


def _client(url: str, monkeypatch: pytest.MonkeyPatch) -> Iterator[TestClient]:
    monkeypatch.setenv("DATABASE_URL", url)
    monkeypatch.setenv("OUTAGE_RETRY_AFTER_S", "1")
    monkeypatch.delenv("PHM_API_KEYS", raising=False)
    clear_caches()
    from app.api import problems
    from app.main import create_app

    monkeypatch.setattr(problems, "_outage_logged_at", [float("-inf")])
    with TestClient(create_app()) as client:
        yield client
    clear_caches()


def _stream_through(client: TestClient, outage: Callable[[], None], recovery: Callable[[], None],
                    caplog: pytest.LogCaptureFixture, batches: int = 40, unreachable: bool = False) -> None:
    """Stream ``batches`` batches; after a few, ``outage()``, then 503s, then ``recovery()``.

    ``unreachable``: the database cannot even be read, so ``/readyz`` must say 503 too (a
    read-only or full SQLite file still serves reads, and readiness says so)."""
    aid = client.post("/v1/assets", json=asset_body(n_particles=300)).json()["id"]
    streamer = Streamer(client, aid, batches)
    api_log = logging.getLogger("app.api")  # the service's loggers do not propagate to the root
    api_log.addHandler(caplog.handler)
    try:
        _stream_and_recover(client, aid, streamer, outage, recovery)
    finally:
        api_log.removeHandler(caplog.handler)
    _check(client, aid, streamer, caplog, batches, unreachable)


def _stream_and_recover(client: TestClient, aid: str, streamer: Streamer, outage: Callable[[], None],
                        recovery: Callable[[], None]) -> None:
    streamer.start()
    deadline = time.monotonic() + 60
    while len(streamer.acknowledged) < 6 * BATCH and time.monotonic() < deadline and streamer.is_alive():
        time.sleep(0.01)
    outage()
    while len(streamer.refusals) < 3 and time.monotonic() < deadline and streamer.is_alive():
        time.sleep(0.01)
    # while it lasts, reads and readiness say 503 (or answer from memory), never 500
    during = [client.get(f"/v1/assets/{aid}/{what}") for what in ("state", "measurements")]
    ready = client.get("/readyz")
    recovery()
    streamer.join(timeout=120)
    streamer.during, streamer.ready = during, ready


def _check(client: TestClient, aid: str, streamer: Streamer, caplog: pytest.LogCaptureFixture,
           batches: int, unreachable: bool) -> None:
    during, ready = streamer.during, streamer.ready
    assert streamer.error is None, streamer.error
    assert not streamer.is_alive(), "the stream did not finish after the database came back"

    assert len(streamer.refusals) >= 3, "the outage never reached the stream"
    assert 500 not in streamer.statuses and set(streamer.statuses) <= {200, 503}, streamer.statuses
    for r in streamer.refusals[:3]:
        body = assert_problem(r, 503)
        assert body["type"] == "urn:resonance:problem:database-unavailable"
        assert r.headers["Retry-After"] == "1"
    assert all(r.status_code in (200, 503) for r in during), [r.text for r in during]
    assert ready.status_code == (503 if unreachable else 200), ready.text

    logged = [rec for rec in caplog.records if "database unavailable" in rec.getMessage()]
    assert len(logged) == 1, [rec.getMessage() for rec in logged]
    metric = [line for line in client.get("/metrics").text.splitlines()
              if line.startswith("resonance_database_unavailable_total")]
    assert metric and float(metric[0].split()[-1]) >= len(streamer.refusals)

    stored = client.get(f"/v1/assets/{aid}/measurements", params={"limit": 100}).json()["items"]
    ids = [m["id"] for m in stored]
    assert len(ids) == len(set(ids)), "a reading was stored twice"
    assert sorted(ids) == sorted(streamer.acknowledged) and len(ids) == batches * BATCH
    state = client.get(f"/v1/assets/{aid}/state").json()
    assert client.post(f"/v1/assets/{aid}/replay").json() == state


def test_postgresql_stopped_and_started_mid_stream(monkeypatch: pytest.MonkeyPatch,
                                                   caplog: pytest.LogCaptureFixture) -> None:
    cluster = cluster_or_skip()
    try:
        upgrade_to_head(cluster.url)
        for client in _client(cluster.url, monkeypatch):
            _stream_through(client, cluster.stop, cluster.start, caplog, unreachable=True)
    finally:
        cluster.remove()


@pytest.fixture
def sqlite_url(tmp_path: Path) -> str:
    url = f"sqlite:///{tmp_path / 'outage.db'}"
    upgrade_to_head(url)
    return url


def _on_every_new_connection(pragma: str) -> tuple[Callable[[], None], Callable[[], None]]:
    """An outage that runs ``pragma`` on every connection the app opens from now on, and its end.

    The hook is registered here, before the stream starts, and switched by a flag: adding or
    removing a listener while another thread opens a connection mutates the engine's listener
    collection under its iteration ("deque mutated during iteration")."""
    on = threading.Event()

    def hook(dbapi_connection: Any, _record: Any) -> None:
        if on.is_set():
            dbapi_connection.execute(pragma)

    engine = db_session.get_engine()
    event.listen(engine, "connect", hook)

    def outage() -> None:
        on.set()
        engine.dispose()

    def recovery() -> None:
        on.clear()
        engine.dispose()

    return outage, recovery


def test_sqlite_switched_read_only_mid_stream(sqlite_url: str, monkeypatch: pytest.MonkeyPatch,
                                              caplog: pytest.LogCaptureFixture) -> None:
    for client in _client(sqlite_url, monkeypatch):
        _stream_through(client, *_on_every_new_connection("PRAGMA query_only = ON"), caplog)


def test_sqlite_full_mid_stream(sqlite_url: str, monkeypatch: pytest.MonkeyPatch,
                                caplog: pytest.LogCaptureFixture) -> None:
    """``max_page_count`` at the file's current size: the next write that needs a page fails
    with SQLite's "database or disk is full"."""
    import sqlite3

    path = sqlite_url.removeprefix("sqlite:///")
    with sqlite3.connect(path) as conn:
        pages = conn.execute("PRAGMA page_count").fetchone()[0]
    for client in _client(sqlite_url, monkeypatch):
        outage, recovery = _on_every_new_connection(f"PRAGMA max_page_count = {pages + 1}")
        _stream_through(client, outage, recovery, caplog)


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes whatever the permission bits say")
def test_sqlite_file_made_read_only_mid_stream(sqlite_url: str, monkeypatch: pytest.MonkeyPatch,
                                               caplog: pytest.LogCaptureFixture) -> None:
    path = Path(sqlite_url.removeprefix("sqlite:///"))
    files = [path, path.with_name(path.name + "-wal"), path.with_name(path.name + "-shm")]

    def outage() -> None:
        for f in files:
            if f.exists():
                f.chmod(0o444)
        path.parent.chmod(0o555)
        db_session.get_engine().dispose()

    def recovery() -> None:
        path.parent.chmod(0o755)
        for f in files:
            if f.exists():
                f.chmod(0o644)
        db_session.get_engine().dispose()

    for client in _client(sqlite_url, monkeypatch):
        _stream_through(client, outage, recovery, caplog)
