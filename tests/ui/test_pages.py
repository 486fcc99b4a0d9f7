"""The dashboard's HTML routes through the ASGI client: status codes, tenancy, the FRAM SVG."""

from __future__ import annotations

import json
import math
import re
import signal
from html.parser import HTMLParser

import pytest

from app.services import dashboard
from app.ui import routes as ui_routes
from tests.factories import ACK_DELTA_SIGMA, asset_body, plate_measurements, steam_turbine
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


def test_the_overview_is_a_shell_with_its_filters_a_polite_live_region_and_a_scrolling_table(client):
    page = client.get("/ui/").text
    for field, label in (("filter-name", "Name"), ("filter-fleet", "Fleet"), ("filter-system", "System"),
                         ("filter-state", "State"), ("horizon", "Horizon")):
        assert f'<label for="{field}">{label}</label>' in page and f'id="{field}"' in page
    assert '<option value="never">never inspected</option>' in page
    assert '<div class="sr-only" id="fleet-live" aria-live="polite" aria-atomic="true"></div>' in page
    assert '<div id="assets" class="scroll table-scroll">' in page
    assert 'id="fleet-status" role="status"' not in page, "the status is not announced at every load"


def _events(client, path: str, headers=None) -> list[tuple[str, dict]]:
    with client.stream("GET", path, headers=headers or {}) as answer:
        assert answer.status_code == 200 and answer.headers["content-type"].startswith("text/event-stream")
        text = "".join(answer.iter_text())
    return [(b.split("event: ")[1].split("\n")[0], json.loads(b.split("data: ")[1].split("\n")[0]))
            for b in text.split("\n\n") if "event: " in b]


def test_the_overviews_events_name_the_assets_written_created_and_deleted(client, monkeypatch):
    marks = iter([(2, 2, "t1"), (2, 2, "t1"), (2, 3, "t2"), (2, 3, "t2")])
    versions = iter([{"a": 1, "b": 1}, {"a": 2, "b": 1}])
    last = {"mark": (2, 3, "t2"), "versions": {"a": 2, "c": 0}}

    def mark(tenant: str):
        return next(marks, (2, 4, "t3"))

    def seen(tenant: str):
        return next(versions, last["versions"])

    monkeypatch.setattr(dashboard, "tenant_mark", mark)
    monkeypatch.setattr(dashboard, "tenant_versions", seen)
    monkeypatch.setattr(ui_routes, "POLL_SECONDS", 0.01)
    monkeypatch.setattr(ui_routes, "STREAM_SECONDS", 0.3)
    events = _events(client, "/ui/events")
    assert events[0] == ("assets", {"count": 2})
    assert events[1] == ("assets", {"count": 2, "changed": ["a"], "removed": []})
    assert events[2] == ("assets", {"count": 2, "changed": ["c"], "removed": ["b"]})
    assert len(events) == 3, "nothing more while nothing moves"


def test_the_overviews_events_are_the_tenants_own(keyed_client, monkeypatch):
    keyed_client.post("/v1/assets", json=asset_body(), headers=KEY)
    monkeypatch.setattr(ui_routes, "STREAM_SECONDS", 0.0)
    assert keyed_client.get("/ui/events").status_code == 401
    assert keyed_client.get("/ui/events", headers={"X-API-Key": "wrong"}).status_code == 401
    assert _events(keyed_client, "/ui/events", KEY) == [("assets", {"count": 1})]
    assert _events(keyed_client, "/ui/events", OTHER) == [("assets", {"count": 0})]


def test_the_overviews_events_follow_real_writes(client, monkeypatch):
    """The aggregate row moves at each step: a new reading, a new asset, a deletion."""
    first = client.post("/v1/assets", json=asset_body()).json()["id"]
    before = dashboard.tenant_mark("default")
    client.post(f"/v1/assets/{first}/measurements", json={"measurements": plate_measurements(1)})
    written = dashboard.tenant_mark("default")
    second = client.post("/v1/assets", json=asset_body("rotor-2")).json()["id"]
    created = dashboard.tenant_mark("default")
    client.delete(f"/v1/assets/{second}")
    deleted = dashboard.tenant_mark("default")
    assert before != written != created != deleted
    assert dashboard.tenant_versions("default") == {first: 1}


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


def test_the_system_page_calls_a_fram_function_a_unit_as_the_api_does(client):
    """The page's own words say "unit" (as /v1/systems/{id}/units does); the one mention of "function"
    is the details panel's heading "Unit (FRAM function)". The feed-water train's own texts do not say "function"."""
    sid = _system(client, feedwater_train())
    html = client.get(f"/ui/systems/{sid}").text
    assert re.findall(r"\bfunctions?\b", html, flags=re.IGNORECASE) == ["function"]
    assert "unit: T time, C control, I input" in html  # the drawing's legend
    assert "8 units, " in html and "8 units drawn as hexagons" in html
    assert '<h2 id="unit-details-heading">Unit (FRAM function)</h2>' in html and "Select a unit in the drawing" in html
    assert 'aria-label="units"' in html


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
        "/ui/systems/nope", "/ui/alerts", "/ui/static/alerts.js", "/ui/static/ui.js", "/ui/static/ui.css",
        "/ui/static/favicon.svg")}
    answers["events"] = client.get(f"/ui/assets/{asset['id']}/events")
    answers["fleet events"] = client.get("/ui/events")
    answers["duty"] = client.get(f"/ui/fragments/assets/{asset['id']}/duty")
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
    assert len(pages) == 7 and any("<svg" in r.text for r in pages)  # the FRAM drawing among them
    for r in pages:
        markup = _Markup()
        markup.feed(r.text)
        assert markup.inline == [], r.url
    for script in ("ui.js", "fleets.js", "charts.js", "alerts.js"):  # nor do the scripts write any into the pages
        text = client.get(f"/ui/static/{script}").text
        assert not re.search(r"style=|<style|\bon[a-z]+=\"|javascript:|\beval\(|new Function", text), script


# --- the duty panel of the asset page: the what-if form and the load records (SPEC §7, docs/ui.md) ---

def _post_loads(client, aid: str, records: list[dict], headers=None) -> None:
    r = client.post(f"/v1/assets/{aid}/loads", json={"loads": records}, headers=headers or {})
    assert r.status_code == 200, r.text


def _record(cycles: float, sigma: float, component: str = "c1", **kw) -> dict:
    return {"component": component, "cycles": cycles, "load": {"delta_sigma_mpa": sigma}, **kw}


class _Duty(HTMLParser):
    """Per component (``data-duty``): its form's attributes, its load-record rows' cells and its text."""

    def __init__(self) -> None:
        super().__init__()
        self.panels: dict[str, dict] = {}
        self._panel: dict | None = None
        self._row: list[str] | None = None
        self._cell: list[str] | None = None

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = dict(attrs)
        if tag == "section" and "data-duty" in a:
            self._panel = self.panels.setdefault(a["data-duty"] or "", {"form": None, "rows": [], "text": []})
        elif self._panel is not None and tag == "form":
            self._panel["form"] = a
        elif self._panel is not None and tag == "tr" and "data-record" in a:
            self._row = []
            self._panel["rows"].append((a["data-record"], self._row))
        elif self._row is not None and tag == "td":
            self._cell = []

    def handle_endtag(self, tag: str) -> None:
        if tag == "td" and self._cell is not None and self._row is not None:
            self._row.append("".join(self._cell).strip())
            self._cell = None
        elif tag == "tr":
            self._row = None
        elif tag == "section":
            self._panel = None

    def handle_data(self, data: str) -> None:
        if self._cell is not None:
            self._cell.append(data)
        if self._panel is not None:
            self._panel["text"].append(data)


def _duty(client, aid: str, headers=None) -> tuple[str, dict[str, dict]]:
    r = client.get(f"/ui/fragments/assets/{aid}/duty", headers=headers or {})
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/html"), r.text
    parsed = _Duty()
    parsed.feed(r.text)
    return r.text, parsed.panels


def test_the_asset_page_names_its_duty_fragment(client):
    asset = client.post("/v1/assets", json=asset_body()).json()
    page = client.get(f"/ui/assets/{asset['id']}").text
    assert f'data-duty-fragment="/ui/fragments/assets/{asset["id"]}/duty"' in page


def test_a_component_without_load_records_offers_a_what_if_at_its_creation_load(client):
    aid = client.post("/v1/assets", json=asset_body()).json()["id"]
    html, panels = _duty(client, aid)
    assert list(panels) == ["c1"]
    c1 = panels["c1"]
    assert c1["form"]["data-whatif"] == "c1" and c1["form"]["data-kind"] == "delta_sigma_mpa"
    assert float(c1["form"]["data-current"]) == ACK_DELTA_SIGMA and "novalidate" in c1["form"]
    assert 'name="load"' in html and 'name="cycles"' in html and 'data-slot="whatif-result"' in html
    assert '<label for="whatif-c1-load">stress range Δσ</label>' in html and ">MPa</span>" in html
    assert [key for key, _ in c1["rows"]] == ["creation"]
    assert c1["rows"][0][1][:2] == ["0", "75 MPa"]
    assert "No load records: the creation load holds" in "".join(c1["text"])
    assert 'data-slot="current-load">75 MPa<' in html


def test_a_component_with_load_records_lists_them_escaped_and_forecasts_from_its_latest_load(client):
    aid = client.post("/v1/assets", json=asset_body(components=["c1", "c2"])).json()["id"]
    client.post(f"/v1/assets/{aid}/measurements", json={"measurements": plate_measurements(3)})
    _post_loads(client, aid, [
        _record(250.0, 82.5, id="<script>alert('x')</script>", stress_ratio=0.1),
        _record(400.0, 82.5, id="q&a"),  # a usage report: the load already holding
        _record(300.0, 70.0, component="c2"),
    ])
    html, panels = _duty(client, aid)
    assert "<script>alert" not in html and "&lt;script&gt;alert(&#x27;x&#x27;)&lt;/script&gt;" in html
    assert "q&amp;a" in html
    listed = client.get(f"/v1/assets/{aid}/loads").json()["items"]
    ids = {(i["component"], i["cycles"]): i["record_id"] for i in listed}
    c1, c2 = panels["c1"], panels["c2"]
    assert [key for key, _ in c1["rows"]] == ["creation", str(ids["c1", 250.0]), str(ids["c1", 400.0])]
    creation, first, usage = (cells for _, cells in c1["rows"])
    assert creation[:2] == ["0", "75 MPa"]
    assert first[:4] == ["250", "82.5 MPa", "0.1", "<script>alert('x')</script>"]  # as given, once unescaped
    assert first[4] == str(ids["c1", 250.0]) and first[5].endswith(" UTC")
    assert usage[:4] == ["400", "82.5 MPa", "–", "q&a"]
    assert float(c1["form"]["data-current"]) == 82.5  # the what-if returns to the latest load
    assert "2 records." in "".join(c1["text"])
    assert [key for key, _ in c2["rows"]] == ["creation", str(ids["c2", 300.0])]
    assert float(c2["form"]["data-current"]) == 70.0 and c2["rows"][1][1][:2] == ["300", "70 MPa"]


def test_the_duty_panel_lists_the_latest_records_of_a_long_history(client):
    from app.ui.pages.asset import LISTED_LOAD_RECORDS

    aid = client.post("/v1/assets", json=asset_body()).json()["id"]
    n = LISTED_LOAD_RECORDS + 5
    _post_loads(client, aid, [_record(100.0 * (i + 1), 75.0 + i) for i in range(n)])
    html, panels = _duty(client, aid)
    rows = panels["c1"]["rows"]
    assert len(rows) == 1 + LISTED_LOAD_RECORDS
    assert [cells[0] for _, cells in rows[1:]] == [f"{100 * (i + 1):,}" for i in range(5, n)]  # the latest, in order
    assert f"The {LISTED_LOAD_RECORDS} latest of {n} records" in html
    assert float(panels["c1"]["form"]["data-current"]) == 75.0 + n - 1


def test_a_ct_component_asks_for_a_force_range(client):
    model = {"geometry": {"type": "ct", "width_m": 0.05, "thickness_m": 0.0125}, "load": {"delta_p_n": 12000},
             "critical_crack_m": 0.035, "measurement_noise_m": 0.0002,
             "prior": {"crack_m": {"mean": 0.0125, "sd": 0.0002}, "log10_c": {"mean": -11.3, "sd": 0.2},
                       "m": {"mean": 3.0, "sd": 0.1}}}
    r = client.post("/v1/assets", json={"name": "rotor", "components": [
        {"id": "rotor", "model": model, "estimator": {"method": "pf", "n_particles": 200}}]})
    assert r.status_code == 201, r.text
    aid = r.json()["id"]
    _post_loads(client, aid, [{"component": "rotor", "cycles": 25000, "load": {"delta_p_n": 13200}}])
    html, panels = _duty(client, aid)
    assert panels["rotor"]["form"]["data-kind"] == "delta_p_n"
    assert '<label for="whatif-rotor-load">force range ΔP</label>' in html and ">N</span>" in html
    assert 'data-slot="current-load">13,200 N<' in html
    assert [cells[:2] for _, cells in panels["rotor"]["rows"]] == [["0", "12,000 N"], ["25,000", "13,200 N"]]


def test_the_duty_fragment_is_the_tenants_own(keyed_client):
    c = keyed_client
    aid = c.post("/v1/assets", json=asset_body(), headers=KEY).json()["id"]
    _post_loads(c, aid, [_record(50.0, 80.0, id="acme-record")], headers=KEY)
    assert c.get(f"/ui/fragments/assets/{aid}/duty").status_code == 401
    assert c.get(f"/ui/fragments/assets/{aid}/duty", headers={"X-API-Key": "wrong"}).status_code == 401
    other = c.get(f"/ui/fragments/assets/{aid}/duty", headers=OTHER)
    assert other.status_code == 404 and "data-not-found" in other.text and "acme-record" not in other.text
    html, panels = _duty(c, aid, KEY)
    assert "acme-record" in html and list(panels) == ["c1"]
    shell = c.get(f"/ui/assets/{aid}")  # no key: a shell naming the fragment, with no data of the tenant
    assert shell.status_code == 200 and "data-duty-fragment=" in shell.text and "acme-record" not in shell.text
    assert c.get("/ui/fragments/assets/nope/duty", headers=KEY).status_code == 404


# --- revisions of a system on the dashboard (SPEC §8.1) ---

def _revised_feedwater() -> dict:
    """The feed-water train's second revision: w7 (condition monitoring) removed, with its three couplings;
    w9 added, fed by w4's pump vibration; w5 edited (no precondition any more)."""
    body = feedwater_train()
    body["units"] = [u for u in body["units"] if u["id"] != "w7"]
    body["units"].append({"id": "w9", "name": "Feed pump lubrication", "input": ["pump vibration"],
                          "output": ["lube oil pressure"]})
    next(u for u in body["units"] if u["id"] == "w5")["precondition"] = []
    return body


def _revise(client, sid: str, body: dict, headers=None) -> dict:
    r = client.put(f"/v1/systems/{sid}", json=body, headers=headers or {})
    assert r.status_code == 200, r.text
    return r.json()


class _Picker(HTMLParser):
    """The revision picker: its form's attributes, and per option its value, text and whether it is selected."""

    def __init__(self) -> None:
        super().__init__()
        self.form: dict | None = None
        self.label_for: str | None = None
        self.options: list[dict] = []
        self._in_picker = False
        self._option: dict | None = None

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = dict(attrs)
        if tag == "form" and a.get("id") == "revision-picker":
            self.form, self._in_picker = a, True
        elif self._in_picker and tag == "label":
            self.label_for = a.get("for")
        elif self._in_picker and tag == "option":
            self._option = {"value": a.get("value"), "selected": "selected" in a, "text": ""}
            self.options.append(self._option)

    def handle_endtag(self, tag: str) -> None:
        if tag == "option":
            self._option = None
        elif tag == "form":
            self._in_picker = False

    def handle_data(self, data: str) -> None:
        if self._option is not None:
            self._option["text"] += data


def _picker(html: str) -> _Picker:
    parsed = _Picker()
    parsed.feed(html)
    assert parsed.form is not None, "no revision picker"
    return parsed


def _unit_tags(html: str) -> dict[str, str]:
    """The drawing's units and their change marks ("" for none)."""
    return {uid: change for uid, change in
            re.findall(r'<g class="unit" data-unit-id="([^"]+)" data-cl="[^"]+"(?: data-change="([^"]+)")?', html)}


def _coupling_tags(html: str) -> dict[str, str]:
    pattern = r'<path class="coupling" data-coupling="([^"]+)" data-aspect="[A-Z]" d="[^"]+"(?: data-change="([^"]+)")?'
    return {key.replace("&gt;", ">"): change for key, change in re.findall(pattern, html)}


def test_the_system_page_lists_every_revision_and_shows_the_one_picked(client):
    sid = _system(client, feedwater_train())
    revised = _revise(client, sid, _revised_feedwater())
    assert revised["revision"] == 2
    listed = client.get(f"/v1/systems/{sid}/revisions").json()["items"]
    current = client.get(f"/ui/systems/{sid}")
    assert current.status_code == 200
    picker = _picker(current.text)
    assert picker.form["method"] == "get" and picker.form["action"] == f"/ui/systems/{sid}"
    assert picker.label_for == "revision" and 'id="revision" name="revision"' in current.text  # labelled
    assert [o["value"] for o in picker.options] == ["2", "1"]  # every revision, newest first
    assert [o["selected"] for o in picker.options] == [True, False]
    for option, item in zip(picker.options, listed, strict=True):
        assert option["text"].startswith(f"{item['revision']} · {item['created_at'][:10]} ")
        assert item["summary"] in option["text"]
    assert picker.options[0]["text"].endswith("(current)") and "initial revision" in picker.options[1]["text"]
    assert "showing revision 2 of 2" in current.text

    units2 = _unit_tags(current.text)
    assert sorted(units2) == ["w1", "w2", "w3", "w4", "w5", "w6", "w8", "w9"]
    first = client.get(f"/ui/systems/{sid}?revision=1")
    assert first.status_code == 200 and "<title>feed-water train, revision 1 · Resonance</title>" in first.text
    units1 = _unit_tags(first.text)
    assert sorted(units1) == ["w1", "w2", "w3", "w4", "w5", "w6", "w7", "w8"]  # revision 1's units
    assert [o["selected"] for o in _picker(first.text).options] == [False, True]
    assert "showing revision 1 of 2" in first.text
    assert 'data-units="8" data-couplings="14"' in first.text and 'data-units="8" data-couplings="12"' in current.text
    assert f'href="/v1/systems/{sid}/coupling?revision=1"' in first.text
    assert f'href="/v1/systems/{sid}/coupling"' in current.text
    check_drawing(client, sid)  # the current drawing, marks and all, still starts and ends every coupling right


def test_what_changed_is_marked_on_the_drawing_and_tabled_under_it(client):
    sid = _system(client, feedwater_train())
    _revise(client, sid, _revised_feedwater())
    html = client.get(f"/ui/systems/{sid}").text
    units = _unit_tags(html)
    assert units["w9"] == "added" and units["w5"] == "edited" and units["w4"] == ""
    assert re.search(r'data-unit-id="w9"[^>]*aria-label="w9 Feed pump lubrication; coupling loss [^"]*; added in '
                     r'revision 2"', html), "the accessible name says it in words"
    assert re.search(r'data-unit-id="w9".*?<g class="change-tag" data-change="added" aria-hidden="true">'
                     r"<rect[^>]*/><text[^>]*>\+ added</text>", html, re.S), "a text tag, not a colour alone"
    couplings = _coupling_tags(html)
    assert couplings["w4->w9"] == "added" and couplings["w4->w5"] == ""
    assert 'class="coupling-halo" data-change="added"' in html
    assert 'id="change-legend"' in html and 'data-change="added"><span class="swatch"' in html
    assert "added in revision 2" in html and "edited in revision 2 (its definition changed)" in html
    # the couplings removed are not in the drawing: the table lists them
    removed = re.findall(r'<tr data-coupling-change="removed"><td>removed</td><td>([^<]+)</td>', html)
    assert sorted(removed) == ["w4 → w7", "w7 → w5", "w7 → w6"]
    assert re.findall(r'<tr data-coupling-change="added"><td>added</td><td>([^<]+)</td>', html) == ["w4 → w9"]
    # the coupling loss of every unit that changed, before → after
    changes = client.get(f"/v1/systems/{sid}/revisions").json()["items"][0]["changes"]
    per_unit = {u["id"]: u for u in changes["per_unit"]}
    rows = dict(re.findall(r'<tr data-unit-change="([^"]+)" data-status="[^"]+">(.*?)</tr>', html))
    assert set(rows) == {uid for uid, u in per_unit.items()
                         if u["status"] != "unchanged" or "coupling_loss" in u["changed"]}
    assert {"w5", "w7", "w9"} <= set(rows)
    w5 = per_unit["w5"]["coupling_loss"]
    cells = f'<td class="num">{w5["before"]:.4f}</td><td class="num">{w5["after"]:.4f}</td>'
    assert f"<td>~ edited</td>{cells}" in rows["w5"]
    assert "− removed" in rows["w7"] and "not in this revision" in rows["w7"] and rows["w7"].count(">–<") == 2
    assert "+ added" in rows["w9"]
    assert 'data-unit-row="w9" data-change="added"' in html  # the index table says it too
    # revision 1: what revision 2 removes is marked, and nothing is "added"
    first = client.get(f"/ui/systems/{sid}?revision=1").text
    assert _unit_tags(first)["w7"] == "removed-next" and _unit_tags(first)["w5"] == ""
    marked = {k: v for k, v in _coupling_tags(first).items() if v}
    assert marked == {"w4->w7": "removed-next", "w7->w5": "removed-next", "w7->w6": "removed-next"}
    assert "removed in revision 2 (still part of this one)" in first and 'id="revision-changes"' not in first
    assert "+ added" not in first
    for page in (html, first):  # nothing inline that the policy refuses
        markup = _Markup()
        markup.feed(page)
        assert markup.inline == []


def test_an_unknown_revision_gives_a_404_page(client):
    sid = _system(client, feedwater_train())
    _revise(client, sid, _revised_feedwater())
    for bad in ("3", "0", "-1", "two", "1.0", "9" * 40):
        page = client.get(f"/ui/systems/{sid}", params={"revision": bad})
        assert page.status_code == 404 and "data-not-found" in page.text, bad
        assert page.headers["content-type"].startswith("text/html")
        fragment = client.get(f"/ui/fragments/systems/{sid}", params={"revision": bad})
        assert fragment.status_code == 404 and "data-not-found" in fragment.text, bad
    assert "Revision 3 of this system does not exist" in client.get(f"/ui/systems/{sid}?revision=3").text
    assert client.get("/ui/systems/nope?revision=1").status_code == 404
    assert client.get(f"/ui/systems/{sid}?revision=").status_code == 200  # an empty choice: the current one


def test_another_tenants_revisions_are_not_found_and_a_shell_keeps_the_revision(keyed_client):
    c = keyed_client
    sid = _system(c, feedwater_train(), KEY)
    _revise(c, sid, _revised_feedwater(), KEY)
    assert c.put(f"/v1/systems/{sid}", json=_revised_feedwater(), headers=OTHER).status_code == 404
    for path in (f"/ui/systems/{sid}?revision=1", f"/ui/fragments/systems/{sid}?revision=1"):
        other = c.get(path, headers=OTHER)
        assert other.status_code == 404 and "w7" not in other.text and "revision-picker" not in other.text
    shell = c.get(f"/ui/systems/{sid}?revision=1")  # a browser's navigation: no key, no data
    assert shell.status_code == 200 and f'data-fragment="/ui/fragments/systems/{sid}?revision=1"' in shell.text
    assert "<svg" not in shell.text and "revision-picker" not in shell.text
    assert c.get(f"/ui/fragments/systems/{sid}?revision=1").status_code == 401
    fragment = c.get(f"/ui/fragments/systems/{sid}?revision=1", headers=KEY)
    assert fragment.status_code == 200 and "w7" in _unit_tags(fragment.text) and "w9" not in _unit_tags(fragment.text)
    assert [o["value"] for o in _picker(fragment.text).options] == ["2", "1"]


# --- a component's lives on the asset page (SPEC §8) ---

def _bound_asset(client, sid: str) -> str:
    """Two coupling-aware plate components bound to the feed-water train's w4 and w7."""
    from tests.factories import plate_model

    body = {"name": "feed pump", "system_id": sid, "particle_budget": 2000, "seed": 3, "components": [
        {"id": "c1", "unit_id": "w4", "model": plate_model(), "estimator": {"method": "coupling_aware"}},
        {"id": "c2", "unit_id": "w7", "model": plate_model(), "estimator": {"method": "coupling_aware"}}]}
    r = client.post("/v1/assets", json=body)
    assert r.status_code == 201, r.text
    return r.json()["id"]


class _Lives(HTMLParser):
    """Per component (``data-lives``): its attributes, the text of its slots (nested ones too), its
    life-record rows and its marks."""

    def __init__(self) -> None:
        super().__init__()
        self.lives: dict[str, dict] = {}
        self._lives: dict | None = None
        self._open: list[str | None] = []  # per open element inside a lives block: the slot it opens
        self._row: list[str] | None = None
        self._cell: list[str] | None = None
        self._json: list[str] | None = None

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = dict(attrs)
        if self._lives is None:
            if tag == "div" and "data-lives" in a:
                self._lives = self.lives.setdefault(a["data-lives"] or "", {"attrs": a, "slots": {}, "rows": []})
                self._open = []
            return
        slot = a.get("data-slot")
        if slot is not None:
            self._lives["slots"][slot] = ""
        self._open.append(slot)
        if tag == "tr" and "data-life-record" in a:
            self._row = []
            self._lives["rows"].append(self._row)
        elif tag == "td" and self._row is not None:
            self._cell = []
        elif tag == "script" and "data-life-marks" in a:
            self._json = []

    def handle_endtag(self, tag: str) -> None:
        if self._lives is None:
            return
        if not self._open:  # the lives block's own end
            self._lives = None
            return
        self._open.pop()
        if tag == "td" and self._cell is not None and self._row is not None:
            self._row.append("".join(self._cell))
            self._cell = None
        elif tag == "tr":
            self._row = None
        elif tag == "script" and self._json is not None:
            self._lives["marks"] = json.loads("".join(self._json))
            self._json = None

    def handle_data(self, data: str) -> None:
        if self._lives is None:
            return
        if self._json is not None:
            self._json.append(data)
        for slot in self._open:
            if slot is not None:
                self._lives["slots"][slot] += data
        if self._cell is not None:
            self._cell.append(data)


def _lives(client, aid: str, headers=None) -> dict[str, dict]:
    r = client.get(f"/ui/fragments/assets/{aid}/duty", headers=headers or {})
    assert r.status_code == 200, r.text
    parsed = _Lives()
    parsed.feed(r.text)
    return parsed.lives


def test_the_asset_page_shows_a_renewal_mark_and_the_life(client):
    aid = client.post("/v1/assets", json=asset_body()).json()["id"]
    r = client.post(f"/v1/assets/{aid}/measurements", json={"measurements": plate_measurements(10, step=100.0)})
    assert r.status_code == 200, r.text
    before = _lives(client, aid)["c1"]
    assert before["attrs"]["data-life"] == "1" and before["slots"]["life"] == "life 1, since creation"
    assert before["marks"] == [] and before["rows"] == [] and "unit-removed" not in before["slots"]
    renewal = client.post(f"/v1/assets/{aid}/components/c1/renewals",
                          json={"cycles": 1050, "kind": "repair", "crack_m": {"mean": 0.01, "sd": 0.0001}})
    assert renewal.status_code == 201, renewal.text
    page = client.get(f"/ui/assets/{aid}")
    assert page.status_code == 200 and f'data-duty-fragment="/ui/fragments/assets/{aid}/duty"' in page.text
    c1 = _lives(client, aid)["c1"]
    assert c1["attrs"]["data-life"] == "2" and float(c1["attrs"]["data-life-since"]) == 1050.0
    assert c1["slots"]["life"] == "life 2, since 1,050 cycles"
    record = renewal.json()["record"]
    assert c1["marks"] == [{"record_id": record["record_id"], "kind": "renewal", "cycles": 1050.0, "life": 2,
                            "label": "repair → life 2",
                            "tip": "repair at 1,050 cycles: life 2 starts from a crack of 10.000 ± 0.100 mm"}]
    assert c1["rows"] == [["1,050", "repair → life 2", "2", c1["marks"][0]["tip"]]]  # the marks in words
    assert "Renewals and reconfigurations (1, marked on the crack chart)" in c1["slots"]["life-records"]
    assert client.get(f"/v1/assets/{aid}/state").json()["components"][0]["life"] == 2


def test_a_revision_shows_on_the_asset_page_as_a_reconfiguration_and_a_removed_unit(client):
    sid = _system(client, feedwater_train())
    aid = _bound_asset(client, sid)
    client.post(f"/v1/assets/{aid}/measurements", json={"measurements": [
        {"component": cid, "cycles": 100.0 * (i + 1), "value": 0.0102 + 0.0002 * i}
        for i in range(3) for cid in ("c1", "c2")]})
    created = {c["id"]: c["n_particles"] for c in client.get(f"/v1/assets/{aid}").json()["components"]}
    revised = _revise(client, sid, _revised_feedwater())
    moved = {r["component"]: r for r in revised["reidentified"]}
    assert moved["c2"]["unit_removed"] and moved["c1"]["n_particles"]["after"] != created["c1"]
    lives = _lives(client, aid)
    c1, c2 = lives["c1"], lives["c2"]
    now = client.get(f"/v1/assets/{aid}").json()["components"][0]["n_particles"]
    label = f"reconfigured {created['c1']:,} → {now:,} particles"
    assert [(m["kind"], m["label"], m["cycles"]) for m in c1["marks"]] == [("reconfiguration", label, 300.0)]
    assert c1["marks"][0]["tip"].startswith("reconfigured at 300 cycles by system revision 2: ")
    assert c1["slots"]["particles"] == f" · particles {created['c1']:,} at creation → {now:,} now"
    assert c1["slots"]["life"] == "life 1, since creation" and "unit-removed" not in c1["slots"]
    assert c2["slots"]["unit-removed"] == "unit removed"
    assert "removed unit w7; the component keeps its last settings" in c2["slots"]["life"]
    assert c2["marks"] == [] and c2["slots"]["particles"] == ""  # it keeps its settings: nothing to mark


def test_another_tenants_lives_are_not_shown(keyed_client):
    c = keyed_client
    aid = c.post("/v1/assets", json=asset_body(), headers=KEY).json()["id"]
    c.post(f"/v1/assets/{aid}/measurements", json={"measurements": plate_measurements(2)}, headers=KEY)
    r = c.post(f"/v1/assets/{aid}/components/c1/renewals", headers=KEY,
               json={"cycles": 500, "kind": "replace", "crack_m": {"mean": 0.01, "sd": 0.0001}, "note": "acme-note"})
    assert r.status_code == 201, r.text
    other = c.get(f"/ui/fragments/assets/{aid}/duty", headers=OTHER)
    assert other.status_code == 404 and "acme-note" not in other.text and "data-lives" not in other.text
    shell = c.get(f"/ui/assets/{aid}")
    assert shell.status_code == 200 and "acme-note" not in shell.text and "data-lives" not in shell.text
    mine = _lives(c, aid, KEY)["c1"]
    assert mine["marks"][0]["label"] == "replace → life 2" and mine["marks"][0]["tip"].endswith("(acme-note)")


# --- the asset page's future: the crack's predictive band and the RUL histogram (docs/ui.md "Asset") ---

def _outlooks(client, aid: str, headers=None) -> dict[str, dict]:
    r = client.get(f"/ui/fragments/assets/{aid}/duty", headers=headers or {})
    assert r.status_code == 200, r.text
    return {cid: json.loads(text) for cid, text in
            re.findall(r'<script type="application/json" data-outlook="([^"]+)">(.*?)</script>', r.text)}


def test_the_duty_fragment_carries_each_components_future_as_the_rul_gives_it(client):
    aid = client.post("/v1/assets", json=asset_body(components=["c1", "c2"])).json()["id"]
    batch = plate_measurements(6) + plate_measurements(3, component="c2")
    assert client.post(f"/v1/assets/{aid}/measurements", json={"measurements": batch}).status_code == 200
    looks = _outlooks(client, aid)
    rul = {c["id"]: c for c in client.get(f"/v1/assets/{aid}/rul?quantiles=0.05,0.5,0.95").json()["components"]}
    state = {c["id"]: c for c in client.get(f"/v1/assets/{aid}/state").json()["components"]}
    assert sorted(looks) == ["c1", "c2"]
    for cid, look in looks.items():
        q = rul[cid]["rul_cycles"]["quantiles"]
        assert look["as_of_cycles"] == rul[cid]["as_of_cycles"] and look["critical_crack_m"] == 0.05
        levels = look["levels_m"]
        assert len(levels) == 24 and levels == sorted(levels) and levels[-1] == 0.05
        crack = state[cid]["crack_m"]
        assert crack["q025"] <= levels[0] <= crack["q50"], "from the crack's 5 % quantile"
        for key in ("q05", "q50", "q95"):  # the crack takes longer to reach a longer length
            cycles = look["cycles"][key]
            assert cycles == sorted(cycles) and cycles[0] >= 0
        # where the band meets the critical length is the end of life the RUL gives
        assert [look["cycles"][k][-1] for k in ("q05", "q50", "q95")] == [q["0.05"], q["0.5"], q["0.95"]]
        eol = rul[cid]["eol_cycles"]
        assert look["eol_cycles"]["q50"] == pytest.approx(eol["median"])
        assert look["eol_cycles"]["q05"] == pytest.approx(eol["quantiles"]["0.05"])
        # the band's edges bracket its median at every length
        for lo, mid, hi in zip(look["cycles"]["q05"], look["cycles"]["q50"], look["cycles"]["q95"], strict=True):
            assert lo <= mid <= hi
        h = look["histogram"]
        assert [h["q05"], h["q50"], h["q95"]] == [q["0.05"], q["0.5"], q["0.95"]]
        assert len(h["counts"]) == 30 and sum(h["counts"]) + h["beyond"] + h["never"] == pytest.approx(1.0)
        assert h["beyond"] <= 0.005 + 1e-9 and h["clipped_at"] == h["edges"][-1]


def test_a_component_that_cannot_forecast_has_no_outlook_and_the_page_still_renders(client, monkeypatch):
    from app.estimation import Estimator

    aid = client.post("/v1/assets", json=asset_body()).json()["id"]
    client.post(f"/v1/assets/{aid}/measurements", json={"measurements": plate_measurements(2)})

    def refuse(self, *a, **k):
        raise ValueError("a load history too long to join the duty")

    monkeypatch.setattr(Estimator, "rul_distribution", refuse)
    r = client.get(f"/ui/fragments/assets/{aid}/duty")
    assert r.status_code == 200 and "data-outlook" not in r.text and 'data-duty="c1"' in r.text


def test_the_histogram_stops_at_the_995_quantile_and_counts_what_lies_beyond_and_what_never_fails():
    import numpy as np

    from app.estimation.rul.distribution import RulDistribution
    from app.services.outlook import histogram

    rng = np.random.default_rng(3)
    times = np.concatenate([rng.lognormal(10, 0.3, 9950), rng.lognormal(14, 0.5, 20), np.full(30, np.inf)])
    h = histogram(RulDistribution(times, np.full(times.size, 1.0 / times.size), None))
    assert h["never"] == pytest.approx(0.003)
    finite = np.sort(times[np.isfinite(times)])
    assert h["edges"][0] == finite[0] and h["clipped_at"] == h["edges"][-1] < finite[-1]
    assert h["beyond"] + h["never"] == pytest.approx(0.005, abs=2e-4), "what lies past the 99.5 % quantile"
    assert sum(h["counts"]) == pytest.approx(1 - h["never"] - h["beyond"])
    assert h["edges"][-1] < finite[-1] / 5, "the long tail does not stretch the bins"
    tail = histogram(RulDistribution(np.array([1.0, 2.0, np.inf, np.inf]), np.full(4, 0.25), None))
    assert tail["never"] == 0.5 and tail["beyond"] == 0.0 and tail["clipped_at"] is None, "the 99.5 % never fails"


# --- on any screen, for any reader (docs/ui.md "On any screen") ---

def test_static_files_may_be_kept_at_their_versioned_urls_only(client):
    from app import __version__

    page = client.get("/ui/").text
    assert f'/ui/static/ui.js?v={__version__}' in page and f'/ui/static/ui.css?v={__version__}' in page
    kept = client.get(f"/ui/static/ui.js?v={__version__}")
    assert kept.status_code == 200 and kept.headers["cache-control"] == "public, max-age=31536000, immutable"
    for url in ("/ui/static/ui.js", "/ui/static/ui.js?v=0.0.1-old", "/ui/static/favicon.svg"):
        r = client.get(url)
        assert r.status_code == 200 and r.headers["cache-control"] == "no-cache", url
    again = client.get(f"/ui/static/ui.js?v={__version__}", headers={"If-None-Match": kept.headers["etag"]})
    assert again.status_code == 304 and again.headers["cache-control"] == kept.headers["cache-control"]
    assert client.get("/ui/static/nope.js").status_code == 404
    assert "content-security-policy" in kept.headers, "the security headers as before"


def test_every_page_starts_with_a_skip_link_to_its_content(client):
    sid = _system(client, steam_turbine())
    aid = client.post("/v1/assets", json=asset_body()).json()["id"]
    for path in ("/ui/", f"/ui/systems/{sid}", f"/ui/assets/{aid}", "/ui/systems/nope", "/ui/alerts"):
        text = client.get(path).text
        body = text.split("<body", 1)[1].split(">", 1)[1]
        assert body.startswith('<a class="skip-link" href="#main">Skip to the content</a>'), path
        assert '<main id="main" tabindex="-1">' in text, path


def test_the_hexagons_are_buttons_a_screen_reader_reaches(client):
    sid = _system(client, steam_turbine())
    text = client.get(f"/ui/systems/{sid}").text
    svg = text[text.index("<svg"):text.index("</svg>")]
    root = svg[:svg.index(">")]
    assert 'role="group"' in root and 'role="img"' not in root, "an image's parts are hidden from screen readers"
    assert 'aria-labelledby="fram-title"' in root and 'aria-describedby="fram-desc"' in root
    buttons = re.findall(r'<g class="unit" [^>]*role="button" [^>]*aria-label="([^"]+)" '
                         r'aria-controls="unit-details">', svg)
    assert len(buttons) == 13 and all(re.match(r"f\d+ \S", b) for b in buttons)
    assert '<g class="couplings" aria-hidden="true">' in svg
    assert 'id="system-live" aria-live="polite"' in text and 'id="unit-details" aria-live' not in text


# --- the alerts page (docs/ui.md "Alerts") ---

RULE_FIELDS = (("rule-scope", "Applies to"), ("rule-asset", "Asset"), ("rule-fleet", "Fleet"),
               ("rule-kind", "Condition"), ("rule-crack", "Crack at least"), ("rule-horizon", "Within"),
               ("rule-probability", "Probability at least"), ("rule-q", "Quantile"), ("rule-at-most", "RUL at most"),
               ("rule-event", "Event"), ("rule-hysteresis", "Hysteresis"))


def test_the_alerts_page_is_a_shell_with_a_labelled_rule_form_and_a_polite_live_region(client):
    from app import __version__

    r = client.get("/ui/alerts")
    assert r.status_code == 200 and 'data-page="alerts"' in r.text and r.headers["cache-control"] == "no-store"
    page = r.text
    for field, label in RULE_FIELDS:
        assert f'<label for="{field}">{label}</label>' in page and f'id="{field}"' in page, field
    assert '<label for="rule-component">Component <span class="muted">(optional)</span></label>' in page
    # the units the levels are typed in: the charts' (mm, cycles, %), never metres
    for field, unit in (("crack", "mm"), ("horizon", "cycles"), ("probability", "%"), ("at-most", "cycles")):
        assert re.search(rf'id="rule-{field}"[^>]*> <span class="unit">{re.escape(unit)}</span>', page), field
    assert "metre" not in page and '<option value="rate_shift">' in page
    assert '<div class="sr-only" id="alerts-live" aria-live="polite" aria-atomic="true"></div>' in page
    for slot in ("open-alerts", "rules", "event-feed", "webhooks"):
        assert f'id="{slot}"' in page, slot
    assert f'/ui/static/alerts.js?v={__version__}' in page and '<a href="/ui/alerts">Alerts</a>' in page
    assert client.get(f"/ui/static/alerts.js?v={__version__}").headers["cache-control"].startswith("public")
    assert "data-rule-id" not in page and "data-event-id" not in page, "the rows come from the API, with the key"
    assert 'href="/ui/alerts"' in client.get("/ui/").text, "the overview links the page"


def test_the_alerts_page_holds_no_tenants_data_with_keys_or_without(keyed_client):
    aid = keyed_client.post("/v1/assets", json=asset_body(name="acme's plate"), headers=KEY).json()["id"]
    body = {"asset_id": aid, "condition": {"crack_mean_m": {"at_least": 0.0101}}}
    rule = keyed_client.post("/v1/alert-rules", json=body, headers=KEY).json()
    for headers in ({}, KEY, OTHER):
        r = keyed_client.get("/ui/alerts", headers=headers)
        assert r.status_code == 200 and 'data-auth="keys"' in r.text
        assert rule["id"] not in r.text and aid not in r.text and "acme's plate" not in r.text
    # what the page's script reads is the API's, tenant by tenant
    assert keyed_client.get("/v1/alert-rules", headers=OTHER).json()["total"] == 0
    assert [x["id"] for x in keyed_client.get("/v1/alert-rules", headers=KEY).json()["items"]] == [rule["id"]]
