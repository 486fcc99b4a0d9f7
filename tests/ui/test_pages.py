"""The dashboard's HTML routes through the ASGI client: status codes, tenancy, the FRAM SVG."""

from __future__ import annotations

import math
import re
import signal
from html.parser import HTMLParser

import pytest

from app.ui import routes as ui_routes
from tests.factories import asset_body, plate_measurements, steam_turbine
from tests.ui.svg_geometry import check_drawing
from tests.ui.systems import chain_system, feedwater_train, random_system, star_system

KEY = {"X-API-Key": "k-acme"}
OTHER = {"X-API-Key": "k-zeta"}


def _system(client, body, headers=None) -> str:
    r = client.post("/v1/systems", json=body, headers=headers or {})
    assert r.status_code == 201, r.text
    return r.json()["id"]


def test_root_redirects_to_the_dashboard(client):
    r = client.get("/", follow_redirects=False)
    assert r.status_code == 307 and r.headers["location"] == "/ui/"
    page = client.get("/ui/")
    assert page.status_code == 200 and 'data-page="fleet"' in page.text and 'data-auth="open"' in page.text


def test_a_fleets_page_is_served_for_a_known_fleet_and_a_404_page_otherwise(client):
    from tests.helpers import build_fleet

    build_fleet(client, "hp-rotors", n=2, per_asset=1)  # labelled, never fitted: known
    page = client.get("/ui/fleets/hp-rotors")
    assert page.status_code == 200
    assert 'data-page="fleet-fit"' in page.text and 'data-fleet-name="hp-rotors"' in page.text
    assert "fleets.js" in page.text
    missing = client.get("/ui/fleets/lp-rotors")
    assert missing.status_code == 404 and "data-not-found" in missing.text
    overview = client.get("/ui/")
    assert 'id="fleets"' in overview.text and 'id="fleets-heading"' in overview.text
    assert '<a href="/ui/#fleets-heading">Fleets</a>' in page.text, "every page's navigation leads to the fleets"


def test_a_fleet_fitted_before_keeps_its_page_when_its_members_are_gone(client):
    from tests.helpers import build_fleet

    made = build_fleet(client, "lp-rotors", n=3, per_asset=3)
    fitted = client.post("/v1/fleets/lp-rotors/prior", json={"tune_noise": False, "cross_check": False})
    assert fitted.status_code == 201, fitted.text
    for aid in made["assets"]:
        assert client.delete(f"/v1/assets/{aid}").status_code == 204
    assert client.get("/ui/fleets/lp-rotors").status_code == 200, "its fits are still listed under GET /v1/fleets"
    assert [f["name"] for f in client.get("/v1/fleets").json()["items"]] == ["lp-rotors"]


def test_another_tenants_fleet_page_is_not_found(keyed_client):
    from tests.helpers import build_fleet

    build_fleet(keyed_client, "hp-rotors", n=2, per_asset=1, headers=KEY)
    assert keyed_client.get("/ui/fleets/hp-rotors", headers=KEY).status_code == 200
    other = keyed_client.get("/ui/fleets/hp-rotors", headers=OTHER)
    assert other.status_code == 404 and "data-not-found" in other.text
    shell = keyed_client.get("/ui/fleets/hp-rotors")  # no key: the shell, which fetches with the key
    assert shell.status_code == 200 and 'data-auth="keys"' in shell.text


def test_static_files_are_served(client):
    for name in ("ui.js", "fleets.js", "charts.js", "ui.css", "favicon.svg"):
        assert client.get(f"/ui/static/{name}").status_code == 200


def test_the_ui_is_not_in_the_openapi_document(client):
    paths = client.get("/openapi.json").json()["paths"]
    assert not [p for p in paths if p == "/" or p.startswith("/ui")]


def test_steam_turbine_drawing_has_one_hexagon_per_unit_and_one_coupling_per_edge(client):
    sid = _system(client, steam_turbine())
    svg = check_drawing(client, sid)
    assert 'data-units="13"' in svg and 'data-couplings="29"' in svg
    for letter in "TCIOPR":  # every corner labelled
        assert f'data-aspect="{letter}"><circle' in svg
    assert "coupling loss degree" in svg  # the legend


def test_system_page_has_the_sortable_index_table_and_unit_details(client):
    sid = _system(client, steam_turbine())
    html = client.get(f"/ui/systems/{sid}").text
    assert 'id="indices"' in html and html.count("data-unit-row=") == 13
    assert 'id="unit-data"' in html and "Steam energy conversion" in html


@pytest.mark.parametrize("body", [feedwater_train(), random_system(50, 1), random_system(50, 2, extra_edges=3),
                                  chain_system(50), star_system(50), random_system(5, 3), chain_system(5)],
                         ids=lambda b: b["name"])
def test_drawings_of_5_to_50_units_have_no_overlapping_hexagons(client, body):
    sid = _system(client, body)
    svg = check_drawing(client, sid)
    width = float(svg.split('width="', 1)[1].split('"', 1)[0])
    n = len(body["units"])
    assert width < 2400 if n <= 50 else True  # folded into bands, not one endless row
    assert math.isfinite(width)


def test_unknown_ids_give_404_pages(client):
    r = client.get("/ui/systems/nope")
    assert r.status_code == 404 and "Not found" in r.text and r.headers["content-type"].startswith("text/html")
    assert client.get("/ui/assets/nope").status_code == 404
    assert client.get("/ui/fragments/systems/nope").status_code == 404


def test_asset_page_and_its_events(client, monkeypatch):
    asset = client.post("/v1/assets", json=asset_body()).json()
    r = client.get(f"/ui/assets/{asset['id']}")
    assert r.status_code == 200 and f'data-asset-id="{asset["id"]}"' in r.text
    client.post(f"/v1/assets/{asset['id']}/measurements", json={"measurements": plate_measurements(2)})
    monkeypatch.setattr(ui_routes, "STREAM_SECONDS", 0.0)
    with client.stream("GET", f"/ui/assets/{asset['id']}/events") as events:
        assert events.headers["content-type"].startswith("text/event-stream")
        text = "".join(events.iter_text())
    assert "event: version" in text and '"version": 1' in text
    assert client.get("/ui/assets/nope/events").status_code == 404


def test_with_keys_pages_are_shells_and_other_tenants_get_404(keyed_client, monkeypatch):
    c = keyed_client
    sid = _system(c, steam_turbine(), KEY)
    asset = c.post("/v1/assets", json=asset_body(), headers=KEY).json()
    shell = c.get(f"/ui/systems/{sid}")  # a browser's navigation carries no key
    assert shell.status_code == 200 and 'data-auth="keys"' in shell.text and "data-fragment=" in shell.text
    assert "<svg" not in shell.text  # nothing of the tenant's data without a key
    assert c.get(f"/ui/fragments/systems/{sid}").status_code == 401
    assert c.get(f"/ui/fragments/systems/{sid}", headers={"X-API-Key": "wrong"}).status_code == 401
    assert c.get(f"/ui/fragments/systems/{sid}", headers=OTHER).status_code == 404
    assert "data-unit-id=" in c.get(f"/ui/fragments/systems/{sid}", headers=KEY).text
    check_drawing(c, sid, KEY)
    assert c.get(f"/ui/systems/{sid}", headers=OTHER).status_code == 404
    assert c.get(f"/ui/assets/{asset['id']}", headers=OTHER).status_code == 404
    assert c.get(f"/ui/assets/{asset['id']}/events").status_code == 401
    assert c.get(f"/ui/assets/{asset['id']}/events", headers=OTHER).status_code == 404
    # the key is taken from a header only: one in the URL would be written to access logs
    assert c.get(f"/ui/assets/{asset['id']}/events?api_key=k-acme").status_code == 401
    monkeypatch.setattr(ui_routes, "STREAM_SECONDS", 0.0)
    with c.stream("GET", f"/ui/assets/{asset['id']}/events", headers=KEY) as events:
        assert events.status_code == 200
        assert "event: version" in "".join(events.iter_text())


def test_the_events_stream_ends_when_the_server_is_stopping(client, monkeypatch):
    class StoppingServer:
        should_exit = True

        def handle_exit(self, sig, frame) -> None:  # the shape of uvicorn's SIGTERM handler
            pass

    asset = client.post("/v1/assets", json=asset_body()).json()
    monkeypatch.setattr(ui_routes, "POLL_SECONDS", 0.01)
    monkeypatch.setattr(signal, "getsignal", lambda sig: StoppingServer().handle_exit)
    with client.stream("GET", f"/ui/assets/{asset['id']}/events") as events:
        text = "".join(events.iter_text())  # returns: the stream ended by itself
    assert text.count("event: version") == 1


def _ui_answers(client, monkeypatch) -> dict[str, object]:
    """One answer of each kind under /ui/: pages, a 404 page, a fragment, the events stream, static files."""
    sid = _system(client, steam_turbine())
    asset = client.post("/v1/assets", json=asset_body()).json()
    monkeypatch.setattr(ui_routes, "STREAM_SECONDS", 0.0)
    answers: dict[str, object] = {path: client.get(path) for path in (
        "/ui/", f"/ui/systems/{sid}", f"/ui/fragments/systems/{sid}", f"/ui/assets/{asset['id']}",
        "/ui/systems/nope", "/ui/static/ui.js", "/ui/static/ui.css", "/ui/static/favicon.svg")}
    answers["events"] = client.get(f"/ui/assets/{asset['id']}/events")
    return answers


def test_every_ui_answer_carries_the_security_headers(client, monkeypatch):
    for name, r in _ui_answers(client, monkeypatch).items():
        assert r.status_code in (200, 404), name
        policy = dict(d.strip().split(" ", 1) for d in r.headers["content-security-policy"].split(";"))
        assert policy["default-src"] == "'none'" and policy["frame-ancestors"] == "'none'", name
        assert policy["script-src"] == "'self'" and policy["style-src"] == "'self'", name  # nothing inline
        assert r.headers["x-content-type-options"] == "nosniff", name
        assert r.headers["referrer-policy"] == "same-origin", name
    api = client.get("/healthz")
    assert "content-security-policy" not in api.headers  # the API's answers are left as they were


class _Markup(HTMLParser):
    """What a page would run or style inline: scripts without src, event handler and style attributes."""

    def __init__(self) -> None:
        super().__init__()
        self.inline: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        names = dict(attrs)
        if tag == "script" and "src" not in names and names.get("type") != "application/json":
            self.inline.append(f"<script> {names}")
        if tag == "style":
            self.inline.append("<style>")
        self.inline.extend(f"{tag} {k}" for k in names if k == "style" or k.startswith("on"))


def test_the_pages_need_nothing_inline_that_their_policy_refuses(client, monkeypatch):
    answers = _ui_answers(client, monkeypatch)
    pages = [r for name, r in answers.items() if r.headers["content-type"].startswith("text/html")]
    assert len(pages) == 5 and any("<svg" in r.text for r in pages)  # the FRAM drawing among them
    for r in pages:
        markup = _Markup()
        markup.feed(r.text)
        assert markup.inline == [], r.url
    for script in ("ui.js", "fleets.js", "charts.js"):  # nor do the scripts write any into the pages
        text = client.get(f"/ui/static/{script}").text
        assert not re.search(r"style=|<style|\bon[a-z]+=\"|javascript:|\beval\(|new Function", text), script
