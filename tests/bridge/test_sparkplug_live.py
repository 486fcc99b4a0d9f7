"""Sparkplug B through the bridge against real parts: mosquitto, the service in a process of its own
and ``resonance bridge`` in another. An edge node's births and data by alias become stored readings
with their ids and units; a message sent again is a duplicate; an unknown alias and a seq gap make
the bridge publish a rebirth request; a dead device's data waits for its birth; a bridge killed
mid-stream loses and doubles nothing."""

from __future__ import annotations

import json
import uuid
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import httpx
import pytest

pytest.importorskip("google.protobuf", reason="Sparkplug B needs protobuf: pip install -e '.[bridge]'")

from app.bridge import sparkplug_b  # noqa: E402
from app.bridge.mapping import SparkplugAddress  # noqa: E402
from app.bridge.sparkplug import reading_id  # noqa: E402
from tests.bridge import spb  # noqa: E402
from tests.bridge.live import BridgeProcess, Listener, Publisher, Recorder, wait_until  # noqa: E402
from tests.factories import asset_body, plate_crack  # noqa: E402
from tests.helpers import free_port  # noqa: E402
from tests.processes import LiveServer  # noqa: E402

T0 = 1772352000000  # 2026-03-01T08:00:00Z, in ms
CRACK = "Crack/Depth mm"


def _mm(cycles: float) -> float:
    return round(plate_crack(cycles) * 1000, 4)


def _stored(url: str, asset: str) -> list[dict[str, Any]]:
    return httpx.get(f"{url}/v1/assets/{asset}/measurements", params={"limit": 1000}, timeout=30).json()["items"]


class Edge:
    """An edge node of its own group for one test, the bridge that reads its device, and listeners on
    the node's commands and the dead-letter topic."""

    def __init__(self, tmp: Path, broker: str, service: LiveServer) -> None:
        tag = uuid.uuid4().hex[:8]
        self.group, self.node = f"plant-{tag}", "unit3-edge"
        self.address = SparkplugAddress(self.group, self.node, spb.DEVICE)
        self.asset = httpx.post(f"{service.url}/v1/assets", json=asset_body(n_particles=200, seed=11),
                                timeout=30).json()["id"]
        self.dead_letter = f"resonance/dead-letter/{tag}"
        self.ops_port = free_port()
        path = tmp / "bridge.toml"
        path.write_text(f"""\
[broker]
url = "{broker}"
client_id = "bridge-{tag}"
reconnect_min_s = 0.2
reconnect_max_s = 1.0

[service]
url = "{service.url}"
timeout_s = 10
retry_max_s = 0.5

[queue]
path = "{tmp / 'queue.db'}"

[dead_letter]
topic = "{self.dead_letter}"

[http]
listen = "127.0.0.1:{self.ops_port}"
""" + spb.source_toml(asset=self.asset, address=f"{self.group}/{self.node}/{spb.DEVICE}"))
        self.bridge = BridgeProcess(path, tmp / "bridge.log", self.ops_port)
        self.publisher = Publisher(broker, f"edge-{tag}")
        self.commands = Recorder(broker, f"spBv1.0/{self.group}/NCMD/{self.node}", f"scada-{tag}")
        self.letters = Listener(broker, self.dead_letter, f"dl-{tag}")

    def send(self, kind: str, payload: bytes) -> None:
        self.publisher.publish(spb.topic(kind, group=self.group, node=self.node), payload)

    def data(self, seq: int, ts: int, cycles: float, **kw: Any) -> bytes:
        payload = spb.ddata(seq, ts, {CRACK: _mm(cycles), "Crack/Sigma mm": 0.05, "Counter/Cycles": int(cycles)}, **kw)
        self.send("DDATA", payload)
        return payload

    def rebirth_requests(self) -> int:
        for _, payload, retain in self.commands.received:
            (m,) = sparkplug_b.decode(payload).metrics
            assert (m.name, m.value, retain) == ("Node Control/Rebirth", True, False)
        return len(self.commands.received)

    def health(self) -> dict[str, Any]:
        return self.bridge.ops("/healthz").json()["sparkplug"]["rotor-crack"]

    def metric(self, name: str, **labels: str) -> float:
        return self.bridge.metric(name, **labels)

    def close(self) -> None:
        for part in (self.publisher, self.commands, self.letters):
            part.close()
        self.bridge.stop()


@pytest.fixture
def edges() -> Any:
    made: list[Edge] = []
    yield made
    for edge in made:
        edge.close()


def _expected_id(edge: Edge, bdseq: int, seq: int, ts: int) -> str:
    return reading_id(edge.address, CRACK, bdseq, seq, ts)


def test_births_data_by_alias_a_repeat_an_unknown_alias_a_seq_gap_and_a_death(
        tmp_path: Path, mqtt_url: str, up: LiveServer, edges: list[Edge]):
    edge = Edge(tmp_path, mqtt_url, up)
    edges.append(edge)
    edge.bridge.start().wait_ready()
    assert edge.health()["status"] == "unborn"
    expected: list[tuple[str, float]] = []  # (id, cycles) of what must be stored, in order

    # births, then data naming the metrics by alias only: readings in metres with ids of bdSeq, seq, timestamp
    edge.send("NBIRTH", spb.nbirth(3, T0))
    edge.send("DBIRTH", spb.dbirth(1, T0))
    edge.data(2, T0 + 1000, 5)
    repeat = edge.data(3, T0 + 2000, 10)
    expected += [(_expected_id(edge, 3, 2, T0 + 1000), 5.0), (_expected_id(edge, 3, 3, T0 + 2000), 10.0)]
    wait_until(lambda: len(_stored(up.url, edge.asset)) == 2, 30, "the first readings stored")
    first = _stored(up.url, edge.asset)[0]
    assert first["id"] == expected[0][0] and first["value"] == _mm(5) / 1000 and first["sigma_m"] == 0.05 / 1000
    assert datetime.fromisoformat(first["timestamp"].replace("Z", "+00:00")) == datetime(2026, 3, 1, 8, 0, 1,
                                                                                          tzinfo=timezone.utc)
    health = edge.health()
    assert (health["status"], health["bdseq"], health["seq"]) == ("online", 3, 3)

    # the same message again (a gateway that did not see the broker's acknowledgement): a duplicate
    edge.send("DDATA", repeat)
    wait_until(lambda: edge.metric("resonance_bridge_duplicates_total", source="rotor-crack") == 1, 20,
               "the repeat counted as a duplicate")
    assert edge.rebirth_requests() == 0

    # an alias no birth gave: a rebirth request, and nothing applied until the birth
    edge.data(4, T0 + 3000, 15, aliases={CRACK: 9})
    wait_until(lambda: edge.rebirth_requests() == 1, 20, "the rebirth request on the unknown alias")
    edge.data(5, T0 + 4000, 20, aliases={CRACK: 9})
    wait_until(lambda: len(edge.letters.messages) == 2, 20, "the two messages not applied, dead-lettered")
    assert [m["reason"] for m in edge.letters.messages] == ["unknown_alias", "awaiting_rebirth"]
    assert "alias 9" in edge.letters.messages[0]["detail"]
    assert {"payload", "payload_base64"} & set(edge.letters.messages[0])
    assert edge.health()["status"] == "awaiting_rebirth"
    # the rebirth: the births again (same bdSeq, seq from 0), alias 9 now the crack's
    edge.send("NBIRTH", spb.nbirth(3, T0 + 5000))
    edge.send("DBIRTH", spb.dbirth(1, T0 + 5000, {**spb.METRICS, CRACK: (9, sparkplug_b.DOUBLE)}))
    edge.data(2, T0 + 6000, 25, aliases={CRACK: 9})
    expected.append((_expected_id(edge, 3, 2, T0 + 6000), 25.0))

    # a seq gap (3 and 4 lost on the way): a rebirth request, and the message itself is read
    edge.data(5, T0 + 7000, 30, aliases={CRACK: 9})
    expected.append((_expected_id(edge, 3, 5, T0 + 7000), 30.0))
    wait_until(lambda: edge.rebirth_requests() == 2, 20, "the rebirth request on the seq gap")
    wait_until(lambda: len(_stored(up.url, edge.asset)) == 4, 30, "the readings after the rebirth stored")
    assert edge.metric("resonance_bridge_sparkplug_rebirth_requests_total", reason="alias") == 1
    assert edge.metric("resonance_bridge_sparkplug_rebirth_requests_total", reason="seq") == 1

    # the device dies: stale in /healthz and /metrics, its data not applied until its next birth
    edge.send("DDEATH", spb.ddeath(6, T0 + 8000))
    wait_until(lambda: edge.health()["status"] == "stale", 20, "the device stale")
    assert edge.health()["why"] == "DDEATH"
    assert edge.metric("resonance_bridge_sparkplug_stale", source="rotor-crack") == 1
    assert edge.bridge.ops("/readyz").status_code == 200  # the bridge itself is ready: other readings flow
    edge.data(7, T0 + 9000, 35, aliases={CRACK: 9})
    wait_until(lambda: len(edge.letters.messages) == 3, 20, "the stale device's data dead-lettered")
    assert edge.letters.messages[2]["reason"] == "stale"
    edge.send("DBIRTH", spb.dbirth(8, T0 + 10000, {**spb.METRICS, CRACK: (9, sparkplug_b.DOUBLE)}))
    edge.data(9, T0 + 11000, 40, aliases={CRACK: 9})
    expected.append((_expected_id(edge, 3, 9, T0 + 11000), 40.0))
    wait_until(lambda: len(_stored(up.url, edge.asset)) == 5, 30, "the reading after the DBIRTH stored")

    stored = _stored(up.url, edge.asset)
    assert [(m["id"], m["cycles"]) for m in stored] == expected
    assert [m["value"] for m in stored] == [_mm(c) / 1000 for _, c in expected]
    assert edge.health()["status"] == "online"
    assert edge.metric("resonance_bridge_sparkplug_stale", source="rotor-crack") == 0
    assert edge.metric("resonance_bridge_applied_total", source="rotor-crack") == 5
    for reason in ("unknown_alias", "awaiting_rebirth", "stale"):
        assert edge.metric("resonance_bridge_sparkplug_not_applied_total", source="rotor-crack", reason=reason) == 1
        assert edge.metric("resonance_bridge_dead_letters_total", reason=reason) == 1


def test_a_bridge_killed_mid_stream_keeps_the_births_and_stores_every_reading_once(
        tmp_path: Path, mqtt_url: str, up: LiveServer, edges: list[Edge]):
    edge = Edge(tmp_path, mqtt_url, up)
    edges.append(edge)
    edge.bridge.start().wait_ready()
    edge.send("NBIRTH", spb.nbirth(1, T0))
    edge.send("DBIRTH", spb.dbirth(1, T0))
    n, kills = 40, (12, 27)
    for i in range(n):
        if i in kills:
            edge.bridge.kill()
            edge.bridge.start()  # what comes meanwhile waits at the broker, for the bridge's session
        if i - 5 in kills:
            edge.bridge.wait_ready()
        seq = (i + 2) % 256
        edge.data(seq, T0 + 1000 * (i + 1), 5 * (i + 1))
    wait_until(lambda: len(_stored(up.url, edge.asset)) >= n, 60, "every reading stored")
    stored = _stored(up.url, edge.asset)
    assert [m["id"] for m in stored] == [_expected_id(edge, 1, (i + 2) % 256, T0 + 1000 * (i + 1)) for i in range(n)]
    # the births were kept in the queue file: no unknown alias, no gap, nothing asked for again
    assert edge.rebirth_requests() == 0 and edge.letters.messages == []
    assert edge.health()["status"] == "online"
    log = [json.loads(line) for line in edge.bridge.log.read_text().splitlines() if line.startswith("{")]
    assert sum("connected to the broker" in line["msg"] for line in log) >= len(kills) + 1
