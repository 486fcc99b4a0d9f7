"""The real parts of the bridge's tests: a broker (the one .ci/run starts, else one of our own when
mosquitto is installed, else the tests skip and say why) and a live service for the module."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.bridge.live import MOSQUITTO_ENV, MQTT_URL_ENV, Mosquitto, mosquitto_binary
from tests.processes import LiveServer

NO_BROKER = (f"no MQTT broker: set {MQTT_URL_ENV} to one, or install mosquitto "
             "(apt-get install mosquitto; .ci/run starts one)")
NO_MOSQUITTO = (f"this test stops and starts its own broker and needs the mosquitto binary "
                f"(apt-get install mosquitto, or {MOSQUITTO_ENV}=/path/to/mosquitto)")


@pytest.fixture(scope="session")
def mqtt_url(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    import os

    given = os.environ.get(MQTT_URL_ENV)
    if given:
        yield given
        return
    binary = mosquitto_binary()
    if binary is None:
        pytest.skip(NO_BROKER)
    broker = Mosquitto(binary, tmp_path_factory.mktemp("mosquitto")).start()
    try:
        yield broker.url
    finally:
        broker.stop()


@pytest.fixture
def own_broker(tmp_path: Path) -> Iterator[Mosquitto]:
    binary = mosquitto_binary()
    if binary is None:
        pytest.skip(NO_MOSQUITTO)
    broker = Mosquitto(binary, tmp_path / "mosquitto").start()
    try:
        yield broker
    finally:
        broker.stop()


@pytest.fixture(scope="module")
def service(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    server = LiveServer(tmp_path_factory.mktemp("service")).start()
    try:
        yield server
    finally:
        server.stop()


@pytest.fixture
def up(service: LiveServer) -> LiveServer:
    """The module's service, started again if a test before left it stopped."""
    if service.proc is None or service.proc.poll() is not None:
        service.start()
    return service
