"""The FRAM drawing in headless Chromium, at 1400 and 400 px: arrowheads on the aspect circles as the
browser lays the paths out, zoom and pan, coupling labels once readable, and the bound assets linked
both ways (hexagon → asset page → its unit on the system page)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pytest

from app.fram.xfmv import load_xfmv
from tests.factories import steam_turbine
from tests.processes import LiveServer
from tests.ui.browsing import READINGS, SCREENSHOTS, console_errors, load, post_readings, rotor_asset, wait_for

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")

F1 = Path("/work/shared/fram-examples/fmv_f1_pit_stop_wad_231.xfmv")


@pytest.fixture(scope="module")
def plant(live_server: LiveServer) -> dict[str, str]:
    turbine = live_server.post("/v1/systems", steam_turbine())["id"]
    rotor = live_server.post("/v1/assets", rotor_asset(turbine, "drawing rotor"))["id"]
    post_readings(live_server, rotor, READINGS)
    return {"turbine": turbine, "rotor": rotor}


def _shot(driver: Any, name: str, width: int) -> None:
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    height = driver.execute_script("return Math.max(document.documentElement.scrollHeight, 700)")
    driver.set_window_size(width, min(int(height) + 40, 4000))
    driver.save_screenshot(str(SCREENSHOTS / f"{name}.png"))


def _arrow_tips(driver: Any) -> list[float]:
    """For every coupling path, the distance from its end (the arrowhead's tip: the marker's reference
    point is its tip) to the centre of its aspect's circle, as the browser lays them out."""
    return driver.execute_script("""
        const units = Object.fromEntries([...document.querySelectorAll('svg.fram g.unit')]
          .map(g => [g.dataset.unitId, g]));
        return [...document.querySelectorAll('svg.fram path.coupling')].map(p => {
          const end = p.getPointAtLength(p.getTotalLength());
          const target = p.dataset.coupling.split('->')[1];
          const c = units[target].querySelector(`g.corner[data-aspect="${p.dataset.aspect}"] circle`);
          return Math.hypot(end.x - c.cx.baseVal.value, end.y - c.cy.baseVal.value);
        });""")


@pytest.mark.parametrize("width", [1400, 400])
def test_the_drawing_zooms_pans_labels_and_links_its_bound_assets_both_ways(browser, live_server, plant, width):
    sid, rotor = plant["turbine"], plant["rotor"]
    try:
        browser.set_window_size(width, 1000)
        load(browser, f"{live_server.url}/ui/systems/{sid}")
        wait_for(browser, "document.querySelector('svg.fram.zoomable')", message="the zoomable drawing")
        # every arrowhead's tip on its aspect's circle (radius 9), within 1 px
        tips = _arrow_tips(browser)
        assert tips and all(abs(d - 9.0) <= 1.0 for d in tips), sorted(tips)[:3] + sorted(tips)[-3:]
        widths = browser.execute_script(
            "return [document.documentElement.scrollWidth, document.documentElement.clientWidth];")
        assert widths[0] <= widths[1], f"at {width} px the page is {widths[0]} px wide"
        # zoom: the buttons scale the drawing; the labels show once the scale makes them readable
        zoom = browser.execute_script("return window.ResonanceSystem.zoom()")
        if width < 640:
            assert zoom == pytest.approx(0.7)
        browser.execute_script("window.ResonanceSystem.zoomTo(0.5)")
        hidden = browser.execute_script(
            "return getComputedStyle(document.querySelector('svg.fram .coupling-label')).display")
        assert hidden == "none"
        w0 = browser.execute_script("return document.querySelector('svg.fram').getBoundingClientRect().width")
        for _ in range(3):
            browser.find_element("css selector", '#drawing-tools button[data-zoom="in"]').click()
        w1 = browser.execute_script("return document.querySelector('svg.fram').getBoundingClientRect().width")
        assert w1 == pytest.approx(w0 * 1.25 ** 3, rel=0.02)
        shown = browser.execute_script(
            "return getComputedStyle(document.querySelector('svg.fram .coupling-label')).display")
        assert shown != "none"
        # pan: a drag moves the drawing in its frame
        from selenium.webdriver.common.action_chains import ActionChains

        frame = browser.find_element("id", "drawing")
        scrolled = "const d = document.getElementById('drawing'); return [d.scrollLeft, d.scrollTop];"
        before = browser.execute_script(scrolled)
        ActionChains(browser).move_to_element_with_offset(frame, 5, 5).click_and_hold().move_by_offset(-80, -40) \
            .release().perform()
        after = browser.execute_script(scrolled)
        assert after != before and after[0] >= before[0], (before, after)
        browser.find_element("css selector", '#drawing-tools button[data-zoom="fit"]').click()
        _shot(browser, f"drawing-{width}", width)
        browser.set_window_size(width, 1000)
        # the bound asset's badge on its unit, linked to its page
        badge = browser.find_element("css selector", 'svg.fram g[data-unit-assets="f4"] a.asset-badge')
        assert badge.get_dom_attribute("href").endswith(f"/ui/assets/{rotor}")
        assert "drawing rotor" in badge.get_attribute("aria-label")
        browser.execute_script("arguments[0].dispatchEvent(new MouseEvent('click', {bubbles: true}))", badge)
        wait_for(browser, "document.querySelector('a[data-slot=\"unit-link\"]')", message="the asset page's unit link")
        link = browser.find_element("css selector", 'a[data-slot="unit-link"]')
        href = link.get_attribute("href")
        assert href.endswith(f"/ui/systems/{sid}#unit-f4")
        # followed by address: a live update may redraw the asset page under a click
        browser.get(href)
        wait_for(browser, "document.querySelector('svg.fram g.unit.selected[data-unit-id=\"f4\"]')",
                 message="f4 selected from the address")
        details = browser.find_element("css selector", '#unit-details [data-slot="bound-assets"]').text
        assert "drawing rotor" in details
        in_view = browser.execute_script("""
            const f = document.getElementById('drawing').getBoundingClientRect();
            const b = document.querySelector('svg.fram g.unit[data-unit-id="f4"]').getBoundingClientRect();
            return b.left >= f.left - 1 && b.right <= f.right + 1;""")
        assert in_view
        assert console_errors(browser) == []
    finally:
        browser.set_window_size(1280, 1000)


@pytest.mark.skipif(not F1.is_file(), reason=f"{F1} is absent (the FMV examples are not in the repository)")
def test_an_fmv_model_is_drawn_where_the_file_put_its_units(browser, live_server):
    """The 33-unit F1 pit stop, imported from its file: drawn from the file's positions, every
    coupling's tip on its circle, saved at 1400 px."""
    defn, _ = load_xfmv(F1.read_bytes())
    sid = live_server.post("/v1/systems", defn.model_dump(mode="json", by_alias=True))["id"]
    try:
        browser.set_window_size(1400, 1000)
        load(browser, f"{live_server.url}/ui/systems/{sid}")
        wait_for(browser, "document.querySelector('svg.fram.zoomable')", message="the drawing")
        assert browser.execute_script("return document.querySelector('svg.fram').dataset.layout") == "file"
        tips = _arrow_tips(browser)
        assert tips and all(math.isclose(d, 9.0, abs_tol=1.0) for d in tips)
        _shot(browser, "drawing-f1-1400", 1400)
        assert console_errors(browser) == []
    finally:
        browser.set_window_size(1280, 1000)
