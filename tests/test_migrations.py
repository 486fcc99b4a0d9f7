"""The Alembic migrations create exactly the schema the ORM describes."""

from __future__ import annotations

from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from sqlalchemy import create_engine

from app.db.base import Base
from app.db import models  # noqa: F401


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
    from app.db.models import Asset, Component
    from app.estimation import Estimator
    from tests.conftest import _clear_caches
    from tests.factories import plate_measurements, plate_model

    url = f"sqlite:///{tmp_path / 'old.db'}"
    command.upgrade(alembic_config(url), "0001")
    model, config = plate_model(), {"method": "pf", "n_particles": 300}
    est = Estimator.create(model=model, estimator=config, n_particles=300, seed=99)
    readings = plate_measurements(8)
    for m in readings[:4]:
        est.update(m["cycles"], m["value"])
    engine = create_engine(url)
    with engine.begin() as conn:
        conn.execute(Asset.__table__.insert(), {"id": "old-asset", "tenant": "default", "name": "old", "seed": 1,
                                                 "version": 4})
        conn.execute(Component.__table__.insert(), {
            "asset_id": "old-asset", "id": "c1", "position": 0, "model": model, "estimator": config,
            "method": "pf", "n_particles": 300, "disturbance_scale": 0.0, "seed": 99, "state": est.to_bytes(),
            "last_cycles": readings[3]["cycles"], "n_measurements": 4})
    upgrade_to_head(url)
    with engine.connect() as conn:
        assert conn.execute(text("SELECT digest, snapshot FROM component_parameters")).all() == [("", b"")]

    monkeypatch.setenv("DATABASE_URL", url)
    _clear_caches()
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
    _clear_caches()
    assert parameters == est.parameters_bytes(), "the first write did not store the parameter row"
    assert Estimator.from_bytes(stored, parameters).to_bytes() == est.to_bytes()
