"""Real parts for the bridge's tests: a throw-away mosquitto on loopback, the bridge as a process
of its own (``python -m app.cli bridge``), a publisher that rides out a broker restart, and a
listener on the dead-letter topic. The service is tests/processes.py's ``LiveServer``."""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import httpx
import paho.mqtt.client as paho
from paho.mqtt.enums import CallbackAPIVersion
from prometheus_client.parser import text_string_to_metric_families

from tests.helpers import free_port
from tests.processes import REPO

#: a broker for the tests that only need one (.ci/run starts it): mqtt://127.0.0.1:PORT
MQTT_URL_ENV = "RESONANCE_TEST_MQTT_URL"
#: the mosquitto binary, for the tests that stop and start their own broker
MOSQUITTO_ENV = "RESONANCE_TEST_MOSQUITTO"


def mosquitto_binary() -> str | None:
    given = os.environ.get(MOSQUITTO_ENV)
    if given:
        return given if os.access(given, os.X_OK) else None
    found = shutil.which("mosquitto")
    if found:
        return found
    for place in ("/usr/sbin/mosquitto", "/usr/local/sbin/mosquitto"):
        if os.access(place, os.X_OK):
            return place
    return None


def wait_until(check: Callable[[], Any], timeout: float, what: str, every: float = 0.05) -> Any:
    """``check()`` once it is truthy (its value), or an AssertionError naming ``what``."""
    deadline = time.monotonic() + timeout
    while True:
        got = check()
        if got:
            return got
        if time.monotonic() > deadline:
            raise AssertionError(f"{what}: not within {timeout} s (last: {got!r})")
        time.sleep(every)


def _port_open(host: str, port: int) -> bool:
    try:
        with socket.create_connection((host, port), timeout=0.2):
            return True
    except OSError:
        return False


class Mosquitto:
    """A mosquitto on a loopback port with its persistence in ``tmp`` (a stop saves the sessions and
    queued messages, a start reads them back), as a broker restart does."""

    def __init__(self, binary: str, tmp: Path) -> None:
        self.binary, self.tmp = binary, tmp
        tmp.mkdir(parents=True, exist_ok=True)
        self.port = free_port()
        self.conf = tmp / "mosquitto.conf"
        lines = [f"listener {self.port} 127.0.0.1", "allow_anonymous true", "persistence true",
                 f"persistence_location {tmp}/", "max_queued_messages 100000", f"log_dest file {tmp / 'mosquitto.log'}",
                 "log_type error", "log_type warning", "log_type notice"]
        if os.geteuid() == 0:
            lines.append("user root")  # else it drops to the mosquitto user, who cannot write here
        self.conf.write_text("\n".join(lines) + "\n")
        self.proc: subprocess.Popen[bytes] | None = None

    @property
    def url(self) -> str:
        return f"mqtt://127.0.0.1:{self.port}"

    def start(self) -> Mosquitto:
        self.proc = subprocess.Popen([self.binary, "-c", str(self.conf)], stdout=subprocess.DEVNULL,
                                     stderr=(self.tmp / "stderr.log").open("ab"))
        wait_until(lambda: _port_open("127.0.0.1", self.port) or self.proc.poll() is not None, 10, "mosquitto starts")
        if self.proc.poll() is not None:
            raise RuntimeError(f"mosquitto exited: {(self.tmp / 'stderr.log').read_text()[-2000:]}")
        return self

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=10)

    def restart(self) -> None:
        self.stop()
        self.start()


def broker_address(url: str) -> tuple[str, int]:
    parts = urlsplit(url)
    return parts.hostname or "127.0.0.1", parts.port or 1883


class Publisher:
    """A plant's gateway: QoS 1 publishes, one at a time, each waited for until the broker has it
    (paho sends what is not acknowledged again after a reconnect, so a broker restart only delays)."""

    def __init__(self, url: str, client_id: str) -> None:
        host, port = broker_address(url)
        self._acked: set[int] = set()
        self._cond = threading.Condition()
        self.client = paho.Client(CallbackAPIVersion.VERSION2, client_id=client_id)
        self.client.reconnect_delay_set(0.1, 0.5)
        self.client.on_publish = self._on_publish
        self.client.connect_async(host, port, keepalive=10)
        self.client.loop_start()

    def _on_publish(self, client: Any, userdata: Any, mid: int, reason: Any, properties: Any) -> None:
        with self._cond:
            self._acked.add(mid)
            self._cond.notify_all()

    def publish(self, topic: str, payload: bytes | str, timeout: float = 30.0, retain: bool = False) -> None:
        info = self.client.publish(topic, payload, qos=1, retain=retain)
        with self._cond:
            if not self._cond.wait_for(lambda: info.mid in self._acked, timeout):
                raise AssertionError(f"the broker did not take a message to {topic} within {timeout} s")
            self._acked.discard(info.mid)

    def close(self) -> None:
        self.client.disconnect()
        self.client.loop_stop()


class Listener:
    """A subscriber that keeps every message of ``topic`` (JSON)."""

    def __init__(self, url: str, topic: str, client_id: str) -> None:
        host, port = broker_address(url)
        self.messages: list[dict[str, Any]] = []
        self._subscribed = threading.Event()
        self.client = paho.Client(CallbackAPIVersion.VERSION2, client_id=client_id)
        self.client.on_connect = lambda c, u, f, r, p: c.subscribe(topic, qos=1)
        self.client.on_subscribe = lambda c, u, m, r, p: self._subscribed.set()
        self.client.on_message = lambda c, u, msg: self.messages.append(json.loads(msg.payload))
        self.client.connect(host, port, keepalive=10)
        self.client.loop_start()
        if not self._subscribed.wait(10):
            raise RuntimeError(f"could not subscribe to {topic}")

    def close(self) -> None:
        self.client.disconnect()
        self.client.loop_stop()


class BridgeProcess:
    """``python -m app.cli bridge MAPPING``, its JSON log lines in ``log``."""

    def __init__(self, mapping: Path, log: Path, ops_port: int) -> None:
        self.mapping, self.log, self.ops_port = mapping, log, ops_port
        self.proc: subprocess.Popen[bytes] | None = None
        self.env = {**os.environ, "LOG_LEVEL": "INFO"}

    def start(self) -> BridgeProcess:
        with self.log.open("ab") as out:
            self.proc = subprocess.Popen([sys.executable, "-m", "app.cli", "bridge", str(self.mapping)], cwd=REPO,
                                         env=self.env, stdout=out, stderr=subprocess.STDOUT)
        return self

    def ops(self, path: str) -> httpx.Response:
        return httpx.get(f"http://127.0.0.1:{self.ops_port}{path}", timeout=2.0)

    def _ready(self) -> bool:
        if self.proc is not None and self.proc.poll() is not None:
            raise RuntimeError(f"the bridge exited ({self.proc.returncode}): {self.log.read_text()[-3000:]}")
        try:
            return self.ops("/readyz").status_code == 200
        except httpx.TransportError:
            return False

    def wait_ready(self, timeout: float = 30.0) -> None:
        wait_until(self._ready, timeout, "the bridge is ready")

    def metrics(self) -> dict[tuple[str, tuple[tuple[str, str], ...]], float]:
        """Every sample of /metrics: (name, labels) -> value."""
        out = {}
        for family in text_string_to_metric_families(self.ops("/metrics").text):
            for sample in family.samples:
                out[(sample.name, tuple(sorted(sample.labels.items())))] = sample.value
        return out

    def metric(self, name: str, **labels: str) -> float:
        return self.metrics().get((name, tuple(sorted(labels.items()))), 0.0)

    def kill(self) -> None:
        """SIGKILL: the bridge dies at once, wherever it is."""
        assert self.proc is not None
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait(timeout=10)

    def stop(self) -> int | None:
        if self.proc is None:
            return None
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=10)
        return self.proc.returncode


def mapping_text(*, broker: str, service: str, asset: str, client_id: str, queue: Path, ops_port: int,
                 topic: str, dead_letter: str = "resonance/dead-letter", limit: int = 10_000, protocol: str = "3.1.1",
                 extra_source: str = "") -> str:
    """A mapping with one crack source: ``{"ts": …, "n": cycles, "crack_mm": mm}`` payloads."""
    return f"""\
[broker]
url = "{broker}"
client_id = "{client_id}"
protocol = "{protocol}"
reconnect_min_s = 0.2
reconnect_max_s = 1.0

[service]
url = "{service}"
timeout_s = 10
retry_max_s = 0.5

[queue]
path = "{queue}"
limit = {limit}

[dead_letter]
topic = "{dead_letter}"

[http]
listen = "127.0.0.1:{ops_port}"

[[sources]]
name = "crack"
topic = "{topic}"
asset = "{asset}"
component = "{{part}}"
components = ["c1"]
value = "crack_mm"
unit = "mm"
sigma = "sigma_mm"
cycles = "n"
timestamp = "ts"
{extra_source}"""


class Recorder:
    """A subscriber that keeps every message of ``topic`` (a filter) as it came: topic, payload and
    the retain flag (a retained message sent at subscription has it set)."""

    def __init__(self, url: str, topic: str, client_id: str) -> None:
        host, port = broker_address(url)
        self.received: list[tuple[str, bytes, bool]] = []
        self._lock = threading.Lock()
        self._subscribed = threading.Event()
        self.client = paho.Client(CallbackAPIVersion.VERSION2, client_id=client_id)
        self.client.on_connect = lambda c, u, f, r, p: c.subscribe(topic, qos=1)
        self.client.on_subscribe = lambda c, u, m, r, p: self._subscribed.set()
        self.client.on_message = self._on_message
        self.client.connect(host, port, keepalive=10)
        self.client.loop_start()
        if not self._subscribed.wait(10):
            raise RuntimeError(f"could not subscribe to {topic}")

    def _on_message(self, client: Any, userdata: Any, msg: Any) -> None:
        with self._lock:
            self.received.append((msg.topic, bytes(msg.payload), bool(msg.retain)))

    def messages(self) -> list[tuple[str, dict[str, Any], bool]]:
        """The messages so far, their payloads read as JSON."""
        with self._lock:
            return [(t, json.loads(p), r) for t, p, r in self.received]

    def close(self) -> None:
        self.client.disconnect()
        self.client.loop_stop()
