"""Sparkplug B without a broker: the payload schema against pysparkplug's bytes, and the reader's
births, aliases, deaths, rebirth requests, ids and units, its state across a restart."""

from __future__ import annotations

import textwrap
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import pytest

pytest.importorskip("google.protobuf", reason="Sparkplug B needs protobuf: pip install -e '.[bridge]'")

from app.bridge import sparkplug_b  # noqa: E402
from app.bridge.mapping import MappingError, SparkplugAddress, load_mapping  # noqa: E402
from app.bridge.ops import BridgeMetrics  # noqa: E402
from app.bridge.queue import ReadingQueue  # noqa: E402
from app.bridge.sparkplug import REBIRTH_RETRY_S, SparkplugReader, SparkplugTopic, reading_id  # noqa: E402
from tests.bridge import spb  # noqa: E402

T0 = 1772352000000  # 2026-03-01T08:00:00Z, in ms

# Made with pysparkplug 0.6.1 (DBirth / DData .encode()): a DBIRTH of four metrics (Double 12.79,
# Int64 5000, Int16 -12, Float 0.25; aliases 1-4) at seq 1, and a DDATA by alias without datatypes
# (13.04, 10000, -7) at seq 2. They pin the schema's field numbers and types to another implementation's.
PYSPARKPLUG_DBIRTH = bytes.fromhex(
    "0880a0a5c3ca3312210a0b437261636b2f446570746810011880a0a5c3ca33200a6914ae47e17a942940121e0a0e436f756e7465722f"
    "4379636c657310021880a0a5c3ca33200458882712150a0454656d7010031880a0a5c3ca33200250f4ff0312170a055369676d61100418"
    "80a0a5c3ca332009650000803e1801")
PYSPARKPLUG_DDATA = bytes.fromhex(
    "0880fd80c5ca33121210011880fd80c5ca336914ae47e17a142a40120c10021880fd80c5ca3358904e120d10031880fd80c5ca3350f9ff"
    "031802")


def test_the_schema_reads_what_pysparkplug_writes():
    birth = sparkplug_b.decode(PYSPARKPLUG_DBIRTH)
    assert (birth.timestamp, birth.seq) == (T0, 1)
    assert [(m.name, m.alias, m.datatype) for m in birth.metrics] == [
        ("Crack/Depth", 1, sparkplug_b.DOUBLE), ("Counter/Cycles", 2, sparkplug_b.INT64),
        ("Temp", 3, sparkplug_b.INT16), ("Sigma", 4, sparkplug_b.FLOAT)]
    assert [sparkplug_b.number(m, None) for m in birth.metrics] == [12.79, 5000.0, -12.0, 0.25]
    data = sparkplug_b.decode(PYSPARKPLUG_DDATA)
    assert data.seq == 2 and all(m.name is None and m.datatype is None for m in data.metrics)
    # without its datatype the Int16 is the unsigned field's number; with the birth's, a negative one
    assert [sparkplug_b.number(m, t) for m, t in zip(data.metrics, (10, 4, 2), strict=True)] == [13.04, 10000.0, -7.0]
    assert sparkplug_b.number(data.metrics[2], None) == 65529.0


def test_a_float_metric_is_the_decimal_its_sender_wrote():
    for written, read in ((0.05, 0.05), (12.79, 12.79), (1e-7, 1e-7), (3.4e38, 3.4e38), (-0.3, -0.3),
                          (16777217.0, 16777216.0)):  # the last has no Float of its own
        (m,) = sparkplug_b.decode(spb.payload([{"name": "x", "datatype": sparkplug_b.FLOAT, "value": written}],
                                              timestamp=T0, seq=1)).metrics
        assert sparkplug_b.number(m, None) == read
        if written == 0.05:
            assert m.value != 0.05  # the Float's bits, as protobuf gives them


def test_the_rebirth_request_is_the_specifications_metric():
    request = sparkplug_b.decode(sparkplug_b.rebirth_request(T0))
    assert request.timestamp == T0 and request.seq is None
    (m,) = request.metrics
    assert (m.name, m.datatype, m.field, m.value) == ("Node Control/Rebirth", sparkplug_b.BOOLEAN, "boolean_value",
                                                      True)


@pytest.mark.parametrize("raw", [b"\xff\xff\xff", b"{\"crack_mm\": 1}", b"\x12\x05\x0a\x03ab"])
def test_bytes_that_are_no_payload_are_refused(raw: bytes):
    with pytest.raises(sparkplug_b.BadPayload, match="not a Sparkplug B"):
        sparkplug_b.decode(raw)


def test_a_metric_that_is_no_number_says_why():
    text = sparkplug_b.decode(spb.payload([{"name": "x", "datatype": sparkplug_b.STRING, "value": "13.9"}],
                                          timestamp=T0, seq=1)).metrics[0]
    null = sparkplug_b.decode(spb.payload([{"name": "x", "datatype": sparkplug_b.DOUBLE, "value": None}],
                                          timestamp=T0, seq=1)).metrics[0]
    nan = sparkplug_b.decode(spb.payload([{"name": "x", "datatype": sparkplug_b.DOUBLE, "value": float("nan")}],
                                         timestamp=T0, seq=1)).metrics[0]
    with pytest.raises(ValueError, match="is a String, not a number"):
        sparkplug_b.number(text, None)
    with pytest.raises(ValueError, match="is_null"):
        sparkplug_b.number(null, None)
    with pytest.raises(ValueError, match="not a finite number"):
        sparkplug_b.number(nan, None)


def test_topics_of_the_namespace():
    assert SparkplugTopic.parse("spBv1.0/g/DDATA/n/d") == SparkplugTopic("g", "DDATA", "n", "d")
    assert SparkplugTopic.parse("spBv1.0/g/NBIRTH/n") == SparkplugTopic("g", "NBIRTH", "n", None)
    for other in ("spBv1.0/STATE/host", "spBv1.0/g/DDATA/n", "spBv1.0/g/NDATA/n/d", "spAv1.0/g/NDATA/n",
                  "spBv1.0/g/XDATA/n"):
        assert SparkplugTopic.parse(other) is None


# --- the reader ----------------------------------------------------------------------------------------

MAPPING = """\
[broker]
client_id = "b"

[dead_letter]
topic = "resonance/dead-letter"
""" + spb.source_toml(asset="a-1") + """
[[sources]]
name = "node-load"
sparkplug = "plant-a/unit3-edge"
kind = "load"
asset = "a-1"
component = "c1"
value = "Load/Range kN"
unit = "kN"
cycles = "Counter/Cycles"
"""


class Clock:
    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


class Rig:
    """A reader over a queue file, its commands kept, each message's state committed as the intake does."""

    def __init__(self, tmp_path: Path) -> None:
        path = tmp_path / "m.toml"
        path.write_text(MAPPING)
        self.mapping = load_mapping(path, {})
        self.queue = ReadingQueue(tmp_path / "q.db", 1000)
        self.conn = self.queue.connect()
        self.metrics = BridgeMetrics()
        self.commands: list[tuple[str, bytes, int]] = []
        self.clock = Clock()
        self.reader = self._reader()

    def _reader(self) -> SparkplugReader:
        return SparkplugReader(self.mapping, lambda t, p, q: self.commands.append((t, p, q)), self.metrics,
                               self.conn, self.clock)

    def restart(self) -> None:
        self.reader = self._reader()

    def send(self, kind: str, payload: bytes, device: str | None = spb.DEVICE) -> Any:
        read = self.reader.read(spb.topic(kind, device=device), payload)
        self.queue.put(self.conn, [(r, 0.0) for r in read.readings], lambda c: self.reader.save(c, [read]))
        return read

    def status(self) -> str:
        return self.reader.health()["rotor-crack"]["status"]

    def metric(self, name: str, **labels: str) -> float:
        return self.metrics.registry.get_sample_value(name, labels) or 0.0

    def rebirths(self) -> list[str]:
        assert all(q == 0 for _, _, q in self.commands)
        for _, payload, _ in self.commands:
            (m,) = sparkplug_b.decode(payload).metrics
            assert (m.name, m.value) == ("Node Control/Rebirth", True)
        return [t for t, _, _ in self.commands]


@pytest.fixture
def rig(tmp_path: Path) -> Rig:
    return Rig(tmp_path)


def _born(rig: Rig, bdseq: int = 7, at: int = T0) -> None:
    rig.send("NBIRTH", spb.nbirth(bdseq, at, {"Load/Range kN": (20, sparkplug_b.DOUBLE),
                                              "Counter/Cycles": (21, sparkplug_b.INT64)}), device=None)
    rig.send("DBIRTH", spb.dbirth(1, at))


def test_births_then_data_by_alias_give_readings_in_metres_with_ids_of_bdseq_seq_and_timestamp(rig: Rig):
    _born(rig)
    assert rig.status() == "online" and rig.reader.health()["rotor-crack"]["bdseq"] == 7
    read = rig.send("DDATA", spb.ddata(2, T0 + 1000, {"Crack/Depth mm": 12.79, "Crack/Sigma mm": 0.25,
                                                      "Counter/Cycles": 5000, "Temperature": -4}))
    assert read.rejected == [] and read.dropped == []
    (r,) = read.readings
    rid = reading_id(SparkplugAddress("plant-a", "unit3-edge", "hp-rotor"), "Crack/Depth mm", 7, 2, T0 + 1000)
    assert r.reading_id == rid and rid.startswith("spb:") and len(rid) == 44
    assert r.kind == "measurement" and r.asset == "a-1" and r.source == "rotor-crack"
    assert r.body == {"component": "c1", "cycles": 5000.0, "value": 12.79 / 1000, "sigma_m": 0.25 / 1000, "id": rid,
                      "timestamp": datetime(2026, 3, 1, 8, 0, 1, tzinfo=timezone.utc).isoformat()}
    # the edge node's own metric, from NDATA, in kN: a load record in newtons
    (load,) = rig.send("NDATA", spb.ddata(3, T0 + 2000, {"Load/Range kN": 13.2, "Counter/Cycles": 5100},
                                          aliases={"Load/Range kN": 20, "Counter/Cycles": 21}), device=None).readings
    assert load.kind == "load" and load.body["load"] == {"delta_p_n": 13200.0} and load.body["cycles"] == 5100.0
    assert rig.commands == []


def test_the_edge_nodes_own_data_feeds_only_its_own_sources(rig: Rig):
    """A metric of the node's NDATA with the name of a device source's metric is not that device's."""
    rig.send("NBIRTH", spb.nbirth(7, T0, {"Crack/Depth mm": (30, sparkplug_b.DOUBLE),
                                          "Counter/Cycles": (21, sparkplug_b.INT64),
                                          "Load/Range kN": (20, sparkplug_b.DOUBLE)}), device=None)
    rig.send("DBIRTH", spb.dbirth(1, T0))
    read = rig.send("NDATA", spb.ddata(2, T0 + 1000, {"Crack/Depth mm": 12.79, "Counter/Cycles": 5000,
                                                      "Load/Range kN": 13.2},
                                       aliases={"Crack/Depth mm": 30, "Counter/Cycles": 21, "Load/Range kN": 20}),
                    device=None)
    assert [r.source for r in read.readings] == ["node-load"] and read.rejected == []
    assert sorted(read.sources) == ["node-load", "rotor-crack"]  # both count it as received


def test_ids_differ_by_each_part_of_the_source_identity():
    a = SparkplugAddress("g", "n", "d")
    ids = {reading_id(a, "m", 1, 2, 3), reading_id(a, "m", 2, 2, 3), reading_id(a, "m", 1, 3, 3),
           reading_id(a, "m", 1, 2, 4), reading_id(a, "m2", 1, 2, 3), reading_id(SparkplugAddress("g", "n", None),
                                                                                  "m", 1, 2, 3)}
    assert len(ids) == 6 and reading_id(a, "m", 1, 2, 3) == reading_id(SparkplugAddress("g", "n", "d"), "m", 1, 2, 3)


def test_a_message_delivered_again_is_a_duplicate_and_changes_nothing(rig: Rig):
    _born(rig)
    message = spb.ddata(2, T0 + 1000, {"Crack/Depth mm": 12.79, "Counter/Cycles": 5000})
    assert len(rig.send("DDATA", message).readings) == 1
    again = rig.send("DDATA", message)
    assert again.duplicate and again.readings == [] and rig.commands == []  # no seq gap either
    # and after a restart of the bridge, from the queue file
    rig.restart()
    assert rig.send("DDATA", message).duplicate
    after = rig.send("DDATA", spb.ddata(3, T0 + 2000, {"Crack/Depth mm": 12.8, "Counter/Cycles": 5100}))
    assert len(after.readings) == 1
    assert rig.commands == []


def test_an_unknown_alias_asks_for_a_rebirth_and_nothing_is_applied_until_the_birth(rig: Rig):
    _born(rig)
    read = rig.send("DDATA", spb.ddata(2, T0 + 1000, {"Crack/Depth mm": 12.79, "Counter/Cycles": 5000},
                                       aliases={"Crack/Depth mm": 9}))
    assert read.readings == [] and [d.reason for d in read.dropped] == ["unknown_alias"]
    assert "alias 9" in read.dropped[0].detail
    assert rig.rebirths() == ["spBv1.0/plant-a/NCMD/unit3-edge"] and rig.status() == "awaiting_rebirth"
    assert rig.metric("resonance_bridge_sparkplug_rebirth_requests_total", reason="alias") == 1
    # known aliases now, but the device's aliases are out of date until its birth: not applied, not asked again
    later = rig.send("DDATA", spb.ddata(3, T0 + 2000, {"Crack/Depth mm": 12.8, "Counter/Cycles": 5100}))
    assert later.readings == [] and [d.reason for d in later.dropped] == ["awaiting_rebirth"]
    assert len(rig.commands) == 1
    rig.clock.now += REBIRTH_RETRY_S + 1  # no birth in time: asked again
    rig.send("DDATA", spb.ddata(4, T0 + 3000, {"Crack/Depth mm": 12.8, "Counter/Cycles": 5200}))
    assert len(rig.commands) == 2
    # the rebirth: the births again (a new NBIRTH with the same bdSeq, seq 0), alias 9 now the crack's
    rig.send("NBIRTH", spb.nbirth(7, T0 + 4000), device=None)
    assert rig.status() == "unborn"
    rig.send("DBIRTH", spb.dbirth(1, T0 + 4000, {**spb.METRICS, "Crack/Depth mm": (9, sparkplug_b.DOUBLE)}))
    (r,) = rig.send("DDATA", spb.ddata(2, T0 + 5000, {"Crack/Depth mm": 12.9, "Counter/Cycles": 5300},
                                       aliases={"Crack/Depth mm": 9})).readings
    assert r.body["value"] == 12.9 / 1000 and rig.status() == "online" and len(rig.commands) == 2


def test_a_seq_gap_asks_for_a_rebirth_and_the_message_is_read(rig: Rig):
    _born(rig)
    rig.send("DDATA", spb.ddata(2, T0 + 1000, {"Crack/Depth mm": 12.79, "Counter/Cycles": 5000}))
    gap = rig.send("DDATA", spb.ddata(5, T0 + 2000, {"Crack/Depth mm": 12.8, "Counter/Cycles": 5100}))
    assert len(gap.readings) == 1 and rig.rebirths() == ["spBv1.0/plant-a/NCMD/unit3-edge"]
    assert rig.metric("resonance_bridge_sparkplug_rebirth_requests_total", reason="seq") == 1
    # the count goes on from there, and wraps from 255 to 0
    rig.clock.now += REBIRTH_RETRY_S + 1
    seq = 5
    for i in range(255):
        seq = (seq + 1) % 256
        rig.send("DDATA", spb.ddata(seq, T0 + 3000 + i, {"Temperature": 1}))
    assert seq == 4 and len(rig.commands) == 1
    # a message of another device of the node counts in the node's seq too
    rig.send("DDATA", spb.ddata(5, T0 + 9000, {"Temperature": 1}), device="other-device")
    rig.send("DDATA", spb.ddata(7, T0 + 9001, {"Temperature": 1}), device="other-device")
    assert len(rig.commands) == 2


def test_a_ddeath_makes_the_device_stale_until_its_next_dbirth(rig: Rig):
    _born(rig)
    rig.send("DDEATH", spb.ddeath(2, T0 + 1000))
    assert rig.status() == "stale" and rig.reader.health()["rotor-crack"]["why"] == "DDEATH"
    assert rig.metric("resonance_bridge_sparkplug_stale", source="rotor-crack") == 1
    late = rig.send("DDATA", spb.ddata(3, T0 + 2000, {"Crack/Depth mm": 12.8, "Counter/Cycles": 5100}))
    assert late.readings == [] and [d.reason for d in late.dropped] == ["stale"]
    rig.send("DBIRTH", spb.dbirth(4, T0 + 3000))
    assert rig.status() == "online" and rig.metric("resonance_bridge_sparkplug_stale", source="rotor-crack") == 0
    assert len(rig.send("DDATA", spb.ddata(5, T0 + 4000, {"Crack/Depth mm": 12.9,
                                                          "Counter/Cycles": 5200})).readings) == 1


def test_an_ndeath_of_the_session_makes_every_device_stale_and_an_old_will_is_ignored(rig: Rig):
    _born(rig, bdseq=7)
    rig.send("NDEATH", spb.ndeath(6, T0 + 1000), device=None)  # the will of the connection before
    assert rig.status() == "online"
    rig.send("NDEATH", spb.ndeath(7, T0 + 1000), device=None)
    assert rig.status() == "stale" and rig.reader.health()["node-load"]["status"] == "stale"
    rig.restart()  # kept in the queue file
    assert rig.status() == "stale" and rig.metric("resonance_bridge_sparkplug_stale", source="rotor-crack") == 1
    _born(rig, bdseq=8, at=T0 + 60_000)
    assert rig.status() == "online" and rig.reader.health()["rotor-crack"]["bdseq"] == 8


def test_data_before_any_birth_asks_for_one(rig: Rig):
    read = rig.send("DDATA", spb.ddata(2, T0, {"Crack/Depth mm": 12.79, "Counter/Cycles": 5000}))
    assert read.readings == [] and [d.reason for d in read.dropped] == ["unborn"]
    assert rig.rebirths() == ["spBv1.0/plant-a/NCMD/unit3-edge"] and rig.status() == "unborn"


def test_what_cannot_be_read_is_rejected_with_its_reason(rig: Rig):
    _born(rig)
    bad = rig.reader.read(spb.topic("DDATA"), b"\xff\xff")
    assert [r.source for r in bad.rejected] == ["rotor-crack"] and "not a Sparkplug B" in bad.rejected[0].reason
    no_cycles = rig.send("DDATA", spb.ddata(2, T0, {"Crack/Depth mm": 12.79}))
    assert "no 'Counter/Cycles' metric" in no_cycles.rejected[0].reason and no_cycles.readings == []
    text = rig.send("DDATA", spb.payload([{"alias": 1, "timestamp": T0, "datatype": sparkplug_b.STRING,
                                           "value": "13.9"}, {"alias": 3, "timestamp": T0, "value": 5}],
                                         timestamp=T0, seq=3))
    assert text.rejected[0].reason == "the metric 'Crack/Depth mm' is a String, not a number"
    no_seq = rig.send("DDATA", spb.payload([], timestamp=T0, seq=None))
    assert no_seq.rejected[0].reason == "a DDATA without seq"
    big = rig.send("DDATA", spb.payload([], timestamp=T0, seq=256))
    assert big.rejected[0].reason == "a DDATA with seq 256, not 0-255"
    # the bad ones did not count in the seq: the next one is no gap
    assert len(rig.send("DDATA", spb.ddata(4, T0 + 1, {"Crack/Depth mm": 12.8, "Counter/Cycles": 5001})).readings) == 1
    assert rig.commands == []


def test_the_bridges_own_commands_and_other_nodes_are_passed_over(rig: Rig):
    _born(rig)
    assert rig.reader.read("spBv1.0/plant-a/NCMD/unit3-edge", sparkplug_b.rebirth_request(T0)).node_key is None
    other = rig.reader.read("spBv1.0/plant-a/DDATA/other-edge/d", b"\xff")
    assert other.rejected == [] and other.readings == [] and other.sources == [""]
    assert rig.reader.read("spBv1.0/STATE/host", b"ONLINE").rejected == []


# --- the mapping -----------------------------------------------------------------------------------------

BASE = """\
[broker]
client_id = "b"
"""


def _problems(tmp_path: Path, sources: str) -> list[str]:
    path = tmp_path / "m.toml"
    path.write_text(BASE + textwrap.dedent(sources))
    with pytest.raises(MappingError) as caught:
        load_mapping(path, {})
    return [str(p).split(": ", 1)[1] for p in caught.value.problems]


def test_a_sparkplug_source_reads_into_its_address_and_subscription(tmp_path: Path):
    path = tmp_path / "m.toml"
    path.write_text(MAPPING)
    m = load_mapping(path, {})
    crack, load = m.sources
    assert crack.sparkplug == SparkplugAddress("plant-a", "unit3-edge", "hp-rotor") and load.sparkplug is not None
    assert load.sparkplug.device is None and str(load.sparkplug) == "plant-a/unit3-edge"
    assert m.filters == ("spBv1.0/plant-a/+/unit3-edge/#",)
    assert crack.value == ("Crack/Depth mm",) and crack.sigma == ("Crack/Sigma mm",)
    assert crack.convert(12.79) == 12.79 / 1000
    assert m.matching("spBv1.0/plant-a/DDATA/unit3-edge/hp-rotor") == []  # never read as JSON


@pytest.mark.parametrize(("keys", "expected"), [
    ('sparkplug = "plant-a/unit3-edge/hp-rotor/extra"',
     "sources[0].sparkplug: 'plant-a/unit3-edge/hp-rotor/extra' is not a Sparkplug B address"),
    ('sparkplug = "plant-a//hp-rotor"', "sources[0].sparkplug: 'plant-a//hp-rotor' is not a Sparkplug B address"),
    ('sparkplug = "plant-a/unit+3/hp-rotor"', "sources[0].sparkplug: 'unit+3' in 'plant-a/unit+3/hp-rotor' is not a"),
    ('sparkplug = "g/n/d"\ntopic = "plant/x"', "sources[0].sparkplug: give one of topic (an MQTT topic with JSON "
                                               "payloads), sparkplug"),
    ('sparkplug = "g/n/d"\ntimestamp = "ts"', "sources[0].timestamp: a Sparkplug B source takes each reading's time "
                                              "from its metric's timestamp"),
    ('sparkplug = "g/n/d"\ntimestamp_unit = "ms"', "sources[0].timestamp_unit: a Sparkplug B source takes"),
    ('sparkplug = "g/n/d"\ncomponent = "{part}"\ncomponents = ["c1"]', "sources[0].components: a Sparkplug B source "
                                                                       "names its component"),
    ('sparkplug = "g/n/d"\nvalue = " "', "sources[0].value: ' ' is not a metric name"),
    ('sparkplug = "g/n/d"\ncycles = "Crack/Depth mm"', "sources[0].cycles: value, cycles, sigma and stress_ratio "
                                                       "name different metrics"),
    ('topic = "spBv1.0/g/DDATA/n/d"\ntimestamp = "ts"', "sources[0].topic: 'spBv1.0/g/DDATA/n/d' is in the "
                                                        "Sparkplug B namespace"),
    ('name = "x"', "sources[0].topic: is missing: give topic (an MQTT topic with JSON payloads), sparkplug"),
    ('topic = "plant/x"', "sources[0].timestamp: is missing"),
])
def test_bad_sparkplug_entries_are_refused_naming_the_field_and_its_line(tmp_path: Path, keys: str, expected: str):
    defaults = {"component": 'component = "c1"', "value": 'value = "Crack/Depth mm"', "cycles": 'cycles = "Cycles"'}
    lines = keys.splitlines()
    for key, line in defaults.items():
        if not any(given.startswith(f"{key} ") for given in lines):
            lines.append(line)
    text = "[[sources]]\n" + "\n".join(["asset = \"a-1\"", 'unit = "mm"'] + lines) + "\n"
    problems = _problems(tmp_path, text)
    assert any(p.startswith(expected) for p in problems), problems
    # and the line is that of the key named (or of its source, for a key that is missing)
    full = BASE + text
    file_lines = full.splitlines()
    (problem,) = [p for p in problems if p.startswith(expected)]
    path = tmp_path / "m.toml"
    with pytest.raises(MappingError) as caught:
        load_mapping(path, {})
    (found,) = [p for p in caught.value.problems if str(p).split(": ", 1)[1] == problem]
    key = problem.split(":", 1)[0].split(".", 1)[1]
    expected_line = next((i + 1 for i, line in enumerate(file_lines) if line.startswith(f"{key} ")),
                         file_lines.index("[[sources]]") + 1)
    assert found.line == expected_line, (found, expected_line)
