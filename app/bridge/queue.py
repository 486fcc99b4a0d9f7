"""The bridge's local queue: readings taken from the broker and not yet stored by the service, in
a SQLite file that survives a restart. WAL, with ``synchronous=NORMAL`` by default: a committed
reading is in the file (the write-ahead log) before its message is acknowledged to the broker, so
it survives the bridge killed (SIGKILL) at any point; ``synchronous=FULL`` (``[queue] synchronous
= "full"``) also syncs each commit to the disk, so it survives a power cut too, at about 0.9 ms of
CPU and 11 ms of wall time per reading more (docs/bridge.md, *The queue's durability*).

Readings leave it in the order they came in. It is bounded: :meth:`ReadingQueue.room` says how many
more it takes, and the bridge stops acknowledging messages while there is none, so the broker
keeps them. A reading put twice (the same id and body: a redelivered message still queued) is
stored once.

The same file keeps what the results thread still owes (:mod:`app.bridge.results`): the components
whose RUL summary is due, and the alert event feed's cursor.
"""

from __future__ import annotations

import json
import sqlite3
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

from app.bridge.readings import Reading

_SCHEMA = """
CREATE TABLE IF NOT EXISTS readings (
    seq INTEGER PRIMARY KEY AUTOINCREMENT,
    reading_id TEXT NOT NULL,
    kind TEXT NOT NULL,
    asset TEXT NOT NULL,
    source TEXT NOT NULL,
    topic TEXT NOT NULL,
    body TEXT NOT NULL,
    received_at REAL NOT NULL,
    UNIQUE (reading_id, body)
);
CREATE TABLE IF NOT EXISTS subscriptions (
    filter TEXT PRIMARY KEY
);
CREATE TABLE IF NOT EXISTS rul_due (
    asset TEXT NOT NULL,
    component TEXT NOT NULL,
    version INTEGER NOT NULL,
    due_since REAL NOT NULL,
    PRIMARY KEY (asset, component)
);
CREATE TABLE IF NOT EXISTS publish_state (
    key TEXT PRIMARY KEY,
    value TEXT NOT NULL
);
CREATE TABLE IF NOT EXISTS sparkplug_nodes (
    grp TEXT NOT NULL,
    node TEXT NOT NULL,
    state TEXT NOT NULL,
    PRIMARY KEY (grp, node)
);
CREATE TABLE IF NOT EXISTS counters (
    asset TEXT NOT NULL,
    component TEXT NOT NULL,
    cycles REAL NOT NULL,
    PRIMARY KEY (asset, component)
);
CREATE TABLE IF NOT EXISTS sparkplug_seen (
    n INTEGER PRIMARY KEY AUTOINCREMENT,
    digest TEXT NOT NULL UNIQUE
);
"""


#: the queue file's durability: ``normal`` survives the process killed, ``full`` a power cut too
SYNCHRONOUS = ("normal", "full")


@dataclass(frozen=True)
class Due:
    """A component whose RUL summary is to be published: ``version`` grows with every reading of it
    stored since, so a summary published meanwhile does not clear a newer one's turn."""

    asset: str
    component: str
    version: int
    due_since: float


@dataclass(frozen=True)
class Queued:
    """A reading in the queue, with its place (``seq``) and when the bridge took it."""

    seq: int
    reading: Reading
    received_at: float


class ReadingQueue:
    """The queue file at ``path``, holding at most ``limit`` readings. Each thread gets its own
    connection (:meth:`connect`); the count and the wake-ups are shared."""

    def __init__(self, path: Path, limit: int, synchronous: str = "normal") -> None:
        if synchronous not in SYNCHRONOUS:
            raise ValueError(f"synchronous is one of {', '.join(SYNCHRONOUS)}, not {synchronous!r}")
        self.path, self.limit, self.synchronous = path, limit, synchronous
        path.parent.mkdir(parents=True, exist_ok=True)
        self._changed = threading.Condition()
        with self.connect() as conn:
            conn.executescript(_SCHEMA)
            self._count = int(conn.execute("SELECT COUNT(*) FROM readings").fetchone()[0])
            row = conn.execute("SELECT received_at FROM readings ORDER BY seq LIMIT 1").fetchone()
            self._oldest: float | None = float(row[0]) if row else None

    def connect(self) -> sqlite3.Connection:
        conn = sqlite3.connect(self.path, timeout=30.0, isolation_level=None, check_same_thread=False)
        conn.execute("PRAGMA journal_mode=WAL")
        conn.execute(f"PRAGMA synchronous={self.synchronous.upper()}")
        return conn

    # --- state shared by the threads -------------------------------------------------------------------
    @property
    def count(self) -> int:
        with self._changed:
            return self._count

    def room(self) -> int:
        with self._changed:
            return max(0, self.limit - self._count)

    def oldest_age_s(self, now: float | None = None) -> float:
        """How long the oldest reading not yet stored has waited (0 with none)."""
        with self._changed:
            oldest = self._oldest
        return 0.0 if oldest is None else max(0.0, (now or time.time()) - oldest)

    def wait_for_readings(self, timeout: float) -> bool:
        with self._changed:
            if self._count == 0:
                self._changed.wait(timeout)
            return self._count > 0

    def wait_for_count(self, n: int, timeout: float) -> None:
        """Wait until at least ``n`` readings are queued, a reading comes or goes, or ``timeout``."""
        with self._changed:
            if self._count < n:
                self._changed.wait(timeout)

    def wait_for_room(self, timeout: float) -> bool:
        with self._changed:
            if self._count >= self.limit:
                self._changed.wait(timeout)
            return self._count < self.limit

    def wake(self) -> None:
        with self._changed:
            self._changed.notify_all()

    # --- changes -------------------------------------------------------------------------------------
    def put(self, conn: sqlite3.Connection, readings: Sequence[tuple[Reading, float]],
            also: Callable[[sqlite3.Connection], None] | None = None) -> list[bool]:
        """Store ``readings`` (each with when its message came) in one transaction, committed and
        synced on return; for each, whether it was new (else the same reading was queued already).
        ``also`` writes in the same transaction what must be kept with them (the Sparkplug B state
        their messages left)."""
        if not readings and also is None:
            return []
        new: list[bool] = []
        conn.execute("BEGIN IMMEDIATE")
        try:
            if also is not None:
                also(conn)
            for r, at in readings:
                cursor = conn.execute(
                    "INSERT OR IGNORE INTO readings (reading_id, kind, asset, source, topic, body, received_at) "
                    "VALUES (?, ?, ?, ?, ?, ?, ?)",
                    (r.reading_id, r.kind, r.asset, r.source, r.topic, json.dumps(r.body, sort_keys=True), at))
                new.append(cursor.rowcount == 1)
            conn.execute("COMMIT")
        except BaseException:
            conn.execute("ROLLBACK")
            raise
        added = sum(new)
        with self._changed:
            self._count += added
            if self._oldest is None and added:
                self._oldest = min(at for (_, at), fresh in zip(readings, new, strict=True) if fresh)
            self._changed.notify_all()
        return new

    def head(self, conn: sqlite3.Connection, n: int) -> list[Queued]:
        """The ``n`` oldest readings, oldest first."""
        rows = conn.execute("SELECT seq, reading_id, kind, asset, source, topic, body, received_at FROM readings "
                            "ORDER BY seq LIMIT ?", (n,)).fetchall()
        return [Queued(int(seq), Reading(rid, kind, asset, source, topic, json.loads(body)), float(at))
                for seq, rid, kind, asset, source, topic, body, at in rows]

    def remove(self, conn: sqlite3.Connection, items: Iterable[Queued],
               due: Iterable[tuple[str, str]] = ()) -> None:
        """Take readings out once the service has stored (or refused) them; in the same transaction,
        mark the ``(asset, component)`` pairs in ``due`` as having a RUL summary to publish, so a
        crash in between neither loses a reading nor the summary it calls for."""
        seqs = [(q.seq,) for q in items]
        marks = [(asset, component, time.time()) for asset, component in dict.fromkeys(due)]
        if not seqs and not marks:
            return
        before = conn.total_changes
        conn.execute("BEGIN IMMEDIATE")
        try:
            conn.executemany("DELETE FROM readings WHERE seq = ?", seqs)
            removed = conn.total_changes - before
            conn.executemany("INSERT INTO rul_due (asset, component, version, due_since) VALUES (?, ?, 1, ?) "
                             "ON CONFLICT (asset, component) DO UPDATE SET version = version + 1", marks)
            conn.execute("COMMIT")
        except BaseException:
            conn.execute("ROLLBACK")
            raise
        row = conn.execute("SELECT received_at FROM readings ORDER BY seq LIMIT 1").fetchone()
        with self._changed:
            self._count -= removed
            self._oldest = float(row[0]) if row else None
            self._changed.notify_all()

    # --- the cycle counters' latest counts ------------------------------------------------------------
    def counters(self, conn: sqlite3.Connection) -> dict[tuple[str, str], float]:
        """Each component's latest cycle count from its counter source (as the last commit left it)."""
        return {(str(a), str(c)): float(n) for a, c, n in conn.execute("SELECT asset, component, cycles FROM counters")}

    @staticmethod
    def save_counters(conn: sqlite3.Connection, counts: dict[tuple[str, str], float]) -> None:
        """Write ``counts`` within the caller's transaction (:meth:`put`'s ``also``)."""
        conn.executemany("INSERT INTO counters (asset, component, cycles) VALUES (?, ?, ?) "
                         "ON CONFLICT (asset, component) DO UPDATE SET cycles = excluded.cycles",
                         [(a, c, n) for (a, c), n in counts.items()])

    # --- the broker session's subscriptions ------------------------------------------------------------
    def subscriptions(self, conn: sqlite3.Connection) -> set[str]:
        return {str(row[0]) for row in conn.execute("SELECT filter FROM subscriptions")}

    def set_subscriptions(self, conn: sqlite3.Connection, filters: Iterable[str]) -> None:
        conn.execute("BEGIN IMMEDIATE")
        try:
            conn.execute("DELETE FROM subscriptions")
            conn.executemany("INSERT INTO subscriptions (filter) VALUES (?)", [(f,) for f in filters])
            conn.execute("COMMIT")
        except BaseException:
            conn.execute("ROLLBACK")
            raise

    # --- results to publish ------------------------------------------------------------------------------
    def due(self, conn: sqlite3.Connection, n: int) -> list[Due]:
        """The ``n`` components whose RUL summary has waited longest to be published."""
        rows = conn.execute("SELECT asset, component, version, due_since FROM rul_due ORDER BY due_since, asset, "
                            "component LIMIT ?", (n,)).fetchall()
        return [Due(str(a), str(c), int(v), float(t)) for a, c, v, t in rows]

    def due_count(self, conn: sqlite3.Connection) -> int:
        return int(conn.execute("SELECT COUNT(*) FROM rul_due").fetchone()[0])

    def done(self, conn: sqlite3.Connection, due: Due) -> bool:
        """The summary of ``due`` is published: clear its turn, unless a reading stored since gave it
        another (then ``False``, and it is published again)."""
        cursor = conn.execute("DELETE FROM rul_due WHERE asset = ? AND component = ? AND version = ?",
                              (due.asset, due.component, due.version))
        return cursor.rowcount == 1

    def drop_due(self, conn: sqlite3.Connection, asset: str) -> int:
        """Forget every summary due for ``asset`` (the service holds it no more)."""
        return conn.execute("DELETE FROM rul_due WHERE asset = ?", (asset,)).rowcount

    def state(self, conn: sqlite3.Connection, key: str) -> str | None:
        """A value the publisher keeps across restarts (the event feed's cursor), or ``None``."""
        row = conn.execute("SELECT value FROM publish_state WHERE key = ?", (key,)).fetchone()
        return None if row is None else str(row[0])

    def set_state(self, conn: sqlite3.Connection, key: str, value: str) -> None:
        """Store ``value`` under ``key``, committed and synced on return."""
        conn.execute("INSERT INTO publish_state (key, value) VALUES (?, ?) "
                     "ON CONFLICT (key) DO UPDATE SET value = excluded.value", (key, value))
