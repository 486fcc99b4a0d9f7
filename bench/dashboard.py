"""Dashboard page loads: the three pages a user opens, timed in a real browser.

A service process as ``make run`` starts it (:class:`bench.service.Server`) holds the steam-turbine
example and 20 assets on its rotor unit, each with a few readings, as a plant's first screen
would. Headless Chromium (Debian's ``chromium`` with ``chromedriver``, driven by selenium, as the
browser tests drive it) loads each page until what the user came for is drawn:

* the fleet overview ``/ui/`` until its table has all 20 rows;
* the system page ``/ui/systems/{id}`` until the coupling graph is drawn;
* an asset page ``/ui/assets/{id}`` until the reliability chart is drawn.

Each page is loaded ``REPEATS`` times, in turn with the others; the table gives the median and the
slowest load (wall clock from the navigation to the condition). The plant then grows to
``BIG_FLEET`` (500) assets and the service is started again on the same database, so that nothing of
them is in its memory: the overview's first load then computes every asset's figures from its stored
snapshot (the cold load) and stores them, the later ones find them kept (GET /v1/assets/summary,
docs/ui.md); the service is started once more and its first load reads the stored figures (the load
after a restart); each until its first 50 rows are drawn, and the summary request alone, first and
kept, in a fourth process.
Each page is saved at 1400 and 400 px (``img/ui-<page>-<width>.png``, shown in docs/ui.md); before the
screenshots (after the timed loads) the plant gets alert rules at its median figures and two webhooks,
one answering and one refusing, so that the alerts page (``/ui/alerts``) shows open alerts, rules, the
event feed and deliveries of each status. Without Chromium or selenium the section says so and
measures nothing.
"""

from __future__ import annotations

import json
import shutil
import statistics
import tempfile
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

import httpx

from bench.common import OUTPUT, REPO, Section, new_component, plate_model, simulate_path, table
from bench.service import Server

ASSETS = 20
#: the large plant of the overview's second measurement, and the rows it waits for
BIG_FLEET = 500
FIRST_ROWS = 50
REPEATS = 5
QUICK_REPEATS = 2
BIG = f"fleet overview, {BIG_FLEET} assets"
#: the overview's first load in a restarted process, the figures read from where the one before stored them
RESTARTED = f"{BIG}, first load after a restart"
#: Targets (seconds) for the page loads on the bench machine; reported, never asserted by the tests.
TARGETS = {"fleet overview": 3.0, "system": 2.0, "asset": 2.0, f"{BIG}, first load": 1.5, RESTARTED: 1.5,
           f"{BIG}, figures kept": 1.5, f"GET /v1/assets/summary, {BIG_FLEET} assets, first": 1.5,
           f"GET /v1/assets/summary, {BIG_FLEET} assets, kept": 1.5}
#: the run-to-failure test records the screenshots' plant holds (hidden on the overview unless shown)
TEST_RECORDS = 2
#: the screen widths each page is saved at, for docs/ui.md
SCREEN_WIDTHS = (1400, 400)
#: the service's settings for the screenshots' webhooks: loopback allowed, retries given up within seconds
ALERT_ENV = {"WEBHOOK_ALLOWED_HOSTS": "127.0.0.1", "WEBHOOK_RETRY_BASE_S": "0.2",
             "WEBHOOK_RETRY_MAX_DELAY_S": "0.5", "WEBHOOK_RETRY_FOR_S": "2"}
#: the alerts page is drawn: its feed and a webhook's deliveries listed
ALERTS_READY = ("document.querySelector('#events-table tr[data-event-id]') && "
                "document.querySelector('section.webhook tr[data-delivery-id]') && "
                "!document.querySelector('#open-alerts [data-slot=\"current\"]')?.textContent.includes('…')")
#: Debian's headless Chromium as the bench and the browser tests (tests/ui) start it.
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--no-first-run"]
WINDOW = "--window-size=1280,1000"


def plant_asset(system_id: str, name: str) -> dict[str, Any]:
    """An asset on the turbine's rotor unit (f4): the bench's plate crack, ``coupling_aware``."""
    model = plate_model()
    return {"name": name, "system_id": system_id, "particle_budget": 2000, "seed": 11,
            "components": [{"id": "rotor", "unit_id": "f4", "model": model,
                            "estimator": new_component(model, {"method": "coupling_aware"})}]}


def seed_plant(client: httpx.Client, assets: int = ASSETS) -> tuple[str, str]:
    """The turbine system and ``assets`` assets with 2–5 readings each; (system id, first asset id)."""
    definition = json.loads((REPO / "examples" / "steam_turbine.json").read_text(encoding="utf-8"))
    r = client.post("/v1/systems", json=definition)
    r.raise_for_status()
    system = r.json()["id"]
    return system, add_assets(client, system, 0, assets)


def add_assets(client: httpx.Client, system: str, start: int, stop: int) -> str:
    """Assets ``start`` to ``stop`` − 1 of the plant, 2–5 readings each; the first one's id."""
    path = simulate_path(0)
    first = None
    for i in range(start, stop):
        r = client.post("/v1/assets", json=plant_asset(system, f"rotor {i:03d}" if stop > 100 else f"rotor {i:02d}"))
        r.raise_for_status()
        aid = r.json()["id"]
        first = first or aid
        readings = [{"component": "rotor", "cycles": float(c), "value": float(y)}
                    for c, y in list(zip(path.cycles, path.measured, strict=True))[: 2 + i % 4]]
        client.post(f"/v1/assets/{aid}/measurements", json={"measurements": readings}).raise_for_status()
    return str(first)


class _Receiver(BaseHTTPRequestHandler):
    """A webhook receiver on loopback: ``/hook`` answers 204, anything else 503."""

    def do_POST(self) -> None:  # noqa: N802 - http.server's name
        self.rfile.read(int(self.headers.get("Content-Length") or 0))
        self.send_response(204 if self.path == "/hook" else 503)
        self.send_header("Content-Length", "0")
        self.end_headers()

    def log_message(self, *args: Any) -> None:
        pass


def seed_alerts(client: httpx.Client) -> tuple[ThreadingHTTPServer, list[str], list[str]]:
    """Rules at the plant's median crack and RUL 5 % quantile (about half its assets past each) and
    one on forced readings; a webhook that answers and one that refuses; then each asset's next reading
    of the plant's path, which the rules decide on (a rule decides from the next reading on). (The
    receiver, the rules' ids, the webhooks' ids), for :func:`clear_alerts`."""
    receiver = ThreadingHTTPServer(("127.0.0.1", 0), _Receiver)
    threading.Thread(target=receiver.serve_forever, daemon=True).start()
    items = client.get("/v1/assets/summary", params={"limit": 1000, "exclude_label": "test-record"}
                       ).raise_for_status().json()["items"]  # the assets in service
    cracks = sorted(c["crack_m"] for i in items for c in i["components"] if c["inspected"])
    lives = sorted(i["rul_q05_cycles"] for i in items if i["rul_q05_cycles"] is not None)
    rules = [{"condition": {"crack_mean_m": {"at_least": round(statistics.median(cracks), 4)}}},
             {"condition": {"rul_quantile": {"q": 0.05, "at_most": float(f"{statistics.median(lives):.2g}")}}},
             {"component": "rotor", "condition": {"engine_event": "forced"}}]
    made = [client.post("/v1/alert-rules", json=rule).raise_for_status().json()["id"] for rule in rules]
    port = receiver.server_address[1]
    hooks = [client.post("/v1/webhooks", json={"url": f"http://127.0.0.1:{port}/{path}", "secret": "bench-secret-0123",
                                                "events": ["raised", "cleared"]}).raise_for_status().json()["id"]
             for path in ("hook", "refused")]
    path = simulate_path(0)
    for item in items:  # each asset's next reading of the plant's path
        state = client.get(f"/v1/assets/{item['asset_id']}/state").json()
        seen = max(c["as_of_cycles"] or 0.0 for c in state["components"])
        nxt = next(((c, y) for c, y in zip(path.cycles, path.measured, strict=True) if c > seen), None)
        if nxt is not None:
            client.post(f"/v1/assets/{item['asset_id']}/measurements", json={"measurements": [
                {"component": "rotor", "cycles": float(nxt[0]), "value": float(nxt[1])}]}).raise_for_status()
    deadline = time.monotonic() + 30  # until the refused deliveries have given up
    while time.monotonic() < deadline:
        pending = [d for h in hooks for d in client.get(f"/v1/webhooks/{h}/deliveries").json()["items"]
                   if d["status"] == "pending"]
        if not pending:
            break
        time.sleep(0.3)
    return receiver, made, hooks


def clear_alerts(client: httpx.Client, seeded: tuple[ThreadingHTTPServer, list[str], list[str]]) -> None:
    """The webhooks, then the rules of :func:`seed_alerts` deleted and its receiver shut down, so the
    500-asset plant is measured as before (no rule evaluated, nothing delivered)."""
    receiver, rules, hooks = seeded
    for h in hooks:
        client.delete(f"/v1/webhooks/{h}").raise_for_status()
    for r in rules:
        client.delete(f"/v1/alert-rules/{r}").raise_for_status()
    receiver.shutdown()
    receiver.server_close()


def find_chromium() -> tuple[str, str] | str:
    """(browser, driver) paths, or why there are none."""
    binary = shutil.which("chromium") or shutil.which("chromium-browser")
    driver = shutil.which("chromedriver") or (
        "/usr/bin/chromedriver" if Path("/usr/bin/chromedriver").exists() else None)
    if not binary or not driver:
        return "Chromium or chromedriver is not installed (Debian: apt-get install chromium chromium-driver)"
    return binary, driver


def _browser() -> Any:
    """A headless Chromium under selenium, or the reason (a string) it could not be started."""
    try:
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service
    except ImportError:
        return "selenium is not installed (it is in the dev extra)"
    found = find_chromium()
    if isinstance(found, str):
        return found
    options = webdriver.ChromeOptions()
    options.binary_location = found[0]
    for flag in [*CHROMIUM_FLAGS, WINDOW]:
        options.add_argument(flag)
    try:
        driver = webdriver.Chrome(options=options, service=Service(executable_path=found[1]))
    except Exception as exc:  # noqa: BLE001 - any failure to start is reported, not raised
        return f"headless Chromium could not be started: {str(exc).splitlines()[0]}"
    driver.set_page_load_timeout(30)
    return driver


def timed_load(driver: Any, url: str, ready_js: str, timeout: float = 30.0) -> float:
    """Seconds from navigating to ``url`` until ``ready_js`` (a JS expression) is true."""
    start = time.monotonic()
    driver.get(url)
    while not driver.execute_script(f"return !!({ready_js});"):
        if time.monotonic() - start > timeout:
            raise TimeoutError(f"{url}: {ready_js} not true after {timeout:.0f} s")
        time.sleep(0.01)
    return time.monotonic() - start


def overview_rows(n: int, exactly: bool = True) -> str:
    """The condition that the overview has drawn ``n`` rows (at least ``n`` unless ``exactly``)."""
    return f"document.querySelectorAll('#fleet-table tbody tr[data-asset-id]').length {'===' if exactly else '>='} {n}"


def pages(base: str, system: str, asset: str, assets: int = ASSETS) -> dict[str, tuple[str, str]]:
    """Page name → (URL, the condition that says it is drawn)."""
    return {
        "fleet overview": (f"{base}/ui/", overview_rows(assets)),
        "system": (f"{base}/ui/systems/{system}", "document.querySelector('svg.fram [data-unit-id]')"),
        "asset": (f"{base}/ui/assets/{asset}", "document.querySelector('[data-chart=\"reliability\"]')"),
    }


def save_screens(driver: Any, targets: dict[str, tuple[str, str]]) -> list[str]:
    """Each page at each of :data:`SCREEN_WIDTHS` as ``<output>/img/ui-<page>-<width>.png`` (its whole
    height, at most 3,000 px); the names written."""
    img = OUTPUT["dir"] / "img"
    img.mkdir(parents=True, exist_ok=True)
    names = []
    for page, (url, ready) in targets.items():
        slug = page.split()[-1] if page != "fleet overview" else "overview"
        for width in SCREEN_WIDTHS:
            driver.set_window_size(width, 1000)
            timed_load(driver, url, ready)
            time.sleep(0.3)  # the charts' last frame
            height = driver.execute_script("return Math.max(document.documentElement.scrollHeight, 700)")
            driver.set_window_size(width, min(int(height) + 40, 3000))
            driver.execute_script("window.scrollTo(0, 0)")
            name = f"ui-{slug}-{width}.png"
            driver.save_screenshot(str(img / name))
            names.append(name)
    driver.set_window_size(*(int(v) for v in WINDOW.split("=")[1].split(",")))
    return names


def big_overview(driver: Any, url: str, repeats: int) -> dict[str, list[float]]:
    """The overview of the plant grown to :data:`BIG_FLEET` assets in a fresh service process: the first
    load (every asset's figures computed, none stored yet) and ``repeats`` more (the figures kept); then,
    the service started again, its first load (the figures read from ``asset_figures``, where the first
    process stored them) and ``repeats`` more. Each until :data:`FIRST_ROWS` rows are drawn."""
    times: dict[str, list[float]] = {f"{BIG}, first load": [], f"{BIG}, figures kept": [], RESTARTED: []}
    ready = overview_rows(FIRST_ROWS, exactly=False)
    with Server(database_url=url) as srv:
        target = f"{srv.base}/ui/"
        times[f"{BIG}, first load"].append(timed_load(driver, target, ready))
        for _ in range(repeats):
            times[f"{BIG}, figures kept"].append(timed_load(driver, target, ready))
    with Server(database_url=url) as srv:  # the figures stored by the first process (it waits for that)
        target = f"{srv.base}/ui/"
        times[RESTARTED].append(timed_load(driver, target, ready))
        for _ in range(repeats):
            times[f"{BIG}, figures kept"].append(timed_load(driver, target, ready))
    return times


def big_summary(url: str, repeats: int) -> dict[str, list[float]]:
    """``GET /v1/assets/summary?limit=50`` alone in another fresh process: first (the figures read from
    ``asset_figures``, stored by the processes before), then kept."""
    first = f"GET /v1/assets/summary, {BIG_FLEET} assets, first"
    kept = f"GET /v1/assets/summary, {BIG_FLEET} assets, kept"
    times: dict[str, list[float]] = {first: [], kept: []}
    with Server(database_url=url) as srv, httpx.Client(base_url=srv.base, timeout=120) as client:
        for i in range(repeats + 1):
            t0 = time.monotonic()
            r = client.get("/v1/assets/summary", params={"limit": FIRST_ROWS})
            r.raise_for_status()
            times[first if i == 0 else kept].append(time.monotonic() - t0)
            assert r.json()["total"] == BIG_FLEET, r.json()["total"]
    return times


def summary_rows(times: dict[str, list[float]]) -> list[list]:
    """One row per page: median, slowest, target and whether the median is within it."""
    rows = []
    for name, ts in times.items():
        med = statistics.median(ts)
        rows.append([name, len(ts), f"{med:.2f}", f"{max(ts):.2f}", f"{TARGETS[name]:.1f}",
                     "yes" if med <= TARGETS[name] else "**no**"])
    return rows


def imported_copy(client: httpx.Client, system: str) -> str:
    """The system exported as a FRAM Model Visualiser file and imported back (``/export?format=xfmv``, then
    ``/v1/systems/import``): a new system whose units carry the file's drawing positions, so its page
    draws them where the file put them (``svg.fram[data-layout="file"]``); its id."""
    r = client.get(f"/v1/systems/{system}/export", params={"format": "xfmv"})
    r.raise_for_status()
    imported = client.post("/v1/systems/import", files={"file": ("steam-turbine.xfmv", r.content, "application/xml")})
    imported.raise_for_status()
    return str(imported.json()["id"])


def add_test_records(client: httpx.Client, system: str, n: int = TEST_RECORDS) -> list[str]:
    """``n`` run-to-failure test records on the rotor unit (label ``test-record``): each read along its own
    simulated path until a few readings before its crack reaches the critical length; their ids."""
    made = []
    for k in range(n):
        body = {**plant_asset(system, f"RTF coupon {k + 1}"), "labels": ["test-record"]}
        aid = client.post("/v1/assets", json=body).raise_for_status().json()["id"]
        path = simulate_path(100 + k)
        readings = [{"component": "rotor", "cycles": float(c), "value": float(y)}
                    for c, y in list(zip(path.cycles, path.measured, strict=True))[:-3]]
        client.post(f"/v1/assets/{aid}/measurements", json={"measurements": readings}).raise_for_status()
        made.append(aid)
    return made


def plant_screens(driver: Any, client: httpx.Client, base: str, targets: dict[str, tuple[str, str]]) -> list[str]:
    """The pages of ``targets`` (the overview with test records hidden, as it opens, and shown), the turbine
    as imported from a file (:func:`imported_copy`) and the alerts page saved (:func:`save_screens`), the
    plant given test records (:func:`add_test_records`), alert rules and webhooks (:func:`seed_alerts`) and
    rid of them after; the names written."""
    system = targets["system"][0].rsplit("/", 1)[1]
    copy = imported_copy(client, system)
    records = add_test_records(client, system)  # before the rules: they raise no alert
    seeded = seed_alerts(client)
    try:
        return save_screens(driver, {
            **targets,
            "overview-records": (f"{base}/ui/?records=shown", "document.querySelector('tr[data-test-record]')"),
            "system-file": (f"{base}/ui/systems/{copy}",
                            "document.querySelector('svg.fram[data-layout=\"file\"] [data-unit-id]')"),
            "alerts": (f"{base}/ui/alerts", ALERTS_READY)})
    finally:
        clear_alerts(client, seeded)
        for aid in records:
            client.delete(f"/v1/assets/{aid}").raise_for_status()
        client.delete(f"/v1/systems/{copy}").raise_for_status()


def screenshots_only() -> list[str]:
    """The screenshots of :func:`run` alone, of the same plant, without the timed loads (``python -m
    bench.dashboard --screenshots-only``); the names written under ``docs/img``."""
    driver = _browser()
    if isinstance(driver, str):
        raise SystemExit(f"no screenshots: {driver}")
    try:
        with (tempfile.TemporaryDirectory(prefix="resonance-bench-plant-") as tmp,
              Server(database_url=f"sqlite:///{tmp}/plant.db", env=ALERT_ENV) as srv,
              httpx.Client(base_url=srv.base, timeout=60) as client):
            system, asset = seed_plant(client)
            return plant_screens(driver, client, srv.base, pages(srv.base, system, asset))
    finally:
        driver.quit()


def run(quick: bool) -> Section:
    title = "Dashboard page loads"
    driver = _browser()
    if isinstance(driver, str):
        return Section(title, f"**Not measured**: {driver}.", [f"dashboard: ABSENT ({driver})"])
    repeats = QUICK_REPEATS if quick else REPEATS
    try:
        with tempfile.TemporaryDirectory(prefix="resonance-bench-plant-") as tmp:
            url = f"sqlite:///{tmp}/plant.db"
            with (Server(database_url=url, env=ALERT_ENV) as srv,
                  httpx.Client(base_url=srv.base, timeout=60) as client):
                system, asset = seed_plant(client)
                targets = pages(srv.base, system, asset)
                times: dict[str, list[float]] = {name: [] for name in targets}
                for _ in range(repeats):
                    for name, (page_url, ready) in targets.items():
                        times[name].append(timed_load(driver, page_url, ready))
                screens = plant_screens(driver, client, srv.base, targets)  # after the timed loads
                add_assets(client, system, ASSETS, BIG_FLEET)
            times.update(big_overview(driver, url, repeats))
            times.update(big_summary(url, repeats))
    finally:
        driver.quit()
    rows = summary_rows(times)
    body = "\n\n".join([
        f"The steam-turbine example and {ASSETS} assets on its rotor unit (2–5 readings each) in one "
        "service process (`python -m app.serve`, one worker, SQLite); headless Chromium loads each page "
        f"{repeats} times, in turn with the others, from the navigation until what the page is for is "
        "drawn (the fleet table's 20 rows, the coupling graph, the asset's reliability chart). Then the "
        f"plant grows to {BIG_FLEET} assets and the service is started again on its database, so that "
        f"none of them is in its memory: the overview's first load, until its first {FIRST_ROWS} rows are "
        "drawn, computes every asset's figures from its stored snapshot (and the readings after it) and "
        f"stores them; the {repeats} loads after it find them kept (they change with an asset's version "
        "only). The service is started again: its first load reads the stored figures (first load after a "
        f"restart), and {repeats} more find them kept. The summary request alone (`GET "
        f"/v1/assets/summary?limit={FIRST_ROWS}`), first (stored figures) and kept, is timed in a fourth "
        "process. Seconds:",
        table(["page", "loads", "median", "slowest", "target", "median within"], rows),
        "The pages as the bench left them (1400 and 400 px wide): " + ", ".join(f"`img/{n}`" for n in screens) + ".",
    ])
    summary = [f"dashboard {r[0]}: median {r[2]} s, slowest {r[3]} s (target {r[4]} s)" for r in rows]
    return Section(title, body, summary)


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(prog="python -m bench.dashboard",
                                 description="The dashboard section alone (python -m bench --only dashboard times it).")
    ap.add_argument("--screenshots-only", action="store_true", required=True,
                    help="save the pages' screenshots (docs/img/ui-*.png) without timing anything")
    ap.parse_args()
    for name in screenshots_only():
        print(f"docs/img/{name}")
