"""OPC UA sources: the reader's readings, ids and duplicates without a server, the mapping's checks,
and the bridge subscribed to an asyncua server started here (with mosquitto and the service)."""

from __future__ import annotations

import asyncio
import json
import textwrap
import threading
import uuid
from datetime import datetime, timedelta, timezone
from pathlib import Path
from typing import Any

import httpx
import pytest

pytest.importorskip("asyncua", reason="OPC UA sources need asyncua: pip install -e '.[bridge]'")

from asyncua import Server, ua  # noqa: E402

from app.bridge.intake import DeadLetters  # noqa: E402
from app.bridge.mapping import MappingError, load_mapping  # noqa: E402
from app.bridge.opcua import Change, OpcUaReader, reading_id  # noqa: E402
from app.bridge.ops import BridgeMetrics  # noqa: E402
from app.bridge.queue import ReadingQueue  # noqa: E402
from tests.bridge.live import BridgeProcess, Listener, wait_until  # noqa: E402
from tests.factories import asset_body, plate_crack  # noqa: E402
from tests.helpers import free_port  # noqa: E402
from tests.processes import LiveServer  # noqa: E402

CRACK, CYCLES = "ns=2;s=Unit3.HPRotor.Crack", "ns=2;s=Unit3.HPRotor.Cycles"
START = datetime(2026, 3, 1, 8, tzinfo=timezone.utc)


def _source(asset: str = "a-1", extra: str = "") -> str:
    return f"""
[[sources]]
name = "rotor-crack"
opcua = "{CRACK}"
cycles = "{CYCLES}"
asset = "{asset}"
component = "c1"
unit = "mm"
{extra}"""


MAPPING = """\
[broker]
client_id = "b"

[opcua]
url = "opc.tcp://127.0.0.1:4840/resonance/"
""" + _source()


class Rig:
    def __init__(self, tmp_path: Path) -> None:
        path = tmp_path / "m.toml"
        path.write_text(MAPPING)
        self.mapping = load_mapping(path, {})
        self.queue = ReadingQueue(tmp_path / "q.db", 100)
        self.conn = self.queue.connect()
        self.metrics = BridgeMetrics()
        self.letters: list[dict[str, Any]] = []
        self.dead = DeadLetters("dl", lambda t, p: self.letters.append(json.loads(p)), self.metrics)
        self.reader = self._reader()

    def _reader(self) -> OpcUaReader:
        return OpcUaReader(self.mapping.opcua_sources, self.queue, self.conn, self.dead, self.metrics)

    def bodies(self) -> list[dict[str, Any]]:
        return [q.reading.body for q in self.queue.head(self.conn, 100)]


def _c(node: str, value: Any, at: datetime | None, status: str | None = None) -> Change:
    return Change(node, value, status, at)


def test_a_value_change_is_a_reading_in_metres_at_the_counters_cycles_with_an_id_of_node_and_time(tmp_path: Path):
    rig = Rig(tmp_path)
    t1, t2 = START, START + timedelta(hours=1)
    # the counter's change of the same publish may come after the value's: it is the one of its time
    rig.reader.changes([_c(CRACK, 12.79, t1), _c(CYCLES, 5000, t1)])
    rig.reader.changes([_c(CYCLES, 9000, t2 - timedelta(minutes=1)), _c(CYCLES, 10000, t2 + timedelta(minutes=1)),
                        _c(CRACK, 13.04, t2)])
    assert rig.bodies() == [
        {"component": "c1", "cycles": 5000.0, "value": 12.79 / 1000, "id": reading_id(CRACK, "a-1", "c1", t1),
         "timestamp": t1.isoformat()},
        {"component": "c1", "cycles": 9000.0, "value": 13.04 / 1000, "id": reading_id(CRACK, "a-1", "c1", t2),
         "timestamp": t2.isoformat()}]
    ids = {reading_id(CRACK, "a-1", "c1", t1), reading_id(CYCLES, "a-1", "c1", t1), reading_id(CRACK, "a-2", "c1", t1),
           reading_id(CRACK, "a-1", "c2", t1), reading_id(CRACK, "a-1", "c1", t2)}
    assert len(ids) == 5 and all(i.startswith("opcua:") and len(i) == 46 for i in ids)
    assert rig.letters == []


def test_a_value_sent_again_is_a_duplicate_even_after_a_restart(tmp_path: Path):
    rig = Rig(tmp_path)
    rig.reader.changes([_c(CYCLES, 5000, START), _c(CRACK, 12.79, START)])
    rig.reader.changes([_c(CRACK, 12.79, START), _c(CYCLES, 5100, START + timedelta(seconds=5))])  # a new subscription
    assert len(rig.bodies()) == 1
    assert rig.metrics.registry.get_sample_value("resonance_bridge_duplicates_total", {"source": "rotor-crack"}) == 1
    rig.reader = rig._reader()  # from the queue file
    rig.reader.changes([_c(CYCLES, 5100, START + timedelta(seconds=5)), _c(CRACK, 12.79, START)])
    assert len(rig.bodies()) == 1
    rig.reader.changes([_c(CRACK, 12.8, START + timedelta(seconds=6))])
    assert [b["cycles"] for b in rig.bodies()] == [5000.0, 5100.0]


def test_one_node_may_feed_two_assets(tmp_path: Path):
    rig = Rig(tmp_path)
    path = tmp_path / "two.toml"
    path.write_text(MAPPING + _source("a-2").replace('name = "rotor-crack"', 'name = "twin"'))
    two = load_mapping(path, {})
    reader = OpcUaReader(two.opcua_sources, rig.queue, rig.conn, rig.dead, rig.metrics)
    reader.changes([_c(CYCLES, 5000, START), _c(CRACK, 12.79, START)])
    reader.changes([_c(CRACK, 12.79, START)])
    assert [(q.reading.asset, q.reading.source) for q in rig.queue.head(rig.conn, 10)] == [("a-1", "rotor-crack"),
                                                                                         ("a-2", "twin")]


@pytest.mark.parametrize(("changes", "reason"), [
    ([_c(CRACK, 12.79, START)], "the cycle counter ns=2;s=Unit3.HPRotor.Cycles has given no value yet"),
    ([_c(CYCLES, 5000, START), _c(CRACK, 12.79, START, "BadSensorFailure")],
     "the value node ns=2;s=Unit3.HPRotor.Crack has the status BadSensorFailure"),
    ([_c(CYCLES, 5000, START), _c(CRACK, "12.79", START)], "holds '12.79', not a number"),
    ([_c(CYCLES, 5000, START), _c(CRACK, True, START)], "holds True, not a number"),
    ([_c(CYCLES, 5000, START), _c(CRACK, float("nan"), START)], "not a finite number"),
    ([_c(CYCLES, 5000, START), _c(CRACK, 12.79, None)], "gave no source timestamp"),
    ([_c(CYCLES, None, START), _c(CRACK, 12.79, START)],
     "the cycle counter node ns=2;s=Unit3.HPRotor.Cycles holds None"),
])
def test_a_change_that_gives_no_reading_is_dead_lettered_and_the_next_one_is_read(tmp_path: Path, changes, reason):
    rig = Rig(tmp_path)
    rig.reader.changes(changes)
    assert rig.bodies() == []
    (letter,) = rig.letters
    assert letter["reason"] == "malformed" and reason in letter["detail"] and letter["topic"] == f"opcua:{CRACK}"
    rig.reader.changes([_c(CYCLES, 6000, START + timedelta(seconds=1)), _c(CRACK, 12.8, START + timedelta(seconds=1))])
    assert [b["cycles"] for b in rig.bodies()] == [6000.0]


@pytest.mark.parametrize(("text", "expected"), [
    (_source(extra='timestamp = "ts"'), "sources[0].timestamp: an OPC UA source takes each reading's time"),
    (_source(extra='sigma = "ns=2;s=S"'), "sources[0].sigma: an OPC UA source takes no sigma"),
    (_source(extra='value = "crack"'), "sources[0].value: an OPC UA source reads its number from the value"),
    (_source(extra='topic = "plant/x"'), "sources[0].opcua: give one of topic"),
    (_source().replace(CRACK, "Unit3.Crack"), "sources[0].opcua: 'Unit3.Crack' is not an OPC UA node id"),
    (_source().replace(CYCLES, "ns=x;i=1"), "sources[0].cycles: 'ns=x;i=1' is not an OPC UA node id"),
    (_source().replace(CYCLES, CRACK), "sources[0].cycles: the value and the cycle counter are two nodes"),
])
def test_bad_opcua_entries_are_refused_naming_the_field_and_its_line(tmp_path: Path, text: str, expected: str):
    full = MAPPING.split("\n[[sources]]")[0] + textwrap.dedent(text)
    path = tmp_path / "m.toml"
    path.write_text(full)
    with pytest.raises(MappingError) as caught:
        load_mapping(path, {})
    key = expected.split(":", 1)[0].split(".", 1)[1]
    line = next(i + 1 for i, ln in enumerate(full.splitlines()) if ln.startswith(f"{key} "))
    assert any(str(p) == f"{path}:{line}: {expected}" or str(p).startswith(f"{path}:{line}: {expected}")
               for p in caught.value.problems), caught.value.problems


def test_an_opcua_source_needs_the_servers_table_with_an_opc_tcp_url(tmp_path: Path):
    path = tmp_path / "m.toml"
    path.write_text("[broker]\nclient_id = \"b\"\n" + _source())
    needs = r"m.toml:\d+: sources\[0\].opcua: an OPC UA source needs an \[opcua\] table"
    with pytest.raises(MappingError, match=needs):
        load_mapping(path, {})
    path.write_text(MAPPING.replace("opc.tcp://127.0.0.1:4840/resonance/", "http://plant:4840"))
    with pytest.raises(MappingError, match=r"m.toml:5: opcua.url: the server's URL starts with opc.tcp://"):
        load_mapping(path, {})


# --- against a server -----------------------------------------------------------------------------------

class UaServer:
    """An asyncua server on a loopback port, in a thread with its own event loop, holding the HP
    rotor's crack (Double, mm) and cycle counter (Int64)."""

    def __init__(self, port: int | None = None) -> None:
        self.port = port or free_port()
        self.url = f"opc.tcp://127.0.0.1:{self.port}/resonance/"
        self.loop = asyncio.new_event_loop()
        self.thread = threading.Thread(target=self.loop.run_forever, name="ua-server", daemon=True)

    def call(self, coro: Any, timeout: float = 30.0) -> Any:
        return asyncio.run_coroutine_threadsafe(coro, self.loop).result(timeout)

    def start(self, crack_mm: float, cycles: int, at: datetime) -> UaServer:
        self.thread.start()
        self.call(self._start(crack_mm, cycles, at))
        return self

    async def _start(self, crack_mm: float, cycles: int, at: datetime) -> None:
        self.server = Server()
        await self.server.init()
        self.server.set_endpoint(self.url)
        idx = await self.server.register_namespace("urn:resonance:tests")
        assert idx == 2
        rotor = await self.server.nodes.objects.add_object(idx, "HPRotor")
        self.crack = await rotor.add_variable(ua.NodeId("Unit3.HPRotor.Crack", idx), "Crack",
                                              ua.Variant(crack_mm, ua.VariantType.Double))
        self.cycles = await rotor.add_variable(ua.NodeId("Unit3.HPRotor.Cycles", idx), "Cycles",
                                               ua.Variant(cycles, ua.VariantType.Int64))
        await self._write(crack_mm, cycles, at)
        await self.server.start()

    async def _write(self, crack_mm: float, cycles: int, at: datetime, status: int = ua.StatusCodes.Good) -> None:
        await self.cycles.write_value(ua.DataValue(ua.Variant(cycles, ua.VariantType.Int64), SourceTimestamp=at))
        await self.crack.write_value(ua.DataValue(ua.Variant(crack_mm, ua.VariantType.Double),
                                                  StatusCode=ua.StatusCode(status), SourceTimestamp=at))

    def write(self, crack_mm: float, cycles: int, at: datetime, status: int = ua.StatusCodes.Good) -> None:
        self.call(self._write(crack_mm, cycles, at, status))

    async def _stop(self) -> None:
        await self.server.stop()
        rest = [t for t in asyncio.all_tasks() if t is not asyncio.current_task()]  # sessions of clients gone
        for task in rest:
            task.cancel()
        await asyncio.gather(*rest, return_exceptions=True)

    def stop(self) -> None:
        try:
            self.call(self._stop())
        finally:
            self.loop.call_soon_threadsafe(self.loop.stop)
            self.thread.join(10)
            self.loop.close()


def _mm(cycles: float) -> float:
    return round(plate_crack(cycles) * 1000, 4)


def _stored(url: str, asset: str) -> list[dict[str, Any]]:
    return httpx.get(f"{url}/v1/assets/{asset}/measurements", params={"limit": 1000}, timeout=30).json()["items"]


def test_the_bridge_subscribed_to_a_server_stores_each_change_once_across_a_kill_and_dead_letters_a_bad_one(
        tmp_path: Path, mqtt_url: str, up: LiveServer):
    asset = httpx.post(f"{up.url}/v1/assets", json=asset_body(n_particles=200, seed=11), timeout=30).json()["id"]
    tag = uuid.uuid4().hex[:8]
    at = [START + timedelta(minutes=i) for i in range(10)]
    server = UaServer().start(_mm(5), 5, at[0])  # the gauge's value before the bridge starts
    ops = free_port()
    path = tmp_path / "bridge.toml"
    path.write_text(f"""\
[broker]
url = "{mqtt_url}"
client_id = "bridge-{tag}"

[service]
url = "{up.url}"
retry_max_s = 0.5

[queue]
path = "{tmp_path / 'queue.db'}"

[dead_letter]
topic = "resonance/dead-letter/{tag}"

[http]
listen = "127.0.0.1:{ops}"

[opcua]
url = "{server.url}"
publishing_ms = 50
sampling_ms = 10
reconnect_min_s = 0.2
reconnect_max_s = 1.0
""" + _source(asset))
    bridge = BridgeProcess(path, tmp_path / "bridge.log", ops)
    letters = Listener(mqtt_url, f"resonance/dead-letter/{tag}", f"dl-{tag}")
    try:
        bridge.start().wait_ready()
        assert bridge.ops("/readyz").json()["opcua"] == {"server": server.url, "state": "subscribed"}
        wait_until(lambda: len(_stored(up.url, asset)) == 1, 30, "the value the server held at the start")
        for i, cycles in ((1, 10), (2, 15)):
            server.write(_mm(cycles), cycles, at[i])
            wait_until(lambda n=i + 1: len(_stored(up.url, asset)) == n, 30, f"the change at {cycles} cycles")
        server.write(_mm(17), 17, at[3], status=ua.StatusCodes.BadSensorFailure)
        wait_until(lambda: letters.messages, 30, "the bad value dead-lettered")
        assert letters.messages[0]["reason"] == "malformed" and "BadSensorFailure" in letters.messages[0]["detail"]

        bridge.kill()  # a new subscription sends the current value again: a duplicate, not a second reading
        bridge.start().wait_ready()
        server.write(_mm(20), 20, at[4])
        wait_until(lambda: len(_stored(up.url, asset)) == 4, 30, "the change after the restart")
        assert bridge.metric("resonance_bridge_applied_total", source="rotor-crack") == 1  # since the restart
        assert len(letters.messages) == 1  # the restart's repeat of the bad value is a duplicate too

        server.stop()  # the server away: the bridge is not ready, and subscribes again once it is back
        wait_until(lambda: bridge.ops("/readyz").status_code == 503, 30, "the bridge not ready without its server")
        assert bridge.ops("/readyz").json()["opcua"]["state"] == "disconnected"
        assert bridge.metric("resonance_bridge_opcua_subscribed") == 0
        server = UaServer(server.port).start(_mm(20), 20, at[4])  # back, holding the last value
        bridge.wait_ready()
        server.write(_mm(25), 25, at[5])
        wait_until(lambda: len(_stored(up.url, asset)) == 5, 30, "the change after the server's restart")
        stored = _stored(up.url, asset)
        assert [(m["id"], m["cycles"]) for m in stored] == [(reading_id(CRACK, asset, "c1", at[i]), float(c))
                                                            for i, c in ((0, 5), (1, 10), (2, 15), (4, 20), (5, 25))]
        assert [m["value"] for m in stored] == [_mm(c) / 1000 for c in (5, 10, 15, 20, 25)]
        assert datetime.fromisoformat(stored[1]["timestamp"].replace("Z", "+00:00")) == at[1]
        assert bridge.metric("resonance_bridge_opcua_subscribed") == 1
        assert bridge.metric("resonance_bridge_duplicates_total", source="rotor-crack") >= 2
        assert "the OPC UA server at" in bridge.log.read_text()  # the lost connection, logged
    finally:
        letters.close()
        bridge.stop()
        server.stop()
