"""Operations: database outages answer 503 with Retry-After, large answers are compressed, and
resource limits refuse with a problem naming the limit (docs/operations.md)."""

from __future__ import annotations

import json
import sqlite3

import pytest
from sqlalchemy.exc import OperationalError

from app.services import session_store
from tests.factories import asset_body, plate_measurements
from tests.helpers import assert_problem


def _asset(client, **kw):
    r = client.post("/v1/assets", json=asset_body(**kw))
    assert r.status_code == 201, r.text
    return r.json()["id"]


def _outage(*_args, **_kwargs):
    raise OperationalError("SELECT 1", {}, sqlite3.OperationalError("disk I/O error"))


@pytest.mark.parametrize("raw", [False, True])
def test_a_database_outage_is_a_503_with_retry_after_and_stores_nothing(client, monkeypatch, caplog, raw):
    aid = _asset(client)
    ms = plate_measurements(4)
    client.post(f"/v1/assets/{aid}/measurements", json={"measurements": ms[:2]})
    before = client.get(f"/v1/assets/{aid}/measurements").json()["total"]
    failure = ((lambda *a, **k: (_ for _ in ()).throw(sqlite3.OperationalError("database is locked")))
               if raw else _outage)
    monkeypatch.setattr(session_store, "load", failure)
    monkeypatch.setattr(session_store.session_cache(), "latest", lambda *a, **k: None)
    for _ in range(3):
        r = client.post(f"/v1/assets/{aid}/measurements", json={"measurements": ms[2:]})
        body = assert_problem(r, 503)
        assert r.headers["Retry-After"] == "5"
        assert body["type"] == "urn:resonance:problem:database-unavailable"
    # NDJSON: a 503 problem for the line, and the stream goes on
    lines = "".join(json.dumps(m) + "\n" for m in ms[2:])
    r = client.post(f"/v1/assets/{aid}/measurements", content=lines, headers={"content-type": "application/x-ndjson"})
    assert [json.loads(line)["status"] for line in r.text.splitlines()] == [503, 503]
    monkeypatch.undo()
    assert client.get(f"/v1/assets/{aid}/measurements").json()["total"] == before
    # back: the same request is applied
    assert client.post(f"/v1/assets/{aid}/measurements", json={"measurements": ms[2:]}).json()["applied"] == 2
    assert "resonance_database_unavailable_total" in client.get("/metrics").text


def test_large_answers_are_gzipped_for_clients_that_ask(database_url, monkeypatch):
    """At or above GZIP_MINIMUM_BYTES (here 2,000) an answer is gzip-compressed when the client
    accepts it, below it or without Accept-Encoding it is not; the JSON is the same either way."""
    import gzip

    from fastapi.testclient import TestClient

    from app.main import create_app
    from tests.helpers import clear_caches

    monkeypatch.setenv("GZIP_MINIMUM_BYTES", "2000")
    clear_caches()
    with TestClient(create_app()) as client:
        aid = _asset(client)
        client.post(f"/v1/assets/{aid}/measurements", json={"measurements": plate_measurements(10)})
        path = f"/v1/assets/{aid}/history"
        plain = client.get(path, headers={"accept-encoding": "identity"})
        assert "content-encoding" not in plain.headers and len(plain.content) > 2000
        raw = client.stream("GET", path, headers={"accept-encoding": "gzip"})
        with raw as r:
            body = b"".join(r.iter_raw())
            assert r.headers["content-encoding"] == "gzip" and "accept-encoding" in r.headers["vary"].lower()
        assert json.loads(gzip.decompress(body)) == plain.json()
        assert len(body) < len(plain.content) / 3
        small = client.get("/healthz", headers={"accept-encoding": "gzip"})
        assert "content-encoding" not in small.headers
    clear_caches()


def test_particle_limits_are_refused_naming_the_limit(client, monkeypatch):
    monkeypatch.setenv("MAX_PARTICLES_PER_COMPONENT", "1000")
    monkeypatch.setenv("MAX_PARTICLES_PER_ASSET", "1500")
    from app.config import get_settings

    get_settings.cache_clear()
    try:
        r = client.post("/v1/assets", json=asset_body(n_particles=1200))
        body = assert_problem(r, 422, ["body", "components", 0, "estimator", "n_particles"])
        assert "1,200 particles exceed the limit of 1,000 per component (MAX_PARTICLES_PER_COMPONENT)" in body["detail"]
        r = client.post("/v1/assets", json=asset_body(n_particles=800, components=["a", "b"]))
        body = assert_problem(r, 422, ["body", "components"])
        assert "1,600 particles in all exceed the limit of 1,500 per asset" in body["detail"]
        assert client.get("/v1/assets").json()["total"] == 0
        assert client.post("/v1/assets", json=asset_body(n_particles=700, components=["a", "b"])).status_code == 201
    finally:
        get_settings.cache_clear()


# ------------------------------------------------------------------ work per request
@pytest.fixture
def limits(monkeypatch):
    """Set limits of the running app (settings are read per request) by their environment names."""
    from app.config import get_settings

    def set_limits(**values: int) -> None:
        for name, value in values.items():
            monkeypatch.setenv(name, str(value))
        get_settings.cache_clear()

    yield set_limits
    get_settings.cache_clear()


def test_the_history_page_is_bounded_like_every_list(client):
    aid = _asset(client)
    client.post(f"/v1/assets/{aid}/measurements", json={"measurements": plate_measurements(3)})
    assert_problem(client.get(f"/v1/assets/{aid}/history", params={"limit": 100_000}), 422, ["query", "limit"])
    assert_problem(client.get(f"/v1/assets/{aid}/history", params={"limit": 1001}), 422, ["query", "limit"])
    assert client.get(f"/v1/assets/{aid}/history", params={"limit": 1000}).json()["total"] == 3
    assert len(client.get(f"/v1/assets/{aid}/history", params={"limit": 2, "offset": 2}).json()["items"]) == 1


def test_every_list_route_documents_and_enforces_the_page_limit(client):
    """Each paginated route of the document caps ``limit`` at 1,000 (docs/security.md "Limits")."""
    paths = client.get("/openapi.json").json()["paths"]
    capped = {}
    for path, ops in paths.items():
        for op in ops.values():
            for p in op.get("parameters", []):
                if p["name"] == "limit":
                    capped[path] = p["schema"].get("maximum")
    assert "/v1/assets/{asset_id}/history" in capped
    assert set(capped.values()) == {1000}, capped


def test_a_stochastic_rul_beyond_its_budget_is_refused_before_it_starts(client, limits, monkeypatch):
    """400 particles count as 5,000 per step (a step's fixed cost), so 2,000 steps are 1e7 particle-steps:
    refused under a budget of 5e6, before any particle is simulated; a shorter horizon fits."""
    from app.estimation.rul import hitting

    aid = _asset(client)
    client.post(f"/v1/assets/{aid}/measurements", json={"measurements": plate_measurements(3)})
    limits(MAX_STOCHASTIC_RUL_PARTICLE_STEPS=5_000_000)
    simulated = []
    real = hitting.hitting_cycles_stochastic
    monkeypatch.setattr(hitting, "hitting_cycles_stochastic", lambda *a, **k: simulated.append(1) or real(*a, **k))
    params = {"mode": "stochastic", "horizon_cycles": 1e12}
    body = assert_problem(client.get(f"/v1/assets/{aid}/rul", params=params), 422, ["query", "horizon_cycles"])
    assert "MAX_STOCHASTIC_RUL_PARTICLE_STEPS" in body["detail"] and "10,000,000" in body["detail"]
    assert simulated == []
    # 1,000 steps of ΔN_ref = 1,000 cycles: 5e6, at the limit
    r = client.get(f"/v1/assets/{aid}/rul", params={"mode": "stochastic", "horizon_cycles": 1e6})
    assert r.status_code == 200, r.text
    assert simulated == [1]
    # the default horizon (3 × the longest quadrature RUL) is counted too: a step is already too much here
    limits(MAX_STOCHASTIC_RUL_PARTICLE_STEPS=4_999)
    body = assert_problem(client.get(f"/v1/assets/{aid}/rul", params={"mode": "stochastic"}), 422,
                          ["query", "horizon_cycles"])
    assert "the default horizon" in body["detail"]
    assert simulated == [1]


def test_a_stochastic_rul_counts_every_component_of_the_asset(client, limits):
    """The system's RUL needs every component's, so the budget is the asset's, even for one component."""
    aid = _asset(client, components=["a", "b"])
    limits(MAX_STOCHASTIC_RUL_PARTICLE_STEPS=15_000_000)
    params = {"mode": "stochastic", "horizon_cycles": 1e12, "component": "a"}
    body = assert_problem(client.get(f"/v1/assets/{aid}/rul", params=params), 422, ["query", "horizon_cycles"])
    assert "20,000,000" in body["detail"]
    assert client.get(f"/v1/assets/{aid}/rul", params={**params, "horizon_cycles": 1e6}).status_code == 200


@pytest.mark.parametrize("estimator", [{"method": "pf_mh"}, {"method": "pf", "resampler": "metropolis"}])
def test_metropolis_rounds_times_particles_beyond_the_limit_are_refused(client, limits, estimator):
    limits(MAX_METROPOLIS_MOVES=100_000)
    body = asset_body(n_particles=1000)
    body["components"][0]["estimator"].update(estimator, metropolis_rounds=101)
    problem = assert_problem(client.post("/v1/assets", json=body), 422,
                             ["body", "components", 0, "estimator", "metropolis_rounds"])
    assert "101 Metropolis rounds × 1,000 particles = 101,000 moves" in problem["detail"]
    assert "MAX_METROPOLIS_MOVES" in problem["detail"]
    assert client.get("/v1/assets").json()["total"] == 0
    body["components"][0]["estimator"]["metropolis_rounds"] = 100
    assert client.post("/v1/assets", json=body).status_code == 201


def test_woa_iterations_times_window_times_particles_beyond_the_limit_are_refused(client, limits):
    limits(MAX_WOA_EVALUATIONS=1_000_000)
    body = asset_body(n_particles=1000, method="coupling_aware")
    body["components"][0]["estimator"]["woa"] = {"iterations": 50, "window": 21}
    problem = assert_problem(client.post("/v1/assets", json=body), 422,
                             ["body", "components", 0, "estimator", "woa", "iterations"])
    assert [e["loc"][-1] for e in problem["errors"]] == ["iterations", "window"]
    assert "MAX_WOA_EVALUATIONS" in problem["detail"] and "1,050,000" in problem["detail"]
    assert client.get("/v1/assets").json()["total"] == 0
    body["components"][0]["estimator"]["woa"]["window"] = 20
    assert client.post("/v1/assets", json=body).status_code == 201


def test_the_work_limits_count_the_particles_a_component_gets_from_its_allocation(client, limits):
    """Without n_particles a component gets 5,000: its Metropolis rounds are counted on those."""
    limits(MAX_METROPOLIS_MOVES=5000 * 32 - 1)
    body = asset_body(method="pf_mh")
    del body["components"][0]["estimator"]["n_particles"]
    assert_problem(client.post("/v1/assets", json=body), 422,
                   ["body", "components", 0, "estimator", "metropolis_rounds"])
    limits(MAX_METROPOLIS_MOVES=5000 * 32)
    assert client.post("/v1/assets", json=body).status_code == 201


def test_the_default_woa_and_metropolis_run_at_every_particle_count_a_component_may_have():
    """The work limits bound what a caller sets, never the defaults: the default WOA and Metropolis
    rounds at MAX_PARTICLES_PER_COMPONENT fit in their budgets (as the defaults of the settings are)."""
    from app.config import Settings
    from app.estimation.estimator_config import EstimatorConfig

    defaults, est = Settings(), EstimatorConfig()
    n = defaults.max_particles_per_component
    assert est.woa.iterations * est.woa.window * n <= defaults.max_woa_evaluations
    assert est.metropolis_rounds * n <= defaults.max_metropolis_moves
