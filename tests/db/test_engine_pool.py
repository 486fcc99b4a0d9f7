"""SQLite engines keep their connections: busy moments reuse them instead of opening new ones."""

from __future__ import annotations

from pathlib import Path

import pytest
from sqlalchemy import event, text

from app.db.session import SQLITE_POOL_SIZE, make_engine


def _opened(engine) -> list[int]:
    opened: list[int] = []
    event.listen(engine, "connect", lambda *_: opened.append(1))
    return opened


def test_concurrent_checkouts_up_to_the_pool_size_are_kept_for_reuse(tmp_path: Path):
    engine = make_engine(f"sqlite:///{tmp_path / 'pool.db'}")
    opened = _opened(engine)
    for _ in range(3):  # three busy moments, each with as many connections as request threads
        held = [engine.connect() for _ in range(SQLITE_POOL_SIZE)]
        for conn in held:
            assert conn.execute(text("PRAGMA journal_mode")).scalar_one() == "wal"
            conn.close()
    assert len(opened) == SQLITE_POOL_SIZE, "connections were reopened instead of reused"
    engine.dispose()


def test_a_checkout_takes_the_connection_returned_last(tmp_path: Path):
    engine = make_engine(f"sqlite:///{tmp_path / 'pool.db'}")
    held = [engine.raw_connection() for _ in range(4)]  # four connections in the pool once returned
    drivers = [raw.driver_connection for raw in held]
    for raw in held:
        raw.close()
    assert engine.pool.checkedin() == 4
    for _ in range(3):  # one request after another: always the one returned last, drivers[-1]
        raw = engine.raw_connection()
        assert raw.driver_connection is drivers[-1]
        raw.close()
    engine.dispose()


@pytest.mark.parametrize("url", ["sqlite://", "sqlite:///:memory:"])
def test_memory_databases_keep_sqlalchemys_single_connection_pool(url: str):
    engine = make_engine(url)
    with engine.connect() as conn:
        assert conn.execute(text("SELECT 1")).scalar_one() == 1
    assert type(engine.pool).__name__ == "SingletonThreadPool"
