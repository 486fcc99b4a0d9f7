"""Per-tenant quotas (``TENANT_QUOTAS``): assets and particles a tenant may hold.

A creation past a quota is a 422 problem naming the quota and its value, and
stores nothing; ``"*"`` covers tenants not named; deleting an asset frees its
share; two creations racing for the last slot cannot both get it.
"""

from __future__ import annotations

import json

import pytest
from pydantic import ValidationError

from app.config import Settings, get_settings
from tests.factories import asset_body
from tests.helpers import assert_problem, create_at_once

ACME, ZETA = {"X-API-Key": "k-acme"}, {"X-API-Key": "k-zeta"}


@pytest.fixture
def quotas(monkeypatch: pytest.MonkeyPatch):
    def set_quotas(value: dict) -> None:
        monkeypatch.setenv("TENANT_QUOTAS", json.dumps(value))
        get_settings.cache_clear()

    yield set_quotas
    get_settings.cache_clear()


def _count(client, headers) -> int:
    return client.get("/v1/assets", headers=headers).json()["total"]


def test_the_asset_quota_refuses_the_next_asset_and_stores_nothing(keyed_client, quotas):
    quotas({"acme": {"assets": 2}})
    for i in range(2):
        assert keyed_client.post("/v1/assets", json=asset_body(f"a{i}"), headers=ACME).status_code == 201
    r = keyed_client.post("/v1/assets", json=asset_body("a2"), headers=ACME)
    body = assert_problem(r, 422, ["body"])
    assert body["type"] == "urn:resonance:problem:quota-exceeded"
    assert "has 2 assets" in body["detail"] and "(TENANT_QUOTAS assets) is 2" in body["detail"]
    assert _count(keyed_client, ACME) == 2
    # another tenant is not limited by acme's quota
    for i in range(3):
        assert keyed_client.post("/v1/assets", json=asset_body(f"z{i}"), headers=ZETA).status_code == 201
    # deleting an asset frees its slot
    first = keyed_client.get("/v1/assets", headers=ACME).json()["items"][0]["id"]
    assert keyed_client.delete(f"/v1/assets/{first}", headers=ACME).status_code == 204
    assert keyed_client.post("/v1/assets", json=asset_body("a3"), headers=ACME).status_code == 201


def test_the_particle_quota_counts_every_component_of_the_tenant(keyed_client, quotas):
    quotas({"*": {"particles": 1000}})
    assert keyed_client.post("/v1/assets", json=asset_body("a", n_particles=400, components=["c1", "c2"]),
                             headers=ACME).status_code == 201
    r = keyed_client.post("/v1/assets", json=asset_body("b", n_particles=300), headers=ACME)
    body = assert_problem(r, 422, ["body", "components"])
    assert "this asset's 300 particles would bring tenant 'acme' to 1,100" in body["detail"]
    assert "(TENANT_QUOTAS particles) of 1,000" in body["detail"]
    assert _count(keyed_client, ACME) == 1
    assert keyed_client.post("/v1/assets", json=asset_body("c", n_particles=200), headers=ACME).status_code == 201
    # "*" applies to zeta as well, on its own count
    assert keyed_client.post("/v1/assets", json=asset_body("d", n_particles=1000), headers=ZETA).status_code == 201
    assert_problem(keyed_client.post("/v1/assets", json=asset_body("e", n_particles=10), headers=ZETA), 422)


def test_a_named_quota_wins_over_the_default(keyed_client, quotas):
    quotas({"*": {"assets": 0}, "zeta": {"assets": 1}})
    assert_problem(keyed_client.post("/v1/assets", json=asset_body(), headers=ACME), 422)
    assert keyed_client.post("/v1/assets", json=asset_body(), headers=ZETA).status_code == 201
    assert_problem(keyed_client.post("/v1/assets", json=asset_body(), headers=ZETA), 422)


def test_two_creations_racing_for_the_last_slot_cannot_both_get_it(keyed_client, quotas):
    quotas({"acme": {"assets": 3}})
    assert sorted(create_at_once(keyed_client, 6, headers=ACME)) == [201, 201, 201, 422, 422, 422]
    assert _count(keyed_client, ACME) == 3


def test_quotas_are_validated_when_the_settings_are_read(monkeypatch: pytest.MonkeyPatch):
    monkeypatch.setenv("TENANT_QUOTAS", json.dumps({"acme": {"assets": -1}}))
    with pytest.raises(ValidationError, match="assets"):
        Settings()
    monkeypatch.setenv("TENANT_QUOTAS", json.dumps({"acme": {"asets": 3}}))
    with pytest.raises(ValidationError, match="asets"):
        Settings()
    monkeypatch.setenv("TENANT_QUOTAS", json.dumps({"acme": {"particles": 10}}))
    assert Settings().quota_for("acme").particles == 10 and Settings().quota_for("zeta") is None
