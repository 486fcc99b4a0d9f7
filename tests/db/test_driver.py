"""Statements on the driver's cursor store what the same statements through Core store.

Each test runs on SQLite and, when ``RESONANCE_TEST_POSTGRES_URL`` names a
database the tests may wipe, on PostgreSQL (qmark vs pyformat parameters,
bind casts, and different JSON, binary and timestamp handling).
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from datetime import datetime, timedelta, timezone

import pytest
from sqlalchemy import Engine, bindparam, create_engine, insert, select, text, update

from app.db.base import Base
from app.db.driver import DriverStatement, driver_cursor, driver_transaction, insert_all_columns
from app.db.models import Asset, HistoryEntry, Measurement
from app.db.session import make_engine

PG_URL = os.environ.get("RESONANCE_TEST_POSTGRES_URL")
BACKENDS = ["sqlite", pytest.param("postgresql", marks=pytest.mark.skipif(
    not PG_URL, reason="RESONANCE_TEST_POSTGRES_URL is not set"))]


@pytest.fixture(params=BACKENDS)
def engine(request: pytest.FixtureRequest, tmp_path) -> Iterator[Engine]:
    if request.param == "sqlite":
        eng = make_engine(f"sqlite:///{tmp_path / 'driver.db'}")
    else:
        eng = create_engine(PG_URL)
        with eng.begin() as conn:
            conn.execute(text("DROP SCHEMA public CASCADE"))
            conn.execute(text("CREATE SCHEMA public"))
    Base.metadata.create_all(eng)
    with eng.begin() as conn:
        conn.execute(insert(Asset.__table__), {"id": "a1", "tenant": "t", "name": "n", "seed": 1,
                                               "version": 0, "created_at": datetime.now(timezone.utc)})
    yield eng
    eng.dispose()


def _raw_rows(engine: Engine, table_name: str) -> list[tuple]:
    """The stored values as the database gives them back, without any type processing."""
    with engine.connect() as conn:
        cols = [c.name for c in Base.metadata.tables[table_name].columns if c.name != "id"]
        return [tuple(r) for r in conn.execute(text(f"SELECT {', '.join(cols)} FROM {table_name} ORDER BY id"))]


MEASUREMENTS = [
    {"asset_id": "a1", "component_id": "c1", "seq": 1, "client_id": "m-1", "cycles": 1000.0, "value": 0.0101,
     "sigma_m": None, "timestamp": datetime(2026, 3, 1, 12, 30, 15, 250000, tzinfo=timezone(timedelta(hours=2))),
     "received_at": datetime(2026, 3, 1, 10, 31, tzinfo=timezone.utc), "treatment": "normal", "retracted_at": None},
    {"asset_id": "a1", "component_id": "c1", "seq": 2, "client_id": None, "cycles": 2000.5, "value": 0.0102,
     "sigma_m": 1e-4, "timestamp": None, "received_at": datetime(2026, 3, 1, 10, 32, 0, 1), "treatment": "robust",
     "retracted_at": datetime(2026, 3, 2, 8, 0, tzinfo=timezone.utc)},
]
HISTORY = [
    {"asset_id": "a1", "component_id": "c1", "seq": 1, "cycles": 1000.0,
     "summary": {"crack_m": {"mean": 0.0101, "q025": 0.01}, "ess": 812.5, "disturbance": None, "ok": True}},
]


@pytest.mark.parametrize(("table", "rows"), [(Measurement.__table__, MEASUREMENTS),
                                             (HistoryEntry.__table__, HISTORY)])
def test_an_insert_stores_exactly_what_core_stores(engine, table, rows):
    with engine.begin() as conn:
        conn.execute(insert_all_columns(table), rows)
    through_core = _raw_rows(engine, table.name)
    with engine.begin() as conn:
        conn.execute(table.delete())
    with driver_transaction(engine) as cursor:
        stmt = DriverStatement(insert_all_columns(table), engine.dialect)
        stmt.run_many(cursor, [stmt.parameters(row) for row in rows])
    assert _raw_rows(engine, table.name) == through_core
    with engine.connect() as conn:  # and the ORM types read them back as given
        back = [dict(r._mapping) for r in conn.execute(select(table).order_by(table.c.id))]
    for given, stored in zip(rows, back, strict=True):
        for key, value in given.items():
            if isinstance(value, datetime):
                assert stored[key] == (value if value.tzinfo else value.replace(tzinfo=timezone.utc))
            else:
                assert stored[key] == value, key


def test_an_update_returns_the_rows_it_matched_and_binds_by_name(engine):
    assets = Asset.__table__
    bump = DriverStatement(update(assets).where(assets.c.id == bindparam("b_asset"),
                                                assets.c.version == bindparam("b_version"))
                           .values(version=bindparam("b_next")), engine.dialect)
    with driver_transaction(engine) as cursor:
        assert bump.run(cursor, bump.parameters({"b_next": 1, "b_version": 0, "b_asset": "a1"})) == 1
        assert bump.run(cursor, bump.parameters({"b_asset": "a1", "b_version": 0, "b_next": 2})) == 0  # already 1
        assert bump.run(cursor, bump.parameters({"b_asset": "nope", "b_version": 1, "b_next": 2})) == 0
    with engine.connect() as conn:
        assert conn.execute(select(assets.c.version)).scalar_one() == 1


def test_a_missing_value_is_named(engine):
    stmt = DriverStatement(insert_all_columns(HistoryEntry.__table__), engine.dialect)
    with pytest.raises(ValueError, match="'summary'"):
        stmt.parameters({k: v for k, v in HISTORY[0].items() if k != "summary"})


def test_the_transaction_commits_on_return_and_rolls_back_on_error(engine):
    insert_row = DriverStatement(insert_all_columns(HistoryEntry.__table__), engine.dialect)
    history_parameters = [insert_row.parameters(row) for row in HISTORY]
    with pytest.raises(RuntimeError):
        with driver_transaction(engine) as cursor:
            insert_row.run_many(cursor, history_parameters)
            raise RuntimeError("fails after writing")
    assert _raw_rows(engine, "history") == []
    with driver_transaction(engine) as cursor:
        insert_row.run_many(cursor, history_parameters)
        insert_row.run_many(cursor, [])  # nothing to run
    assert len(_raw_rows(engine, "history")) == 1
    assert engine.pool.checkedout() == 0, "the connection did not go back to the pool"


def test_a_core_connection_lends_its_transaction(engine):
    """Written on the cursor of a Core connection, rows commit or roll back with that connection."""
    insert_row = DriverStatement(insert_all_columns(HistoryEntry.__table__), engine.dialect)
    history_parameters = [insert_row.parameters(row) for row in HISTORY]
    with engine.connect() as conn:
        conn.execute(select(Asset.__table__.c.version)).all()  # the transaction began with a read
        insert_row.run_many(driver_cursor(conn), history_parameters)
        conn.rollback()
    assert _raw_rows(engine, "history") == []
    with engine.connect() as conn:
        conn.execute(select(Asset.__table__.c.version)).all()
        insert_row.run_many(driver_cursor(conn), history_parameters)
        conn.commit()
    assert len(_raw_rows(engine, "history")) == 1
