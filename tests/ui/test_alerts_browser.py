"""The alerts in a real (headless) Chromium: the alerts page (rules, the event feed, webhook deliveries),
open alerts grouped by asset on the overview, in words and the charts' units, at 1400 and at 400 px.

The servers of this module let webhooks post to loopback (``WEBHOOK_ALLOWED_HOSTS``), so that a
receiver that answers and one that refuses give deliveries of each status.
"""

from __future__ import annotations

import math
import re
import time
from collections.abc import Iterator
from typing import Any

import pytest

from tests.factories import steam_turbine
from tests.processes import LiveServer
from tests.ui.browsing import (
    READINGS,
    assert_fits,
    console_errors,
    load,
    post_readings,
    rotor_asset,
    shot_at,
    ui_server,
    use_key,
    wait_for,
)
from tests.webhook_receivers import Receiver

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning")

WIDTHS = [1400, 400]
UUID = re.compile(r"[0-9a-f]{8}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{4}-[0-9a-f]{12}")
RULES = "[...document.querySelectorAll('#rules-table tr[data-rule-id]')]"
EVENTS = "[...document.querySelectorAll('#events-table tr[data-event-id]')]"
GROUPS = "[...document.querySelectorAll('#open-alerts .alert-group')]"
#: webhooks here retry fast and give up soon, so a refusing receiver's deliveries end "failed"
WEBHOOK_ENV = {"WEBHOOK_ALLOWED_HOSTS": "127.0.0.1", "WEBHOOK_RETRY_BASE_S": "0.2",
               "WEBHOOK_RETRY_MAX_DELAY_S": "0.5", "WEBHOOK_RETRY_FOR_S": "2"}


@pytest.fixture(scope="module")
def live_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    srv = ui_server(tmp_path_factory.mktemp("ui-alerts-open"), env=WEBHOOK_ENV)
    try:
        yield srv
    finally:
        srv.stop()


@pytest.fixture(scope="module")
def keyed_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    srv = ui_server(tmp_path_factory.mktemp("ui-alerts-keys"), keys="acme:k-acme,zeta:k-zeta", env=WEBHOOK_ENV)
    try:
        yield srv
    finally:
        srv.stop()


def mm(m: float) -> str:
    """Metres as the page shows them: four significant digits in mm, at least one decimal."""
    x = m * 1000
    digits = max(0, 3 - math.floor(math.log10(abs(x))))
    s = f"{x:.{digits}f}"
    s = s.rstrip("0") if "." in s else s + "."
    return (s + "0" if s.endswith(".") else s) + " mm"


def test_mm_formatting_matches_the_page():
    assert [mm(v) for v in (0.03, 0.0126, 0.01279, 0.01005, 0.005)] == [
        "30.0 mm", "12.6 mm", "12.79 mm", "10.05 mm", "5.0 mm"]


@pytest.fixture(scope="module")
def alerting(live_server: LiveServer) -> Iterator[dict[str, Any]]:
    """The turbine, two rotors with readings, three rules (one never met), two webhooks (one refusing)."""
    turbine = live_server.post("/v1/systems", steam_turbine())["id"]
    first = live_server.post("/v1/assets", rotor_asset(turbine))["id"]
    second = live_server.post("/v1/assets", rotor_asset(turbine, "unit-4 HP rotor"))["id"]
    rules = [live_server.post("/v1/alert-rules", body) for body in (
        {"asset_id": first, "condition": {"crack_mean_m": {"at_least": 0.0126}}},
        {"condition": {"rul_quantile": {"q": 0.05, "at_most": 1e9}}},
        {"component": "rotor", "condition": {"crack_mean_m": {"at_least": 0.05}}, "hysteresis": 0.2})]
    good, refusing = Receiver(), Receiver(fail=10_000)
    hooks = [live_server.post("/v1/webhooks", {"url": r.url, "secret": "s" * 20, "events": ["raised", "cleared"]})
             for r in (good, refusing)]
    post_readings(live_server, first, READINGS[:3])
    post_readings(live_server, second, [(5000, 0.0128), (10000, 0.0131)])
    events = live_server.request("GET", "/v1/events")[1]["items"]
    assert len(events) == 3, events  # the crack on the first rotor, the RUL rule on both
    good.wait_for(3)
    try:
        yield {"turbine": turbine, "first": first, "second": second, "rules": rules,
               "hooks": hooks, "receivers": (good, refusing)}
    finally:
        good.close()
        refusing.close()


def _window(browser, width: int) -> None:
    browser.set_window_size(width, 1000)


def _pick(browser, element_id: str, value: str) -> None:
    """Choose an option of a select by its value, as a user does (a change event follows)."""
    from selenium.webdriver.support.ui import Select

    Select(browser.find_element("id", element_id)).select_by_value(value)


def _listen(browser) -> None:
    """Record every text the polite live region takes from now on (``window.said``)."""
    browser.execute_script(
        "window.said = []; const live = document.getElementById('alerts-live');"
        "new MutationObserver(() => window.said.push(live.textContent))"
        ".observe(live, {childList: true, characterData: true, subtree: true});")


def _said(browser) -> list[str]:
    return browser.execute_script("return window.said")


def _rules_and_events_ready(browser, n_rules: int, n_events: int) -> None:
    wait_for(browser, f"{RULES}.length === {n_rules} && {EVENTS}.length === {n_events}",
             message=f"{n_rules} rules and {n_events} events")


@pytest.mark.parametrize("width", WIDTHS)
def test_the_alerts_page_shows_rules_events_and_deliveries_in_words(browser, live_server, alerting, width):
    srv, first = live_server, alerting["first"]
    # the refusing receiver's deliveries have given up (WEBHOOK_RETRY_FOR_S) before the page loads
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        refused = srv.request("GET", f"/v1/webhooks/{alerting['hooks'][1]['id']}/deliveries")[1]["items"]
        if len(refused) == 3 and all(d["status"] == "failed" for d in refused):
            break
        time.sleep(0.2)
    _window(browser, width)
    load(browser, srv.url + "/ui/alerts")
    _rules_and_events_ready(browser, 3, 3)

    # the rules: their ids (the hook), scope by name, the condition in words and mm
    rules = srv.request("GET", "/v1/alert-rules")[1]["items"]
    shown = browser.execute_script(f"return {RULES}.map(r => [r.dataset.ruleId, r.querySelector("
                                   "'[data-slot=\"condition\"]').textContent, r.cells[0].textContent, "
                                   "r.cells[2].textContent, r.dataset.enabled])")
    assert [s[0] for s in shown] == [r["id"] for r in rules]
    assert [s[1] for s in shown] == ["crack ≥ 12.6 mm", "RUL 5 % quantile ≤ 1,000,000,000 cycles", "crack ≥ 50.0 mm"]
    assert [s[2] for s in shown] == ["asset unit-3 HP rotor", "every asset", "every asset, component rotor"]
    assert [s[3] for s in shown] == ["10 %", "10 %", "20 %"] and {s[4] for s in shown} == {"true"}

    # the feed: every event by its id, newest first, names and words, a relative time with the ISO time in its tooltip
    events = srv.request("GET", "/v1/events")[1]["items"]
    rows = browser.execute_script(f"return {EVENTS}.map(r => [r.dataset.eventId, r.textContent, "
                                  "r.querySelector('time').textContent, r.querySelector('time').title])")
    assert [r[0] for r in rows] == [e["id"] for e in reversed(events)]
    crack_event = next(e for e in events if "crack_mean_m" in e["values"])
    crack_row = next(r for r in rows if r[0] == crack_event["id"])
    assert "unit-3 HP rotor / rotor" in crack_row[1] and "crack ≥ 12.6 mm" in crack_row[1]
    assert mm(crack_event["values"]["crack_mean_m"]) in crack_row[1] and "raised" in crack_row[1]
    for _, _, ago, title in rows:
        assert re.fullmatch(r"just now|\d+ min ago", ago), ago
        assert re.fullmatch(r"\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ", title), title
    assert title[:16] == events[0]["time"][:16].replace(" ", "T")

    # open alerts: by asset, worst first (the summary's order), the value when raised beside the value now
    summary = [i["asset_id"] for i in srv.request("GET", "/v1/assets/summary")[1]["items"]]
    wait_for(browser, f"{GROUPS}.length === 2 && !document.querySelector('#open-alerts [data-slot=\"current\"]')"
                      ".textContent.includes('…')", message="the open alerts and their values now")
    assert browser.execute_script(f"return {GROUPS}.map(g => g.dataset.assetId)") == summary
    text = browser.execute_script("return document.getElementById('open-alerts').textContent")
    assert not UUID.search(text), "assets by name, never by id"
    assert "unit-3 HP rotor" in text and "unit-4 HP rotor" in text and "3 open alerts on 2 assets" in text
    row = f"document.querySelector('#open-alerts tr[data-alert-event=\"{crack_event['id']}\"]')"
    raised = browser.execute_script(f"return {row}.querySelector('[data-slot=\"raised\"]').textContent")
    now = browser.execute_script(f"return {row}.querySelector('[data-slot=\"current\"]').textContent")
    state = srv.request("GET", f"/v1/assets/{first}/state")[1]["components"][0]["crack_m"]["mean"]
    assert raised.startswith(mm(crack_event["values"]["crack_mean_m"])), raised
    assert f"at {crack_event['cycles']:,.0f} cycles" in raised, raised
    assert now == mm(state)
    life_event = next(e for e in events if e["asset"] == first and "rul_quantile" in e["values"])
    life_now = browser.execute_script(f"return document.querySelector('#open-alerts tr[data-alert-event=\""
                                      f"{life_event['id']}\"] [data-slot=\"current\"]').textContent")
    rul = srv.request("GET", f"/v1/assets/{first}/rul?quantiles=0.05")[1]["components"][0]["rul_cycles"]["quantiles"]
    assert life_now == f"{round(rul['0.05']):,} cycles"

    # each webhook's deliveries with their status: the answering one delivered, the refusing one failed with its 503
    hooks = browser.execute_script(
        "return [...document.querySelectorAll('section.webhook')].map(s => [s.dataset.webhookId, "
        "[...s.querySelectorAll('tr[data-delivery-id]')].map(r => [r.dataset.status, r.cells[3].textContent]), "
        "s.querySelector('[data-slot=\"delivery-counts\"]').textContent])")
    assert [h[0] for h in hooks] == [h["id"] for h in alerting["hooks"]]
    assert [s for s, _ in hooks[0][1]] == ["delivered"] * 3 and hooks[0][2] == "3 deliveries: 3 delivered"
    assert hooks[1][1] == [["failed", "503"]] * 3 and hooks[1][2] == "3 deliveries: 3 failed"

    assert_fits(browser, width)
    shot_at(browser, f"alerts-{width}", width)
    assert console_errors(browser) == []


@pytest.mark.parametrize("width", WIDTHS)
def test_a_rule_is_created_disabled_enabled_and_deleted_on_the_page(browser, live_server, alerting, width):
    srv, second = live_server, alerting["second"]
    before = {r["id"] for r in srv.request("GET", "/v1/alert-rules")[1]["items"]}
    n_events = len(srv.request("GET", "/v1/events")[1]["items"])
    _window(browser, width)
    load(browser, srv.url + "/ui/alerts")
    _rules_and_events_ready(browser, len(before), n_events)
    browser.execute_script("window.confirm = () => true")
    _listen(browser)
    f = browser.find_element
    assert not f("id", "rule-asset").is_displayed()
    _pick(browser, "rule-scope", "asset")
    assert f("id", "rule-asset").is_displayed() and not f("id", "rule-fleet").is_displayed()
    _pick(browser, "rule-asset", second)
    crack = f("id", "rule-crack")
    crack.clear()
    crack.send_keys("13.5")
    f("id", "rule-create").click()
    wait_for(browser, f"{RULES}.length === {len(before) + 1}", message="the new rule")
    (made,) = [r for r in srv.request("GET", "/v1/alert-rules")[1]["items"] if r["id"] not in before]
    assert made["asset_id"] == second and made["condition"] == {"crack_mean_m": {"at_least": pytest.approx(0.0135)}}
    assert made["hysteresis"] == pytest.approx(0.1) and made["enabled"] is True
    mine = f"document.querySelector('tr[data-rule-id=\"{made['id']}\"]')"
    assert browser.execute_script(f"return {mine}.cells[0].textContent") == "asset unit-4 HP rotor"
    assert _said(browser) == ["Rule created: crack ≥ 13.5 mm."]

    # a reading past its level: the feed shows the raise live and announces it alone
    last = srv.request("GET", f"/v1/assets/{second}/state")[1]["components"][0]["cycles"]
    post_readings(srv, second, [(last + 5000, 0.0139 + last * 1e-9)])  # a new reading at every run
    wait_for(browser, f"{EVENTS}.length === {n_events + 1}", message="the live event")
    raised = [e for e in srv.request("GET", "/v1/events")[1]["items"] if e["rule"] == made["id"]]
    assert [e["type"] for e in raised] == ["raised"]
    assert browser.execute_script(f"return {EVENTS}.map(r => r.dataset.eventId)").count(raised[0]["id"]) == 1
    wait_for(browser, "window.said.length === 2", message="the announcement")
    assert _said(browser)[1] == "New event: unit-4 HP rotor rotor: crack ≥ 13.5 mm raised.", "the new event alone"
    wait_for(browser, f"document.querySelector('#open-alerts tr[data-alert=\"{made['id']}\"]')", message="its alert")

    # disabled: the API says so, its alert is cleared and gone from the open alerts; enabled again; deleted
    browser.execute_script(f"{mine}.querySelector('[data-action=\"toggle\"]').click()")
    wait_for(browser, f"document.querySelector('tr[data-rule-id=\"{made['id']}\"]').dataset.enabled === 'false'",
             message="the disabled rule")
    assert srv.request("GET", f"/v1/alert-rules/{made['id']}")[1]["enabled"] is False
    assert "Rule disabled: crack ≥ 13.5 mm." in _said(browser)
    assert not browser.execute_script(f"return document.querySelector('#open-alerts tr[data-alert=\"{made['id']}\"]')")
    wait_for(browser, f"{EVENTS}.some(r => r.dataset.type === 'cleared' && r.textContent.includes('rule disabled'))",
             message="the cleared event")
    button = f"document.querySelector('tr[data-rule-id=\"{made['id']}\"] [data-action=\"{{}}\"]')"
    browser.execute_script(f"{button.format('toggle')}.click()")
    wait_for(browser, f"document.querySelector('tr[data-rule-id=\"{made['id']}\"]').dataset.enabled === 'true'",
             message="the enabled rule")
    assert srv.request("GET", f"/v1/alert-rules/{made['id']}")[1]["enabled"] is True
    wait_for(browser, f"document.activeElement.closest('tr')?.dataset.ruleId === {made['id']!r}",
             message="the focus on the rule's button again")
    browser.execute_script(f"{button.format('delete')}.click()")
    wait_for(browser, f"{RULES}.length === {len(before)}", message="the rule gone")
    assert srv.request("GET", f"/v1/alert-rules/{made['id']}")[0] == 404
    assert_fits(browser, width)
    assert console_errors(browser) == []


@pytest.mark.parametrize("width", WIDTHS)
def test_a_refused_rule_shows_the_services_problem_detail_and_stores_nothing(browser, live_server, alerting, width):
    srv = live_server
    total = srv.request("GET", "/v1/alert-rules")[1]["total"]
    _window(browser, width)
    load(browser, srv.url + "/ui/alerts")
    wait_for(browser, f"{RULES}.length === {total}", message="the rules")
    f = browser.find_element
    error = "document.querySelector('[data-slot=\"rule-error\"]')"
    cases = [  # (what is typed, the problem detail the page must show)
        (lambda: (f("id", "rule-crack").clear(), f("id", "rule-crack").send_keys("-5")),
         "Invalid body.condition.crack_mean_m.at_least: Input should be greater than 0"),
        (lambda: (_pick(browser, "rule-kind", "failure_probability"), f("id", "rule-horizon").send_keys("20000")),
         "Invalid body.condition.failure_probability.at_least: Input should be a valid number"),
        (lambda: (f("id", "rule-probability").send_keys("150")),
         "Invalid body.condition.failure_probability.at_least: Input should be less than or equal to 1"),
        (lambda: (_pick(browser, "rule-scope", "fleet"), f("id", "rule-fleet").send_keys("no spaces!"),
                  f("id", "rule-probability").clear(), f("id", "rule-probability").send_keys("20")),
         "Invalid body.fleet: String should match pattern"),
    ]
    for type_in, detail in cases:
        type_in()
        f("id", "rule-create").click()
        text = wait_for(browser, f"{error} && {error}.textContent.includes({detail!r}) && {error}.textContent",
                        message=detail)
        assert text.startswith("The rule was refused: Unprocessable Content (422): "), text
        assert browser.execute_script(f"return {error}.getAttribute('role')") == "alert"
        browser.execute_script(f"{error}.remove()")
    assert srv.request("GET", "/v1/alert-rules")[1]["total"] == total
    assert browser.execute_script(f"return {RULES}.length") == total
    assert_fits(browser, width)
    assert all("422" in e["message"] for e in console_errors(browser))  # the refused POSTs, nothing else


def test_another_tenants_rules_events_and_alerts_never_appear(browser, keyed_server):
    srv = keyed_server
    turbine = srv.post("/v1/systems", steam_turbine(), "k-acme")["id"]
    aid = srv.post("/v1/assets", rotor_asset(turbine, "acme rotor"), "k-acme")["id"]
    acme = srv.post("/v1/alert-rules", {"asset_id": aid, "condition": {"crack_mean_m": {"at_least": 0.0126}}}, "k-acme")
    zeta = srv.post("/v1/alert-rules", {"condition": {"engine_event": "forced"}}, "k-zeta")
    post_readings(srv, aid, READINGS[:2], "k-acme")
    (event,) = srv.request("GET", "/v1/events", key="k-acme")[1]["items"]
    try:
        use_key(browser, srv, "k-zeta")
        load(browser, srv.url + "/ui/alerts")
        wait_for(browser, f"{RULES}.length === 1 && document.getElementById('no-events') && "
                          "document.getElementById('no-alerts')", message="zeta's page")
        assert browser.execute_script(f"return {RULES}.map(r => r.dataset.ruleId)") == [zeta["id"]]
        assert browser.execute_script(f"return {RULES}[0].textContent").startswith("every asseta reading is forced")
        html = browser.page_source
        assert acme["id"] not in html and event["id"] not in html and aid not in html and "acme rotor" not in html
        assert console_errors(browser) == []

        use_key(browser, srv, "k-acme")
        load(browser, srv.url + "/ui/alerts")
        _rules_and_events_ready(browser, 1, 1)
        assert browser.execute_script(f"return {RULES}.map(r => r.dataset.ruleId)") == [acme["id"]]
        assert browser.execute_script(f"return {EVENTS}.map(r => r.dataset.eventId)") == [event["id"]]
        wait_for(browser, f"{GROUPS}.length === 1", message="acme's open alert")
        assert zeta["id"] not in browser.page_source
        assert console_errors(browser) == []
    finally:
        use_key(browser, srv, None)


@pytest.mark.parametrize("width", WIDTHS)
def test_the_overview_groups_open_alerts_by_asset_worst_first_in_pages(browser, live_server, alerting, width):
    srv = live_server
    made = []
    for i in range(10):  # twelve assets with open alerts: two pages of ten
        body = rotor_asset(alerting["turbine"], f"spare rotor {i:02d}")
        body["particle_budget"] = 400
        made.append(srv.post("/v1/assets", body)["id"])
        post_readings(srv, made[-1], READINGS[: 2 + i % 3])
    try:
        open_alerts = srv.request("GET", "/v1/alerts")[1]["items"]
        with_alerts = {a["asset"] for a in open_alerts}
        assert len(with_alerts) == 12
        order = [i["asset_id"] for i in srv.request("GET", "/v1/assets/summary")[1]["items"]
                 if i["asset_id"] in with_alerts]
        names = {i["asset_id"]: i["name"] for i in srv.request("GET", "/v1/assets/summary")[1]["items"]}
        _window(browser, width)
        load(browser, srv.url + "/ui/")
        groups = "[...document.querySelectorAll('#alerts .alert-group')]"
        wait_for(browser, f"{groups}.length === 10", message="the first page of open alerts")
        assert browser.execute_script(f"return {groups}.map(g => g.dataset.assetId)") == order[:10]
        heads = browser.execute_script(f"return {groups}.map(g => g.querySelector('h3 a').textContent)")
        assert heads == [names[a] for a in order[:10]]
        assert not UUID.search(browser.execute_script("return document.getElementById('alerts').textContent"))
        count = browser.execute_script(
            "return document.querySelector('#alerts [data-slot=\"alerts-count\"]').textContent")
        assert count == f"{len(open_alerts)} open alerts on 12 assets"
        assert browser.execute_script(
            "return document.querySelector('#alerts [data-slot=\"alerts-pager\"] [aria-current]').textContent") == "1"
        browser.execute_script("document.querySelector('#alerts button[data-page=\"1\"]').click()")
        wait_for(browser, f"{groups}.length === 2 && {groups}[0].dataset.assetId === {order[10]!r}",
                 message="the second page")
        assert browser.execute_script(f"return {groups}.map(g => g.dataset.assetId)") == order[10:]
        wait_for(browser, f"document.activeElement.closest('.alert-group')?.dataset.assetId === {order[10]!r}",
                 message="the focus on the page's first asset")
        assert_fits(browser, width)
        assert console_errors(browser) == []
    finally:
        load(browser, f"{srv.url}/ui/static/favicon.svg")
        for aid in made:
            assert srv.request("DELETE", f"/v1/assets/{aid}")[0] == 204
