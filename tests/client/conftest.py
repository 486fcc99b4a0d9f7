"""One live service for the module's tests (each test makes its own assets)."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from app.client import ResonanceClient, RetryPolicy
from tests.processes import LiveServer


@pytest.fixture(scope="session")
def live(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    server = LiveServer(tmp_path_factory.mktemp("live")).start()
    try:
        yield server
    finally:
        server.stop()


@pytest.fixture
def client(live: LiveServer) -> Iterator[ResonanceClient]:
    with ResonanceClient(live.url, retry=RetryPolicy(retries=2, backoff_s=0.05)) as c:
        yield c
