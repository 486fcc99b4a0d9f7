"""Results out, against real parts: the bridge publishes each component's RUL summary (retained)
after the service stored a reading, and every alert event of its assets from the service's event
feed, with the feed's cursor kept across a SIGKILL; nothing is published unless the mapping says
so, and a broker restart while publishing loses no reading and leaves the latest summary."""

from __future__ import annotations

import json
import time
import uuid
from datetime import datetime, timedelta, timezone
from pathlib import Path
from typing import Any

import httpx
import pytest

from tests.bridge.live import BridgeProcess, Mosquitto, Publisher, Recorder, mapping_text, wait_until
from tests.factories import asset_body, plate_crack
from tests.helpers import free_port
from tests.processes import LiveServer

START = datetime(2026, 3, 1, tzinfo=timezone.utc)

PUBLISH = """
[publish]
tenant = "default"
timeout_s = 5

[publish.rul]
topic = "results/{tag}/{{tenant}}/{{asset}}/{{component}}/rul"

[publish.events]
topic = "results/{tag}/{{tenant}}/{{asset}}/{{component}}/alerts/{{type}}"
poll_s = 0.3
"""


def _payload(k: int) -> dict[str, Any]:
    """The k-th gauge reading (k from 1): every 100 cycles, the plate's crack in mm, exactly."""
    cycles = 100 * k
    return {"ts": (START + timedelta(hours=k)).isoformat().replace("+00:00", "Z"), "n": cycles,
            "crack_mm": round(plate_crack(cycles) * 1000, 4), "sigma_mm": 0.05}


def _direct(url: str, asset: str, k: int) -> None:
    """The k-th reading posted over HTTP, past the bridge."""
    p = _payload(k)
    body = {"component": "c1", "cycles": p["n"], "value": p["crack_mm"] / 1000, "sigma_m": 0.05 / 1000}
    answer = httpx.post(f"{url}/v1/assets/{asset}/measurements", json={"measurements": [body]}, timeout=30)
    assert answer.status_code == 200, answer.text


def _rule(url: str, asset: str, at_least_m: float) -> str:
    """A rule raised once the crack's posterior mean reaches ``at_least_m``."""
    answer = httpx.post(f"{url}/v1/alert-rules", json={"asset_id": asset, "component": "c1",
                                                       "condition": {"crack_mean_m": {"at_least": at_least_m}}},
                        timeout=30)
    assert answer.status_code == 201, answer.text
    return str(answer.json()["id"])


def _feed(url: str, asset: str) -> list[dict[str, Any]]:
    return httpx.get(f"{url}/v1/events", params={"asset": asset, "limit": 1000}, timeout=30).json()["items"]


def _stored(url: str, asset: str) -> list[dict[str, Any]]:
    return httpx.get(f"{url}/v1/assets/{asset}/measurements", params={"limit": 1000}, timeout=30).json()["items"]


class Rig:
    """A bridge with one crack source (component c1) on its own topics; ``publish`` is the mapping's
    ``[publish]`` table, if any."""

    def __init__(self, tmp: Path, broker: str, service: LiveServer, publish: str | None) -> None:
        self.tag = uuid.uuid4().hex[:8]
        self.broker = broker
        self.asset = httpx.post(f"{service.url}/v1/assets", json=asset_body(n_particles=200, seed=11),
                                timeout=30).json()["id"]
        self.topic = f"plant/{self.tag}/c1/crack"
        self.rul_topic = f"results/{self.tag}/default/{self.asset}/c1/rul"
        self.events_filter = f"results/{self.tag}/default/{self.asset}/c1/alerts/+"
        ops = free_port()
        path = tmp / "bridge.toml"
        path.write_text(mapping_text(broker=broker, service=service.url, asset=self.asset,
                                     client_id=f"bridge-{self.tag}", queue=tmp / "queue.db", ops_port=ops,
                                     topic=f"plant/{self.tag}/{{part}}/crack",
                                     dead_letter=f"resonance/dead-letter/{self.tag}",
                                     extra_source=publish.format(tag=self.tag) if publish else ""))
        self.bridge = BridgeProcess(path, tmp / "bridge.log", ops)
        self.publisher = Publisher(broker, f"gateway-{self.tag}")
        self.recorders: list[Recorder] = []

    def record(self, topic: str) -> Recorder:
        recorder = Recorder(self.broker, topic, f"rec-{uuid.uuid4().hex[:8]}")
        self.recorders.append(recorder)
        return recorder

    def send(self, k: int) -> None:
        self.publisher.publish(self.topic, json.dumps(_payload(k)))

    def published(self, kind: str) -> float:
        return self.bridge.metric("resonance_bridge_published_total", kind=kind)

    def close(self) -> None:
        for recorder in self.recorders:
            recorder.close()
        self.publisher.close()
        self.bridge.stop()


@pytest.fixture
def rigs() -> Any:
    made: list[Rig] = []
    yield made
    for rig in made:
        rig.close()


def test_a_reading_in_gives_a_retained_rul_summary_and_an_alert_an_event(
        tmp_path: Path, mqtt_url: str, up: LiveServer, rigs: list[Rig]):
    rig = Rig(tmp_path, mqtt_url, up, PUBLISH)
    rigs.append(rig)
    rule = _rule(up.url, rig.asset, 0.01075)  # raised by the third reading (10.91 mm; the second is 10.59)
    summaries, events = rig.record(rig.rul_topic), rig.record(rig.events_filter)
    rig.bridge.start().wait_ready()
    for k in (1, 2, 3):  # one at a time: each reading stored gives its summary
        rig.send(k)
        last = wait_until(lambda k=k: [m for _, m, _ in summaries.messages() if m["cycles_now"] == 100.0 * k], 30,
                          f"the summary after reading {k}")[-1]
    assert len(_stored(up.url, rig.asset)) == 3

    rul = httpx.get(f"{up.url}/v1/assets/{rig.asset}/rul", timeout=30).json()["components"][0]["rul_cycles"]
    assert (last["median"], last["q05"], last["q95"]) == (rul["median"], rul["quantiles"]["0.05"],
                                                         rul["quantiles"]["0.95"])
    assert last["median"] > 0 and last["q05"] < last["median"] < last["q95"]
    assert (last["tenant"], last["asset"], last["component"], last["life"]) == ("default", rig.asset, "c1", 1)
    assert all(topic == rig.rul_topic and not retained for topic, _, retained in summaries.received)
    assert [m["cycles_now"] for _, m, _ in summaries.messages()][-1] == 300.0

    late = rig.record(rig.rul_topic)  # a subscriber that comes later gets the latest summary, retained
    (topic, retained_summary, retained), = wait_until(late.messages, 10, "the retained summary")
    assert retained and retained_summary == last

    (feed_event,) = wait_until(lambda: _feed(up.url, rig.asset), 30, "the rule raised")
    (topic, event, retained), = wait_until(events.messages, 30, "the event published")
    assert topic == rig.events_filter.replace("+", "raised") and not retained
    assert event == {"tenant": "default", **feed_event} and event["rule"] == rule and event["type"] == "raised"
    assert rig.published("event") == 1 and rig.published("rul") >= 3
    body = rig.bridge.ops("/readyz").json()
    assert body["publish"]["rul_due"] == 0 and body["publish"]["events_after"] == str(feed_event["position"])


def test_a_bridge_killed_and_started_again_neither_repeats_nor_misses_an_event(
        tmp_path: Path, mqtt_url: str, up: LiveServer, rigs: list[Rig]):
    rig = Rig(tmp_path, mqtt_url, up, PUBLISH)
    rigs.append(rig)
    events = rig.record(rig.events_filter)
    _rule(up.url, rig.asset, 0.01015)   # raised by the first reading, before the bridge's first start
    _rule(up.url, rig.asset, 0.01075)   # by the third, through the bridge
    _rule(up.url, rig.asset, 0.01143)   # by the fifth, posted over HTTP while the bridge is down
    _rule(up.url, rig.asset, 0.01180)   # by the sixth, published while it is down, posted once it is back
    _direct(up.url, rig.asset, 1)
    rig.bridge.start().wait_ready()
    rig.send(2)
    rig.send(3)
    wait_until(lambda: rig.published("event") == 1, 30, "the third reading's event published")
    rig.bridge.kill()

    _direct(up.url, rig.asset, 4)
    _direct(up.url, rig.asset, 5)
    rig.send(6)  # the broker keeps it for the bridge's session
    assert len(_feed(up.url, rig.asset)) == 3
    rig.bridge.start().wait_ready()
    wait_until(lambda: len(events.messages()) >= 3, 30, "the events after the restart")
    time.sleep(1.5)  # several polls of the feed: nothing more comes
    feed = _feed(up.url, rig.asset)
    assert [e["cycles"] for e in feed] == [100.0, 300.0, 500.0, 600.0]
    got = [m for _, m, _ in events.messages()]
    assert [m["id"] for m in got] == [e["id"] for e in feed[1:]], "an event repeated, missed or out of order"
    assert rig.published("event") == 2  # this start's: the fifth reading's and the sixth's
    assert rig.bridge.metric("resonance_bridge_events_position") == feed[-1]["position"]


def test_nothing_is_published_unless_the_mapping_says_so(
        tmp_path: Path, mqtt_url: str, up: LiveServer, rigs: list[Rig]):
    rig = Rig(tmp_path, mqtt_url, up, None)
    rigs.append(rig)
    _rule(up.url, rig.asset, 0.01015)
    everything = rig.record("#")
    rig.bridge.start().wait_ready()
    rig.send(1)
    rig.send(2)
    wait_until(lambda: len(_stored(up.url, rig.asset)) == 2 and _feed(up.url, rig.asset), 30,
               "the readings stored and the rule raised")
    time.sleep(1.5)
    mentions = [(t, p) for t, p, _ in everything.received if rig.asset.encode() in p or rig.asset in t]
    assert mentions == []
    assert [t for t, _, _ in everything.received if rig.tag in t] == [rig.topic, rig.topic]  # the gauge's own
    assert "publish" not in rig.bridge.ops("/readyz").json()
    assert rig.published("rul") == 0 and rig.published("event") == 0


def test_a_broker_restart_while_publishing_loses_no_reading_and_the_last_summary_is_retained(
        tmp_path: Path, own_broker: Mosquitto, up: LiveServer, rigs: list[Rig]):
    rig = Rig(tmp_path, own_broker.url, up, PUBLISH)
    rigs.append(rig)
    rig.bridge.start().wait_ready()
    for k in range(1, 13):
        if k == 6:
            own_broker.restart()  # summaries in flight are lost with the connection, and sent again
        rig.send(k)
    wait_until(lambda: len(_stored(up.url, rig.asset)) == 12, 60, "every reading stored")
    assert [m["cycles"] for m in _stored(up.url, rig.asset)] == [100.0 * k for k in range(1, 13)]
    wait_until(lambda: rig.bridge.metric("resonance_bridge_rul_due") == 0, 30, "no summary left due")
    late = rig.record(rig.rul_topic)
    (_, summary, retained), = wait_until(late.messages, 10, "the retained summary")
    rul = httpx.get(f"{up.url}/v1/assets/{rig.asset}/rul", timeout=30).json()["components"][0]
    assert retained and summary["cycles_now"] == 1200.0 and summary["median"] == rul["rul_cycles"]["median"]
    assert rig.bridge.metric("resonance_bridge_queued") == 0


def test_results_are_written_to_the_opc_ua_server_the_bridge_exposes(
        tmp_path: Path, mqtt_url: str, up: LiveServer, rigs: list[Rig]):
    from asyncua.sync import Client

    port = free_port()
    rig = Rig(tmp_path, mqtt_url, up, f"""
[publish]

[publish.opcua]
endpoint = "opc.tcp://127.0.0.1:{port}/resonance/"
namespace = "urn:test:{{tag}}"
""")
    rigs.append(rig)
    rig.bridge.start().wait_ready()
    wait_until(lambda: rig.bridge.ops("/healthz").json()["opcua_server"]["state"] == "serving", 90,
               "the OPC UA server serving")  # asyncua builds its address space in seconds
    client = Client(f"opc.tcp://127.0.0.1:{port}/resonance/", timeout=10)
    client.connect()
    try:
        ns = client.get_namespace_index(f"urn:test:{rig.tag}")
        folder = client.nodes.objects.get_child([f"{ns}:Resonance", f"{ns}:{rig.asset}", f"{ns}:c1"])
        names = sorted(child.read_browse_name().Name for child in folder.get_children())
        assert names == sorted(["AsOfCycles", "CrackLength", "CrackLengthQ025", "CrackLengthQ975", "CyclesNow",
                                "RulMedian", "RulQ05", "RulQ95"])

        def value(name: str) -> float:
            return float(client.get_node(f"ns={ns};s=Resonance.{rig.asset}.c1.{name}").read_value())

        assert value("RulMedian") != value("RulMedian")  # NaN: nothing stored yet
        for k in (1, 2, 3):
            rig.send(k)
            wait_until(lambda k=k: value("CyclesNow") == 100.0 * k, 30, f"the variables after reading {k}")
        rul = httpx.get(f"{up.url}/v1/assets/{rig.asset}/rul", params={"quantiles": "0.05,0.5,0.95"},
                        timeout=30).json()["components"][0]
        state = httpx.get(f"{up.url}/v1/assets/{rig.asset}/state", timeout=30).json()["components"][0]
        assert value("RulMedian") == rul["rul_cycles"]["median"] > 0
        assert (value("RulQ05"), value("RulQ95")) == (rul["rul_cycles"]["quantiles"]["0.05"],
                                                      rul["rul_cycles"]["quantiles"]["0.95"])
        assert value("AsOfCycles") == 300.0
        assert (value("CrackLengthQ025"), value("CrackLength"), value("CrackLengthQ975")) == (
            state["crack_m"]["q025"], state["crack_m"]["q50"], state["crack_m"]["q975"])
        assert 0.0105 < value("CrackLength") < 0.0115  # the third reading: 10.91 mm
        assert rig.published("opcua") >= 3 and rig.published("rul") == 0
    finally:
        client.disconnect()
