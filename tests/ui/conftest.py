"""The browser tests' fixtures: two live servers (one open, one with two tenants' keys) and a headless
Chromium, which is skipped with the reason when it is missing or cannot start (tests/ui/browsing.py
holds the helpers the tests share)."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest

from tests.processes import LiveServer
from tests.ui.browsing import CHROMIUM_FLAGS, SCREENSHOTS, WINDOW, find_chromium, ui_server


@pytest.fixture(scope="module")
def live_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    srv = ui_server(tmp_path_factory.mktemp("ui-open"))
    try:
        yield srv
    finally:
        srv.stop()


@pytest.fixture(scope="module")
def keyed_server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    srv = ui_server(tmp_path_factory.mktemp("ui-keys"), keys="acme:k-acme,zeta:k-zeta")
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
