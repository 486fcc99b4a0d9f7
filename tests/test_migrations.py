"""The Alembic migrations create exactly the schema the ORM describes."""

from __future__ import annotations

import re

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
    after ``upgrade head``, continues bit for bit, and its first snapshot (here at shutdown) stores
    the parameter row."""
    import json

    from alembic import command
    from fastapi.testclient import TestClient
    from sqlalchemy import text

    from app.db.migrations import alembic_config, upgrade_to_head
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
        conn.execute(text(  # the columns of revision 0001
            "INSERT INTO components (asset_id, id, position, model, estimator, method, n_particles, "
            "disturbance_scale, seed, state, last_cycles, n_measurements) VALUES ('old-asset', 'c1', 0, :model, "
            ":estimator, 'pf', 300, 0.0, 99, :state, :last, 4)"),
            {"model": json.dumps(model), "estimator": json.dumps(config), "state": est.to_bytes(),
             "last": readings[3]["cycles"]})
    upgrade_to_head(url)
    with engine.connect() as conn:
        assert conn.execute(text("SELECT digest, snapshot FROM component_parameters")).all() == [("", b"")]

    monkeypatch.setenv("DATABASE_URL", url)
    clear_caches()
    from app.main import create_app

    with TestClient(create_app()) as client:
        state = client.get("/v1/assets/old-asset/state").json()["components"][0]
        assert state == {"id": "c1", **est.state(), "unit_removed": False}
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
    assert parameters == est.parameters_bytes(), "the first snapshot did not store the parameter row"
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


def _at_0006_with_a_snapshot_per_measurement(url: str, readings: list[dict], applied: int):
    """A database at revision 0006 holding what that code stored: asset ``old`` whose component's
    snapshot (format 4, its parameters apart) was rewritten with each of its ``applied`` readings."""
    import json

    from alembic import command
    from sqlalchemy import text

    from app.db.migrations import alembic_config
    from app.estimation import Estimator
    from app.estimation.serialization import snapshot_digest
    from tests.factories import plate_model

    command.upgrade(alembic_config(url), "0006")
    model, config = plate_model(), {"method": "pf", "n_particles": 300}
    est = Estimator.create(model=model, estimator=config, n_particles=300, seed=99)
    for m in readings[:applied]:
        est.update(m["cycles"], m["value"])
    engine = create_engine(url)
    with engine.begin() as conn:
        conn.execute(text("INSERT INTO assets (id, tenant, name, seed, version, retracted_measurements, created_at) "
                          "VALUES ('old', 'default', 'old', 1, :n, 0, '2026-01-01 00:00:00')"), {"n": applied})
        conn.execute(text(
            "INSERT INTO components (asset_id, id, position, model, estimator, method, n_particles, "
            "disturbance_scale, seed, state, last_cycles, n_measurements) VALUES ('old', 'c1', 0, :model, "
            ":estimator, 'pf', 300, 0.0, 99, :state, :last, :n)"),
            {"model": json.dumps(model), "estimator": json.dumps(config), "n": applied,
             "state": est.to_bytes(detach_parameters=True), "last": readings[applied - 1]["cycles"]})
        parameters = est.parameters_bytes()
        conn.execute(text("INSERT INTO component_parameters VALUES ('old', 'c1', :d, :p)"),
                     {"d": snapshot_digest(parameters), "p": parameters})
        for seq, m in enumerate(readings[:applied], start=1):
            conn.execute(text("INSERT INTO measurements (asset_id, component_id, seq, cycles, value, received_at, "
                              "treatment) VALUES ('old', 'c1', :seq, :cycles, :value, '2026-01-01 00:00:00', "
                              "'normal')"), {"seq": seq, **m})
    engine.dispose()
    return est


def test_sessions_stored_with_every_measurement_continue_bit_for_bit_after_the_log_upgrade(tmp_path, monkeypatch):
    """0007 on a database the snapshot-per-measurement code wrote: every snapshot holds all its
    records (``snapshot_seq`` is the asset's last), its platform is unknown and trusted (no
    rebuild), and the session continues bit for bit; the redundant measurement index is gone."""
    from fastapi.testclient import TestClient
    from sqlalchemy import inspect, text

    from app.db.migrations import upgrade_to_head
    from tests.factories import plate_measurements
    from tests.helpers import clear_caches

    url = f"sqlite:///{tmp_path / 'before-log.db'}"
    readings = plate_measurements(10)
    est = _at_0006_with_a_snapshot_per_measurement(url, readings, 6)
    upgrade_to_head(url)
    engine = create_engine(url)
    with engine.connect() as conn:
        assert conn.execute(text("SELECT snapshot_seq, snapshot_platform, rebuilt_on_other_platform "
                                 "FROM components")).one() == (6, None, 0)
        indexes = {i["name"] for i in inspect(conn).get_indexes("measurements")}
    assert "ix_measurements_asset_id" not in indexes and "ix_measurement_client_id" in indexes

    monkeypatch.setenv("DATABASE_URL", url)
    clear_caches()
    from app.main import create_app

    def rebuilt_elsewhere(client) -> float:  # the counter is the process's: other tests may have moved it
        found = re.search(r"^resonance_sessions_rebuilt_on_other_platform_total\s+(\S+)$", client.get("/metrics").text,
                          re.M)
        return float(found.group(1)) if found else 0.0

    with TestClient(create_app()) as client:
        before = rebuilt_elsewhere(client)
        assert (client.get("/v1/assets/old/state").json()["components"][0]
                == {"id": "c1", **est.state(), "unit_removed": False})
        r = client.post("/v1/assets/old/measurements", json={"measurements": readings[6:]})
        assert r.status_code == 200, r.text
        for m in readings[6:]:
            est.update(m["cycles"], m["value"])
        state = client.get("/v1/assets/old/state").json()
        assert state["components"][0] == {"id": "c1", **est.state(), "unit_removed": False}
        assert client.post("/v1/assets/old/replay").json() == state
        assert client.get("/v1/assets/old").json()["components"][0]["rebuilt_on_other_platform"] is False
        assert rebuilt_elsewhere(client) == before
    engine.dispose()
    clear_caches()


def test_going_back_before_the_log_empties_the_snapshots_records_came_after(tmp_path, monkeypatch):
    """Downgrading 0007 leaves no snapshot that the earlier code would read as the whole session
    while records came after it: such a state is emptied (that code rebuilds an unreadable one from
    its measurements) with the count of its records; a snapshot that holds all of them stays."""
    from alembic import command
    from fastapi.testclient import TestClient
    from sqlalchemy import text

    from app.db.migrations import alembic_config, upgrade_to_head
    from tests.factories import asset_body, plate_measurements
    from tests.helpers import clear_caches

    url = f"sqlite:///{tmp_path / 'back.db'}"
    upgrade_to_head(url)
    monkeypatch.setenv("DATABASE_URL", url)
    monkeypatch.setenv("SNAPSHOT_INTERVAL_S", "3600")
    clear_caches()
    from app.main import create_app

    readings = plate_measurements(5)
    with TestClient(create_app()) as client:
        tail = client.post("/v1/assets", json=asset_body("tail")).json()["id"]
        quiet = client.post("/v1/assets", json=asset_body("quiet")).json()["id"]
        client.post(f"/v1/assets/{tail}/measurements", json={"measurements": readings})
        expected = client.get(f"/v1/assets/{tail}/state").json()
        engine = create_engine(url)
        with engine.begin() as conn:  # as if the process had been killed before any snapshot
            conn.execute(text("UPDATE components SET state = (SELECT state FROM components WHERE asset_id = :q), "
                              "snapshot_seq = 0, n_measurements = 0 WHERE asset_id = :t"), {"q": quiet, "t": tail})
            quiet_state = conn.execute(text("SELECT state FROM components WHERE asset_id = :q"), {"q": quiet}).scalar()
        from app.services.session_store import session_cache

        session_cache().clear()
    command.downgrade(alembic_config(url), "0006")
    with engine.connect() as conn:
        rows = dict(conn.execute(text("SELECT asset_id, state FROM components")).all())
        counts = dict(conn.execute(text("SELECT asset_id, n_measurements FROM components")).all())
    assert rows[tail] == b"" and counts[tail] == 5
    assert rows[quiet] == quiet_state and counts[quiet] == 0
    upgrade_to_head(url)  # and forward again: the emptied snapshot is rebuilt from its records
    clear_caches()
    with TestClient(create_app()) as client:
        assert client.get(f"/v1/assets/{tail}/state").json() == expected
    engine.dispose()
    clear_caches()


def test_the_defaults_migration_writes_every_setting_a_stored_component_lacks(tmp_path):
    """A component stored by the previous release (its model and estimator without the settings left at
    a null default, its particle count and scale in columns alone) holds after the upgrade exactly what
    a component of version 1 stores, with ``defaults_version`` 1; a setting it held is kept."""
    import json

    from alembic import command
    from sqlalchemy import text

    from app.db.migrations import alembic_config, upgrade_to_head
    from app.estimation.config import ModelConfig
    from app.estimation.defaults import resolved_estimator, resolved_model
    from app.estimation.estimator_config import EstimatorConfig
    from tests.factories import plate_model

    url = f"sqlite:///{tmp_path / 'old.db'}"
    command.upgrade(alembic_config(url), "0008")
    model = ModelConfig.model_validate(plate_model(rate_correction={"knots_m": [0.01, 0.03], "values": [0.0, 0.2]}))
    configs = {"c1": {"method": "pf_upi", "ess_threshold": 0.7}, "c2": {"method": "coupling_aware"}}
    engine = create_engine(url)
    with engine.begin() as conn:
        conn.execute(text("INSERT INTO assets (id, tenant, name, seed, version, retracted_measurements, created_at) "
                          "VALUES ('old', 'default', 'old', 1, 0, 0, '2026-01-01 00:00:00')"))
        for position, (cid, config) in enumerate(configs.items()):
            stored = EstimatorConfig.model_validate(config).model_dump(mode="json", exclude_none=True)
            stored.pop("shift", None)
            conn.execute(text(
                "INSERT INTO components (asset_id, id, position, model, estimator, method, n_particles, "
                "disturbance_scale, seed, state, n_measurements) VALUES ('old', :id, :pos, :model, :estimator, "
                ":method, 300, 0.1, 99, :state, 0)"),
                {"id": cid, "pos": position, "model": json.dumps(model.model_dump(mode="json", exclude_none=True)),
                 "estimator": json.dumps(stored), "method": config["method"], "state": b""})
    upgrade_to_head(url)
    with engine.connect() as conn:
        rows = {r.id: r for r in conn.execute(text(
            "SELECT id, model, estimator, defaults_version FROM components ORDER BY position"))}
    engine.dispose()
    for cid, config in configs.items():
        row = rows[cid]
        assert row.defaults_version == 1
        assert json.loads(row.model) == resolved_model(model)
        assert json.loads(row.estimator) == resolved_estimator(EstimatorConfig.model_validate(config))
    assert json.loads(rows["c1"].estimator)["ess_threshold"] == 0.7
    assert json.loads(rows["c1"].estimator)["disturbance_memory_cycles"] is None


def test_the_revisions_migration_makes_every_stored_system_its_own_revision_1(tmp_path, monkeypatch):
    """0010 on a database with a system stored before it: the system reads revision 1, its one
    revision holds its definition and indices, ``?revision=1`` reads it, a PUT stores revision 2,
    and deleting the system takes its revisions with it; going back keeps the system."""
    import json

    from alembic import command
    from fastapi.testclient import TestClient
    from sqlalchemy import text

    from app.db.migrations import alembic_config, upgrade_to_head
    from app.fram.analysis import analyse
    from app.fram.definition import SystemDefinition
    from app.fram.graph_export import graph_json
    from app.fram.network import build_network
    from tests.factories import chain_system
    from tests.helpers import clear_caches

    url = f"sqlite:///{tmp_path / 'before-revisions.db'}"
    command.upgrade(alembic_config(url), "0009")
    defn = SystemDefinition.model_validate(chain_system(n=3))
    graph = build_network(defn)
    stored = {"definition": defn.model_dump(mode="json", by_alias=True), "coupling": analyse(defn, graph),
              "graph": graph_json(graph)}
    engine = create_engine(url)
    with engine.begin() as conn:
        conn.execute(text(  # the columns of revision 0009
            "INSERT INTO systems (id, tenant, name, definition, coupling, graph, n_units, n_couplings, created_at) "
            "VALUES ('old-system', 'default', 'chain', :definition, :coupling, :graph, 3, 2, "
            "'2026-01-01 00:00:00.000000')"), {k: json.dumps(v) for k, v in stored.items()})
    upgrade_to_head(url)
    with engine.connect() as conn:
        assert conn.execute(text("SELECT revision FROM systems")).scalar() == 1
        row = conn.execute(text("SELECT system_id, revision, definition, coupling, graph, n_units, n_couplings, "
                                "changes, created_at FROM system_revisions")).one()
    assert row[:2] == ("old-system", 1) and row[5:8] == (3, 2, None)
    assert [json.loads(v) for v in row[2:5]] == [stored["definition"], stored["coupling"], stored["graph"]]
    assert row.created_at.startswith("2026-01-01 00:00:00")

    monkeypatch.setenv("DATABASE_URL", url)
    clear_caches()
    from app.main import create_app

    with TestClient(create_app()) as client:
        assert client.get("/v1/systems/old-system").json()["revision"] == 1
        assert client.get("/v1/systems/old-system/coupling", params={"revision": 1}).json() == {
            k: v for k, v in stored["coupling"].items() if k != "centrality"}
        r = client.put("/v1/systems/old-system", json=chain_system(n=4))
        assert r.status_code == 200, r.text
        assert r.json()["revision"] == 2
        listed = client.get("/v1/systems/old-system/revisions").json()
        assert [i["revision"] for i in listed["items"]] == [2, 1]
    clear_caches()
    command.downgrade(alembic_config(url), "0009")
    with engine.connect() as conn:
        assert conn.execute(text("SELECT n_units FROM systems")).scalar() == 4
    upgrade_to_head(url)
    with engine.begin() as conn:
        assert conn.execute(text("SELECT revision FROM system_revisions")).scalars().all() == [1]
    clear_caches()
    with TestClient(create_app()) as client:
        assert client.delete("/v1/systems/old-system").status_code == 204
    with engine.connect() as conn:
        assert conn.execute(text("SELECT count(*) FROM system_revisions")).scalar() == 0
    engine.dispose()
    clear_caches()
