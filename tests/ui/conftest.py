"""A live server and a headless Chromium for the browser tests.

Chromium and its driver come from Debian's packages (``chromium``, ``chromium-driver``);
selenium is pointed at them, so nothing is downloaded. When either is missing or the
browser cannot start, the browser tests are skipped with the reason.
"""

from __future__ import annotations

import http.client
import json
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from app.db.migrations import upgrade_to_head
from bench.dashboard import CHROMIUM_FLAGS, WINDOW, find_chromium
from tests.helpers import free_port
from tests.processes import stop_process_group

REPO = Path(__file__).resolve().parents[2]
SCREENSHOTS = REPO / "var" / "screenshots"


class LiveServer:
    """``uvicorn app.main:app`` on a loopback port with a temporary SQLite database."""

    def __init__(self, tmp: Path, keys: str | None = None, env: dict[str, str] | None = None) -> None:
        url = f"sqlite:///{tmp / 'ui.db'}"
        upgrade_to_head(url)
        self.port = free_port()
        self.log = tmp / "server.log"
        env = {**os.environ, **(env or {}), "DATABASE_URL": url, "LOG_LEVEL": "WARNING"}
        env.pop("PHM_API_KEYS", None)
        if keys:
            env["PHM_API_KEYS"] = keys
        with self.log.open("ab") as out:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", "uvicorn", "app.main:app", "--host", "127.0.0.1", "--port", str(self.port),
                 "--log-level", "warning", "--no-access-log", "--timeout-graceful-shutdown", "2"],
                cwd=REPO, env=env, stdout=out, stderr=subprocess.STDOUT, start_new_session=True)
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            try:
                if self.request("GET", "/healthz")[0] == 200:
                    return
            except OSError:
                pass
            if self.proc.poll() is not None:
                break
            time.sleep(0.1)
        raise RuntimeError(f"the server did not start: {self.log.read_text()[-2000:]}")

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def request(self, method: str, path: str, body: Any = None, key: str | None = None) -> tuple[int, Any]:
        conn = http.client.HTTPConnection("127.0.0.1", self.port, timeout=60)
        headers = {"Content-Type": "application/json"}
        if key:
            headers["X-API-Key"] = key
        conn.request(method, path, None if body is None else json.dumps(body), headers)
        r = conn.getresponse()
        data = r.read()
        conn.close()
        try:
            return r.status, json.loads(data) if data else None
        except ValueError:
            return r.status, data.decode()

    def post(self, path: str, body: Any, key: str | None = None) -> Any:
        status, data = self.request("POST", path, body, key)
        assert status in (200, 201), (status, data)
        return data

    def stop(self) -> None:
        stop_process_group(self.proc, grace_s=10)


@pytest.fixture(scope="module")
def live_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    srv = LiveServer(tmp_path_factory.mktemp("ui-open"))
    try:
        yield srv
    finally:
        srv.stop()


@pytest.fixture(scope="module")
def keyed_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    srv = LiveServer(tmp_path_factory.mktemp("ui-keys"), keys="acme:k-acme,zeta:k-zeta")
    try:
        yield srv
    finally:
        srv.stop()


def _chromium() -> tuple[str, str]:
    found = find_chromium()
    if isinstance(found, str):
        pytest.skip(found)
    return found


@pytest.fixture(scope="module")
def browser(live_server: LiveServer, keyed_server: LiveServer) -> Iterator[Any]:
    """A headless Chromium driven by selenium; started after (so stopped before) the servers."""
    try:
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service
    except ImportError:
        pytest.skip("selenium is not installed (it is in the dev extra)")
    binary, driver_path = _chromium()
    options = webdriver.ChromeOptions()
    options.binary_location = binary
    for flag in [*CHROMIUM_FLAGS, WINDOW]:
        options.add_argument(flag)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    try:
        driver = webdriver.Chrome(options=options, service=Service(executable_path=driver_path))
    except Exception as exc:  # noqa: BLE001 - any failure to start means: skip, and say why
        pytest.skip(f"headless Chromium could not be started: {str(exc).splitlines()[0]}")
    driver.set_page_load_timeout(30)
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    try:
        yield driver
    finally:
        driver.quit()


def screenshot(driver: Any, name: str, full: bool = True) -> Path:
    """Save the page as ``var/screenshots/<name>.png`` (the whole page height when ``full``)."""
    path = SCREENSHOTS / f"{name}.png"
    if full:
        height = driver.execute_script("return Math.max(document.body.scrollHeight, 700)")
        driver.set_window_size(1280, min(int(height) + 40, 6000))
    driver.save_screenshot(str(path))
    driver.set_window_size(1280, 1000)
    return path


def console_errors(driver: Any) -> list[dict[str, Any]]:
    """The browser console's errors since the last call (favicon misses aside)."""
    return [entry for entry in driver.get_log("browser")
            if entry.get("level") == "SEVERE" and "favicon" not in entry.get("message", "")]
