"""The session cache is bounded and never serves a session saved at another version."""

from __future__ import annotations

import pytest

from app.services.assets import component_seed
from app.services.session_store import SessionCache


def test_cache_returns_only_the_matching_version():
    cache = SessionCache(capacity=2)
    sessions = {"c1": object()}
    cache.put("a", 3, sessions, "t")
    assert cache.get("a", 3) is sessions
    assert cache.get("a", 4) is None
    cache.drop("a")
    assert cache.get("a", 3) is None


def test_cache_evicts_the_least_recently_used():
    cache = SessionCache(capacity=2)
    for key in ("a", "b"):
        cache.put(key, 0, {key: object()}, "t")
    assert cache.get("a", 0) is not None  # a is now the most recent
    cache.put("c", 0, {}, "t")
    assert cache.get("b", 0) is None and cache.get("a", 0) is not None and cache.get("c", 0) is not None


def test_zero_capacity_caches_nothing():
    cache = SessionCache(capacity=0)
    cache.put("a", 0, {}, "t")
    assert cache.get("a", 0) is None


def test_component_seeds_are_reproducible_distinct_and_fit_a_signed_bigint():
    seeds = [component_seed(42, i) for i in range(50)]
    assert seeds == [component_seed(42, i) for i in range(50)]
    assert len(set(seeds)) == 50
    assert component_seed(43, 0) != seeds[0]
    assert all(0 <= s < 2**63 for s in seeds)


def test_latest_is_the_last_put_version_for_the_same_tenant_only():
    cache = SessionCache(capacity=2)
    sessions = {"c1": object()}
    cache.put("a", 3, sessions, "t")
    assert cache.latest("a", "t") == (3, sessions, 0)
    assert cache.latest("a", "other") is None, "another tenant's asset was served"
    cache.put("a", 4, sessions, "t", retracted=2)
    assert cache.latest("a", "t") == (4, sessions, 2)
    cache.drop("a")
    assert cache.latest("a", "t") is None


@pytest.mark.parametrize("mode", ["snapshot", "log"])
def test_the_parameter_row_is_rewritten_exactly_when_the_parameters_change(client, database_url, monkeypatch, mode):
    """The state (format 4) is stored with every snapshot (with every measurement under
    SESSION_WRITE_MODE=snapshot, after each one here with SNAPSHOT_EVERY=1 under log), the
    parameter snapshot only when resampling changed it; at every step the two together are the
    session."""
    from sqlalchemy import create_engine, text

    from app.config import get_settings
    from app.db.driver import DriverStatement
    from app.estimation import Estimator
    from app.estimation.serialization import MAGIC, snapshot_digest
    from tests.factories import asset_body, plate_measurements
    from tests.helpers import settle_snapshots

    monkeypatch.setenv("SESSION_WRITE_MODE", mode)
    monkeypatch.setenv("SNAPSHOT_EVERY", "1")
    get_settings.cache_clear()
    aid = client.post("/v1/assets", json=asset_body("split", n_particles=400)).json()["id"]
    reader = create_engine(database_url)

    def stored() -> tuple[bytes, str, bytes]:
        with reader.connect() as conn:
            return conn.execute(text(
                "SELECT c.state, p.digest, p.snapshot FROM components c JOIN component_parameters p "
                "ON p.asset_id = c.asset_id AND p.component_id = c.id WHERE c.asset_id = :a"), {"a": aid}).one()

    state, _, parameters = stored()
    reference = Estimator.from_bytes(state, parameters)
    writes: list[str] = []

    real_run_many = DriverStatement.run_many

    real_run = DriverStatement.run

    def record(self, cursor, rows) -> None:  # the writes run on the driver's cursor
        if rows and self.sql.startswith("UPDATE component_parameters"):
            writes.append(self.sql)
        real_run_many(self, cursor, rows)

    def record_one(self, cursor, parameters) -> int:
        if self.sql.startswith("UPDATE component_parameters"):
            writes.append(self.sql)
        return real_run(self, cursor, parameters)

    monkeypatch.setattr(DriverStatement, "run_many", record)
    monkeypatch.setattr(DriverStatement, "run", record_one)
    changes = []
    try:
        for m in plate_measurements(20):
            before, issued = reference.parameters_bytes(), len(writes)
            reference.update(m["cycles"], m["value"])
            changed = reference.parameters_bytes() is not before
            assert client.post(f"/v1/assets/{aid}/measurements", json={"measurements": [m]}).status_code == 200
            settle_snapshots()
            state, digest, parameters = stored()
            assert int.from_bytes(state[len(MAGIC):len(MAGIC) + 2], "big") == 4
            assert parameters == reference.parameters_bytes() and digest == snapshot_digest(parameters)
            assert Estimator.from_bytes(state, parameters).state() == reference.state()
            assert (len(writes) > issued) == changed, "the parameter row was written without a change, or not after one"
            changes.append(changed)
    finally:
        reader.dispose()
    assert 0 < sum(changes) < len(changes), "the series never (or always) changed the parameters"


def test_the_cache_is_bounded_by_the_bytes_its_sessions_hold():
    from app.estimation import Estimator
    from tests.factories import plate_model

    def sessions(n: int) -> dict:
        return {"c1": Estimator.create(plate_model(), {"method": "pf"}, n_particles=n, seed=1)}

    one = sessions(1000)["c1"].memory_bytes()
    assert one >= 4 * 8 * 1000  # crack, log10 C, m and log-weights at least
    cache = SessionCache(capacity=100, max_bytes=int(2.5 * one))
    for key in ("a", "b", "c"):
        cache.put(key, 0, sessions(1000), "t")
    assert cache.get("a", 0) is None and cache.get("b", 0) is not None and cache.get("c", 0) is not None
    assert cache.bytes <= 2.5 * one
    cache.put("huge", 0, sessions(10_000), "t")  # larger than the whole budget: not kept, nothing evicted
    assert cache.get("huge", 0) is None and cache.get("c", 0) is not None
    cache.put("b", 1, sessions(1000), "t")  # a new version replaces the old one's bytes
    assert cache.bytes <= 2.5 * one
    cache.clear()
    assert cache.bytes == 0
