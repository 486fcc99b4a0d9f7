"""The bridge against real parts: mosquitto, the service in a process of its own, and the bridge as
``resonance bridge`` in another, killed with SIGKILL, its broker restarted, its service stopped.
Every reading published is stored exactly once and in order, and the asset ends in the state a
direct HTTP stream of the same readings gives."""

from __future__ import annotations

import json
import os
import random
import re
import shutil
import subprocess
import sys
import time
import uuid
from datetime import datetime, timedelta, timezone
from pathlib import Path
from typing import Any

import httpx
import pytest

from app.bridge.readings import reading_id
from tests.bridge.live import BridgeProcess, Listener, Mosquitto, Publisher, mapping_text, wait_until
from tests.factories import asset_body, plate_crack
from tests.helpers import free_port
from tests.processes import REPO, LiveServer

START = datetime(2026, 3, 1, tzinfo=timezone.utc)
#: How long the service stays down in the mid-stream stop (the bridge's backoff keeps trying meanwhile).
SERVICE_DOWN_S = 30.0


def _readings(n: int, seed: int, step: float = 5.0) -> list[dict[str, Any]]:
    """A gauge's payloads: cycles every ``step``, the plate's crack in mm with a little seeded noise."""
    rng = random.Random(seed)
    out = []
    for i in range(n):
        cycles = step * (i + 1)
        mm = round(plate_crack(cycles) * 1000 + rng.gauss(0, 0.05), 4)
        out.append({"ts": (START + timedelta(seconds=i)).isoformat().replace("+00:00", "Z"), "n": cycles,
                    "crack_mm": mm})
    return out


def _as_measurement(topic: str, payload: dict[str, Any]) -> dict[str, Any]:
    """The measurement the bridge should make of a payload, for the direct stream."""
    stamp = datetime.fromisoformat(payload["ts"])
    return {"component": "c1", "cycles": float(payload["n"]), "value": payload["crack_mm"] / 1000.0,
            "id": reading_id(topic, "c1", stamp), "timestamp": stamp.isoformat()}


def _stored(url: str, asset: str) -> list[dict[str, Any]]:
    return httpx.get(f"{url}/v1/assets/{asset}/measurements", params={"limit": 1000}, timeout=30).json()["items"]


def _readout(url: str, asset: str) -> tuple[dict, dict]:
    state = httpx.get(f"{url}/v1/assets/{asset}/state", timeout=30).json()
    rul = httpx.get(f"{url}/v1/assets/{asset}/rul", timeout=30).json()
    state.pop("asset_id")
    rul.pop("asset_id")
    return state, rul


def _asset(url: str, seed: int = 11) -> str:
    return httpx.post(f"{url}/v1/assets", json=asset_body(n_particles=200, seed=seed), timeout=30).json()["id"]


class Rig:
    """A bridge between a broker and the service for one test, with its own topic and client ids."""

    def __init__(self, tmp: Path, broker: str, service: LiveServer, asset: str, **mapping: Any) -> None:
        tag = uuid.uuid4().hex[:8]
        self.topic_pattern = f"plant/{tag}/{{part}}/crack"
        self.topic = f"plant/{tag}/c1/crack"
        self.dead_letter = f"resonance/dead-letter/{tag}"
        self.ops_port = free_port()
        path = tmp / "bridge.toml"
        path.write_text(mapping_text(broker=broker, service=service.url, asset=asset, client_id=f"bridge-{tag}",
                                     queue=tmp / "queue.db", ops_port=self.ops_port, topic=self.topic_pattern,
                                     dead_letter=self.dead_letter, **mapping))
        self.mapping = path
        self.bridge = BridgeProcess(path, tmp / "bridge.log", self.ops_port)
        self.publisher = Publisher(broker, f"gateway-{tag}")

    def close(self) -> None:
        self.publisher.close()
        self.bridge.stop()


@pytest.fixture
def rigs() -> Any:
    made: list[Rig] = []
    yield made
    for rig in made:
        rig.close()


def test_a_stream_through_five_bridge_kills_and_two_broker_restarts_is_stored_once_in_order(
        tmp_path: Path, own_broker: Mosquitto, up: LiveServer, rigs: list[Rig]):
    asset, direct = _asset(up.url), _asset(up.url)
    rig = Rig(tmp_path, own_broker.url, up, asset)
    rigs.append(rig)
    payloads = _readings(1000, seed=5, step=1.5)  # within the plate's life (it fails near 3,600 cycles)
    rig.bridge.start().wait_ready()
    kills, broker_restarts = (120, 300, 480, 650, 830), (400, 720)
    for i, payload in enumerate(payloads):
        if i in kills:
            rig.bridge.kill()
            rig.bridge.start()  # the next readings reach the broker while the bridge starts again
        if i in broker_restarts:
            own_broker.restart()
        if i - 8 in kills:
            rig.bridge.wait_ready()
        rig.publisher.publish(rig.topic, json.dumps(payload))
        time.sleep(0.01)
    wait_until(lambda: len(_stored(up.url, asset)) >= len(payloads), 180, "every reading stored")
    time.sleep(0.5)  # nothing more arrives late

    expected = [_as_measurement(rig.topic, p) for p in payloads]
    stored = _stored(up.url, asset)
    assert [m["id"] for m in stored] == [m["id"] for m in expected], "a reading lost, doubled or out of order"
    assert [m["cycles"] for m in stored] == [m["cycles"] for m in expected]
    assert [m["value"] for m in stored] == [m["value"] for m in expected]
    assert all(m["id"].startswith("mqtt:") and len(m["id"]) <= 200 for m in stored)

    for k in range(0, len(expected), 100):
        answer = httpx.post(f"{up.url}/v1/assets/{direct}/measurements",
                            json={"measurements": expected[k:k + 100]}, timeout=60)
        assert answer.status_code == 200, answer.text
    assert _readout(up.url, asset) == _readout(up.url, direct)
    log = rig.bridge.log.read_text()
    # each start, and after each of the broker's restarts
    assert log.count("connected to the broker") >= 1 + len(kills) + len(broker_restarts)
    assert rig.bridge.metric("resonance_bridge_queued") == 0


def test_the_service_stopped_mid_stream_loses_nothing_and_a_full_queue_stops_acknowledging(
        tmp_path: Path, mqtt_url: str, up: LiveServer, rigs: list[Rig]):
    asset = _asset(up.url)
    rig = Rig(tmp_path, mqtt_url, up, asset, limit=15)
    rigs.append(rig)
    payloads = _readings(60, seed=6)
    rig.bridge.start().wait_ready()
    for payload in payloads[:20]:
        rig.publisher.publish(rig.topic, json.dumps(payload))
    wait_until(lambda: len(_stored(up.url, asset)) == 20, 30, "the first readings stored")

    up.kill()
    stopped = time.monotonic()
    for payload in payloads[20:]:
        rig.publisher.publish(rig.topic, json.dumps(payload))  # the broker takes them all
    wait_until(lambda: rig.bridge.metric("resonance_bridge_queued") == 15, 20, "the queue filled to its limit")
    wait_until(lambda: rig.bridge.metric("resonance_bridge_held") > 0, 20, "messages held unacknowledged")
    # the poster marks the service down at its first failed post, which may come after the queue filled
    wait_until(lambda: rig.bridge.metric("resonance_bridge_service_up") == 0, 20, "the service seen down")
    ready = rig.bridge.ops("/readyz")
    assert ready.status_code == 503 and ready.json()["service"] == "down", ready.text
    assert rig.bridge.ops("/healthz").status_code == 200
    assert rig.bridge.metric("resonance_bridge_lag_seconds") > 0
    time.sleep(max(0.0, SERVICE_DOWN_S - (time.monotonic() - stopped)))

    up.start()
    wait_until(lambda: len(_stored(up.url, asset)) >= 60, 60, "the queued and held readings stored")
    stored = _stored(up.url, asset)
    assert [m["id"] for m in stored] == [_as_measurement(rig.topic, p)["id"] for p in payloads]
    wait_until(lambda: rig.bridge.metric("resonance_bridge_queued") == 0, 10, "the queue drained")
    assert rig.bridge.metric("resonance_bridge_held") == 0
    assert "the service answers again" in rig.bridge.log.read_text()


def test_refused_readings_and_malformed_payloads_are_dead_lettered_and_never_block(
        tmp_path: Path, mqtt_url: str, up: LiveServer, rigs: list[Rig]):
    asset = _asset(up.url)
    rig = Rig(tmp_path, mqtt_url, up, asset, protocol="5")
    rigs.append(rig)
    letters = Listener(mqtt_url, rig.dead_letter, f"dl-{uuid.uuid4().hex[:8]}")
    good = _readings(3, seed=7)
    rig.bridge.start().wait_ready()
    sent: list[bytes] = [
        json.dumps(good[0]).encode(),
        b"\x89PNG not a reading",
        json.dumps({"ts": "2026-03-02T00:00:00Z", "n": 7}).encode(),            # no crack_mm
        b'{"ts": "2026-03-02T00:00:01Z", "n": 8, "crack_mm": NaN}',           # NaN
        json.dumps({"ts": "2026-03-02T00:00:02Z", "n": 9, "crack_mm": "10.3"}).encode(),  # a string
        json.dumps(good[1]).encode(),
        json.dumps({"ts": "2026-03-02T00:00:03Z", "n": 12, "crack_mm": 90000.0}).encode(),  # 90 m: impossible
        json.dumps(good[2]).encode(),
    ]
    for body in sent:
        rig.publisher.publish(rig.topic, body)
    rig.publisher.publish(rig.topic.replace("/c1/", "/c9/"), json.dumps(good[2]))  # a component not mapped
    try:
        wait_until(lambda: len(letters.messages) >= 6, 30, "the dead letters")
        wait_until(lambda: len(_stored(up.url, asset)) == 3, 30, "the good readings stored")
    finally:
        letters.close()
    assert [m["cycles"] for m in _stored(up.url, asset)] == [5.0, 10.0, 15.0]
    malformed = [m for m in letters.messages if m["reason"] == "malformed"]
    refused = [m for m in letters.messages if m["reason"] == "refused"]
    assert len(malformed) == 5 and len(refused) == 1, letters.messages
    details = " | ".join(m["detail"] for m in malformed)
    for expect in ("not UTF-8", "no field 'crack_mm'", "NaN", "not a number", "c9"):
        assert expect in details, details
    assert malformed[0]["payload_base64"] and malformed[0]["source"] == "crack"
    letter = refused[0]
    assert letter["status"] == 422 and letter["reading"]["value"] == 90.0 and letter["asset"] == asset
    assert "limit" in letter["detail"] and letter["problem"]["reading"]["verdict"] == "impossible", letter
    assert rig.bridge.metric("resonance_bridge_malformed_total", source="crack") == 5
    assert rig.bridge.metric("resonance_bridge_refused_total", source="crack", status="422") == 1
    assert rig.bridge.metric("resonance_bridge_applied_total", source="crack") == 3
    assert rig.bridge.metric("resonance_bridge_dead_letters_total", reason="malformed") == 5
    refusal = [json.loads(line) for line in rig.bridge.log.read_text().splitlines()
               if "the service refused a reading" in line]
    assert refusal and refusal[0]["level"] == "WARNING" and refusal[0]["status"] == 422
    assert refusal[0]["reading_id"].startswith("mqtt:") and "limit" in refusal[0]["msg"]


LOAD_SOURCE = """
[[sources]]
name = "load"
kind = "load"
topic = "{topic}"
asset = "{asset}"
component = "c1"
value = "range_mpa"
unit = "MPa"
cycles = "n"
timestamp = "ts"
"""


def test_a_message_delivered_again_is_a_duplicate_and_a_load_message_a_load_record(
        tmp_path: Path, mqtt_url: str, up: LiveServer, rigs: list[Rig]):
    asset = _asset(up.url)
    load_topic = f"plant/{uuid.uuid4().hex[:8]}/c1/load"
    rig = Rig(tmp_path, mqtt_url, up, asset, extra_source=LOAD_SOURCE.format(topic=load_topic, asset=asset))
    rigs.append(rig)
    payloads = _readings(3, seed=8)
    rig.bridge.start().wait_ready()
    for payload in payloads:
        rig.publisher.publish(rig.topic, json.dumps(payload))
    wait_until(lambda: len(_stored(up.url, asset)) == 3, 30, "the readings stored")
    again = dict(payloads[0], ts=payloads[0]["ts"].replace("Z", "+00:00"))  # the same instant, written otherwise
    rig.publisher.publish(rig.topic, json.dumps(again))
    wait_until(lambda: rig.bridge.metric("resonance_bridge_duplicates_total", source="crack") == 1, 20,
               "the repeat counted as a duplicate")
    assert len(_stored(up.url, asset)) == 3
    assert rig.bridge.metric("resonance_bridge_applied_total", source="crack") == 3

    rig.publisher.publish(load_topic, json.dumps({"ts": "2026-03-01T00:10:00Z", "n": 20, "range_mpa": 82.5}))
    loads = wait_until(lambda: httpx.get(f"{up.url}/v1/assets/{asset}/loads").json()["items"], 20,
                       "the load record stored")
    assert [(r["cycles"], r["load"]["delta_sigma_mpa"]) for r in loads] == [(20.0, 82.5)]
    assert loads[0]["id"].startswith("mqtt:")
    assert rig.bridge.metric("resonance_bridge_applied_total", source="load") == 1


def _bridge_command(mapping: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "app.cli", "bridge", str(mapping), *extra], cwd=REPO,
                          capture_output=True, text=True, timeout=60)


def test_an_unknown_asset_or_component_is_refused_at_start_up_with_its_line(tmp_path: Path, up: LiveServer):
    asset = _asset(up.url)
    text = mapping_text(broker="mqtt://127.0.0.1:1", service=up.url, asset=asset, client_id="start-up",
                        queue=tmp_path / "q.db", ops_port=free_port(), topic="plant/x/{part}/crack",
                        extra_source="""
[[sources]]
name = "elsewhere"
topic = "plant/y/crack"
asset = "00000000-0000-4000-8000-000000000000"
component = "c1"
value = "crack_mm"
unit = "mm"
cycles = "n"
timestamp = "ts"
""").replace('components = ["c1"]', 'components = ["c1", "c7"]')
    mapping = tmp_path / "bad.toml"
    mapping.write_text(text)
    lines = text.splitlines()
    asset_line = lines.index('asset = "00000000-0000-4000-8000-000000000000"') + 1
    components_line = lines.index('components = ["c1", "c7"]') + 1
    for extra in (("--check",), ()):
        done = _bridge_command(mapping, *extra)
        assert done.returncode == 2, (done.stdout, done.stderr)
        assert f"{mapping}:{asset_line}: sources[1].asset: the service at {up.url} holds no asset" in done.stderr
        assert f"{mapping}:{components_line}: sources[0].components[1]: asset {asset}" in done.stderr
        assert "has no component 'c7'; it has c1" in done.stderr
    good = mapping_text(broker="mqtt://127.0.0.1:1", service=up.url, asset=asset, client_id="start-up",
                        queue=tmp_path / "q.db", ops_port=free_port(), topic="plant/x/{part}/crack")
    mapping.write_text(good)
    done = _bridge_command(mapping, "--check")
    assert done.returncode == 0 and "1 sources" in done.stdout, done.stderr


def _readme_block() -> str:
    text = (REPO / "README.md").read_text(encoding="utf-8")
    after = text.split("then the steam turbine's HP rotor", 1)[1]
    return after.split("```sh\n", 1)[1].split("```", 1)[0]


def test_the_readme_from_a_plant_runs_as_written(tmp_path: Path, own_broker: Mosquitto, up: LiveServer):
    """The README's "From a plant" commands, with the ports of this test's broker, service and bridge."""
    for tool in ("curl", "mosquitto_pub"):
        if shutil.which(tool) is None:
            pytest.skip(f"{tool} is not installed")
    ops = free_port()
    script = (_readme_block().replace("mosquitto_pub ", f"mosquitto_pub -p {own_broker.port} ")
              .replace("localhost:9108", f"localhost:{ops}"))
    env = {**os.environ, "RESONANCE_URL": up.url, "RESONANCE_BRIDGE_BROKER": own_broker.url,
           "RESONANCE_BRIDGE_QUEUE": str(tmp_path / "queue.db"), "RESONANCE_BRIDGE_LISTEN": f"127.0.0.1:{ops}"}
    script += '\necho "ASSET=$ASSET"; kill $!; wait $! || true\n'  # the bridge, in the background
    done = subprocess.run(["bash", "-euo", "pipefail", "-c", script], cwd=REPO, env=env, capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-3000:]
    assert re.search(r"rotor\s*│\s*5,000\s*│", done.stdout), done.stdout
    asset = re.search(r"^ASSET=([0-9a-f-]{36})$", done.stdout, re.M).group(1)
    (stored,) = _stored(up.url, asset)
    assert stored["value"] == 0.01279 and stored["timestamp"].startswith("2026-03-01T08:00:00")


def test_a_cycle_counter_of_its_own_gives_the_cycles_of_the_readings_after_it_across_a_kill(
        tmp_path: Path, mqtt_url: str, up: LiveServer, rigs: list[Rig]):
    asset = _asset(up.url)
    rig = Rig(tmp_path, mqtt_url, up, asset)
    rigs.append(rig)
    tag = rig.topic.split("/")[1]
    counter_topic = f"plant/{tag}/c1/cycles"
    text = rig.mapping.read_text().replace('cycles = "n"\n', "", 1)
    rig.mapping.write_text(text + f"""
[[sources]]
name = "counter"
kind = "cycles"
topic = "{counter_topic}"
asset = "{asset}"
component = "c1"
value = "count"
""")
    payloads = [{k: v for k, v in p.items() if k != "n"} for p in _readings(3, seed=3)]
    rig.bridge.start().wait_ready()
    for k, payload in enumerate(payloads[:2]):
        rig.publisher.publish(counter_topic, json.dumps({"count": 100 * (k + 1)}))
        rig.publisher.publish(rig.topic, json.dumps(payload))
        wait_until(lambda k=k: len(_stored(up.url, asset)) == k + 1, 30, f"reading {k + 1} stored")
    rig.publisher.publish(counter_topic, json.dumps({"count": 300}))
    wait_until(lambda: rig.bridge.metric("resonance_bridge_received_total", source="counter") == 3, 30,
               "the third count read")
    time.sleep(0.5)
    rig.bridge.kill()  # the count is in the queue file, or else the broker sends it again
    rig.bridge.start().wait_ready()
    rig.publisher.publish(rig.topic, json.dumps(payloads[2]))
    wait_until(lambda: len(_stored(up.url, asset)) == 3, 30, "the third reading stored")
    stored = _stored(up.url, asset)
    assert [m["cycles"] for m in stored] == [100.0, 200.0, 300.0]
    assert [m["value"] for m in stored] == [p["crack_mm"] / 1000.0 for p in payloads]
