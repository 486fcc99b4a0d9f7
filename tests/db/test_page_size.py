"""A new SQLite file gets the small page size (fewer bytes per commit); an existing file keeps its own."""

from __future__ import annotations

import sqlite3
from pathlib import Path

from sqlalchemy import text

from app.db.migrations import upgrade_to_head
from app.db.session import SQLITE_PAGE_SIZE, make_engine


def _page_size(path: Path) -> int:
    with sqlite3.connect(path) as conn:
        return int(conn.execute("PRAGMA page_size").fetchone()[0])


def test_a_new_database_is_made_with_the_small_pages(tmp_path: Path):
    path = tmp_path / "new.db"
    upgrade_to_head(f"sqlite:///{path}")
    assert SQLITE_PAGE_SIZE < 4096
    assert _page_size(path) == SQLITE_PAGE_SIZE


def test_an_existing_database_keeps_its_pages_and_its_rows(tmp_path: Path):
    path = tmp_path / "old.db"
    with sqlite3.connect(path) as conn:  # as a file made before the setting: the default 4,096-byte pages
        conn.execute("PRAGMA page_size=4096")
        conn.execute("PRAGMA journal_mode=WAL")
        conn.execute("CREATE TABLE t (x INTEGER)")
        conn.execute("INSERT INTO t VALUES (7)")
    engine = make_engine(f"sqlite:///{path}")
    with engine.begin() as conn:
        conn.execute(text("INSERT INTO t VALUES (8)"))
        assert conn.execute(text("PRAGMA page_size")).scalar_one() == 4096
        assert conn.execute(text("SELECT x FROM t ORDER BY x")).scalars().all() == [7, 8]
    engine.dispose()
    assert _page_size(path) == 4096
