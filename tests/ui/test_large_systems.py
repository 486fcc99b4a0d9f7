"""The system page of large systems (docs/ui.md): drawn up to the drawing limits, a summary and
the index table past them, rendered once per stored revision."""

from __future__ import annotations

import json
import re
import uuid
from collections.abc import Callable, Iterator
from typing import Any

import pytest

from app.config import get_settings
from app.db.models import System
from app.db.session import get_sessionmaker
from app.fram.definition import SystemDefinition
from app.fram.graph_export import graph_json
from app.fram.network import build_network
from app.ui import routes as ui_routes
from app.ui.pages import system_index
from tests.ui.svg_geometry import check_drawing
from tests.ui.systems import complete_system, feedwater_train, random_system


@pytest.fixture
def drawing_limits(monkeypatch: pytest.MonkeyPatch) -> Iterator[Callable[[int, int], None]]:
    def set_limits(units: int, couplings: int) -> None:
        monkeypatch.setenv("UI_DRAWING_MAX_UNITS", str(units))
        monkeypatch.setenv("UI_DRAWING_MAX_COUPLINGS", str(couplings))
        get_settings.cache_clear()

    yield set_limits
    get_settings.cache_clear()


@pytest.fixture
def renders(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """The system ids whose page content is rendered (not served from the cache)."""
    seen: list[str] = []
    real = ui_routes.system_content

    def counted(row_id: str, *args: Any, **kwargs: Any) -> str:
        seen.append(row_id)
        return real(row_id, *args, **kwargs)

    monkeypatch.setattr(ui_routes, "system_content", counted)
    ui_routes.SYSTEM_PAGES.clear()
    return seen


def _stored(client: Any, body: dict[str, Any]) -> str:
    r = client.post("/v1/systems", json=body)
    assert r.status_code == 201, r.text
    return r.json()["id"]


def _unit_data(html: str) -> dict[str, Any]:
    text = html.split('<script type="application/json" id="unit-data">', 1)[1].split("</script>", 1)[0]
    return json.loads(text)


def _rows(html: str) -> list[str]:
    return re.findall(r'data-unit-row="([^"]+)"', html)


def test_a_complete_system_at_the_coupling_limit_gets_a_summary_and_its_index_table(client):
    """71 units feeding one another (4,970 couplings, within MAX_SYSTEM_COUPLINGS) are more than
    the dashboard draws: the page answers with the summary, every row and every unit's details."""
    sid = _stored(client, complete_system(71))
    for path in (f"/ui/systems/{sid}", f"/ui/fragments/systems/{sid}"):
        r = client.get(path)
        assert r.status_code == 200
        assert "<svg" not in r.text and 'id="drawing-summary"' in r.text
        assert "71 units and 4,970 couplings" in r.text
        assert f'href="/v1/systems/{sid}/graph?format=graphml"' in r.text
        assert f'href="/v1/systems/{sid}/export"' in r.text
        assert len(_rows(r.text)) == 71
        units = _unit_data(r.text)["units"]
        assert len(units) == 71
        assert len(units["u0"]["in"]) == system_index.LISTED_NEIGHBOURS and units["u0"]["in_more"] == 70 - 50
    assert client.get(f"/v1/systems/{sid}/graph?format=graphml").status_code == 200


def test_a_system_at_the_drawing_limits_is_drawn_and_one_past_them_is_not(client, drawing_limits):
    sid = _stored(client, feedwater_train())  # 8 units, 14 couplings
    drawing_limits(8, 14)
    check_drawing(client, sid)
    for units, couplings in ((7, 14), (8, 13)):
        drawing_limits(units, couplings)
        html = client.get(f"/ui/systems/{sid}").text
        assert "<svg" not in html and 'id="drawing-summary"' in html
        assert f"({units:,} units and {couplings:,} couplings at most)" in html
        assert len(_rows(html)) == 8 and _unit_data(html)["units"]["w4"]["out"] == ["w5", "w7"]


@pytest.mark.slow  # over 3 s of CPU (4.6 s measured)
def test_a_system_at_the_default_drawing_limits_is_drawn_without_overlaps(client):
    """200 units and 1,000 couplings (UI_DRAWING_MAX_UNITS, UI_DRAWING_MAX_COUPLINGS): drawn, every
    coupling from its O corner to its receiving corner; one coupling more and it is summarised."""
    body = random_system(200, 5, extra_edges=8)  # 1,001 couplings
    first = next(iter(build_network(SystemDefinition.model_validate(body)).edges))
    over = _stored(client, body)
    body["couplings"] = [{"source": first[0], "target": first[1], "remove": True}]
    at = _stored(client, body)
    svg = check_drawing(client, at)
    assert 'data-units="200" data-couplings="1000"' in svg
    html = client.get(f"/ui/systems/{over}").text
    assert "<svg" not in html and "200 units and 1,001 couplings" in html


def _store_directly(body: dict[str, Any]) -> str:
    """A system stored as the service stores it, without the size limits in force now (as a system
    stored before them, or under larger ones) and with indices left at zero, to keep the test quick."""
    defn = SystemDefinition.model_validate(body)
    graph = build_network(defn)
    zero = dict.fromkeys(("entropy", "influence_centrality", "variability", "coupling_loss",
                          "coupling_index", "betweenness", "pagerank"), 0.0)
    coupling = {"ahp": {"dimension_weights": {"timing": 0.5, "precision": 0.5}, "state_severity": [0.25] * 4,
                        "consistency_ratio": {"dimensions": 0.0, "states": 0.0}},
                "units": [{"id": u.id, "degree": graph.degree(u.id), **zero} for u in defn.units]}
    row = System(id=str(uuid.uuid4()), tenant="default", name=defn.name,
                 definition=defn.model_dump(mode="json", by_alias=True), coupling=coupling,
                 graph=graph_json(graph), n_units=graph.number_of_nodes(), n_couplings=graph.number_of_edges())
    with get_sessionmaker()() as session:
        session.add(row)
        session.commit()
    return row.id


@pytest.mark.slow  # over 3 s of CPU (4.0 s measured)
def test_a_stored_complete_system_of_300_units_gets_its_page_without_reading_its_network(client):
    """89,700 couplings: the summary and the index table; past NEIGHBOURS_LISTED_UP_TO the details
    name no neighbours, so the stored network is not read at all."""
    sid = _store_directly(complete_system(300))
    r = client.get(f"/ui/systems/{sid}")
    assert r.status_code == 200
    assert "<svg" not in r.text and "300 units and 89,700 couplings" in r.text
    assert 'id="neighbours-unlisted"' in r.text
    assert len(_rows(r.text)) == 300
    units = _unit_data(r.text)["units"]
    assert units["u7"]["in"] is None and units["u7"]["out"] is None
    assert units["u7"]["aspects"]["O"] == ["o7"] and len(units["u7"]["aspects"]["I"]) == 299


def test_the_table_of_a_system_past_its_row_limit_shows_the_highest_coupling_losses(client, monkeypatch,
                                                                                   drawing_limits):
    sid = _stored(client, feedwater_train())
    losses = {u["id"]: u["coupling_loss"] for u in client.get(f"/v1/systems/{sid}/coupling").json()["units"]}
    monkeypatch.setattr(system_index, "TABLE_MAX_ROWS", 3)
    drawing_limits(4, 100)
    html = client.get(f"/ui/systems/{sid}").text
    top = sorted(losses, key=lambda uid: -losses[uid])[:3]
    assert _rows(html) == top
    assert "The 3 units of highest coupling loss of 8" in html
    assert sorted(_unit_data(html)["units"]) == sorted(top)  # details of the rows shown


def test_a_page_is_rendered_once_per_stored_revision(client, renders, drawing_limits):
    sid = _stored(client, feedwater_train())
    first = client.get(f"/ui/systems/{sid}").text
    client.get(f"/ui/fragments/systems/{sid}")
    assert client.get(f"/ui/systems/{sid}").text == first
    assert renders == [sid]
    revised = {**feedwater_train(), "description": "Revised feed-water train."}
    assert client.put(f"/v1/systems/{sid}", json=revised).status_code == 200
    assert "Revised feed-water train." in client.get(f"/ui/systems/{sid}").text
    assert renders == [sid, sid]
    # revision 1 again: rendered once more, as it now has a later revision (whose removals it marks);
    # its picker lists both revisions, whether or not the content was rendered afresh
    older = client.get(f"/ui/systems/{sid}?revision=1").text
    assert "Revised feed-water train." not in older and older.count("<option ") == 2
    assert renders == [sid, sid, sid]
    assert client.get(f"/ui/systems/{sid}?revision=1").text == older
    assert client.get(f"/ui/fragments/systems/{sid}?revision=2").status_code == 200
    assert renders == [sid, sid, sid]
    drawing_limits(4, 100)  # other drawing limits: rendered again, without the drawing
    assert "<svg" not in client.get(f"/ui/systems/{sid}").text
    assert renders == [sid, sid, sid, sid]
    assert client.get("/ui/systems/nope").status_code == 404 and renders == [sid, sid, sid, sid]
    assert client.get(f"/ui/systems/{sid}?revision=3").status_code == 404 and len(renders) == 4


def test_a_system_too_large_to_draw_keeps_its_picker_and_says_what_changed(client, drawing_limits):
    """Past the drawing limits the page has the summary, the picker, the tables of what changed and the
    change tags in the index table; every revision is read with its own size."""
    body = feedwater_train()
    sid = _stored(client, body)
    body["units"] = [u for u in body["units"] if u["id"] != "w7"]
    body["units"].append({"id": "w9", "name": "Feed pump lubrication", "input": ["pump vibration"],
                          "output": ["lube oil pressure"]})
    assert client.put(f"/v1/systems/{sid}", json=body).status_code == 200
    drawing_limits(4, 100)
    for path in (f"/ui/systems/{sid}", f"/ui/fragments/systems/{sid}"):
        html = client.get(path).text
        assert "<svg" not in html and 'id="drawing-summary"' in html and "8 units and 12 couplings" in html
        assert re.findall(r'<option value="(\d+)"', html) == ["2", "1"]
        assert 'id="revision-changes"' in html and "w7 → w5" in html
        assert 'data-unit-row="w9" data-change="added"' in html and 'id="change-legend"' in html
    older = client.get(f"/ui/systems/{sid}?revision=1").text
    assert "<svg" not in older and "8 units and 14 couplings" in older
    assert f'href="/v1/systems/{sid}/export?revision=1"' in older
    assert f'href="/v1/systems/{sid}/graph?format=graphml&amp;revision=1"' in older
    assert 'data-unit-row="w7" data-change="removed-next"' in older and 'id="revision-changes"' not in older
    assert sorted(_unit_data(older)["units"]) == ["w1", "w2", "w3", "w4", "w5", "w6", "w7", "w8"]
    assert client.get(f"/v1/systems/{sid}/export?revision=1").status_code == 200


def test_another_tenants_cached_page_is_not_served(keyed_client):
    key, other = {"X-API-Key": "k-acme"}, {"X-API-Key": "k-zeta"}
    r = keyed_client.post("/v1/systems", json=feedwater_train(), headers=key)
    sid = r.json()["id"]
    assert keyed_client.get(f"/ui/fragments/systems/{sid}", headers=key).status_code == 200  # now cached
    assert keyed_client.get(f"/ui/fragments/systems/{sid}", headers=other).status_code == 404
    assert keyed_client.get(f"/ui/systems/{sid}", headers=other).status_code == 404
