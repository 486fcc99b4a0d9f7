"""What the browser tests share: the live servers they read, the headless Chromium they drive, and
the steps every test takes with it (load a page, wait for a script, set the tab's key, screenshots).

Chromium and its driver come from Debian's packages (``chromium``, ``chromium-driver``); selenium is
pointed at them, so nothing is downloaded. The dashboard bench (bench/dashboard.py) starts the same
browser with the same flags; the tests keep their own copy so that they import nothing of the bench.
"""

from __future__ import annotations

import shutil
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from tests.processes import REPO, LiveServer

SCREENSHOTS = REPO / "var" / "screenshots"
#: Debian's headless Chromium as the browser tests start it (bench/dashboard.py starts it alike).
CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--no-first-run"]
WINDOW = "--window-size=1280,1000"

#: Five readings of the rotor, 5,000 cycles apart.
READINGS = [(5000, 0.01279), (10000, 0.01304), (15000, 0.01337), (20000, 0.01366), (25000, 0.01398)]


def ui_server(tmp: Path, keys: str | None = None, env: Mapping[str, str] | None = None) -> LiveServer:
    """A started live server for the browser tests: ``ui.db``, and a 2 s graceful stop (open event
    streams would otherwise hold the stop up)."""
    return LiveServer(tmp, keys=keys, env=env, database="ui.db", options=("--timeout-graceful-shutdown", "2"),
                      grace_s=10).start()


def find_chromium() -> tuple[str, str] | str:
    """(browser, driver) paths, or why there are none."""
    binary = shutil.which("chromium") or shutil.which("chromium-browser")
    driver = shutil.which("chromedriver") or (
        "/usr/bin/chromedriver" if Path("/usr/bin/chromedriver").exists() else None)
    if not binary or not driver:
        return "Chromium or chromedriver is not installed (Debian: apt-get install chromium chromium-driver)"
    return binary, driver


def rotor_asset(system_id: str, name: str = "unit-3 HP rotor") -> dict[str, Any]:
    """An asset with one crack on the turbine's rotor unit (f4)."""
    return {
        "name": name, "system_id": system_id, "particle_budget": 2000, "seed": 11,
        "components": [{
            "id": "rotor", "unit_id": "f4", "estimator": {"method": "coupling_aware"},
            "model": {"geometry": {"type": "ct", "width_m": 0.05, "thickness_m": 0.0125},
                      "load": {"delta_p_n": 12000}, "stress_ratio": 0.1, "critical_crack_m": 0.035,
                      "prior": {"crack_m": {"mean": 0.0125, "sd": 0.0002},
                                "log10_c": {"mean": -11.3, "sd": 0.2}, "m": {"mean": 3.0, "sd": 0.1}},
                      "measurement_noise_m": 0.0002}}]}


def post_readings(srv: LiveServer, asset_id: str, readings, key: str | None = None) -> None:
    """Post ``(cycles, value)`` readings of the rotor."""
    srv.post(f"/v1/assets/{asset_id}/measurements",
             {"measurements": [{"component": "rotor", "cycles": c, "value": v} for c, v in readings]}, key)


def wait_for(driver, script: str, timeout: float = 20.0, message: str = "") -> Any:
    """Until the JavaScript expression ``script`` is truthy; its value."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = driver.execute_script(f"return ({script});")
        if value:
            return value
        time.sleep(0.1)
    raise AssertionError(f"timed out waiting for {message or script}")


def load(driver, url: str) -> None:
    """Open ``url`` and wait until the document is complete."""
    driver.get(url)
    wait_for(driver, "document.readyState === 'complete'")


def use_key(driver, server: LiveServer, key: str | None) -> None:
    """Set (or clear) the tab's API key from a script-free page of the server's origin.

    Setting it while a dashboard page is still fetching would send that page's
    remaining requests with the new tenant's key; the console errors they log
    (404s for the other tenant's assets) are drained here too.
    """
    load(driver, server.url + "/ui/static/favicon.svg")
    if key is None:
        driver.execute_script("sessionStorage.clear()")
    else:
        driver.execute_script("sessionStorage.setItem('resonance.apiKey', arguments[0])", key)
    console_errors(driver)


def screenshot(driver: Any, name: str, full: bool = True) -> Path:
    """Save the page as ``var/screenshots/<name>.png`` (the whole page height when ``full``)."""
    path = SCREENSHOTS / f"{name}.png"
    if full:
        height = driver.execute_script("return Math.max(document.body.scrollHeight, 700)")
        driver.set_window_size(1280, min(int(height) + 40, 6000))
    driver.save_screenshot(str(path))
    driver.set_window_size(1280, 1000)
    return path


def shot_at(driver, name: str, width: int) -> Any:
    """The whole page at ``width`` px as ``var/screenshots/<name>.png``; the window is 1280 × 1000 again after."""
    driver.set_window_size(width, 1000)
    height = driver.execute_script("return Math.max(document.documentElement.scrollHeight, 700)")
    driver.set_window_size(width, min(int(height) + 40, 6000))
    driver.execute_script("window.scrollTo(0, 0)")
    path = SCREENSHOTS / f"{name}.png"
    driver.save_screenshot(str(path))
    return path


def assert_fits(driver, width: int) -> None:
    """The page is no wider than the window (``width`` px, named in the failure)."""
    widths = driver.execute_script(
        "return [document.documentElement.scrollWidth, document.documentElement.clientWidth];")
    assert widths[0] <= widths[1], f"at {width} px the page is {widths[0]} px wide"


def console_errors(driver: Any) -> list[dict[str, Any]]:
    """The browser console's errors since the last call (favicon misses aside)."""
    return [entry for entry in driver.get_log("browser")
            if entry.get("level") == "SEVERE" and "favicon" not in entry.get("message", "")]
