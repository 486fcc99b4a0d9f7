"""Another tenant's id is answered as one that does not exist, by every resource's lookup (SPEC §5).

The API routes and the dashboard both go through these lookups; tests/api and tests/ui/test_pages.py
check the same through HTTP.
"""

from __future__ import annotations

import uuid
from collections.abc import Callable
from typing import Any

import pytest
from sqlalchemy.orm import Session

from app.db.models import FleetFitRecord, Webhook
from app.db.session import get_sessionmaker
from app.services import alert_rules, assets, dashboard, fleets, systems, webhooks
from app.services.errors import NotFound
from tests.factories import asset_body
from tests.ui.systems import feedwater_train

ACME = {"X-API-Key": "k-acme"}
RISK = {"failure_probability": {"horizon_cycles": 1000, "at_least": 0.2}}


@pytest.fixture
def owned_by_acme(keyed_client: Any) -> dict[str, str]:
    """An asset, a system, an alert rule, a webhook and a fleet fit of tenant ``acme``; their ids."""
    asset = keyed_client.post("/v1/assets", json=asset_body(), headers=ACME)
    system = keyed_client.post("/v1/systems", json=feedwater_train(), headers=ACME)
    assert asset.status_code == 201 and system.status_code == 201, (asset.text, system.text)
    rule = keyed_client.post("/v1/alert-rules", json={"asset_id": asset.json()["id"], "condition": RISK},
                             headers=ACME)
    assert rule.status_code == 201, rule.text
    ids = {"asset": asset.json()["id"], "system": system.json()["id"], "rule": rule.json()["id"],
           "webhook": str(uuid.uuid4()), "fit": str(uuid.uuid4())}
    with get_sessionmaker()() as session, session.begin():
        session.add(Webhook(id=ids["webhook"], tenant="acme", url="https://hooks.example/x", secret="s" * 16,
                            events=["alert.opened"]))
        session.add(FleetFitRecord(id=ids["fit"], tenant="acme", fleet="hp-rotors", status="succeeded",
                                   settings={}, n_components=0, n_measurements=0, members=[]))
    return ids


LOOKUPS: dict[str, Callable[[Session, str, str], Any]] = {
    "asset": assets.get_asset,
    "system": systems.get_system,
    "rule": alert_rules.get_rule,
    "webhook": webhooks.get_webhook,
    "fit": lambda session, tenant, fit_id: fleets.get_fit(session, tenant, "hp-rotors", fit_id),
}


@pytest.mark.parametrize("resource", sorted(LOOKUPS))
def test_a_lookup_finds_the_tenants_row_and_not_another_tenants(owned_by_acme: dict[str, str],
                                                                   resource: str) -> None:
    lookup, row_id = LOOKUPS[resource], owned_by_acme[resource]
    with get_sessionmaker()() as session:
        assert lookup(session, "acme", row_id).id == row_id
        with pytest.raises(NotFound, match="does not exist|has no fit"):
            lookup(session, "zeta", row_id)
        with pytest.raises(NotFound):
            lookup(session, "acme", str(uuid.uuid4()))


def test_a_fit_of_another_fleet_is_not_found(owned_by_acme: dict[str, str]) -> None:
    with get_sessionmaker()() as session, pytest.raises(NotFound, match="has no fit"):
        fleets.get_fit(session, "acme", "other-fleet", owned_by_acme["fit"])


def test_the_dashboards_reads_are_the_tenants_own(owned_by_acme: dict[str, str]) -> None:
    asset_id, system_id = owned_by_acme["asset"], owned_by_acme["system"]
    page = dict(limits=(100, 100), neighbours_up_to=10, listed_up_to=5, rendered=lambda key: None)
    assert dashboard.system_page_data("acme", system_id, None, **page).number == 1
    with pytest.raises(NotFound, match="This system"):
        dashboard.system_page_data("zeta", system_id, None, **page)
    with pytest.raises(NotFound, match="Revision 2 of this system"):
        dashboard.system_page_data("acme", system_id, 2, **page)
    duty = dashboard.asset_duty_data("acme", asset_id, 5)
    assert duty is not None and [cid for cid, _ in duty.components] == list(duty.lives)
    assert dashboard.asset_duty_data("zeta", asset_id, 5) is None
    assert dashboard.asset_version("acme", asset_id) == 0
    assert dashboard.asset_version("zeta", asset_id) is None
    assert dashboard.tenant_versions("acme") == {asset_id: 0}
    assert dashboard.tenant_versions("zeta") == {}
    assert dashboard.tenant_mark("zeta")[0] == 0 and dashboard.tenant_mark("acme")[0] == 1
    assert dashboard.fleet_known("acme", "hp-rotors") and not dashboard.fleet_known("zeta", "hp-rotors")
