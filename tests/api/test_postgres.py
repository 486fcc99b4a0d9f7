"""The same service on PostgreSQL (SPEC §5: "PostgreSQL through the same URL").

Runs when ``RESONANCE_TEST_POSTGRES_URL`` names a database the test may wipe
(``.ci/run`` starts a throw-away cluster and sets it); skipped otherwise.
"""

from __future__ import annotations

import os
import threading
from collections.abc import Iterator

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import create_engine, text

from app.db.migrations import upgrade_to_head
from tests.factories import asset_body, plate_measurements, steam_turbine
from tests.helpers import clear_caches, create_at_once

PG_URL = os.environ.get("RESONANCE_TEST_POSTGRES_URL")
pytestmark = pytest.mark.skipif(not PG_URL, reason="RESONANCE_TEST_POSTGRES_URL is not set")


def _empty_migrated_database(monkeypatch: pytest.MonkeyPatch) -> None:
    """Wipe the test database, migrate it to head and point the service at it."""
    engine = create_engine(PG_URL)
    with engine.begin() as conn:
        conn.execute(text("DROP SCHEMA public CASCADE"))
        conn.execute(text("CREATE SCHEMA public"))
    engine.dispose()
    upgrade_to_head(PG_URL)
    monkeypatch.setenv("DATABASE_URL", PG_URL)
    monkeypatch.delenv("PHM_API_KEYS", raising=False)


@pytest.fixture
def pg_client(monkeypatch: pytest.MonkeyPatch) -> Iterator[TestClient]:
    _empty_migrated_database(monkeypatch)
    clear_caches()
    from app.main import create_app

    with TestClient(create_app()) as client:
        yield client
    clear_caches()


def test_full_cycle_on_postgres(pg_client: TestClient):
    c = pg_client
    assert c.get("/readyz").json()["migrations"] == "at head"
    sid = c.post("/v1/systems", json=steam_turbine()).json()["id"]
    body = asset_body(system_id=sid, method="coupling_aware")
    body["components"][0]["unit_id"] = "f4"
    aid = c.post("/v1/assets", json=body).json()["id"]
    ms = plate_measurements(6)
    assert c.post(f"/v1/assets/{aid}/measurements", json={"measurements": ms[:3]}).json()["applied"] == 3
    assert c.post(f"/v1/assets/{aid}/measurements", json={"measurements": ms}).json()["duplicates"] == 3
    assert c.post(f"/v1/assets/{aid}/measurements", json={"measurements": [dict(ms[0], value=1.0)]}
                  ).status_code == 409
    assert c.get(f"/v1/assets/{aid}/measurements").json()["total"] == 6
    assert c.delete(f"/v1/systems/{sid}").status_code == 409
    state = c.get(f"/v1/assets/{aid}/state").json()
    assert c.post(f"/v1/assets/{aid}/replay").json() == state
    # a retraction frees the reading's cycles and a correction rebuilds; numbers are not reused
    assert c.delete(f"/v1/assets/{aid}/measurements/6").status_code == 200
    assert c.post(f"/v1/assets/{aid}/measurements", json={"measurements": [ms[5]]}).json()["applied"] == 1
    assert c.patch(f"/v1/assets/{aid}/measurements/7", json={"sigma_m": 0.002}).status_code == 200
    listed = c.get(f"/v1/assets/{aid}/measurements", params={"include_retracted": True}).json()["items"]
    seqs = [m["seq"] for m in listed]
    assert seqs == [1, 2, 3, 4, 5, 6, 7]
    assert c.get(f"/v1/assets/{aid}/measurement-changes").json()["total"] == 2


def test_concurrent_writers_on_postgres(pg_client: TestClient):
    c = pg_client
    aid = c.post("/v1/assets", json=asset_body()).json()["id"]
    reference = c.post("/v1/assets", json=asset_body(name="reference")).json()["id"]
    ms = plate_measurements(6)
    c.post(f"/v1/assets/{reference}/measurements", json={"measurements": ms})
    failures: list[str] = []

    def send_all() -> None:
        for m in ms:
            r = c.post(f"/v1/assets/{aid}/measurements", json={"measurements": [m]})
            if r.status_code != 200:
                failures.append(r.text)

    threads = [threading.Thread(target=send_all) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert failures == []
    assert c.get(f"/v1/assets/{aid}/measurements").json()["total"] == 6
    got = c.get(f"/v1/assets/{aid}/state").json()["components"]
    want = c.get(f"/v1/assets/{reference}/state").json()["components"]
    assert got == want


def test_fleet_fit_and_from_fleet_on_postgres(pg_client: TestClient):
    """SPEC §6 on PostgreSQL: the fleet columns and fits table, a synchronous and a background fit."""
    from tests.helpers import build_fleet, from_fleet_component, poll

    c = pg_client
    build_fleet(c, "pg-fleet", n=3, per_asset=2)
    r = c.post("/v1/fleets/pg-fleet/prior", json={"tune_noise": False})
    assert r.status_code == 201, r.text
    fitted = r.json()
    background = c.post("/v1/fleets/pg-fleet/prior", json={"tune_noise": False}, params={"wait": "false"})
    assert background.status_code == 202, background.text
    assert poll(c, background.headers["location"])["mean"] == fitted["mean"]
    listed = c.get("/v1/fleets").json()["items"]
    assert [(f["name"], f["n_components"]) for f in listed] == [("pg-fleet", 3)]
    created = c.post("/v1/assets", json={"name": "new", "components": [from_fleet_component("c", "pg-fleet")]})
    assert created.status_code == 201, created.text
    assert created.json()["components"][0]["model"]["prior"]["paris"]["mean"] == fitted["mean"]


def test_quota_race_on_postgres(pg_client: TestClient, monkeypatch: pytest.MonkeyPatch):
    """The per-tenant lock of TENANT_QUOTAS is an advisory lock on PostgreSQL."""
    import json

    from app.config import get_settings

    monkeypatch.setenv("TENANT_QUOTAS", json.dumps({"*": {"assets": 3}}))
    get_settings.cache_clear()
    assert sorted(create_at_once(pg_client, 6)) == [201, 201, 201, 422, 422, 422]
    assert pg_client.get("/v1/assets").json()["total"] == 3
    get_settings.cache_clear()


def test_alert_rule_limit_race_on_postgres(pg_client: TestClient, monkeypatch: pytest.MonkeyPatch):
    """The per-tenant lock of ALERT_RULES_PER_TENANT is an advisory lock on PostgreSQL."""
    from app.config import get_settings

    monkeypatch.setenv("ALERT_RULES_PER_TENANT", "3")
    get_settings.cache_clear()
    statuses: list[int] = []
    start = threading.Barrier(6)

    def create() -> None:
        start.wait()
        statuses.append(pg_client.post("/v1/alert-rules", json={"condition": {"crack_mean_m": {"at_least": 0.02}}})
                        .status_code)

    threads = [threading.Thread(target=create) for _ in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(statuses) == [201, 201, 201, 422, 422, 422]
    assert pg_client.get("/v1/alert-rules").json()["total"] == 3
    get_settings.cache_clear()


def test_webhook_claims_on_postgres(monkeypatch: pytest.MonkeyPatch):
    """Workers claiming at once on PostgreSQL take one row per webhook between them, each once."""
    _empty_migrated_database(monkeypatch)
    monkeypatch.setenv("WEBHOOK_DELIVERY", "false")  # the workers below are the only ones
    clear_caches()
    from app.main import create_app

    try:
        with TestClient(create_app()) as client:
            _claim_at_once(client)
    finally:
        clear_caches()


def _claim_at_once(pg_client: TestClient) -> None:
    from app.db.models import Webhook, utcnow
    from app.db.session import get_sessionmaker
    from app.services.alert_rules import bump_generation
    from app.services.webhooks import DeliveryWorker

    factory = get_sessionmaker()
    rule = pg_client.post("/v1/alert-rules", json={"condition": {"crack_mean_m": {"at_least": 0.0101}}})
    assert rule.status_code == 201, rule.text
    with factory() as session:
        for hook in ("w1", "w2"):
            session.add(Webhook(id=hook, tenant="default", url=f"http://127.0.0.1:9/{hook}", secret="s" * 16,
                                events=["raised", "cleared"], created_at=utcnow()))
        bump_generation(session, "default")
        session.commit()
    for name in ("a", "b"):
        aid = pg_client.post("/v1/assets", json=asset_body(name=name, n_particles=200)).json()["id"]
        r = pg_client.post(f"/v1/assets/{aid}/measurements", json={"measurements": plate_measurements(2)})
        assert r.status_code == 200, r.text
    workers = [DeliveryWorker(factory) for _ in range(4)]
    claimed: list[tuple[int, str]] = []
    start = threading.Barrier(len(workers))

    def claim(worker: DeliveryWorker) -> None:
        start.wait()
        claimed.extend((row.id, row.webhook_id) for row in worker._claim())

    threads = [threading.Thread(target=claim, args=(w,)) for w in workers]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(hook for _, hook in claimed) == ["w1", "w2"]
    assert all(w._claim() == [] for w in workers)


def test_requests_waiting_for_the_group_commit_hold_no_connection(monkeypatch: pytest.MonkeyPatch):
    """With a pool of two connections and eight concurrent batches, every batch is applied:
    a request gives its read connection back before it waits for the group committer, which
    needs one of the pool's to commit (held, they would starve it into pool timeouts)."""
    _empty_migrated_database(monkeypatch)
    monkeypatch.setenv("DB_POOL_SIZE", "2")
    monkeypatch.setenv("DB_MAX_OVERFLOW", "0")
    monkeypatch.setenv("DB_POOL_TIMEOUT_S", "3")
    clear_caches()
    from app.main import create_app

    with TestClient(create_app()) as c:
        assets = [c.post("/v1/assets", json=asset_body(f"pool-{i}", n_particles=2000)).json()["id"]
                  for i in range(8)]
        statuses: list[int] = []
        start = threading.Barrier(len(assets))

        def stream(aid: str) -> None:
            start.wait()
            for k in range(3):
                batch = plate_measurements(9)[3 * k:3 * k + 3]
                statuses.append(c.post(f"/v1/assets/{aid}/measurements", json={"measurements": batch}).status_code)

        threads = [threading.Thread(target=stream, args=(aid,)) for aid in assets]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        assert statuses == [200] * 24, statuses
        assert all(c.get(f"/v1/assets/{aid}/measurements").json()["total"] == 9 for aid in assets)
    clear_caches()


def test_revisions_rebinding_and_renewals_on_postgres(pg_client: TestClient):
    """SPEC §8 on PostgreSQL: a revision reconfigures bound components in its transaction (row locks
    rather than the SQLite write turn), a rebinding and a renewal go through the write unit, and a
    replay gives the same state."""
    from tests.factories import plate_model, without_tank_coupling

    c = pg_client
    sid = c.post("/v1/systems", json=steam_turbine()).json()["id"]
    comps = [{"id": cid, "unit_id": unit, "model": plate_model(), "estimator": {"method": "coupling_aware"}}
             for cid, unit in (("rotor", "f4"), ("tank", "f11"))]
    aid = c.post("/v1/assets", json={"name": "t", "system_id": sid, "particle_budget": 2000, "seed": 1,
                                     "components": comps}).json()["id"]
    ms = [{**m, "component": cid} for cid in ("rotor", "tank") for m in plate_measurements(5)]
    assert c.post(f"/v1/assets/{aid}/measurements", json={"measurements": ms}).status_code == 200
    revised = c.put(f"/v1/systems/{sid}", json=without_tank_coupling())
    assert revised.status_code == 200, revised.text
    assert {p["component"] for p in revised.json()["reidentified"]} == {"rotor", "tank"}
    assert c.get(f"/v1/assets/{aid}/components/tank/life-records").json()["total"] == 1
    assert c.patch(f"/v1/assets/{aid}/components/tank", json={"unit_id": "f7"}).status_code == 200
    renewal = {"cycles": 600.0, "kind": "repair", "crack_m": {"mean": 0.01, "sd": 0.0001}}
    assert c.post(f"/v1/assets/{aid}/components/rotor/renewals", json=renewal).status_code == 201
    state = c.get(f"/v1/assets/{aid}/state").json()
    assert {b["id"]: b["life"] for b in state["components"]} == {"rotor": 2, "tank": 1}
    clear_caches()
    assert c.get(f"/v1/assets/{aid}/state").json() == state
    assert c.post(f"/v1/assets/{aid}/replay").status_code == 200
    assert c.get(f"/v1/assets/{aid}/state").json() == state
