"""The dashboard in a real (headless) Chromium against live servers.

Screenshots are saved under ``var/screenshots/`` as test artefacts.
"""

from __future__ import annotations

import json
import re
import time
from types import SimpleNamespace
from typing import Any

import pytest

from tests.factories import steam_turbine
from tests.helpers import DISTURBED_FLEET, build_fleet, from_fleet_component
from tests.processes import LiveServer
from tests.ui.browsing import (
    READINGS,
    assert_fits,
    console_errors,
    load,
    post_readings,
    rotor_asset,
    screenshot,
    shot_at,
    use_key,
    wait_for,
)
from tests.ui.svg_geometry import expected_paths
from tests.ui.systems import complete_system, feedwater_train, random_system

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")

@pytest.fixture(scope="module")
def seeded(live_server: LiveServer) -> dict[str, str]:
    turbine = live_server.post("/v1/systems", steam_turbine())["id"]
    water = live_server.post("/v1/systems", feedwater_train())["id"]
    big = live_server.post("/v1/systems", random_system(50, 2, extra_edges=2))["id"]
    first = live_server.post("/v1/assets", rotor_asset(turbine))["id"]
    post_readings(live_server, first, READINGS)
    second = live_server.post("/v1/assets", rotor_asset(turbine, "unit-4 HP rotor"))["id"]
    post_readings(live_server, second, [(5000, 0.0128), (10000, 0.0131), (15000, 0.0139), (20000, 0.0149)])
    return {"turbine": turbine, "water": water, "random50": big, "asset": first, "second": second}


FLEET_ROWS = "[...document.querySelectorAll('#fleet-table tbody tr[data-asset-id]')]"


def _fleet_rows(driver) -> list[dict[str, Any]]:
    """The overview's rows as shown: asset id and the text of each figure's cell."""
    return driver.execute_script(f"""
        return {FLEET_ROWS}.map(r => ({{
          id: r.dataset.assetId, never: !!r.querySelector('[data-slot="never-inspected"]'),
          name: r.querySelector('td.asset a').textContent,
          ...Object.fromEntries([...r.querySelectorAll('td[data-slot]')].map(c => [c.dataset.slot, c.textContent])),
        }}));""")


def _fleet_ready(driver, n: int) -> None:
    wait_for(driver, f"{FLEET_ROWS}.length === {n}", message=f"the overview's {n} rows")


def test_the_overview_ranks_by_the_rul_5_percent_quantile_from_one_request(browser, live_server, seeded):
    spare = live_server.post("/v1/assets", rotor_asset(seeded["turbine"], "spare rotor"))["id"]  # never inspected
    try:
        load(browser, live_server.url + "/")
        assert browser.current_url.endswith("/ui/")
        _fleet_ready(browser, 3)
        summary = live_server.request("GET", "/v1/assets/summary")[1]
        rows = _fleet_rows(browser)
        assert [r["id"] for r in rows] == [i["asset_id"] for i in summary["items"]], "the summary's order"
        assert rows[-1]["id"] == spare and rows[-1]["never"] and not any(r["never"] for r in rows[:-1])
        for row, item in zip(rows, summary["items"], strict=True):
            assert row["q05"].startswith(f"{round(item['rul_q05_cycles']):,}")
            assert row["driving"] == "rotor (unit f4)"
            assert row["crack"].strip().startswith(f"{round(item['crack_ratio'] * 100)} %")
            assert f"{item['components'][0]['crack_m'] * 1000:.2f} of 35.00 mm" in row["crack"]
        requests = browser.execute_script(
            "return performance.getEntriesByType('resource').map(e => e.name).filter(u => u.includes('/v1/assets'))")
        assert [u.split("?")[0].removeprefix(live_server.url) for u in requests] == ["/v1/assets/summary"]
        # the default horizon is the fleet's median RUL, and says so
        assert float(browser.find_element("id", "horizon").get_attribute("value")) == summary["horizon_cycles"]
        assert browser.find_element("id", "horizon-note").text == "the fleet's median RUL"
        assert browser.execute_script("return document.querySelector('[data-slot=\"horizon-saturated\"]')") is None
        for width in (1400, 400):  # the whole table in sight, no page wider than the screen
            shot = shot_at(browser, f"overview-{width}", width)
            assert shot.stat().st_size > 10_000
            widths = browser.execute_script("return [document.documentElement.scrollWidth, "
                                            "document.documentElement.clientWidth];")
            assert widths[0] <= widths[1], f"at {width} px the page is {widths[0]} px wide"
            shown = browser.execute_script(f"""return {FLEET_ROWS}.slice(0, 1).flatMap(r =>
                [...r.querySelectorAll('td[data-slot="q05"], td[data-slot="risk"]')].map(c => {{
                  const b = c.getBoundingClientRect(); return b.right <= window.innerWidth + 1 && b.width > 0; }}));""")
            assert shown == [True, True], f"at {width} px the ranking figures are in sight"
        browser.set_window_size(1280, 1000)
        # a horizon that saturates is flagged, and one click goes back to the median RUL
        field = browser.find_element("id", "horizon")
        field.clear()
        field.send_keys("1")
        browser.find_element("css selector", "#horizon-form button").click()
        hint = wait_for(browser, "document.querySelector('[data-slot=\"horizon-saturated\"]')?.textContent",
                        message="the saturation hint")
        assert "3 of 3 assets read 0 % or 100 %" in hint and "median RUL" in hint, hint
        assert browser.current_url.endswith("/ui/?horizon=1")
        screenshot(browser, "overview-saturated")
        browser.find_element("id", "use-median").click()
        wait_for(browser, "!document.querySelector('[data-slot=\"horizon-saturated\"]')", message="the hint gone")
        assert browser.current_url.endswith("/ui/")
        assert console_errors(browser) == []
    finally:
        _delete_assets(browser, live_server, [spare])


def test_the_overview_sorts_filters_and_follows_a_new_reading(browser, live_server, seeded):
    from selenium.webdriver.support.ui import Select

    pair = rotor_asset(seeded["turbine"], "twin casing")
    pair["fleet"] = "casings"
    pair["components"].append({**pair["components"][0], "id": "casing", "unit_id": "f2"})
    twin = live_server.post("/v1/assets", pair)["id"]
    spare = live_server.post("/v1/assets", rotor_asset(seeded["turbine"], "spare rotor"))["id"]
    try:
        live_server.post(f"/v1/assets/{twin}/measurements", {"measurements": [
            {"component": "rotor", "cycles": c, "value": v} for c, v in READINGS[:2]] + [
            {"component": "casing", "cycles": c, "value": v + 0.0005 * k} for k, (c, v) in enumerate(READINGS)]})
        load(browser, live_server.url + "/ui/")
        _fleet_ready(browser, 4)
        row = next(r for r in _fleet_rows(browser) if r["id"] == twin)
        summary = live_server.request("GET", "/v1/assets/summary?horizon_cycles=1e5&limit=10")[1]["items"]
        item = next(i for i in summary if i["asset_id"] == twin)
        assert row["driving"].startswith(item["driving_component"]) and "first of 2 to fail" in row["driving"]
        # sortable: by failure probability, highest first, then reversed; a never-inspected row stays last by RUL
        browser.find_element("css selector", '#fleet-table th[data-sort-key="risk"] button').click()
        risks = [float(r) for r in browser.execute_script(f"return {FLEET_ROWS}.map(r => r.dataset.risk)")]
        assert risks == sorted(risks, reverse=True)
        assert browser.find_element("css selector", '#fleet-table th[data-sort-key="risk"]').get_attribute(
            "aria-sort") == "descending"
        browser.find_element("css selector", '#fleet-table th[data-sort-key="risk"] button').click()
        risks = [float(r) for r in browser.execute_script(f"return {FLEET_ROWS}.map(r => r.dataset.risk)")]
        assert risks == sorted(risks)
        browser.find_element("css selector", '#fleet-table th[data-sort-key="median"] button').click()
        assert [r["id"] for r in _fleet_rows(browser)][-1] == spare, "the never-inspected last by RUL"
        assert "sort=median" in browser.current_url
        # filters: by name, fleet, system and state, counted
        browser.find_element("id", "filter-name").send_keys("twin")
        assert [r["id"] for r in _fleet_rows(browser)] == [twin]
        assert browser.find_element("id", "filter-count").text == "1 of 4 assets"
        browser.find_element("id", "filter-name").clear()
        browser.execute_script(
            "document.getElementById('filter-name').dispatchEvent(new Event('input', {bubbles: true}))")
        Select(browser.find_element("id", "filter-fleet")).select_by_visible_text("casings")
        assert [r["id"] for r in _fleet_rows(browser)] == [twin]
        Select(browser.find_element("id", "filter-fleet")).select_by_value("")
        Select(browser.find_element("id", "filter-state")).select_by_visible_text("never inspected")
        assert [r["id"] for r in _fleet_rows(browser)] == [spare]
        Select(browser.find_element("id", "filter-state")).select_by_value("")
        Select(browser.find_element("id", "filter-system")).select_by_value(seeded["turbine"])
        _fleet_ready(browser, 4)
        assert "system=" in browser.current_url
        screenshot(browser, "overview-filtered")
        # live: a reading posted by another client moves its row, and only that change is announced
        browser.execute_script("window.__sameDocument = 'yes';")
        before = next(r for r in _fleet_rows(browser) if r["id"] == spare)
        post_readings(live_server, spare, READINGS[:3])
        wait_for(browser, f"!document.querySelector('tr[data-asset-id=\"{spare}\"] [data-slot=\"never-inspected\"]')",
                 message="the spare rotor's new figures")
        after = next(r for r in _fleet_rows(browser) if r["id"] == spare)
        assert after["q05"] != before["q05"]
        said = wait_for(browser, "document.getElementById('fleet-live').textContent", message="the announcement")
        assert said.startswith("spare rotor: RUL 5 %") and "twin" not in said, said
        assert browser.execute_script("return window.__sameDocument") == "yes"
        live = browser.execute_script("return document.getElementById('fleet-live').getAttribute('aria-live')")
        assert live == "polite"
        assert console_errors(browser) == []
    finally:
        _delete_assets(browser, live_server, [twin, spare])


def test_the_overview_hides_the_test_records_until_asked(browser, live_server, seeded):
    """A run-to-failure test record read far past the rotors would head the ranking: it is left out (of the
    rows, the median RUL and the counts) unless the Test records filter shows it."""
    from selenium.webdriver.support.ui import Select

    load(browser, live_server.url + "/ui/?records=only")  # none yet: said, not the "no assets yet" page
    said = wait_for(browser, "document.getElementById('no-kept')?.textContent", message="the empty filter said")
    assert said.startswith("No asset is a test record; 2 in service are hidden.") and not browser.execute_script(
        "return document.getElementById('no-assets')")
    browser.find_element("id", "show-records").click()
    _fleet_ready(browser, 2)
    assert "records=shown" in browser.current_url
    body = rotor_asset(seeded["turbine"], "coupon RTF-7")
    body["labels"] = ["test-record"]
    record = live_server.post("/v1/assets", body)["id"]
    post_readings(live_server, record, [(5000, 0.0135), (10000, 0.0170), (15000, 0.0230), (20000, 0.0300)])
    try:
        everything = live_server.request("GET", "/v1/assets/summary")[1]
        assert everything["items"][0]["asset_id"] == record, "the record is the riskiest"
        kept = live_server.request("GET", "/v1/assets/summary?exclude_label=test-record")[1]
        load(browser, live_server.url + "/ui/")
        _fleet_ready(browser, 2)
        assert [r["id"] for r in _fleet_rows(browser)] == [i["asset_id"] for i in kept["items"]]
        assert browser.find_element("id", "filter-count").text == "2 assets, 1 test record hidden"
        assert float(browser.find_element("id", "horizon").get_attribute("value")) == kept["horizon_cycles"]
        assert kept["horizon_cycles"] != everything["horizon_cycles"], "the median RUL of the assets in service"
        Select(browser.find_element("id", "filter-records")).select_by_visible_text("shown")
        _fleet_ready(browser, 3)
        rows = _fleet_rows(browser)
        assert rows[0]["id"] == record and "records=shown" in browser.current_url
        badges = browser.execute_script(
            f"return {FLEET_ROWS}.map(r => !!r.querySelector('[data-slot=\"test-record\"]'))")
        assert badges == [True, False, False]
        assert browser.find_element("id", "filter-count").text == "3 assets"
        Select(browser.find_element("id", "filter-records")).select_by_visible_text("only")
        _fleet_ready(browser, 1)
        assert browser.find_element("id", "filter-count").text == "1 asset, 2 in service hidden"
        load(browser, live_server.url + "/ui/?records=only")  # kept in the address
        _fleet_ready(browser, 1)
        assert _fleet_rows(browser)[0]["id"] == record
        assert console_errors(browser) == []
    finally:
        _delete_assets(browser, live_server, [record])


@pytest.mark.parametrize("which", ["turbine", "water", "random50"])
def test_system_page_draws_one_hexagon_per_unit_and_a_coupling_into_each_aspect(browser, live_server, seeded, which):
    sid = seeded[which]
    graph = live_server.request("GET", f"/v1/systems/{sid}/graph")[1]
    load(browser, f"{live_server.url}/ui/systems/{sid}")
    units = browser.execute_script(
        "return [...document.querySelectorAll('svg.fram [data-unit-id]')].map(e => e.dataset.unitId)")
    assert sorted(units) == sorted(n["id"] for n in graph["nodes"])
    drawn = browser.execute_script("return [...document.querySelectorAll('svg.fram path.coupling')]"
                                   ".map(e => [...e.dataset.coupling.split('->'), e.dataset.aspect])")
    assert sorted(tuple(d) for d in drawn) == expected_paths(graph)  # one path per aspect each edge enters
    # the drawing is visible and every hexagon is inside it
    boxes = browser.execute_script("""
        const svg = document.querySelector('svg.fram').getBoundingClientRect();
        return [...document.querySelectorAll('svg.fram g.unit')].map(g => {
          const b = g.getBoundingClientRect();
          return [b.left >= svg.left - 1 && b.right <= svg.right + 1, b.width > 20];
        });""")
    assert all(inside and wide for inside, wide in boxes)
    screenshot(browser, f"system-{which}")
    # click a unit: its aspects and variability are shown
    first = graph["nodes"][3]["id"]
    browser.find_element("css selector", f'svg.fram g.unit[data-unit-id="{first}"]').click()
    wait_for(browser, f"document.querySelector('[data-unit-detail=\"{first}\"]')", message="the unit details")
    details = browser.find_element("id", "unit-details").text
    assert "variability" in details.lower() and "input" in details
    # sort the index table by coupling loss, descending
    browser.find_element("css selector", '#indices button.sort[data-key="6"]').click()
    values = browser.execute_script(
        "return [...document.querySelectorAll('#indices tbody tr')].map(r => parseFloat(r.cells[6].dataset.value))")
    assert values == sorted(values, reverse=True)
    screenshot(browser, f"system-{which}-selected")
    assert console_errors(browser) == []


def test_a_system_too_large_to_draw_gets_a_summary_and_its_rows_select_their_details(browser, live_server):
    """60 units feeding one another (3,540 couplings): past UI_DRAWING_MAX_COUPLINGS, so no drawing."""
    sid = live_server.post("/v1/systems", complete_system(60))["id"]
    load(browser, f"{live_server.url}/ui/systems/{sid}")
    assert browser.execute_script("return document.querySelector('svg.fram')") is None
    assert "60 units and 3,540 couplings" in browser.find_element("id", "drawing-summary").text
    assert browser.execute_script("return document.querySelectorAll('#indices tbody tr').length") == 60
    browser.find_element("css selector", 'tr[data-unit-row="u5"]').click()
    wait_for(browser, "document.querySelector('[data-unit-detail=\"u5\"]')", message="the unit details")
    details = browser.find_element("id", "unit-details").text
    assert "u0, u1, u2" in details and "and 9 more" in details  # 59 feeders: 50 named, the rest counted
    browser.find_element("css selector", '#indices button.sort[data-key="6"]').click()  # the table still sorts
    screenshot(browser, "system-not-drawn")
    assert console_errors(browser) == []


def _revision_shown(driver, revision: int) -> None:
    wait_for(driver, f"document.querySelector('#system[data-revision=\"{revision}\"] svg.fram')",
             message=f"revision {revision}'s drawing")


def _drawn(driver) -> dict[str, Any]:
    """The drawing's units and couplings with their change marks, and the tags shown in the hexagons."""
    return driver.execute_script("""
        const mark = e => e.getAttribute('data-change') || '';
        return {
          units: Object.fromEntries([...document.querySelectorAll('svg.fram g.unit')]
            .map(g => [g.dataset.unitId, mark(g)])),
          couplings: Object.fromEntries([...document.querySelectorAll('svg.fram path.coupling')]
            .map(p => [p.dataset.coupling, mark(p)])),
          tags: Object.fromEntries([...document.querySelectorAll('svg.fram g.unit g.change-tag')]
            .map(t => [t.closest('g.unit').dataset.unitId, t.textContent])),
        };""")


def test_the_revision_picker_shows_each_revision_and_marks_what_changed(browser, live_server, seeded):
    """A revision that adds a unit (w9, fed by w4) and removes a coupling (w7 → w5: w5 takes no
    precondition any more): the picker goes back to revision 1 and forward to 2, by mouse and keyboard."""
    from selenium.webdriver.common.keys import Keys
    from selenium.webdriver.support.ui import Select

    body = feedwater_train()
    sid = live_server.post("/v1/systems", body)["id"]
    next(u for u in body["units"] if u["id"] == "w5")["precondition"] = []
    body["units"].append({"id": "w9", "name": "Feed pump lubrication", "input": ["pump vibration"],
                          "output": ["lube oil pressure"]})
    status, revised = live_server.request("PUT", f"/v1/systems/{sid}", body)
    assert status == 200 and revised["revision"] == 2, revised
    assert [e["source"] + "->" + e["target"] for e in revised["changes"]["couplings"]["removed"]] == ["w7->w5"]

    load(browser, f"{live_server.url}/ui/systems/{sid}")
    _revision_shown(browser, 2)
    picker = Select(browser.find_element("id", "revision"))
    assert [o.get_attribute("value") for o in picker.options] == ["2", "1"]
    assert picker.first_selected_option.get_attribute("value") == "2"
    label = browser.find_element("css selector", 'label[for="revision"]').text
    assert label == "Revision"
    now = _drawn(browser)
    assert now["units"]["w9"] == "added" and now["tags"]["w9"] == "+ added" and now["units"]["w5"] == "edited"
    assert now["couplings"]["w4->w9"] == "added" and "w7->w5" not in now["couplings"]
    name = browser.find_element("css selector", 'svg.fram g.unit[data-unit-id="w9"]').get_attribute("aria-label")
    assert name.endswith("; added in revision 2"), name
    removed = browser.execute_script("return [...document.querySelectorAll('#couplings-changed "
                                     "tr[data-coupling-change=\"removed\"]')].map(r => r.cells[1].textContent)")
    assert removed == ["w7 → w5"]
    legend = browser.find_element("id", "change-legend").text
    assert "+ added added in revision 2" in legend and "~ edited edited in revision 2" in legend
    screenshot(browser, "system-revision-2")

    picker.select_by_value("1")  # back to revision 1 with the mouse
    browser.find_element("css selector", '#revision-picker button[type="submit"]').click()
    _revision_shown(browser, 1)
    assert browser.current_url.endswith(f"/ui/systems/{sid}?revision=1")
    assert browser.title == "feed-water train, revision 1 · Resonance"
    before = _drawn(browser)
    assert sorted(before["units"]) == sorted(u["id"] for u in feedwater_train()["units"])  # no w9
    assert before["couplings"]["w7->w5"] == "removed-next", "the coupling revision 2 removes is marked"
    assert not [u for u, m in before["units"].items() if m], "no unit is added, edited or removed by revision 2"
    assert browser.execute_script("return document.getElementById('revision-changes')") is None
    assert "removed in revision 2" in browser.find_element("id", "change-legend").text
    screenshot(browser, "system-revision-1")

    field = browser.find_element("id", "revision")  # and forward to revision 2 with the keyboard
    field.send_keys(Keys.HOME)  # the newest first
    field.send_keys(Keys.TAB)
    browser.switch_to.active_element.send_keys(Keys.ENTER)
    _revision_shown(browser, 2)
    again = _drawn(browser)
    assert again["units"]["w9"] == "added" and "w7->w5" not in again["couplings"]
    assert console_errors(browser) == []


def test_with_keys_the_revision_picker_fetches_the_revision_with_the_tabs_key(browser, keyed_server):
    body = feedwater_train()
    sid = keyed_server.post("/v1/systems", body, key="k-acme")["id"]
    body["units"] = [u for u in body["units"] if u["id"] != "w7"]
    status, _ = keyed_server.request("PUT", f"/v1/systems/{sid}", body, key="k-acme")
    assert status == 200
    use_key(browser, keyed_server, "k-acme")
    load(browser, f"{keyed_server.url}/ui/systems/{sid}?revision=1")
    _revision_shown(browser, 1)
    assert "w7" in _drawn(browser)["units"] and _drawn(browser)["units"]["w7"] == "removed-next"
    browser.find_element("css selector", '#revision-picker option[value="2"]').click()
    browser.find_element("css selector", '#revision-picker button[type="submit"]').click()
    _revision_shown(browser, 2)
    assert "w7" not in _drawn(browser)["units"]
    assert console_errors(browser) == []
    use_key(browser, keyed_server, None)


def test_the_asset_page_marks_renewals_and_reconfigurations_on_the_crack_chart(browser, live_server, seeded):
    """A rotor bound to f4 of a turbine, beside a casing on f2: a revision that makes f2 more variable moves
    particles from the rotor to the casing; then the rotor is repaired at 27,000 cycles."""
    turbine = live_server.post("/v1/systems", steam_turbine())["id"]
    asset = rotor_asset(turbine, "renewed rotor")
    asset["components"].append({**asset["components"][0], "id": "casing", "unit_id": "f2"})
    aid = live_server.post("/v1/assets", asset)["id"]
    try:
        post_readings(live_server, aid, READINGS)
        body = steam_turbine()
        f2 = next(u for u in body["units"] if u["id"] == "f2")
        f2["variability"] = {"timing": [0.1, 0.2, 0.3, 0.4], "precision": [0.1, 0.2, 0.3, 0.4]}
        status, revised = live_server.request("PUT", f"/v1/systems/{turbine}", body)
        assert status == 200, revised
        live_server.post(f"/v1/assets/{aid}/components/rotor/renewals",
                         {"cycles": 27000, "kind": "repair", "crack_m": {"mean": 0.0125, "sd": 0.0002}})
        post_readings(live_server, aid, [(30000, 0.01262), (35000, 0.01281)])
        records = live_server.request("GET", f"/v1/assets/{aid}/components/rotor/life-records")[1]["items"]
        assert [r["kind"] for r in records] == ["reconfiguration", "renewal"]
        load(browser, f"{live_server.url}/ui/assets/{aid}")
        chart = _chart(browser, "crack")  # the rotor's: the casing may stand first, being the first to fail
        wait_for(browser, f"{chart} && {chart}.querySelector('[data-series=\"renewal\"]')", message="the renewal mark")
        marks = browser.execute_script(f"""
            return [...{chart}.querySelectorAll('line.life-mark')].map(l => [l.dataset.series, +l.dataset.x,
              l.querySelector('title').textContent]);""")
        n = records[0]["n_particles"]
        assert marks[0][:2] == ["reconfiguration", 25000.0] and marks[1][:2] == ["renewal", 27000.0]
        assert marks[1][2].startswith("repair at 27,000 cycles: life 2 starts from a crack of 12.500 ± 0.200 mm")
        labels = browser.execute_script(f"return [...{chart}.querySelectorAll('text[data-label-of=\"renewal\"], "
                                        "text[data-label-of=\"reconfiguration\"]')].map(t => t.textContent)")
        moved = f"reconfigured {n['before']:,.0f} → {n['after']:,.0f} particles"
        assert sorted(labels) == sorted(["repair → life 2", moved])
        critical = browser.execute_script(f"return {chart}.querySelector('[data-series=\"critical-length\"]').tagName")
        assert critical == "line"  # the critical length stays a horizontal line of its own
        alt = browser.execute_script(f"return {chart}.getAttribute('aria-label')")
        assert "repair → life 2 at 27,000 cycles" in alt and "Renewals and reconfigurations" in alt, alt
        mean = browser.execute_script(
            f"return {chart}.querySelector('[data-series=\"posterior-mean\"]').getAttribute('d')")
        assert mean.count("M") == 2, "each life's posterior is drawn on its own"
        life = browser.find_element("css selector", 'section[data-component="rotor"] [data-slot="life"]').text
        assert life == "life 2, since 27,000 cycles"
        settings = browser.find_element("css selector", 'section[data-component="rotor"] [data-slot="settings"]').text
        assert f"particles {n['before']:,.0f} at creation → {n['after']:,.0f} now" in settings, settings
        rows = "document.querySelectorAll('[data-component=\"rotor\"] [data-table=\"life-records\"] tbody tr').length"
        assert browser.execute_script(f"return {rows}") == 2
        screenshot(browser, "asset-lives")
        assert console_errors(browser) == []
    finally:
        _delete_assets(browser, live_server, [aid])


def _series(driver) -> dict[str, Any]:
    return driver.execute_script("""
        const q = s => document.querySelector(s);
        const d = s => (q(s) || {getAttribute: () => ''}).getAttribute('d');
        return {
          measurements: document.querySelectorAll('[data-chart="crack"] [data-series="measurements"] circle').length,
          mean: d('[data-chart="crack"] [data-series="posterior-mean"]'),
          band: d('[data-chart="crack"] [data-series="band-95"]'),
          critical: !!q('[data-chart="crack"] [data-series="critical-length"]'),
          bins: document.querySelectorAll('[data-chart="rul-histogram"] rect').length,
          reliability: d('[data-chart="reliability"] [data-series="reliability"]'),
          posteriors: document.querySelectorAll('[data-table="posteriors"] tbody tr').length,
          version: q('#asset') && q('#asset').dataset.version,
        };""")


def test_asset_page_shows_every_series(browser, live_server, seeded):
    load(browser, f"{live_server.url}/ui/assets/{seeded['asset']}")
    wait_for(browser, "document.querySelectorAll('[data-series=\"measurements\"] circle').length === 5",
             message="the measurements")
    s = _series(browser)
    assert s["measurements"] == len(READINGS)
    assert s["mean"].startswith("M") and s["mean"].count("L") == len(READINGS) - 1
    assert s["band"].startswith("M") and s["band"].endswith("Z")
    assert s["critical"] and s["bins"] > 5 and s["reliability"].startswith("M") and s["posteriors"] >= 3
    labels = browser.execute_script(
        "return [...document.querySelectorAll('.chart svg .axis-label')].map(t => t.textContent)")
    assert labels and all("(" in t and t.endswith(")") for t in labels)  # a unit on every axis
    alts = browser.execute_script(
        "return [...document.querySelectorAll('.chart svg[data-chart]')].map(s => s.getAttribute('aria-label'))")
    assert alts and all(alts)
    screenshot(browser, "asset")
    assert console_errors(browser) == []


def _chart(driver, name: str, component: str = "rotor") -> str:
    return f"document.querySelector('section[data-component=\"{component}\"] [data-chart=\"{name}\"]')"


def test_the_asset_page_shows_the_future_on_the_cycle_axis(browser, live_server, seeded):
    """The crack chart goes on past the last reading: the predictive band to the critical length under the
    assumed duty, the end of life's median and 90 % interval on the same axis, the legend under the plot."""
    aid = seeded["asset"]
    rul = live_server.request("GET", f"/v1/assets/{aid}/rul?quantiles=0.05,0.5,0.95")[1]["components"][0]
    load(browser, f"{live_server.url}/ui/assets/{aid}")
    crack = _chart(browser, "crack")
    wait_for(browser, f"{crack} && {crack}.querySelector('[data-series=\"forecast\"]')", message="the forecast band")
    got = browser.execute_script(f"""
        const svg = {crack};
        const xs = d => (d.match(/[ML]([\\d.]+),/g) || []).map(t => parseFloat(t.slice(1)));
        const band = svg.querySelector('[data-series="forecast"]').getAttribute('d');
        const past = svg.querySelector('[data-series="band-95"]').getAttribute('d');
        const eol = svg.querySelector('[data-series="eol-median"]');
        return {{ band: band, bandRight: Math.max(...xs(band)), pastRight: Math.max(...xs(past)),
                 median: !!svg.querySelector('[data-series="forecast-median"]'), eolX: +eol.dataset.x,
                 eolTip: eol.querySelector('title').textContent,
                 interval: svg.querySelector('[data-series="eol-90"] title').textContent,
                 legendInside: !!svg.querySelector('.legend'),
                 legend: [...svg.parentElement.querySelectorAll('ul.chart-legend li')].map(l => l.textContent),
                 ticks: [...svg.querySelectorAll('.axis text[text-anchor="middle"]:not(.axis-label)')]
                   .map(t => t.textContent),
                 alt: svg.getAttribute('aria-label') }};""")
    assert got["band"].startswith("M") and got["band"].endswith("Z") and got["median"]
    assert got["bandRight"] > got["pastRight"] + 100, "the band runs on past the last reading"
    eol = rul["eol_cycles"]
    assert got["eolX"] == pytest.approx(eol["median"]), "the end of life's median on the cycle axis"
    assert got["interval"] == (f"end of life, 90 % interval: {round(eol['quantiles']['0.05']):,} – "
                               f"{round(eol['quantiles']['0.95']):,} cycles")
    assert not got["legendInside"], "no legend over the data"
    assert "90 % predictive band" in got["legend"] and "end of life: median" in got["legend"]
    assert any(t.startswith("forecast median (assumes 12,000 N until failure)") for t in got["legend"]), got["legend"]
    assert "reaches the critical length at" in got["alt"] and f"{round(eol['median']):,} cycles (median)" in got["alt"]
    assert max(float(t.replace(",", "")) for t in got["ticks"]) >= eol["quantiles"]["0.95"] * 0.9, got["ticks"]
    # the load history shares the longer axis and draws the duty the RUL assumes, dashed, from the clock
    assumed = browser.execute_script(
        f"return {_chart(browser, 'load-history')}.querySelector('[data-series=\"assumed-duty\"]') !== null")
    assert assumed
    # the histogram: median and 5 / 95 % markers, its tail clipped at the 99.5 % quantile and said
    hist = _chart(browser, "rul-histogram")
    markers = browser.execute_script(
        f"return Object.fromEntries([...{hist}.querySelectorAll('[data-marker]')]"
        ".map(l => [l.dataset.marker, +l.dataset.x]))")
    q = rul["rul_cycles"]["quantiles"]
    assert markers == pytest.approx({"q05": q["0.05"], "q50": rul["rul_cycles"]["median"], "q95": q["0.95"]})
    beyond = browser.find_element("css selector", 'section[data-component="rotor"] [data-slot="rul-beyond"]').text
    assert re.fullmatch(r"\+0\.\d % beyond [\d,]+ cycles \(the 99\.5 % quantile\), not drawn", beyond), beyond
    # the time of the last reading, not a version
    status = wait_for(browser, "document.querySelector('#live-status.live')?.textContent", message="the live status")
    assert status.startswith("live — last reading received ") and "version" not in status
    assert "(rotor at 25,000 cycles)" in status, status
    summary = browser.find_element("css selector", SUMMARY).text
    assert f"end of life at about {round(eol['median']):,} cycles" in summary, summary
    for width in (1400, 400):
        shot_at(browser, f"asset-future-{width}", width)
        widths = browser.execute_script("return [document.documentElement.scrollWidth, "
                                        "document.documentElement.clientWidth];")
        assert widths[0] <= widths[1], f"at {width} px the page is {widths[0]} px wide"
    browser.set_window_size(1280, 1000)
    assert console_errors(browser) == []


def test_forced_and_robust_readings_are_drawn_apart_and_a_clumped_posterior_is_flagged(browser, live_server, seeded):
    body = rotor_asset(seeded["turbine"], "treated rotor")
    body["components"][0]["estimator"]["outliers"] = "robust"
    aid = live_server.post("/v1/assets", body)["id"]
    try:
        readings = [{"component": "rotor", "cycles": c, "value": v} for c, v in READINGS[:3]]
        readings += [{"component": "rotor", "cycles": 20000, "value": 0.0250},  # an outlier: applied robustly
                     {"component": "rotor", "cycles": 25000, "value": 0.0145, "sigma_m": 0.00001, "force": True}]
        live_server.post(f"/v1/assets/{aid}/measurements", {"measurements": readings})
        stored = live_server.request("GET", f"/v1/assets/{aid}/measurements")[1]["items"]
        assert [m["treatment"] for m in stored] == ["normal", "normal", "normal", "robust", "forced"]
        state = live_server.request("GET", f"/v1/assets/{aid}/state")[1]["components"][0]
        assert state["ess"] < 0.1 * state["n_particles"], "the forced reading clumps the posterior"
        load(browser, f"{live_server.url}/ui/assets/{aid}")
        crack = _chart(browser, "crack")
        wait_for(browser, f"{crack} && {crack}.querySelectorAll('[data-series=\"measurements\"] circle').length === 5")
        drawn = browser.execute_script(f"""return [...{crack}.querySelectorAll('[data-series="measurements"] circle')]
            .map(c => [c.getAttribute('class') || '', getComputedStyle(c).fill, getComputedStyle(c).stroke]);""")
        assert [d[0] for d in drawn] == ["", "", "", "treated robust", "treated forced"]
        assert drawn[3][1:] != drawn[0][1:] and drawn[4][1:] != drawn[0][1:] and drawn[3][1:] != drawn[4][1:]
        legend = browser.execute_script(f"return [...{crack}.parentElement.querySelectorAll('ul.chart-legend li')]"
                                        ".map(l => l.textContent)")
        assert "forced reading (applied as it is)" in legend
        assert "robust reading (outlier, heavy-tailed likelihood)" in legend
        warning = browser.find_element("css selector", '[data-slot="ess-warning"]').text
        assert f"effective sample size is {round(state['ess']):,} of {state['n_particles']:,} particles" in warning
        assert "too narrow" in warning, warning
        screenshot(browser, "asset-treated")
        assert console_errors(browser) == []
    finally:
        _delete_assets(browser, live_server, [aid])


def test_components_stand_riskiest_first_and_close(browser, live_server, seeded):
    """Three components: the casing, read furthest along, fails first and leads; past the first two a
    component starts closed, its heading and a line of figures in sight."""
    body = rotor_asset(seeded["turbine"], "three-part rotor")
    body["components"] += [{**body["components"][0], "id": "casing", "unit_id": "f2"},
                           {**body["components"][0], "id": "shaft", "unit_id": "f7"}]
    aid = live_server.post("/v1/assets", body)["id"]
    try:
        live_server.post(f"/v1/assets/{aid}/measurements", {"measurements": [
            {"component": "rotor", "cycles": c, "value": v} for c, v in READINGS[:3]] + [
            {"component": "casing", "cycles": c, "value": v + 0.0006 * k} for k, (c, v) in enumerate(READINGS)] + [
            {"component": "shaft", "cycles": c, "value": v} for c, v in READINGS[:2]]})
        rul = live_server.request("GET", f"/v1/assets/{aid}/rul")[1]["components"]
        first = sorted(rul, key=lambda c: c["rul_cycles"]["quantiles"]["0.05"])
        load(browser, f"{live_server.url}/ui/assets/{aid}")
        wait_for(browser, "document.querySelectorAll('[data-chart=\"reliability\"]').length === 3",
                 message="the charts")
        order = browser.execute_script("return [...document.querySelectorAll('#components > section')]"
                                       ".map(s => [s.dataset.component, s.querySelector('details').open])")
        assert [o[0] for o in order] == [c["id"] for c in first] and first[0]["id"] == "casing"
        assert [o[1] for o in order] == [True, True, False]
        line = browser.find_element("css selector", '[data-slot="first-to-fail-line"]').text
        assert line.startswith("First to fail: casing (unit f2), RUL 5 % ") and line.endswith(" cycles."), line
        badge = browser.find_element("css selector", 'section[data-component="casing"] [data-slot="first-to-fail"]')
        assert badge.text == "first to fail"
        closed = browser.find_element("css selector", f'section[data-component="{first[2]["id"]}"] summary')
        assert "RUL 5 %" in closed.text and "% of critical" in closed.text
        closed.click()  # opens
        wait_for(browser, f"document.querySelector('section[data-component=\"{first[2]['id']}\"] details').open")
        browser.find_element("css selector", 'section[data-component="casing"] summary').click()  # closes
        assert not browser.execute_script(
            "return document.querySelector('section[data-component=\"casing\"] details').open")
        screenshot(browser, "asset-components")
        assert console_errors(browser) == []
    finally:
        _delete_assets(browser, live_server, [aid])


class _Posts:
    """``build_fleet``'s client (``post(path, json=...)`` → a response) over a live server."""

    def __init__(self, srv: LiveServer) -> None:
        self.srv = srv

    def post(self, path: str, json: Any = None, headers: Any = None) -> SimpleNamespace:  # noqa: A002
        status, data = self.srv.request("POST", path, json)
        return SimpleNamespace(status_code=status, json=lambda: data, text=str(data))


SETTINGS = "document.querySelector('[data-slot=\"settings\"]')"


def _delete_assets(browser, srv: LiveServer, made: list[str]) -> None:
    """Leave a script-free page first (so no page of the deleted assets is still fetching), then delete."""
    load(browser, f"{srv.url}/ui/static/favicon.svg")
    for aid in made:
        assert srv.request("DELETE", f"/v1/assets/{aid}")[0] == 204


def _settings_line(browser, url: str) -> str:
    load(browser, url)
    return wait_for(browser, f"{SETTINGS} && {SETTINGS}.textContent", message="the settings line")


def test_the_asset_page_says_where_the_prior_came_from_and_how_the_disturbance_moves(browser, live_server, seeded):
    text = _settings_line(browser, f"{live_server.url}/ui/assets/{seeded['asset']}")
    assert text.startswith("Prior: independent log10 C and m priors"), text
    assert "disturbance: mean-reverting" in text and "memory 10,000 cycles" in text, text
    assert text.endswith("Liu–West kernel: marginal"), text

    made = build_fleet(_Posts(live_server), "plates", n=4)["assets"]
    try:
        fit = live_server.post("/v1/fleets/plates/prior", {})
        member = from_fleet_component("c1", "plates")
        member["estimator"] = {"method": "coupling_aware", "n_particles": 500}
        made.append(live_server.post("/v1/assets", {"name": "plate from the fleet", "seed": 3,
                                                    "components": [member]})["id"])
        text = _settings_line(browser, f"{live_server.url}/ui/assets/{made[-1]}")
        assert text.startswith(f"Prior: fleet plates (fit {fit['id'][:8]}, {fit['finished_at'][:10]})"), text
        assert "disturbance: none (scale 0)" in text, "the fleet's readings support no disturbance"
        assert text.endswith("Liu–West kernel: joint"), text
        assert console_errors(browser) == []
    finally:  # the fleet page's later tests count the seeded assets
        _delete_assets(browser, live_server, made)


def test_a_fleets_page_shows_its_fit_and_fits_it_again(browser, live_server, seeded):
    made = build_fleet(_Posts(live_server), "ui-plates", n=4)["assets"]
    try:
        fit = live_server.post("/v1/fleets/ui-plates/prior", {})
        load(browser, live_server.url + "/ui/")
        link = wait_for(browser, "document.querySelector('[data-fleet-row=\"ui-plates\"] a')", message="the fleet list")
        assert link.get_attribute("href").endswith("/ui/fleets/ui-plates")
        cells = browser.execute_script(
            "return [...document.querySelector('[data-fleet-row=\"ui-plates\"]').cells].map(c => c.textContent)")
        assert cells[1:4] == ["2", "4", "80"] and cells[4].startswith(fit["finished_at"][:10]), cells

        link.click()
        chart = "document.querySelector('[data-chart=\"fleet-constants\"]')"
        wait_for(browser, chart, message="the constants chart")
        points = browser.execute_script(f"return {chart}.querySelectorAll('[data-series=\"members\"] circle').length")
        assert points == 4
        region = browser.execute_script(
            f"return {chart}.querySelector('[data-series=\"prior-region-95\"]').getAttribute('d')")
        assert region.count("L") == 96, "the 95 % region is drawn as a closed curve"
        # the members' points in data units, read back from their tooltips, are the fit's
        tips = browser.execute_script(f"return [...{chart}.querySelectorAll('[data-series=\"members\"] title')]"
                                      ".map(t => t.textContent)")
        for p, tip in zip(fit["per_component"], tips, strict=True):
            shown = re.fullmatch(r"(\S+): log10 C (\S+), m (\S+)", tip)
            assert shown and shown[1] == p["key"], tip
            assert (float(shown[2]), float(shown[3])) == pytest.approx((p["log10_c"], p["m"]), rel=1e-3)
        prior = browser.execute_script("return [...document.querySelectorAll('#prior-table tbody tr')]"
                                       ".map(r => [...r.cells].map(c => c.textContent))")
        assert float(prior[0][1]) == pytest.approx(fit["mean"][0], rel=1e-3)
        assert float(prior[0][2]) == pytest.approx(fit["mean"][1], rel=1e-3)
        cov = fit["cov"]
        assert float(prior[1][3]) == pytest.approx(cov[0][1] / (cov[0][0] * cov[1][1]) ** 0.5, abs=1e-3)
        assert len(prior) == 3, "no disturbance kept: no separate prior for members without one"
        noise = browser.execute_script("return document.querySelector('#noise-table').textContent")
        assert f"{fit['noise']['measurement_noise_m'] * 1000:.3f} mm" in noise and "dropped" in noise, noise
        assert browser.execute_script("return document.querySelectorAll('#check-table tbody tr').length") == 3
        # the members by asset name, first to fail first: the summary's RUL 5 % quantile of each member's component
        members = browser.execute_script(
            "return [...document.querySelectorAll('#members-table tbody tr')]"
            ".map(r => [r.dataset.member, r.cells[0].textContent, r.cells[1].textContent])")
        summary = {i["asset_id"]: i for i in live_server.request("GET", "/v1/assets/summary")[1]["items"]}

        def q05(m):
            comps = summary[m["asset_id"]]["components"]
            return next(c for c in comps if c["id"] == m["component_id"])["rul_q05_cycles"]
        ranked = sorted(fit["members"], key=q05)
        assert [m[0] for m in members] == [m["key"] for m in ranked]
        assert [m[1] for m in members] == [f"{summary[m['asset_id']]['name']} / {m['component_id']}" for m in ranked]
        assert [m[2] for m in members] == [f"{round(q05(m)):,}" for m in ranked]
        # the check's warning at the service's threshold (coverage_warn_below), not a constant of the page
        low = [s["stage"] for s in fit["scores"] if s["coverage_90"] < fit["coverage_warn_below"]]
        assert bool(browser.execute_script("return document.getElementById('check-warning')")) == bool(low)
        flagged = browser.execute_script("return document.querySelectorAll('#check-table td.risk-high').length")
        assert flagged == len(low)
        screenshot(browser, "fleet-fit")
        browser.set_window_size(400, 900)  # a fleet's page on a narrow screen: its tables scroll, not the page
        time.sleep(0.3)
        assert_fits(browser, 400)
        shot_at(browser, "narrow-fleet-fit-400", 400)
        browser.set_window_size(1280, 1000)

        browser.find_element("id", "fit-now").click()
        summary = "document.querySelector('[data-slot=\"fit-summary\"]').textContent"
        wait_for(browser, f"!{summary}.includes('{fit['id'][:8]}')", message="the new fit")
        newest = live_server.request("GET", "/v1/fleets/ui-plates/prior")[1]
        assert newest["id"] != fit["id"]
        assert newest["id"][:8] in browser.execute_script(f"return {summary}")
        assert console_errors(browser) == []
    finally:  # the fleet page's later tests count the seeded assets
        _delete_assets(browser, live_server, made)


def test_a_fleet_that_keeps_a_disturbance_shows_the_prior_of_members_without_one(browser, live_server, seeded):
    made = build_fleet(_Posts(live_server), "ui-disturbed", **DISTURBED_FLEET)["assets"]
    try:
        fit = live_server.post("/v1/fleets/ui-disturbed/prior", {})
        plain = fit["noise"]["without_disturbance"]
        assert fit["noise"]["disturbance"]["supported"] and plain["mean"] is not None
        load(browser, live_server.url + "/ui/fleets/ui-disturbed")
        row = wait_for(browser, "document.querySelector('[data-row=\"without-disturbance\"]')", message="the row")
        cells = [c.text for c in row.find_elements("css selector", "td")]
        shown = [tuple(float(x) for x in c.split(" ± ")) for c in cells[:2]]
        for (mean, sd), i in zip(shown, (0, 1), strict=True):
            assert mean == pytest.approx(plain["mean"][i], rel=1e-3)
            assert sd == pytest.approx(plain["cov"][i][i] ** 0.5, rel=5e-3)  # shown to 3 digits
        assert "kept" in browser.execute_script("return document.querySelector('#noise-table').textContent")
        screenshot(browser, "fleet-fit-disturbed")
        assert console_errors(browser) == []
    finally:
        _delete_assets(browser, live_server, made)


def test_a_fleet_not_fitted_yet_offers_a_fit_and_an_unknown_one_is_not_found(browser, live_server, seeded):
    made = build_fleet(_Posts(live_server), "ui-unfitted", n=2, per_asset=1)["assets"]
    try:
        load(browser, live_server.url + "/ui/fleets/ui-unfitted")
        wait_for(browser, "document.getElementById('not-fitted')", message="the not-fitted note")
        browser.find_element("id", "fit-now").click()
        status = wait_for(browser, "document.getElementById('fit-status').textContent.includes('422') && "
                                   "document.getElementById('fit-status').textContent", message="the refusal")
        assert "at least 3" in status, "two members are too few, and the page says why"
        assert not browser.find_element("id", "fit-now").get_attribute("disabled")
        console_errors(browser)  # the refused POST logs its 422
        load(browser, live_server.url + "/ui/fleets/no-such-fleet")
        assert browser.execute_script("return document.querySelector('[data-not-found]') !== null")
        assert all("404" in e["message"] for e in console_errors(browser))  # the page's own status, nothing else
    finally:
        _delete_assets(browser, live_server, made)


def test_a_measurement_from_another_client_moves_the_plot_without_a_reload(browser, live_server, seeded):
    from websockets.sync.client import connect

    aid = seeded["second"]
    load(browser, f"{live_server.url}/ui/assets/{aid}")
    wait_for(browser, "document.querySelector('#live-status.live')", message="the live connection")
    wait_for(browser, "document.querySelectorAll('[data-series=\"measurements\"] circle').length === 4")
    before = _series(browser)
    browser.execute_script("window.__sameDocument = 'yes';")
    with connect(f"ws://127.0.0.1:{live_server.port}/v1/assets/{aid}/stream") as sock:  # another client, by WebSocket
        sock.send(json.dumps({"component": "rotor", "cycles": 25000, "value": 0.0160}))
        assert json.loads(sock.recv())["applied"] is True
    wait_for(browser, "document.querySelectorAll('[data-series=\"measurements\"] circle').length === 5",
             message="the new measurement on the plot")
    post_readings(live_server, aid, [(30000, 0.0172)])  # and by a JSON batch
    wait_for(browser, "document.querySelectorAll('[data-series=\"measurements\"] circle').length === 6")
    wait_for(browser,
             "document.querySelector('[data-series=\"posterior-mean\"]').getAttribute('d').split('L').length === 6")
    after = _series(browser)
    assert after["mean"] != before["mean"] and after["band"] != before["band"]
    assert int(after["version"]) > int(before["version"])
    assert browser.execute_script("return window.__sameDocument") == "yes"  # no reload
    screenshot(browser, "asset-live")
    assert console_errors(browser) == []


def test_with_keys_the_ui_asks_once_and_another_tenants_ids_give_404_pages(browser, keyed_server):
    turbine = keyed_server.post("/v1/systems", steam_turbine(), key="k-acme")["id"]
    asset = keyed_server.post("/v1/assets", rotor_asset(turbine), key="k-acme")["id"]
    post_readings(keyed_server, asset, READINGS[:3], key="k-acme")

    use_key(browser, keyed_server, None)
    load(browser, keyed_server.url + "/ui/")
    wait_for(browser, "document.querySelector('dialog.key[open]')", message="the key prompt")
    screenshot(browser, "key-prompt", full=False)
    browser.find_element("id", "api-key-input").send_keys("k-zeta")
    browser.find_element("id", "api-key-submit").click()
    wait_for(browser, "document.querySelector('#no-assets')", message="zeta's empty fleet")
    for path in (f"/ui/assets/{asset}", f"/ui/systems/{turbine}"):
        load(browser, keyed_server.url + path)
        wait_for(browser, "document.querySelector('[data-not-found]')", message=f"a 404 page for {path}")
        assert browser.execute_script("return document.querySelector('dialog.key[open]')") is None  # asked once
        assert "another tenant" in browser.find_element("tag name", "main").text
    screenshot(browser, "not-found")

    use_key(browser, keyed_server, "k-acme")
    load(browser, f"{keyed_server.url}/ui/systems/{turbine}")
    wait_for(browser, "document.querySelectorAll('svg.fram [data-unit-id]').length === 13", message="acme's drawing")
    load(browser, f"{keyed_server.url}/ui/assets/{asset}")
    wait_for(browser, "document.querySelectorAll('[data-series=\"measurements\"] circle').length === 3")
    wait_for(browser, "document.querySelector('#live-status.live')", message="the live connection with the key")
    post_readings(keyed_server, asset, READINGS[3:], key="k-acme")
    wait_for(browser, "document.querySelectorAll('[data-series=\"measurements\"] circle').length === 5")
    errors = [e for e in console_errors(browser) if "404" not in e["message"]]  # the 404s above are expected
    assert errors == []


def test_pages_render_with_twenty_assets(browser, live_server, seeded):
    """The three pages with a plant's first screen of assets. How fast they load is measured by the
    bench (``bench/dashboard.py``, docs/benchmarks.md), not asserted here."""
    for i in range(20 - 2):
        aid = live_server.post("/v1/assets", rotor_asset(seeded["turbine"], f"rotor {i:02d}"))["id"]
        post_readings(live_server, aid, READINGS[: 2 + i % 4])
    load(browser, live_server.url + "/ui/")
    wait_for(browser, "document.querySelectorAll('#fleet-table tbody tr').length === 20", timeout=30)
    screenshot(browser, "fleet-20")
    load(browser, f"{live_server.url}/ui/systems/{seeded['turbine']}")
    wait_for(browser, "document.querySelector('svg.fram [data-unit-id]')", message="the coupling graph")
    load(browser, f"{live_server.url}/ui/assets/{seeded['asset']}")
    wait_for(browser, "document.querySelector('[data-chart=\"reliability\"]')")
    assert console_errors(browser) == []


def test_an_empty_fleet_says_what_to_do_and_offers_a_demo_asset(browser, keyed_server):
    keyed_server.post("/v1/systems", steam_turbine(), key="k-zeta")
    use_key(browser, keyed_server, "k-zeta")
    status, listed = keyed_server.request("GET", "/v1/assets", key="k-zeta")
    assert status == 200 and listed["total"] == 0
    load(browser, keyed_server.url + "/ui/")
    wait_for(browser, "document.querySelector('#demo-asset')", message="the demo offer")
    text = browser.find_element("id", "no-assets").text
    assert "POST /v1/assets" in text
    assert browser.find_element("link text", "the API docs").get_attribute("href").endswith("/docs")
    screenshot(browser, "fleet-empty")
    browser.find_element("id", "demo-asset").click()
    wait_for(browser, "location.pathname.startsWith('/ui/assets/')", message="the demo asset's page")
    wait_for(browser, "document.querySelectorAll('[data-series=\"measurements\"] circle').length === 4")
    assert console_errors(browser) == []


@pytest.mark.parametrize(("path", "rendered", "refused_host"), [
    ("/docs", "document.querySelectorAll('.swagger-ui .opblock').length > 20", None),
    # ReDoc's sidebar shows its vendor's logo from a CDN: the page's policy refuses it, and it hides
    ("/redoc", "document.querySelectorAll('[data-section-id^=\"operation/\"]').length > 20", "cdn.redoc.ly"),
])
def test_the_api_docs_render_from_the_service_s_own_files(browser, live_server, path, rendered, refused_host):
    """No network here but loopback: a page that needed a CDN would stay blank."""
    load(browser, live_server.url + path)
    wait_for(browser, rendered, timeout=30, message=f"{path} rendered")
    loaded = browser.execute_script("return performance.getEntriesByType('resource').map(e => e.name)")
    errors = [e["message"] for e in console_errors(browser)]
    refused = [m for m in errors if "Content Security Policy" in m and "has been blocked" in m]
    assert [m for m in errors if m not in refused] == []
    assert all(refused_host and refused_host in m for m in refused), refused
    outside = [u for u in loaded if not u.startswith(live_server.url + "/")]
    assert loaded and all(any(u in m for m in refused) for u in outside), outside  # none was let through
    screenshot(browser, "api" + path.replace("/", "-"), full=False)


def test_the_asset_page_lists_its_open_alert_and_who_acknowledged_it(browser, live_server, seeded):
    aid = live_server.post("/v1/assets", rotor_asset(seeded["turbine"], "alerting rotor"))["id"]
    rule = live_server.post("/v1/alert-rules", {"asset_id": aid, "condition": {"crack_mean_m": {"at_least": 0.0126}}})
    try:
        post_readings(live_server, aid, READINGS[:2])
        status, alerts = live_server.request("GET", f"/v1/alerts?asset={aid}")
        assert status == 200 and alerts["total"] == 1
        event_id = alerts["items"][0]["since"]["id"]
        load(browser, f"{live_server.url}/ui/assets/{aid}")
        row = wait_for(browser, "document.querySelector('#asset-alerts tr[data-alert]')?.textContent",
                       message="the open alert")
        assert "rotor" in row and "acknowledged" not in row
        status, acked = live_server.request("POST", f"/v1/alerts/{event_id}/ack", {"note": "on it"})
        assert status == 200
        load(browser, f"{live_server.url}/ui/assets/{aid}")
        row = wait_for(browser, "document.querySelector('#asset-alerts tr[data-alert]')?.textContent",
                       message="the acknowledged alert")
        assert f"acknowledged by {acked['since']['acknowledged']['by']}" in row
        screenshot(browser, "asset-alert-acknowledged")
        assert console_errors(browser) == []
    finally:
        assert live_server.request("DELETE", f"/v1/alert-rules/{rule['id']}")[0] == 204
        _delete_assets(browser, live_server, [aid])


WHATIF = "document.querySelector('form[data-whatif=\"rotor\"]')"
SUMMARY = 'section[data-component="rotor"] .summary'


def test_the_asset_page_plots_the_load_history_and_forecasts_a_what_if(browser, live_server, seeded):
    """The rotor of docs/duty.md: 12 kN from creation, 13.2 kN from 25,000 cycles, a usage report at 30,000."""
    aid = live_server.post("/v1/assets", rotor_asset(seeded["turbine"], "what-if rotor"))["id"]
    try:
        post_readings(live_server, aid, READINGS)
        live_server.post(f"/v1/assets/{aid}/loads", {"loads": [
            {"component": "rotor", "cycles": 25000, "load": {"delta_p_n": 13200}, "id": "hist-<q3>"},
            {"component": "rotor", "cycles": 30000, "load": {"delta_p_n": 13200}, "id": "hist-q4"}]})
        rul = live_server.request("GET", f"/v1/assets/{aid}/rul?quantiles=0.05,0.5,0.95")[1]["components"][0]
        assert rul["as_of_cycles"] == 30000.0
        load(browser, f"{live_server.url}/ui/assets/{aid}")
        wait_for(browser, f"{WHATIF} && document.querySelector('[data-chart=\"load-history\"]')",
                 message="the load history and the what-if form")
        wait_for(browser, "document.querySelector('#live-status.live')", message="the live connection")

        # the step plot: 12 kN from 0, one step up at 25,000, on to the clock; both records as points
        step = browser.execute_script(
            "return document.querySelector('[data-chart=\"load-history\"] [data-series=\"load-history\"]')"
            ".getAttribute('d')")
        assert step.startswith("M") and step.count(" V") == 1 and step.count(" H") == 2, step
        tips = browser.execute_script("return [...document.querySelectorAll('[data-series=\"load-records\"] title')]"
                                      ".map(t => t.textContent)")
        assert tips == ["record 1 (hist-<q3>): from 25,000 cycles at 13,200 N",
                        "record 2 (hist-q4): from 30,000 cycles at 13,200 N"], tips
        # it stands under the crack chart on the same cycle axis: the same plot area, the same ticks
        axes = browser.execute_script("""
            return ['crack', 'load-history'].map(name => {
              const svg = document.querySelector(`[data-chart="${name}"]`);
              const b = svg.querySelector('.axis path').getBoundingClientRect();
              const ticks = [...svg.querySelectorAll('.axis text[text-anchor="middle"]')]
                .filter(t => !t.classList.contains('axis-label')).map(t => t.textContent);
              return [b.left, b.right, b.top, ticks];
            });""")
        (crack_l, crack_r, crack_top, crack_ticks), (load_l, load_r, load_top, load_ticks) = axes
        assert abs(crack_l - load_l) < 1 and abs(crack_r - load_r) < 1 and load_top > crack_top
        assert crack_ticks == load_ticks and max(float(t.replace(",", "")) for t in load_ticks) >= 30000
        clock_line = "document.querySelector('[data-chart=\"crack\"] [data-series=\"clock\"]')"
        assert browser.execute_script(f"return !!{clock_line}"), "the clock, past the last reading, on the crack chart"

        # the clock beside the last reading, and the duty the RUL assumed, in words
        summary = browser.find_element("css selector", SUMMARY).text
        assert "last reading at 25,000 cycles" in summary and "clock 30,000 cycles" in summary, summary
        duty = browser.find_element("css selector", '[data-slot="assumed-duty"]').text
        assert duty == "assumes 13,200 N until failure"
        rows = browser.execute_script("return [...document.querySelectorAll('[data-table=\"load-records\"] tbody tr')]"
                                      ".map(r => r.dataset.record)")
        assert rows == ["creation", "1", "2"]

        # what if: 5,000 cycles at 15 kN, then back to 13.2 kN
        browser.find_element("id", "whatif-rotor-load").send_keys("15000")
        browser.find_element("id", "whatif-rotor-cycles").send_keys("5000")
        browser.find_element("css selector", 'form[data-whatif="rotor"] button[type="submit"]').click()
        wait_for(browser, "document.querySelector('[data-table=\"whatif\"] [data-row=\"forecast\"]')",
                 message="the forecast")
        status, expected = live_server.request("POST", f"/v1/assets/{aid}/forecasts", {
            "component": "rotor", "quantiles": [0.05, 0.5, 0.95],
            "future_duty": [{"cycles": 5000, "load": {"delta_p_n": 15000}}, {"load": {"delta_p_n": 13200}}]})
        assert status == 200, expected
        fc = expected["components"][0]
        cells = browser.execute_script("""
            return Object.fromEntries([...document.querySelectorAll('[data-table="whatif"] tbody tr')]
              .map(r => [r.dataset.row, [...r.cells].map(c => c.textContent)]));""")

        def shown(block: dict) -> list[str]:
            q = block["rul_cycles"]["quantiles"]
            return [f"{round(block['rul_cycles']['median']):,}", f"{round(q['0.05']):,} – {round(q['0.95']):,}"]

        change = browser.find_element("css selector", '[data-slot="whatif-change"]').text
        assert cells["current"][0] == "now assumes 13,200 N until failure" and cells["current"][1:] == shown(rul)
        assert cells["forecast"][0] == "what-if assumes 5,000 cycles at 15,000 N, then 13,200 N until failure"
        assert [cells["forecast"][1].removesuffix(change), cells["forecast"][2]] == shown(fc)
        d = round(rul["rul_cycles"]["median"] - fc["rul_cycles"]["median"])
        assert d > 0 and change.startswith(f"−{d:,} (−"), change  # 15 kN for a while shortens it
        assert console_errors(browser) == []
        for width in (1400, 420):  # the page, what-if box and all, fits the screen: nothing wider than it
            shot = shot_at(browser, f"whatif-{width}", width)
            assert shot.stat().st_size > 10_000
            widths = browser.execute_script("return [document.documentElement.scrollWidth, "
                                            "document.documentElement.clientWidth];")
            assert widths[0] <= widths[1], f"at {width} px the page is {widths[0]} px wide"
        browser.set_window_size(1280, 1000)

        # a load record from another client: the plot, the records and the form's current load follow
        browser.execute_script("window.__sameDocument = 'yes';")
        live_server.post(f"/v1/assets/{aid}/loads", {"loads": [
            {"component": "rotor", "cycles": 32000, "load": {"delta_p_n": 14000}}]})
        wait_for(browser, "document.querySelectorAll('[data-series=\"load-records\"] circle').length === 3",
                 message="the new record on the plot")
        wait_for(browser, "document.querySelectorAll('[data-table=\"load-records\"] tbody tr').length === 4")
        wait_for(browser, "document.querySelector('[data-slot=\"current-load\"]').textContent === '14,000 N'")
        wait_for(browser, "document.querySelector('[data-slot=\"whatif-stale\"]')", message="the stale note")
        assert browser.find_element("id", "whatif-rotor-load").get_attribute("value") == "15000"  # kept
        assert browser.execute_script("return window.__sameDocument") == "yes"
        assert "clock 32,000 cycles" in browser.find_element("css selector", SUMMARY).text

        # bad input: the server's problem detail
        field = browser.find_element("id", "whatif-rotor-load")
        field.clear()
        field.send_keys("-5")
        browser.find_element("css selector", 'form[data-whatif="rotor"] button[type="submit"]').click()
        error = wait_for(browser, "document.querySelector('[data-slot=\"whatif-error\"]')?.textContent",
                         message="the problem detail")
        assert "(422)" in error and "future_duty.0.load.delta_p_n" in error, error
        assert all("422" in e["message"] for e in console_errors(browser))  # the refused POST, nothing else
        screenshot(browser, "whatif-refused")
    finally:
        browser.set_window_size(1280, 1000)
        _delete_assets(browser, live_server, [aid])


def test_with_keys_the_duty_panel_and_the_forecast_go_with_the_tabs_key(browser, keyed_server):
    turbine = keyed_server.post("/v1/systems", steam_turbine(), key="k-acme")["id"]
    aid = keyed_server.post("/v1/assets", rotor_asset(turbine, "keyed what-if"), key="k-acme")["id"]
    post_readings(keyed_server, aid, READINGS[:3], key="k-acme")
    use_key(browser, keyed_server, "k-acme")
    load(browser, f"{keyed_server.url}/ui/assets/{aid}")
    wait_for(browser, WHATIF, message="the what-if form, fetched with the key")
    assert browser.find_element("css selector", '[data-slot="current-load"]').text == "12,000 N"
    browser.find_element("id", "whatif-rotor-load").send_keys("11000")  # lighter, until failure
    browser.find_element("css selector", 'form[data-whatif="rotor"] button[type="submit"]').click()
    words = wait_for(browser, "document.querySelector('[data-row=\"forecast\"] th')?.textContent",
                     message="the forecast")
    assert words == "what-if assumes 11,000 N until failure"
    assert browser.find_element("css selector", '[data-slot="whatif-change"]').text.startswith("+")
    assert console_errors(browser) == []


# --- on any screen, for any reader (docs/ui.md "On any screen") ---

@pytest.mark.parametrize("width", [400, 360])
def test_every_page_works_on_a_narrow_screen(browser, live_server, seeded, width):
    """Panels stacked, charts drawn narrower, tables and the drawing scrolling in their own frames: the page
    itself is never wider than the screen."""
    pages = {
        "overview": ("/ui/", f"{FLEET_ROWS}.length >= 2"),
        "system": (f"/ui/systems/{seeded['turbine']}", "document.querySelector('svg.fram g.unit')"),
        "asset": (f"/ui/assets/{seeded['asset']}", "document.querySelector('[data-chart=\"reliability\"]')"),
    }
    try:
        browser.set_window_size(width, 900)
        for name, (path, ready) in pages.items():
            load(browser, live_server.url + path)
            wait_for(browser, ready, message=f"the {name} page at {width} px")
            time.sleep(0.3)
            assert_fits(browser, width)
            if name == "system":  # the drawing keeps a readable scale and scrolls in its frame
                frame = browser.execute_script("""const d = document.getElementById('drawing');
                    return [d.scrollWidth, d.clientWidth,
                            document.querySelector('svg.fram').getBoundingClientRect().width];""")
                assert frame[0] > frame[1] and frame[2] > width, frame
                table = browser.execute_script("const t = document.getElementById('indices').parentElement;"
                                               "return [t.scrollWidth, t.clientWidth, getComputedStyle(t).overflowX];")
                assert table[2] == "auto" and table[0] >= table[1], table
            if name == "asset":  # the charts are drawn narrower, so their text stays readable
                boxes = browser.execute_script("return [...document.querySelectorAll('.chart svg[data-chart]')]"
                                               ".map(s => s.viewBox.baseVal.width)")
                assert boxes and max(boxes) <= 380, boxes
                stacked = browser.execute_script("""
                    const c = [...document.querySelectorAll('section[data-component="rotor"] .charts > .chart')]
                      .map(e => e.getBoundingClientRect());
                    return c.every((b, i) => !i || b.top >= c[i - 1].bottom);""")
                assert stacked, "the crack, RUL and reliability panels one under the other"
            shot_at(browser, f"narrow-{name}-{width}", width)
        assert console_errors(browser) == []
    finally:
        browser.set_window_size(1280, 1000)


def test_a_skip_link_leads_the_keyboard_to_the_content(browser, live_server, seeded):
    from selenium.webdriver.common.keys import Keys

    load(browser, f"{live_server.url}/ui/systems/{seeded['turbine']}")
    wait_for(browser, "document.querySelector('svg.fram g.unit')")
    browser.find_element("tag name", "body").send_keys(Keys.TAB)
    first = browser.switch_to.active_element
    assert first.text == "Skip to the content" and first.get_attribute("href").endswith("#main")
    assert first.rect["y"] >= 0, "shown when focused"
    first.send_keys(Keys.ENTER)
    assert browser.execute_script("return document.activeElement.id") == "main"
    browser.switch_to.active_element.send_keys(Keys.TAB)  # the next stop is inside the content, not the header
    assert browser.execute_script("return document.getElementById('main').contains(document.activeElement)")
    assert console_errors(browser) == []


def test_a_screen_reader_reaches_every_hexagon_and_hears_what_is_selected(browser, live_server, seeded):
    from selenium.webdriver.common.keys import Keys

    load(browser, f"{live_server.url}/ui/systems/{seeded['turbine']}")
    wait_for(browser, "document.querySelector('svg.fram g.unit')")
    tree = browser.execute_cdp_cmd("Accessibility.getFullAXTree", {})["nodes"]
    buttons = [n["name"]["value"] for n in tree if not n.get("ignored") and n.get("role", {}).get("value") == "button"
               and re.match(r"f\d+ ", n.get("name", {}).get("value", ""))]
    assert len(buttons) == 13, buttons
    assert any(b.startswith("f4 Steam energy conversion; coupling loss") for b in buttons), buttons
    group = [n for n in tree if not n.get("ignored")
             and n.get("name", {}).get("value", "").startswith("FRAM network of")]
    assert group and group[0]["role"]["value"] == "group"
    hexagon = browser.find_element("css selector", 'svg.fram g.unit[data-unit-id="f4"]')
    browser.execute_script("arguments[0].focus()", hexagon)
    hexagon.send_keys(Keys.ENTER)
    said = wait_for(browser, "document.getElementById('system-live').textContent", message="the announcement")
    assert said == "f4 · Steam energy conversion: its details are shown after the drawing."
    assert console_errors(browser) == []


def test_the_asset_pages_live_region_says_what_changed_and_nothing_else(browser, live_server, seeded):
    aid = live_server.post("/v1/assets", rotor_asset(seeded["turbine"], "announced rotor"))["id"]
    try:
        post_readings(live_server, aid, READINGS[:3])
        load(browser, f"{live_server.url}/ui/assets/{aid}")
        wait_for(browser, "document.querySelector('#live-status.live')", message="the live connection")
        wait_for(browser, "document.querySelectorAll('[data-series=\"measurements\"] circle').length === 3")
        status = browser.find_element("id", "live-status")
        assert status.get_attribute("aria-live") is None and status.get_attribute("role") is None
        assert browser.find_element("id", "asset-live").get_attribute("aria-live") == "polite"
        assert browser.execute_script("return document.getElementById('asset-live').textContent") == "", "nothing yet"
        before = live_server.request("GET", f"/v1/assets/{aid}/rul")[1]["components"][0]["rul_cycles"]["median"]
        post_readings(live_server, aid, [READINGS[3]])
        said = wait_for(browser, "document.getElementById('asset-live').textContent", message="the announcement")
        after = live_server.request("GET", f"/v1/assets/{aid}/rul")[1]["components"][0]["rul_cycles"]["median"]
        assert said == (f"rotor: new reading {READINGS[3][1] * 1000:.2f} mm at {READINGS[3][0]:,} cycles; "
                        f"RUL median {round(before):,} → {round(after):,} cycles."), said
        assert console_errors(browser) == []
    finally:
        _delete_assets(browser, live_server, [aid])


def test_the_asset_page_marks_a_detected_rate_shift_on_the_crack_chart(browser, live_server):
    """A component with ``estimator.shift`` on, read through an undeclared −30 % load step: the reading that
    detects it carries the event in its history row, and the crack chart marks it with its size."""
    from app.estimation.config import ModelConfig
    from app.estimation.paris import ParisModel
    from bench.undeclared_shifts import SCENARIOS, model_dict, simulate

    path = simulate(SCENARIOS[5], 5, 0, ParisModel(ModelConfig.model_validate(model_dict())), 77)
    aid = live_server.post("/v1/assets", {"name": "shifted plate", "seed": 3, "components": [
        {"id": "c1", "model": model_dict(),
         "estimator": {"method": "coupling_aware", "n_particles": 1000, "outliers": "accept", "shift": {}}}]})["id"]
    try:
        upto = path.first_after + 8
        live_server.post(f"/v1/assets/{aid}/measurements", {"measurements": [
            {"component": "c1", "cycles": float(c), "value": float(v)}
            for c, v in zip(path.cycles[:upto], path.measured[:upto], strict=True)]})
        history = live_server.request("GET", f"/v1/assets/{aid}/history")[1]["items"]
        shift = next(h["rate_shift"] for h in history if h["rate_shift"])
        load(browser, f"{live_server.url}/ui/assets/{aid}")
        chart = _chart(browser, "crack", "c1")
        wait_for(browser, f"{chart} && {chart}.querySelector('[data-series=\"rate_shift\"]')", message="the shift mark")
        x = browser.execute_script(f"return +{chart}.querySelector('line[data-series=\"rate_shift\"]').dataset.x")
        assert x == shift["cycles"]
        label = browser.execute_script(
            f"return {chart}.querySelector('text[data-label-of=\"rate_shift\"]').textContent")
        assert label == f"rate × {shift['ratio']:.2f}"
        alt = browser.execute_script(f"return {chart}.getAttribute('aria-label')")
        assert "undeclared rate shift" in alt, alt
        assert console_errors(browser) == []
    finally:
        live_server.request("DELETE", f"/v1/assets/{aid}")
