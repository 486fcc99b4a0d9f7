"""Bridge (issue 36, "Speed"): readings through mosquitto and ``resonance bridge`` into the service.

Everything runs as it does in a plant, on loopback: a throw-away mosquitto on a free port, the
service as bench/service.py starts it (``python -m app.serve``, one worker, a fresh migrated SQLite
database), and the bridge as its own process (``python -m app.cli bridge MAPPING.toml``) with one
JSON source per device (``{"ts": …, "n": cycles, "crack_mm": mm}`` payloads, mm converted to m by
the mapping). The publisher (paho-mqtt, QoS 1, in this process) sends the An–Choi–Kim plate's
readings, one asset per device.

* **Latency** is publish → stored in the service: the payload's ``ts`` is the wall clock
  (``time.time``) just before ``publish``; the service writes the measurement's ``received_at`` from
  the same machine clock when it inserts the row, in the transaction that stores it. Both are read
  from the service's database after the run: nothing polls during it. The bridge acknowledges a
  message to the broker earlier, once its reading is committed to the bridge's local queue; a
  reading is only safe in the service at ``received_at``, so that is the end point measured.
* **Throughput** is a burst: every reading of every device published as fast as the broker takes
  them, readings per second = readings / (last ``received_at`` − first publish).
* **Paced runs** give the latency and the CPU: the devices publish in turn at ``PACE`` readings per
  second in all (or half the burst rate if that is lower), so what is measured is the path of a
  reading at a steady pace, not a backlog. The bridge runs with its defaults: its linger (100 ms)
  lets the readings of one device that come within it share a request; readings of 8 devices in
  turn are each their asset's only one in the window, and go one per request.
* **CPU over direct HTTP**: the same readings (same values, same pacing, new assets of the same
  settings) posted one per request by one httpx client, as an integrator's own gateway would, with
  the ``id`` and ``timestamp`` the bridge would send. Measured: user + system CPU seconds from /proc
  of the bridge + the service over a paced run, against the service's alone over the direct run,
  and against the service's + the direct HTTP client's (this process's CPU during the direct run:
  the bridge is an HTTP client too, and a direct ingest needs one). The broker's CPU is shown apart
  (a plant runs one whatever feeds the service); the MQTT publisher stands for the plant's devices
  and is counted in neither.
"""

from __future__ import annotations

import json
import os
import shutil
import sqlite3
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

import httpx

from bench.common import REPO, Section, fmt, ms_stats, plate_model, simulate_path, table
from bench.processes import cpu_seconds, free_port
from bench.service import Server

#: the paced runs' rate, readings per second in all: a steady pace, far below the burst rate (a plant's
#: gauges read far less often); one device's readings come 50 ms apart, within the bridge's linger
PACE = 20.0
#: readings of each device whose latency is left out (the first post to an asset builds its filter)
WARMUP = 3
NO_MOSQUITTO = ("skipped: no mosquitto binary (apt-get install mosquitto, or RESONANCE_TEST_MOSQUITTO="
                "/path/to/mosquitto); the Bridge section needs a real broker")


def mosquitto_binary() -> str | None:
    """The mosquitto binary: $RESONANCE_TEST_MOSQUITTO, the PATH, or Debian's /usr/sbin (None: not installed)."""
    given = os.environ.get("RESONANCE_TEST_MOSQUITTO")
    if given:
        return given if os.access(given, os.X_OK) else None
    found = shutil.which("mosquitto")
    if found:
        return found
    for place in ("/usr/sbin/mosquitto", "/usr/local/sbin/mosquitto"):
        if os.access(place, os.X_OK):
            return place
    return None


class Broker:
    """A mosquitto on a free loopback port, its files in ``tmp``, stopped on exit."""

    def __init__(self, binary: str, tmp: Path) -> None:
        self.port = free_port()
        self.conf = tmp / "mosquitto.conf"
        lines = [f"listener {self.port} 127.0.0.1", "allow_anonymous true", "max_queued_messages 100000",
                 "max_inflight_messages 100", f"log_dest file {tmp / 'mosquitto.log'}", "log_type error"]
        if os.geteuid() == 0:
            lines.append("user root")  # else it drops to the mosquitto user, who cannot write here
        self.conf.write_text("\n".join(lines) + "\n")
        self.binary = binary
        self.proc: subprocess.Popen[bytes] | None = None

    def __enter__(self) -> Broker:
        import socket

        self.proc = subprocess.Popen([self.binary, "-c", str(self.conf)], stdout=subprocess.DEVNULL,
                                     stderr=subprocess.DEVNULL)
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and self.proc.poll() is None:
            try:
                with socket.create_connection(("127.0.0.1", self.port), timeout=0.2):
                    return self
            except OSError:
                time.sleep(0.05)
        self.__exit__()
        raise RuntimeError("mosquitto did not start within 10 s")

    def __exit__(self, *exc: object) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            self.proc.wait(timeout=10)


@dataclass
class Device:
    """One gauge: its asset, its topic and its readings (cycles, crack in mm)."""

    asset: str
    topic: str
    readings: list[tuple[float, float]]


def _readings(seed: int, count: int) -> list[tuple[float, float]]:
    path = simulate_path(seed, 0.001, step=5.0)
    pairs = list(zip(path.cycles, path.measured, strict=True))[:count]
    if len(pairs) < count:
        raise ValueError(f"the path of seed {seed} has {len(pairs)} readings, fewer than {count}")
    return [(float(c), round(float(y) * 1000.0, 5)) for c, y in pairs]


def _asset(client: httpx.Client, name: str, estimator: dict) -> str:
    body = {"name": name, "seed": 7, "components": [{"id": "c1", "model": plate_model(), "estimator": estimator}]}
    r = client.post("/v1/assets", json=body)
    r.raise_for_status()
    return r.json()["id"]


def _stamp(t: float) -> str:
    return datetime.fromtimestamp(t, timezone.utc).isoformat().replace("+00:00", "Z")


def mapping_toml(broker_port: int, service: str, devices: list[Device], queue: Path, ops_port: int) -> str:
    """The bridge's mapping: one JSON crack source per device."""
    head = f"""\
[broker]
url = "mqtt://127.0.0.1:{broker_port}"
client_id = "resonance-bench-bridge"

[service]
url = "{service}"

[queue]
path = "{queue}"

[dead_letter]
topic = "bench/dead-letter"

[http]
listen = "127.0.0.1:{ops_port}"
"""
    sources = [f"""
[[sources]]
name = "dev{k}"
topic = "{d.topic}"
asset = "{d.asset}"
component = "c1"
value = "crack_mm"
unit = "mm"
cycles = "n"
timestamp = "ts"
""" for k, d in enumerate(devices)]
    return head + "".join(sources)


class Bridge:
    """``python -m app.cli bridge MAPPING`` until exit; ready once its /readyz answers 200."""

    def __init__(self, mapping: Path, ops_port: int, log: Path) -> None:
        self.mapping, self.ops_port, self.log = mapping, ops_port, log
        self.proc: subprocess.Popen[bytes] | None = None

    def __enter__(self) -> Bridge:
        env = {**os.environ, "LOG_LEVEL": "WARNING"}
        with self.log.open("ab") as out:
            self.proc = subprocess.Popen([sys.executable, "-m", "app.cli", "bridge", str(self.mapping)], cwd=REPO,
                                         env=env, stdout=out, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"the bridge exited: {self.log.read_text()[-2000:]}")
            try:
                if httpx.get(f"http://127.0.0.1:{self.ops_port}/readyz", timeout=1).status_code == 200:
                    return self
            except httpx.HTTPError:
                pass
            time.sleep(0.1)
        self.__exit__()
        raise RuntimeError("the bridge was not ready within 60 s")

    def __exit__(self, *exc: object) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.proc.kill()


class Publisher:
    """One paho client publishing at QoS 1 (paho keeps up to 100 messages in flight)."""

    def __init__(self, port: int) -> None:
        import paho.mqtt.client as paho
        from paho.mqtt.enums import CallbackAPIVersion

        self.client = paho.Client(CallbackAPIVersion.VERSION2, client_id="resonance-bench-publisher")
        self.client.max_inflight_messages_set(100)
        self._connected = threading.Event()
        self.client.on_connect = lambda c, u, f, r, p: self._connected.set()
        self.client.connect("127.0.0.1", port, keepalive=30)
        self.client.loop_start()
        if not self._connected.wait(10):
            raise RuntimeError("the publisher could not connect to the broker")

    def send(self, topic: str, cycles: float, mm: float) -> float:
        """Publish one reading stamped with the time of its publish; returns that time."""
        t = time.time()
        self.client.publish(topic, json.dumps({"ts": _stamp(t), "n": cycles, "crack_mm": mm}), qos=1)
        return t

    def close(self) -> None:
        self.client.disconnect()
        self.client.loop_stop()


def _schedule(devices: list[Device], rate: float | None) -> list[tuple[float, int, int]]:
    """(offset in s, device, reading) in publish order: round robin at ``rate`` readings/s in all, or
    all at once (``None``)."""
    per = max(len(d.readings) for d in devices)
    order = [(k, i) for i in range(per) for k in range(len(devices)) if i < len(devices[k].readings)]
    return [(0.0 if rate is None else j / rate, k, i) for j, (k, i) in enumerate(order)]


def _stored(db: Path, assets: list[str]) -> list[tuple[str, float, float]]:
    """(asset, timestamp, received_at) of every stored measurement of ``assets``, as Unix seconds."""
    marks = ",".join("?" * len(assets))
    with sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=30) as conn:
        rows = conn.execute(f"SELECT asset_id, timestamp, received_at FROM measurements WHERE asset_id IN ({marks}) "
                            "ORDER BY seq", assets).fetchall()

    def unix(text: str) -> float:
        return datetime.fromisoformat(text).replace(tzinfo=timezone.utc).timestamp()

    return [(a, unix(ts), unix(rec)) for a, ts, rec in rows]


def _wait_stored(db: Path, assets: list[str], count: int, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    marks = ",".join("?" * len(assets))
    while True:
        with sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=30) as conn:
            got = conn.execute(f"SELECT count(*) FROM measurements WHERE asset_id IN ({marks})", assets).fetchone()[0]
        if got >= count:
            return
        if time.monotonic() > deadline:
            raise RuntimeError(f"{got} of {count} readings stored after {timeout:.0f} s")
        time.sleep(0.25)


def _latencies(rows: list[tuple[str, float, float]]) -> list[float]:
    seen: dict[str, int] = {}
    out = []
    for asset, sent, stored in rows:
        seen[asset] = seen.get(asset, 0) + 1
        if seen[asset] > WARMUP:
            out.append(stored - sent)
    return out


def _through_bridge(pub: Publisher, devices: list[Device], rate: float | None, db: Path,
                    pids: dict[str, int]) -> dict:
    """Publish ``devices``' readings on their schedule and wait until the service holds them all."""
    assets = [d.asset for d in devices]
    total = sum(len(d.readings) for d in devices)
    cpu0 = {k: cpu_seconds(p) for k, p in pids.items()}
    start = time.perf_counter()
    first = time.time()
    for offset, k, i in _schedule(devices, rate):
        wait = start + offset - time.perf_counter()
        if wait > 0:
            time.sleep(wait)
        pub.send(devices[k].topic, *devices[k].readings[i])
    _wait_stored(db, assets, total, timeout=60 + 2 * total)
    cpu = {k: cpu_seconds(p) - cpu0[k] for k, p in pids.items()}
    rows = _stored(db, assets)
    return {"rate": total / (max(r[2] for r in rows) - first), "lat": ms_stats(_latencies(rows)), "cpu": cpu,
            "n": total}


def _direct(client: httpx.Client, devices: list[Device], rate: float, db: Path, service_pid: int) -> dict:
    """The same readings posted one per request on the same schedule, as the bridge would post them."""
    from app.bridge.readings import reading_id

    assets = [d.asset for d in devices]
    total = sum(len(d.readings) for d in devices)
    cpu0, own0 = cpu_seconds(service_pid), time.process_time()
    start = time.perf_counter()
    for offset, k, i in _schedule(devices, rate):
        wait = start + offset - time.perf_counter()
        if wait > 0:
            time.sleep(wait)
        cycles, mm = devices[k].readings[i]
        stamp = datetime.fromtimestamp(time.time(), timezone.utc)
        body = {"component": "c1", "cycles": cycles, "value": mm / 1000.0, "timestamp": stamp.isoformat(),
                "id": reading_id(devices[k].topic, "c1", stamp)}
        client.post(f"/v1/assets/{devices[k].asset}/measurements", json={"measurements": [body]}).raise_for_status()
    client_cpu = time.process_time() - own0  # this process did nothing else meanwhile: the client's CPU
    _wait_stored(db, assets, total, timeout=60)
    cpu = cpu_seconds(service_pid) - cpu0
    rows = _stored(db, assets)
    return {"lat": ms_stats(_latencies(rows)), "cpu": cpu, "client_cpu": client_cpu, "n": total}


def _skipped(reason: str) -> Section:
    print(reason, flush=True)
    return Section("Bridge", f"*{reason}.*", [f"bridge: {reason}"], headline=[f"Bridge: {reason}"])


def run(quick: bool, per_device: dict[int, int] | None = None) -> Section:
    """The Bridge section: burst and paced runs for 1 and 8 devices, and the direct-HTTP twin of each paced run.

    ``per_device`` (devices → readings of each) replaces the sizes of ``quick`` (a smoke test's).
    """
    binary = mosquitto_binary()
    if binary is None:
        return _skipped(NO_MOSQUITTO)
    if per_device is None:
        per_device = {1: 40, 8: 10} if quick else {1: 400, 8: 100}
    if any(count < 1 or per <= WARMUP for count, per in per_device.items()):
        raise ValueError(f"every device count needs at least one device and more than {WARMUP} readings each")
    estimator: dict = {}  # as a new component gets it (the creation defaults)
    tmp = tempfile.TemporaryDirectory(prefix="resonance-bench-bridge-")
    root = Path(tmp.name)
    rows, cpu_rows, summary, headline = [], [], [], []
    try:
        with Broker(binary, root) as broker, Server() as srv, httpx.Client(base_url=srv.base, timeout=120) as client:
            db = Path(srv.url.removeprefix("sqlite:///"))
            plan: dict[int, dict[str, list[Device]]] = {}
            for count, per in per_device.items():
                plan[count] = {}
                for phase in ("burst", "paced", "direct"):
                    plan[count][phase] = [
                        Device(_asset(client, f"{phase}-{count}-{k}", estimator), f"bench/{phase}{count}/dev{k}/crack",
                               _readings(10 + k, per)) for k in range(count)]
            bridged = [d for p in plan.values() for ph in ("burst", "paced") for d in p[ph]]
            ops_port = free_port()
            mapping = root / "bridge.toml"
            mapping.write_text(mapping_toml(broker.port, srv.base, bridged, root / "queue.db", ops_port))
            with Bridge(mapping, ops_port, root / "bridge.log") as bridge:
                pub = Publisher(broker.port)
                try:
                    pids = {"bridge": bridge.proc.pid, "service": srv.proc.pid, "broker": broker.proc.pid}
                    for count in per_device:
                        burst = _through_bridge(pub, plan[count]["burst"], None, db, pids)
                        rate = min(PACE, burst["rate"] / 2)
                        paced = _through_bridge(pub, plan[count]["paced"], rate, db, pids)
                        direct = _direct(client, plan[count]["direct"], rate, db, srv.proc.pid)
                        devices = f"{count} device{'s' if count > 1 else ''}"
                        lat, dlat = paced["lat"], direct["lat"]
                        rows.append([devices, burst["n"], burst["rate"], rate, lat["median"], lat["p99"],
                                     dlat["median"], dlat["p99"]])
                        both = paced["cpu"]["bridge"] + paced["cpu"]["service"]
                        extra = both / direct["cpu"] - 1
                        extra_client = both / (direct["cpu"] + direct["client_cpu"]) - 1
                        cpu_rows.append([devices, paced["n"], 1e3 * paced["cpu"]["bridge"] / paced["n"],
                                         1e3 * paced["cpu"]["service"] / paced["n"],
                                         1e3 * direct["cpu"] / direct["n"], 1e3 * direct["client_cpu"] / direct["n"],
                                         f"{100 * extra:+.0f} %", f"{100 * extra_client:+.0f} %",
                                         1e3 * paced["cpu"]["broker"] / paced["n"]])
                        summary.append(f"bridge {count} device(s): {burst['rate']:.0f} readings/s burst; at "
                                       f"{rate:.0f}/s publish->stored p50 {fmt(lat['median'])} ms, p99 "
                                       f"{fmt(lat['p99'])} ms (direct HTTP p50 {fmt(dlat['median'])} ms); "
                                       f"CPU bridge+service vs service alone {100 * extra:+.0f} %, "
                                       f"vs service+HTTP client {100 * extra_client:+.0f} %")
                        headline.append(f"Bridge, {devices}: {burst['rate']:.0f} readings/s end to end; publish → "
                                        f"stored p50 {fmt(lat['median'])} ms, p99 {fmt(lat['p99'])} ms; the bridge "
                                        f"adds {100 * extra:+.0f} % CPU over direct HTTP ingest (goal ≤ +20 %; "
                                        f"{100 * extra_client:+.0f} % counting the direct client's CPU)")
                finally:
                    pub.close()
    finally:
        tmp.cleanup()
    body = "\n\n".join([
        "mosquitto, the service (`python -m app.serve`, one worker, SQLite) and `resonance bridge` as three "
        "processes on 127.0.0.1, the publisher (paho-mqtt, QoS 1) in the bench's process; one JSON crack "
        "source per device, one asset per device with the plate model and the estimator a new component "
        "gets (its creation defaults). **Latency** is publish → stored: from the wall clock just before the "
        "publish (carried in the payload as its `ts`) to the `received_at` the service writes into the "
        "measurement's row as it stores it (same machine clock, read from the database after the run). The "
        "bridge acknowledges each message to the broker before that, once the reading is committed to its "
        "local queue. **Burst**: every reading published at once; readings/s = readings / (last stored − "
        "first published); the bridge then posts what has queued in batches, one request per asset in each round. "
        f"**Paced**: the devices publishing in turn at {PACE:.0f} readings/s in all (or half the burst rate if "
        "lower), the bridge with its defaults: a 100 ms linger (`[service] linger_ms`), so one device's readings "
        "(50 ms apart) mostly go two to a request, while 8 devices' are each the only one of its asset within "
        "the linger and go one per request; the queue file with `synchronous = normal`; "
        f"the first {WARMUP} readings of each device are left out of the latency. **Direct HTTP**: the same "
        "readings on the same schedule posted one per request by one httpx client, with the id and "
        "timestamp the bridge would send, to new assets of the same settings.",
        table(["devices", "readings (burst)", "burst readings/s", "paced readings/s", "p50 publish → stored (ms)",
               "p99 (ms)", "direct HTTP p50 (ms)", "direct HTTP p99 (ms)"], rows),
        "**CPU** of the paced runs: user + system seconds from /proc per reading, of the bridge and of the "
        "service through the bridge, and of the service alone when the same readings come over direct HTTP; "
        "*added* is (bridge + service) / (service alone) − 1, the goal ≤ +20 %. The bridge is an HTTP client "
        "itself; a direct ingest has one too (the gateway that posts), so *added, client counted* is (bridge + "
        "service) / (service + the direct HTTP client) − 1, the client's CPU being the bench process's during "
        "the direct run (it does nothing else then). The broker's CPU is shown apart (a plant runs its broker "
        "whatever reads it); the MQTT publisher stands for the plant's devices and is counted in neither.",
        table(["devices", "readings", "bridge CPU ms/reading", "service CPU ms/reading (via bridge)",
               "service CPU ms/reading (direct HTTP)", "direct HTTP client CPU ms/reading", "added",
               "added, client counted", "broker CPU ms/reading"], cpu_rows),
    ])
    return Section("Bridge", body, summary, headline=headline)


if __name__ == "__main__":
    sec = run("--quick" in sys.argv[1:])
    print(sec.body)
    print("\n".join(sec.summary))
