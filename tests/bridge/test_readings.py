"""From a message to readings: units, the id from the source's identity, and what is malformed."""

from __future__ import annotations

import json
from datetime import datetime, timezone
from pathlib import Path

import pytest

from app.bridge.mapping import load_mapping
from app.bridge.readings import reading_id, readings_of
from tests.bridge.mappings import COUNTER, GOOD

TOPIC = "plant/unit3/rotor/crack"


@pytest.fixture
def mapping(tmp_path: Path):
    path = tmp_path / "m.toml"
    path.write_text(GOOD)
    return load_mapping(path, {"PLANT_KEY": "k"})


def _one(mapping, payload, topic: str = TOPIC):
    raw = payload if isinstance(payload, bytes) else json.dumps(payload).encode()
    return readings_of(mapping, topic, raw)


def test_a_crack_reading_in_mm_is_posted_in_metres_with_its_sigma_and_time(mapping):
    readings, rejected = _one(mapping, {"ts": "2026-03-01T08:00:00Z", "counter": {"cycles": 5000},
                                        "data": {"crack_mm": 12.79, "sigma_mm": 0.2}})
    assert rejected == []
    (r,) = readings
    assert r.kind == "measurement" and r.asset == "1b2c" and r.source == "rotor-crack"
    assert r.body == {"component": "rotor", "cycles": 5000.0, "value": 12.79 / 1000, "sigma_m": 0.2 / 1000,
                      "id": r.reading_id, "timestamp": "2026-03-01T08:00:00+00:00"}


def test_an_optional_sigma_may_be_absent_or_null(mapping):
    for data in ({"crack_mm": 12.79}, {"crack_mm": 12.79, "sigma_mm": None}):
        (r,), _ = _one(mapping, {"ts": "2026-03-01T08:00:00Z", "counter": {"cycles": 5000}, "data": data})
        assert "sigma_m" not in r.body


def test_the_id_is_the_topic_component_and_instant_so_a_repeat_is_the_same_reading(mapping):
    base = {"counter": {"cycles": 5000}, "data": {"crack_mm": 12.79}}
    (a,), _ = _one(mapping, {**base, "ts": "2026-03-01T08:00:00Z"})
    (b,), _ = _one(mapping, {**base, "ts": "2026-03-01T09:00:00+01:00"})  # the same instant
    (c,), _ = _one(mapping, {**base, "ts": "2026-03-01T08:00:00.001Z"})
    (d,), _ = _one(mapping, {**base, "ts": "2026-03-01T08:00:00Z"}, topic="plant/unit3/casing/crack")
    assert a.reading_id == b.reading_id != c.reading_id != d.reading_id
    assert a.reading_id == reading_id(TOPIC, "rotor", datetime(2026, 3, 1, 8, tzinfo=timezone.utc))
    assert a.reading_id.startswith("mqtt:") and len(a.reading_id) == 45
    long_topic = "plant/" + "x" * 5000 + "/rotor/crack"
    assert len(reading_id(long_topic, "rotor", datetime.now(timezone.utc))) == 45


def test_a_load_in_kn_is_a_force_range_in_newtons_with_an_epoch_ms_time(mapping):
    (r,), rejected = _one(mapping, {"t_ms": 1772352000000, "cycles": 20000, "range_kn": 13.2},
                          topic="plant/unit3/rotor/load")
    assert rejected == [] and r.kind == "load"
    assert r.body == {"component": "rotor", "cycles": 20000.0, "load": {"delta_p_n": 13200.0}, "id": r.reading_id}
    assert r.reading_id == reading_id("plant/unit3/rotor/load", "rotor",
                                      datetime(2026, 3, 1, 8, tzinfo=timezone.utc))


@pytest.mark.parametrize(("payload", "reason"), [
    (b"\xff\xfe", "not UTF-8"),
    (b"crack=12.7", "not JSON"),
    (b"[1, 2]", "not an object"),
    (b'{"ts": "2026-03-01T08:00:00Z", "counter": {"cycles": 5000}, "data": {"crack_mm": NaN}}', "NaN"),
    (b'{"ts": "2026-03-01T08:00:00Z", "counter": {"cycles": 5000}, "data": {"crack_mm": Infinity}}', "Infinity"),
    ({"ts": "2026-03-01T08:00:00Z", "counter": {"cycles": 5000}, "data": {}}, "no field 'data.crack_mm'"),
    ({"ts": "2026-03-01T08:00:00Z", "counter": {}, "data": {"crack_mm": 1}}, "no field 'counter.cycles'"),
    ({"ts": "2026-03-01T08:00:00Z", "counter": {"cycles": True}, "data": {"crack_mm": 1}}, "not a number"),
    ({"ts": "yesterday", "counter": {"cycles": 1}, "data": {"crack_mm": 1}}, "not an ISO 8601 time"),
    ({"ts": 1e300, "counter": {"cycles": 1}, "data": {"crack_mm": 1}}, "outside the times"),
    ({"counter": {"cycles": 1}, "data": {"crack_mm": 1}}, "no field 'ts'"),
])
def test_a_malformed_payload_gives_a_reason_and_no_reading(mapping, payload, reason: str):
    readings, rejected = _one(mapping, payload)
    assert readings == []
    (r,) = rejected
    assert r.source == "rotor-crack" and reason in r.reason, r.reason


def test_a_topic_no_source_reads_or_a_component_outside_the_list_is_rejected(mapping):
    readings, rejected = _one(mapping, {"ts": 1}, topic="plant/unit9/rotor/crack")
    assert readings == [] and rejected[0].source == "" and "no source" in rejected[0].reason
    readings, rejected = _one(mapping, {"ts": 1}, topic="plant/unit3/blade/crack")
    assert readings == [] and "'blade'" in rejected[0].reason and "rotor, casing" in rejected[0].reason





@pytest.fixture
def counted(tmp_path: Path):
    path = tmp_path / "counted.toml"
    path.write_text(GOOD.replace('cycles = "counter.cycles"\n', "", 1) + COUNTER)
    return load_mapping(path, {"PLANT_KEY": "k"})


def test_a_reading_without_cycles_takes_its_components_latest_counter_value(counted):
    counters: dict[tuple[str, str], float] = {}
    crack = json.dumps({"ts": "2026-03-01T08:00:00Z", "data": {"crack_mm": 12.79}}).encode()
    readings, (rejected,) = readings_of(counted, TOPIC, crack, counters)
    assert readings == [] and "no count has come from the cycle counter of component 'rotor' yet" in rejected.reason
    for part, count in (("rotor", 5000), ("casing", 7), ("rotor", 5200)):
        assert readings_of(counted, f"plant/unit3/{part}/cycles", json.dumps({"count": count}).encode(),
                           counters) == ([], [])
    assert counters == {("1b2c", "rotor"): 5200.0, ("1b2c", "casing"): 7.0}
    (r,), rejected = readings_of(counted, TOPIC, crack, counters)
    assert rejected == [] and r.body["cycles"] == 5200.0 and r.body["value"] == 12.79 / 1000
    readings, (bad,) = readings_of(counted, "plant/unit3/rotor/cycles", b'{"count": "many"}', counters)
    assert readings == [] and bad.source == "rotor-cycles" and "not a number" in bad.reason
    assert counters[("1b2c", "rotor")] == 5200.0
