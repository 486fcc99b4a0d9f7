"""Engine and session factory. SQLite runs in WAL mode with foreign keys on."""

from __future__ import annotations

import os
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from functools import lru_cache

try:  # POSIX; elsewhere the write turn is this process's lock alone
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None  # type: ignore[assignment]

from sqlalchemy import Connection, Engine, create_engine, event
from sqlalchemy.orm import Session, sessionmaker

from app.config import get_settings, sqlite_path
from app.db.driver import driver_transaction
from app.db.group_commit import GroupCommitter, group_committer

#: Pooled SQLite connections: anyio's default limit of worker threads (40).
SQLITE_POOL_SIZE = 40
#: The page size of a new SQLite file (an existing file keeps its own; docs/sessions.md says how to
#: convert one). A commit writes every page it touches to the WAL whole, and a reading's commit
#: touches about seven (the asset's row, the measurement and history rows, their indexes): with
#: 4,096-byte pages that was 33 KiB of disk per single-measurement request at N = 1,000 under
#: ``SESSION_WRITE_MODE=log``, with 1,024-byte pages 17 KiB (one-off runs of bench/sessions.py,
#: 60 requests, on the 2-core machine; 20 KiB in docs/benchmarks.md). Snapshots span more
#: overflow pages, which costs nothing measurable at N = 1,000 and makes the snapshot-per-write
#: design 20 % dearer at N = 10,000.
SQLITE_PAGE_SIZE = 1024


def make_engine(url: str, *, sqlite_synchronous: str = "FULL", pool_size: int = 5, max_overflow: int = 10,
                pool_timeout_s: float = 30.0) -> Engine:
    """Create an engine; for SQLite set WAL, foreign keys and a busy timeout.

    ``pool_size``, ``max_overflow`` and ``pool_timeout_s`` size the connection pool of a
    server database (PostgreSQL); a SQLite file's pool follows the request thread pool.
    """
    if url.startswith("sqlite"):
        path = sqlite_path(url)
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
        # A local file cannot drop a connection, so no pre-ping; the pool keeps as many
        # connections as the request thread pool runs at once (SQLITE_POOL_SIZE), so busy
        # moments reuse connections instead of opening (and configuring) new ones. Last in,
        # first out: a request takes the connection returned last, whose page cache (and the
        # CPU caches) still hold the pages it will touch, rather than the least recently used
        # one (8 clients, two workers, `coupling_aware` at N = 5,000, three alternating one-off
        # runs: a median of 20.3–24.0 ms against 23.5–29.2 ms, 0.5–0.9 ms less CPU per request).
        plain_file = path is not None and not str(path).startswith("file:")
        pool = ({"pool_size": SQLITE_POOL_SIZE, "max_overflow": SQLITE_POOL_SIZE, "pool_use_lifo": True}
                if plain_file else {})
        engine = create_engine(url, connect_args={"check_same_thread": False, "timeout": 30}, **pool)

        @event.listens_for(engine, "connect")
        def _sqlite_pragmas(dbapi_connection, _record) -> None:
            cursor = dbapi_connection.cursor()
            cursor.execute(f"PRAGMA page_size={SQLITE_PAGE_SIZE}")  # a new file's; an existing one keeps its own
            cursor.execute("PRAGMA journal_mode=WAL")
            cursor.execute("PRAGMA foreign_keys=ON")
            cursor.execute("PRAGMA busy_timeout=30000")
            cursor.execute(f"PRAGMA synchronous={sqlite_synchronous}")
            cursor.close()

        return engine
    return create_engine(url, pool_pre_ping=True, pool_size=pool_size, max_overflow=max_overflow,
                         pool_timeout=pool_timeout_s)


@lru_cache
def get_engine() -> Engine:
    """The process-wide engine for ``DATABASE_URL``."""
    settings = get_settings()
    return make_engine(settings.database_url, sqlite_synchronous=settings.sqlite_synchronous,
                       pool_size=settings.db_pool_size, max_overflow=settings.db_max_overflow,
                       pool_timeout_s=settings.db_pool_timeout_s)


@lru_cache
def get_sessionmaker() -> sessionmaker[Session]:
    return sessionmaker(bind=get_engine(), expire_on_commit=False)


def get_db() -> Iterator[Session]:
    """FastAPI dependency: one session per request, closed afterwards."""
    with get_sessionmaker()() as session:
        yield session


_SQLITE_WRITER = threading.Lock()
_turn = threading.local()


def holds_write_turn() -> bool:
    """Whether this thread holds the SQLite write turn (work that needs it must not wait here)."""
    return getattr(_turn, "held", False)


def _writer_lock_path(database: str | None) -> str | None:
    """The lock file that serialises the processes writing ``database``; None where there is none."""
    if fcntl is None or not database or database == ":memory:" or database.startswith("file:"):
        return None
    return f"{database}.writer-lock"


@contextmanager
def sqlite_write_turn(session: Session) -> Iterator[None]:
    """Take the SQLite write turn for the duration of a write transaction.

    SQLite admits one writer at a time and makes the others wait in a busy
    handler that sleeps in growing steps (up to 100 ms), which gives concurrent
    writers long tail latencies. Queuing them instead hands the database over
    as soon as it is free: a lock between the threads of this process, and an
    ``flock`` on ``<database>.writer-lock`` between the worker processes that
    share the file (the kernel wakes the next waiter at once). Other databases
    need no such turn.
    """
    with write_turn(session.get_bind()):
        yield


@contextmanager
def write_turn(bind: Engine | Connection) -> Iterator[None]:
    """:func:`sqlite_write_turn` for an engine or connection: the SQLite write lock, nothing elsewhere."""
    if bind.dialect.name != "sqlite":
        yield
        return
    with _SQLITE_WRITER:
        _turn.held = True
        try:
            path = _writer_lock_path(bind.engine.url.database)
            if path is None:
                yield
                return
            # Opened for each turn: an flock belongs to its open file, so a descriptor kept
            # across a fork would let parent and child hold the turn at once; closing releases it.
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX)
                yield
            finally:
                os.close(fd)
        finally:
            _turn.held = False


def committer_for(engine: Engine) -> GroupCommitter:
    """The process's group committer for ``engine``; on SQLite it takes the write turn (see group_commit.py).

    Its jobs write with a DB-API cursor (:func:`app.db.driver.driver_transaction`).
    """
    return group_committer(engine, lambda: write_turn(engine), lambda: driver_transaction(engine))
