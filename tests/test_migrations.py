"""The Alembic migrations create exactly the schema the ORM describes."""

from __future__ import annotations

import pytest
from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from sqlalchemy import create_engine

from app.db import models  # noqa: F401
from app.db.base import Base


def test_migrated_schema_matches_models(database_url):
    engine = create_engine(database_url)
    with engine.connect() as conn:
        diff = compare_metadata(MigrationContext.configure(conn), Base.metadata)
    engine.dispose()
    assert diff == [], diff


def test_sqlite_runs_in_wal_mode(client):
    from app.db.session import get_engine

    with get_engine().connect() as conn:
        assert conn.exec_driver_sql("PRAGMA journal_mode").scalar() == "wal"
        assert conn.exec_driver_sql("PRAGMA foreign_keys").scalar() == 1


def test_sessions_stored_before_the_parameter_split_load_and_continue_after_the_upgrade(tmp_path, monkeypatch):
    """A component saved at revision 0001 (its state holding its parameters, format 3) is read
    after ``upgrade head``, continues bit for bit, and its first write stores the parameter row."""
    from alembic import command
    from fastapi.testclient import TestClient
    from sqlalchemy import text

    from app.db.migrations import alembic_config, upgrade_to_head
    from app.db.models import Component
    from app.estimation import Estimator
    from tests.factories import plate_measurements, plate_model
    from tests.helpers import clear_caches

    url = f"sqlite:///{tmp_path / 'old.db'}"
    command.upgrade(alembic_config(url), "0001")
    model, config = plate_model(), {"method": "pf", "n_particles": 300}
    est = Estimator.create(model=model, estimator=config, n_particles=300, seed=99)
    readings = plate_measurements(8)
    for m in readings[:4]:
        est.update(m["cycles"], m["value"])
    engine = create_engine(url)
    with engine.begin() as conn:
        conn.execute(text("INSERT INTO assets (id, tenant, name, seed, version, created_at) "
                          "VALUES ('old-asset', 'default', 'old', 1, 4, '2026-01-01 00:00:00')"))
        conn.execute(Component.__table__.insert(), {
            "asset_id": "old-asset", "id": "c1", "position": 0, "model": model, "estimator": config,
            "method": "pf", "n_particles": 300, "disturbance_scale": 0.0, "seed": 99, "state": est.to_bytes(),
            "last_cycles": readings[3]["cycles"], "n_measurements": 4})
    upgrade_to_head(url)
    with engine.connect() as conn:
        assert conn.execute(text("SELECT digest, snapshot FROM component_parameters")).all() == [("", b"")]

    monkeypatch.setenv("DATABASE_URL", url)
    clear_caches()
    from app.main import create_app

    with TestClient(create_app()) as client:
        state = client.get("/v1/assets/old-asset/state").json()["components"][0]
        assert state == {"id": "c1", **est.state()}
        r = client.post("/v1/assets/old-asset/measurements", json={"measurements": readings[4:]})
        assert r.status_code == 200, r.text
    for m in readings[4:]:
        est.update(m["cycles"], m["value"])
    with engine.connect() as conn:
        stored, parameters = conn.execute(text(
            "SELECT c.state, p.snapshot FROM components c JOIN component_parameters p "
            "ON p.asset_id = c.asset_id AND p.component_id = c.id")).one()
    engine.dispose()
    clear_caches()
    assert parameters == est.parameters_bytes(), "the first write did not store the parameter row"
    assert Estimator.from_bytes(stored, parameters).to_bytes() == est.to_bytes()


def test_the_fleet_migration_keeps_every_row_both_ways(tmp_path):
    """0003 adds the fleet columns and table to a populated database and drops them again
    without copying ``assets`` or ``components`` (a copy would drop the old table, and with
    foreign keys on that would cascade to the measurements and parameter rows)."""
    from alembic import command
    from sqlalchemy import text

    from app.db.migrations import alembic_config, upgrade_to_head
    from app.db.session import make_engine

    url = f"sqlite:///{tmp_path / 'fleets.db'}"
    command.upgrade(alembic_config(url), "0002")
    engine = make_engine(url)  # foreign keys on, as the service runs
    tables = ("assets", "components", "component_parameters", "measurements", "history")
    with engine.begin() as conn:
        conn.execute(text("INSERT INTO assets (id, tenant, name, seed, version, created_at) "
                          "VALUES ('a', 't', 'n', 1, 1, '2026-01-01 00:00:00')"))
        conn.execute(text("INSERT INTO components (asset_id, id, position, model, estimator, method, n_particles, "
                          "disturbance_scale, seed, state, n_measurements) "
                          "VALUES ('a', 'c', 0, '{}', '{}', 'pf', 10, 0.0, 1, x'00', 1)"))
        conn.execute(text("INSERT INTO component_parameters VALUES ('a', 'c', 'd', x'01')"))
        conn.execute(text("INSERT INTO measurements (asset_id, component_id, seq, cycles, value, received_at) "
                          "VALUES ('a', 'c', 1, 100.0, 0.01, '2026-01-01 00:00:00')"))
        conn.execute(text("INSERT INTO history (asset_id, component_id, seq, cycles, summary) "
                          "VALUES ('a', 'c', 1, 100.0, '{}')"))

    def counts() -> list[int]:
        with engine.connect() as conn:
            return [conn.execute(text(f"SELECT count(*) FROM {t}")).scalar() for t in tables]

    upgrade_to_head(url)
    assert counts() == [1] * len(tables)
    with engine.connect() as conn:
        assert conn.execute(text("SELECT fleet, prior_source FROM components")).one() == (None, None)
        assert conn.execute(text("SELECT fleet FROM assets")).one() == (None,)
        assert conn.execute(text("SELECT count(*) FROM fleet_fits")).scalar() == 0
    command.downgrade(alembic_config(url), "0002")
    assert counts() == [1] * len(tables)
    upgrade_to_head(url)
    assert counts() == [1] * len(tables)
    engine.dispose()


def test_the_bad_readings_migration_keeps_every_row_and_frees_retracted_cycles(tmp_path):
    """0004 gives existing measurements the treatment ``normal``, lets a retracted reading's cycles
    be measured again, and going back drops only the retracted rows."""
    from alembic import command
    from sqlalchemy import text
    from sqlalchemy.exc import IntegrityError

    from app.db.migrations import alembic_config, upgrade_to_head
    from app.db.session import make_engine

    url = f"sqlite:///{tmp_path / 'readings.db'}"
    command.upgrade(alembic_config(url), "0003")
    engine = make_engine(url)
    insert = ("INSERT INTO measurements (asset_id, component_id, seq, cycles, value, received_at{extra}) "
              "VALUES ('a', 'c', {seq}, {cycles}, 0.01, '2026-01-01 00:00:00'{values})")
    with engine.begin() as conn:
        conn.execute(text("INSERT INTO assets (id, tenant, name, seed, version, created_at) "
                          "VALUES ('a', 't', 'n', 1, 1, '2026-01-01 00:00:00')"))
        conn.execute(text(insert.format(extra="", seq=1, cycles=100.0, values="")))
        conn.execute(text(insert.format(extra="", seq=2, cycles=200.0, values="")))
    upgrade_to_head(url)
    with engine.begin() as conn:
        assert conn.execute(text("SELECT seq, treatment, retracted_at FROM measurements ORDER BY seq")).all() == [
            (1, "normal", None), (2, "normal", None)]
        assert conn.execute(text("SELECT retracted_measurements FROM assets")).scalar() == 0
        conn.execute(text("UPDATE measurements SET retracted_at = '2026-01-02 00:00:00' WHERE seq = 2"))
        conn.execute(text(insert.format(extra="", seq=3, cycles=200.0, values="")))
    with pytest.raises(IntegrityError), engine.begin() as conn:
        conn.execute(text(insert.format(extra="", seq=4, cycles=100.0, values="")))
    command.downgrade(alembic_config(url), "0003")
    with engine.connect() as conn:
        assert conn.execute(text("SELECT seq FROM measurements ORDER BY seq")).scalars().all() == [1, 3]
    upgrade_to_head(url)
    engine.dispose()
