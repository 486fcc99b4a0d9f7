"""System revisions through the ASGI app (SPEC §8.1): ``PUT /v1/systems/{id}``, ``?revision=``,
``GET /v1/systems/{id}/revisions``, the import as a revision, and the service's hook."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select

from app.config import get_settings
from app.fram.allocation import allocate_particles
from app.fram.analysis import analyse
from app.fram.definition import SystemDefinition
from tests.factories import chain_system, steam_turbine, unit
from tests.helpers import assert_problem

FIXTURES = Path(__file__).resolve().parents[1] / "fram" / "fixtures"
COOLING = (FIXTURES / "cooling_loop.xfmv").read_bytes()
XML = {"Content-Type": "application/xml"}
ANSWER = {"id", "name", "revision", "units", "couplings", "coupling", "changes", "reidentified"}


def _unit(body: dict[str, Any], uid: str) -> dict[str, Any]:
    return next(u for u in body["units"] if u["id"] == uid)


def _create(client: TestClient, body: dict[str, Any], headers: dict[str, str] | None = None) -> str:
    r = client.post("/v1/systems", json=body, headers=headers)
    assert r.status_code == 201, r.text
    return r.json()["id"]


def _put(client: TestClient, sid: str, body: dict[str, Any], status: int = 200,
         headers: dict[str, str] | None = None) -> dict[str, Any]:
    r = client.put(f"/v1/systems/{sid}", json=body, headers=headers)
    assert r.status_code == status, r.text
    return r.json()


def _losses(body: dict[str, Any]) -> dict[str, float]:
    return {u["id"]: u["coupling_loss"] for u in analyse(SystemDefinition.model_validate(body))["units"]}


def _snapshot(client: TestClient, sid: str, headers: dict[str, str] | None = None) -> dict[str, Any]:
    """Everything a read of the system's current revision says."""
    def get(path: str, **params: Any) -> Any:
        r = client.get(f"/v1/systems/{sid}{path}", params=params, headers=headers)
        assert r.status_code == 200, r.text
        return r.content
    return {"system": get(""), "coupling": get("/coupling"), "graph": get("/graph"),
            "graphml": get("/graph", format="graphml"), "dot": get("/graph", format="dot"),
            "export": get("/export"), "revisions": get("/revisions")}


@pytest.fixture
def turbine(client: TestClient) -> str:
    return _create(client, steam_turbine())


# --- PUT ------------------------------------------------------------------------------------

def test_removing_f5s_resource_reports_the_coupling_and_the_deltas_computed_directly(client, turbine):
    before, after = steam_turbine(), steam_turbine()
    _unit(after, "f5")["resource"] = []  # "bearing oil film", which f13 puts out: the coupling f13 -> f5
    body = _put(client, turbine, after)
    assert set(body) == ANSWER
    assert (body["id"], body["revision"], body["units"], body["couplings"]) == (turbine, 2, 13, 28)
    assert body["reidentified"] == []
    changes = body["changes"]
    assert changes["summary"] == "1 unit edited, 1 coupling removed"
    assert changes["units"]["edited_fields"] == {"f5": ["resource"]}
    assert changes["couplings"]["removed"] == [
        {"source": "f13", "target": "f5", "weight": 0.8, "labels": ["bearing oil film"], "aspects": ["resource"]}]

    old, new = _losses(before), _losses(after)
    ids = list(old)
    old_alloc, new_alloc = (allocate_particles(5000 * len(ids), ids, cl) for cl in (old, new))
    assert {u["id"]: u["coupling_loss"] for u in body["coupling"]["units"]} == pytest.approx(new, rel=1e-12)
    per_unit = {u["id"]: u for u in changes["per_unit"]}
    for uid in ids:
        got = per_unit[uid]
        assert got["coupling_loss"]["before"] == pytest.approx(old[uid], rel=1e-12)
        assert got["coupling_loss"]["after"] == pytest.approx(new[uid], rel=1e-12)
        assert got["allocation"] == {"before": old_alloc[uid], "after": new_alloc[uid]}
        assert got["relative_disturbance"]["after"] == pytest.approx(new[uid] / max(new.values()), rel=1e-12)
        if old[uid] == new[uid]:
            assert "coupling_loss" not in got["changed"], uid
            assert got["coupling_loss"]["before"] == got["coupling_loss"]["after"]
        else:
            assert "coupling_loss" in got["changed"], uid
    assert {"f1", "f4", "f7", "f10", "f11", "f12"} <= {u for u in ids if "coupling_loss" not in per_unit[u]["changed"]}

    current = client.get(f"/v1/systems/{turbine}").json()
    assert current["revision"] == 2 and current["definition"]["units"][4]["resource"] == []
    assert client.get(f"/v1/systems/{turbine}/coupling").json() == body["coupling"]
    assert client.get("/v1/systems").json()["items"][0]["revision"] == 2


def test_add_remove_and_edit_units_revision_after_revision(client):
    sid = _create(client, chain_system(n=3))
    grown = chain_system(n=4)
    assert _put(client, sid, grown)["changes"]["summary"] == "1 unit added, 1 coupling added"
    shrunk = chain_system(n=4)
    shrunk["units"] = [u for u in shrunk["units"] if u["id"] != "u2"]
    removed = _put(client, sid, shrunk)["changes"]
    assert removed["units"]["removed"] == ["u2"]
    assert {(e["source"], e["target"]) for e in removed["couplings"]["removed"]} == {("u1", "u2"), ("u2", "u3")}
    assert removed["per_unit"][-1]["id"] == "u2" and removed["per_unit"][-1]["coupling_loss"]["after"] is None
    edited = [dict(u) for u in shrunk["units"]]
    edited[0] = {**edited[0], "name": "the first", "variability": {"timing": [0.2, 0.2, 0.3, 0.3],
                                                                    "precision": [0.2, 0.2, 0.3, 0.3]}}
    body = _put(client, sid, {**shrunk, "units": edited})
    assert body["revision"] == 4
    assert body["changes"]["units"]["edited_fields"] == {"u1": ["name", "variability"]}
    assert body["changes"]["summary"] == "1 unit edited"
    u1 = next(u for u in body["changes"]["per_unit"] if u["id"] == "u1")
    assert u1["status"] == "edited" and "coupling_loss" not in u1["changed"]  # u1 has no coupling: CL 0 both times

    listed = client.get(f"/v1/systems/{sid}/revisions").json()
    assert listed["total"] == 4
    assert [(i["revision"], i["units"], i["couplings"], i["summary"]) for i in listed["items"]] == [
        (4, 3, 1, "1 unit edited"), (3, 3, 1, "1 unit removed, 2 couplings removed"),
        (2, 4, 3, "1 unit added, 1 coupling added"), (1, 3, 2, "initial revision")]
    assert listed["items"][-1]["changes"] is None and listed["items"][0]["changes"] == body["changes"]
    page = client.get(f"/v1/systems/{sid}/revisions", params={"limit": 2, "offset": 1}).json()
    assert [i["revision"] for i in page["items"]] == [3, 2] and page["total"] == 4


def test_revision_1_reads_the_original_after_a_put(client, turbine):
    original = _snapshot(client, turbine)
    after = steam_turbine()
    _unit(after, "f5")["resource"] = []
    after["name"] = "steam-turbine-b"
    _put(client, turbine, after)
    now = _snapshot(client, turbine)
    assert now["coupling"] != original["coupling"] and now["graph"] != original["graph"]

    def get(path: str, **params: Any) -> bytes:
        r = client.get(f"/v1/systems/{turbine}{path}", params={"revision": 1, **params})
        assert r.status_code == 200, r.text
        return r.content

    import json
    old = json.loads(original["system"])
    at_1 = json.loads(get(""))
    assert at_1 == {**old, "revision": 1}
    assert at_1["name"] == "steam-turbine"
    assert get("/coupling") == original["coupling"]
    assert get("/graph") == original["graph"]
    assert get("/graph", format="graphml") == original["graphml"]
    assert get("/graph", format="dot") == original["dot"]
    assert get("/export") == original["export"]
    assert json.loads(get("", revision=2)) == json.loads(now["system"])
    assert 'filename="steam-turbine-b.xfmv"' in client.get(f"/v1/systems/{turbine}/export").headers[
        "content-disposition"]


@pytest.mark.parametrize("path", ["", "/coupling", "/graph", "/graph?format=dot", "/export"])
def test_an_unknown_revision_is_404_naming_it(client, turbine, path):
    sep = "&" if "?" in path else "?"
    body = assert_problem(client.get(f"/v1/systems/{turbine}{path}{sep}revision=5"), 404, ["query", "revision"])
    assert "no revision 5" in body["detail"] and "current revision is 1" in body["detail"]
    assert_problem(client.get(f"/v1/systems/{turbine}{path}{sep}revision=0"), 422, ["query", "revision"])


def _bad_bodies() -> list[tuple[dict[str, Any], list[Any]]]:
    missing_edge = steam_turbine()
    missing_edge["couplings"].append({"source": "f1", "target": "f13", "remove": True})
    bad_probabilities = steam_turbine()
    _unit(bad_probabilities, "f3")["variability"]["timing"] = [0.5, 0.5, 0.5, 0.0]
    unknown_unit = steam_turbine()
    unknown_unit["couplings"].append({"source": "f1", "target": "f99"})
    return [(missing_edge, ["body", "couplings", 2]), (bad_probabilities, ["body", "units", 2, "variability"]),
            (unknown_unit, ["body", "couplings"])]


@pytest.mark.parametrize("index", range(3))
def test_an_invalid_definition_is_422_as_on_post_and_changes_nothing(client, turbine, index):
    bad, loc = _bad_bodies()[index]
    before = _snapshot(client, turbine)
    on_post = assert_problem(client.post("/v1/systems", json=bad), 422, loc)
    on_put = assert_problem(client.put(f"/v1/systems/{turbine}", json=bad), 422, loc)
    assert on_put["errors"] == on_post["errors"]
    assert _snapshot(client, turbine) == before
    assert client.get("/v1/systems").json()["total"] == 1


def test_the_size_limits_apply_to_a_put(client, turbine, monkeypatch):
    before = _snapshot(client, turbine)
    monkeypatch.setenv("MAX_SYSTEM_UNITS", "12")
    get_settings.cache_clear()
    try:
        body = assert_problem(client.put(f"/v1/systems/{turbine}", json=steam_turbine()), 422, ["body", "units"])
    finally:
        monkeypatch.delenv("MAX_SYSTEM_UNITS")
        get_settings.cache_clear()
    assert "(MAX_SYSTEM_UNITS)" in body["errors"][0]["msg"]
    assert _snapshot(client, turbine) == before


def test_an_unknown_system_is_404(client):
    assert_problem(client.put("/v1/systems/nope", json=chain_system()), 404)
    assert_problem(client.get("/v1/systems/nope/revisions"), 404)
    assert_problem(client.get("/v1/systems/nope", params={"revision": 1}), 404)


def test_a_revision_stored_meanwhile_is_a_conflict_that_changes_nothing(client, turbine):
    """Two revisions of one number cannot both be stored: the second writer gets 409 and its rows go."""
    from app.db.models import SystemRevision
    from app.db.session import get_sessionmaker

    with get_sessionmaker()() as session:  # as if another writer had stored revision 2 and not yet the row
        first = session.get(SystemRevision, (turbine, 1))
        session.add(SystemRevision(system_id=turbine, revision=2, definition=first.definition,
                                   coupling=first.coupling, graph=first.graph, n_units=first.n_units,
                                   n_couplings=first.n_couplings, changes=None))
        session.commit()
    before = client.get(f"/v1/systems/{turbine}").content
    assert_problem(client.put(f"/v1/systems/{turbine}", json=chain_system()), 409)
    assert client.get(f"/v1/systems/{turbine}").content == before


def test_deleting_a_system_deletes_its_revisions(client, turbine):
    from sqlalchemy import func

    from app.db.models import SystemRevision
    from app.db.session import get_sessionmaker

    _put(client, turbine, chain_system())
    assert client.delete(f"/v1/systems/{turbine}").status_code == 204
    with get_sessionmaker()() as session:
        assert session.scalar(select(func.count()).select_from(SystemRevision)) == 0


# --- tenants --------------------------------------------------------------------------------

def test_another_tenants_system_is_404_for_every_revision_route(keyed_client):
    c = keyed_client
    acme, zeta = {"Authorization": "Bearer k-acme"}, {"X-API-Key": "k-zeta"}
    sid = _create(c, steam_turbine(), headers=acme)
    before = _snapshot(c, sid, headers=acme)
    assert_problem(c.put(f"/v1/systems/{sid}", json=chain_system(), headers=zeta), 404)
    assert_problem(c.get(f"/v1/systems/{sid}/revisions", headers=zeta), 404)
    for path in ("", "/coupling", "/graph", "/export"):
        assert_problem(c.get(f"/v1/systems/{sid}{path}", params={"revision": 1}, headers=zeta), 404)
    exported = c.get(f"/v1/systems/{sid}/export", headers=acme).content
    assert_problem(c.post("/v1/systems/import", params={"system_id": sid}, content=exported,
                          headers={**zeta, **XML}), 404)
    assert_problem(c.put(f"/v1/systems/{sid}", json=chain_system()), 401)
    assert _snapshot(c, sid, headers=acme) == before
    assert c.get("/v1/systems", headers=zeta).json()["total"] == 0
    assert _put(c, sid, chain_system(), headers=acme)["revision"] == 2


# --- the .xfmv import as a revision ----------------------------------------------------------

def test_an_xfmv_import_with_system_id_stores_the_next_revision(client):
    first = client.post("/v1/systems/import", content=COOLING, headers=XML)
    assert first.status_code == 201, first.text
    sid = first.json()["id"]
    exported = client.get(f"/v1/systems/{sid}/export").content
    again = client.post("/v1/systems/import", params={"system_id": sid}, content=exported, headers=XML)
    assert again.status_code == 200, again.text
    body = again.json()
    assert set(body) == ANSWER | {"defaulted"}
    assert (body["id"], body["revision"]) == (sid, 2)
    assert body["couplings"] == first.json()["couplings"] and body["changes"]["couplings"]["removed"] == []
    assert "location" not in again.headers
    assert client.get("/v1/systems").json()["total"] == 1

    files = {"file": ("cooling.xfmv", COOLING, "application/xml"),
             "options": ("options.json", b'{"name": "cooling, renamed"}', "application/json")}
    third = client.post("/v1/systems/import", params={"system_id": sid}, files=files)
    assert third.status_code == 200, third.text
    assert third.json()["revision"] == 3 and third.json()["name"] == "cooling, renamed"
    assert "name" in third.json()["changes"]["system_fields"]


def test_an_xfmv_revision_that_fails_stores_nothing(client):
    sid = client.post("/v1/systems/import", content=COOLING, headers=XML).json()["id"]
    before = _snapshot(client, sid)
    assert_problem(client.post("/v1/systems/import", params={"system_id": sid}, content=b"<FM><Functions>",
                               headers=XML), 422, ["body", "xfmv"])
    assert_problem(client.post("/v1/systems/import", params={"system_id": "nope"}, content=COOLING,
                               headers=XML), 404)
    assert _snapshot(client, sid) == before
    assert client.get("/v1/systems").json()["total"] == 1


# --- the hook ----------------------------------------------------------------------------------

def _revise_with(hook: Any, sid: str) -> Any:
    from app.db.session import get_sessionmaker
    from app.services.system_revisions import revise_system

    body = steam_turbine()
    _unit(body, "f5")["resource"] = []
    with get_sessionmaker()() as session:
        return revise_system(session, "default", sid, SystemDefinition.model_validate(body), on_revision=hook)


REIDENTIFIED = {"asset_id": "a1", "component": "rotor", "unit_id": "f5", "n_particles": {"before": 400, "after": 380},
                "disturbance_scale": {"before": 0.1, "after": 0.09}, "kept": False, "unit_removed": False}


def test_a_hook_that_writes_is_stored_with_the_revision_in_one_transaction(client, turbine):
    from app.api.routes.system_revisions import revised_body
    from app.db.models import AlertConfig, System, SystemRevision

    seen: dict[str, Any] = {}
    original = client.get(f"/v1/systems/{turbine}/coupling").json()

    def hook(session, row_after, before, after):
        seen.update(revision=row_after.revision, before=before, after=after)
        # the rows are written (flushed) before the hook runs: its queries see them
        seen["stored"] = session.get(SystemRevision, (turbine, 2)) is not None
        seen["row"] = session.scalars(select(System.revision).where(System.id == turbine)).one()
        session.add(AlertConfig(tenant="default", generation=41))
        return [REIDENTIFIED]

    result = _revise_with(hook, turbine)
    assert seen["revision"] == 2 and seen["stored"] and seen["row"] == 2
    assert {u["id"]: u["coupling_loss"] for u in seen["before"]["units"]} == {
        u["id"]: u["coupling_loss"] for u in original["units"]}
    assert seen["after"] == result.system.coupling == result.revision.coupling
    assert result.reidentified == [REIDENTIFIED]
    assert revised_body(result).model_dump(mode="json")["reidentified"] == [REIDENTIFIED]

    from app.db.session import get_sessionmaker
    with get_sessionmaker()() as session:
        assert session.get(AlertConfig, "default").generation == 41
    assert client.get(f"/v1/systems/{turbine}").json()["revision"] == 2


def test_a_hook_that_raises_leaves_nothing_stored(client, turbine):
    from app.db.models import AlertConfig
    from app.db.session import get_sessionmaker

    before = _snapshot(client, turbine)

    def hook(session, row_after, before, after):
        session.add(AlertConfig(tenant="default", generation=41))
        session.flush()
        raise RuntimeError("re-identification failed")

    with pytest.raises(RuntimeError, match="re-identification failed"):
        _revise_with(hook, turbine)
    assert _snapshot(client, turbine) == before
    with get_sessionmaker()() as session:
        assert session.get(AlertConfig, "default") is None
    assert _put(client, turbine, steam_turbine())["revision"] == 2  # and the system is revisable as before


def test_a_validated_hook_of_the_wrong_shape_fails_the_revision(client, turbine):
    from pydantic import ValidationError

    from app.schemas.system_revisions import ComponentReidentified
    from app.services.system_revisions import validated_hook

    before = _snapshot(client, turbine)
    with pytest.raises(ValidationError):
        _revise_with(validated_hook(lambda *_: [{"asset_id": "a1"}]), turbine)
    assert _snapshot(client, turbine) == before
    result = _revise_with(validated_hook(lambda *_: [REIDENTIFIED]), turbine)
    assert result.reidentified == [ComponentReidentified.model_validate(REIDENTIFIED)]
    assert _revise_with(validated_hook(lambda *_: None), turbine).reidentified == []
    with pytest.raises(TypeError, match="hook must be callable"):
        validated_hook(None)


def test_the_hook_must_be_callable(client, turbine):
    with pytest.raises(TypeError, match="on_revision must be callable"):
        _revise_with(42, turbine)


def test_a_put_with_a_shared_label_is_normalised_like_a_post(client):
    sid = _create(client, {"name": "norm", "units": [unit("a", output=["oil"]), unit("b")]})
    body = _put(client, sid, {"name": "norm", "units": [unit("a", output=["  OIL "]), unit("b", input=["oil"])]})
    assert body["couplings"] == 1
    assert body["changes"]["couplings"]["added"][0]["labels"] == ["oil"]
