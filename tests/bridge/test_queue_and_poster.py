"""The local queue (order, bound, a restart, a repeat) and the poster that drains it: a refused
reading is dead-lettered and the others go on in order, an unavailable service is tried again."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import httpx
import pytest

from app.bridge.intake import DeadLetters
from app.bridge.ops import BridgeMetrics
from app.bridge.poster import Poster, groups
from app.bridge.queue import Queued, ReadingQueue
from app.bridge.readings import Reading
from app.client import NO_RETRIES, ResonanceClient
from tests.bridge.live import wait_until


def _reading(i: int, source: str = "s", kind: str = "measurement", asset: str = "a-1") -> Reading:
    body = {"component": "c1", "cycles": float(i), "value": 0.01 + i * 1e-5, "id": f"mqtt:{i}"}
    return Reading(f"mqtt:{i}", kind, asset, source, "t/c1", body)  # type: ignore[arg-type]


def test_the_queue_keeps_order_and_bound_and_survives_a_reopen(tmp_path: Path):
    path = tmp_path / "q" / "queue.db"
    q = ReadingQueue(path, limit=5)
    conn = q.connect()
    assert q.put(conn, [(_reading(i), 100.0 + i) for i in range(3)]) == [True, True, True]
    assert q.put(conn, [(_reading(1), 200.0), (_reading(3), 201.0)]) == [False, True]  # a repeat is kept once
    assert q.count == 4 and q.room() == 1
    assert q.oldest_age_s(now=110.0) == 10.0
    conn.close()

    again = ReadingQueue(path, limit=5)
    conn = again.connect()
    head = again.head(conn, 10)
    assert [h.reading.reading_id for h in head] == ["mqtt:0", "mqtt:1", "mqtt:2", "mqtt:3"]
    assert head[0].reading == _reading(0) and again.count == 4
    again.remove(conn, head[:2])
    assert again.count == 2 and [h.reading.reading_id for h in again.head(conn, 10)] == ["mqtt:2", "mqtt:3"]
    assert again.oldest_age_s(now=110.0) == 8.0
    again.set_subscriptions(conn, ["a/+", "b/#"])
    assert again.subscriptions(conn) == {"a/+", "b/#"}


class Service:
    """A mock service: answers each batch as ``answer`` says, keeping what it stored."""

    def __init__(self, refuse: set[str] | None = None, unavailable: int = 0, loc: bool = True) -> None:
        self.refuse, self.unavailable, self.loc = refuse or set(), unavailable, loc
        self.batches: list[list[str]] = []
        self.assets: list[str] = []
        self.stored: list[str] = []

    def __call__(self, request: httpx.Request) -> httpx.Response:
        items = json.loads(request.content)["measurements"]
        self.assets.append(request.url.path.split("/")[3])
        ids = [m["id"] for m in items]
        self.batches.append(ids)
        if self.unavailable:
            self.unavailable -= 1
            return httpx.Response(503, json={"status": 503, "title": "Service Unavailable", "detail": "database"})
        for i, rid in enumerate(ids):
            if rid in self.refuse:
                errors = [{"loc": ["body", "measurements", i, "value"], "msg": "too big"}] if self.loc else []
                return httpx.Response(422, json={"status": 422, "title": "Unprocessable Content",
                                                 "detail": f"{rid} is impossible", "errors": errors})
        self.stored.extend(ids)
        return httpx.Response(200, json={"applied": len(ids), "duplicates": 0,
                                         "state": {"asset_id": "a-1", "components": []}})


def _drain(tmp_path: Path, service: Service, readings: list[Reading],
           limit: int = 100) -> tuple[list[tuple[str, Any]], BridgeMetrics]:
    q = ReadingQueue(tmp_path / "queue.db", limit=limit)
    conn = q.connect()
    q.put(conn, [(r, time.time()) for r in readings])
    letters: list[tuple[str, Any]] = []
    metrics = BridgeMetrics()
    dead = DeadLetters("dl", lambda topic, payload: letters.append((topic, json.loads(payload))), metrics)
    client = ResonanceClient("http://svc", transport=httpx.MockTransport(service), retry=NO_RETRIES)
    poster = Poster(q, client, batch=50, retry_max_s=0.2, dead_letters=dead, metrics=metrics)
    poster.start()
    try:
        wait_until(lambda: q.count == 0, 20, "the queue drained")
    finally:
        poster.stop()
        client.close()
    return letters, metrics


def test_a_refused_reading_is_dead_lettered_and_the_rest_go_on_in_order(tmp_path: Path):
    service = Service(refuse={"mqtt:2"})
    letters, metrics = _drain(tmp_path, service, [_reading(i) for i in range(5)])
    assert service.stored == ["mqtt:0", "mqtt:1", "mqtt:3", "mqtt:4"]
    assert service.batches == [["mqtt:0", "mqtt:1", "mqtt:2", "mqtt:3", "mqtt:4"], ["mqtt:0", "mqtt:1"],
                               ["mqtt:2", "mqtt:3", "mqtt:4"], ["mqtt:3", "mqtt:4"]]
    (topic, letter), = letters
    assert topic == "dl" and letter["reason"] == "refused" and letter["status"] == 422
    assert letter["detail"] == "mqtt:2 is impossible" and letter["reading"]["id"] == "mqtt:2"
    assert letter["problem"]["errors"][0]["loc"] == ["body", "measurements", 0, "value"]
    assert metrics.refused.labels("s", "422")._value.get() == 1
    assert metrics.applied.labels("s")._value.get() == 4


def test_a_refusal_naming_no_item_is_found_one_reading_at_a_time(tmp_path: Path):
    service = Service(refuse={"mqtt:1"}, loc=False)
    letters, _ = _drain(tmp_path, service, [_reading(i) for i in range(3)])
    assert service.stored == ["mqtt:0", "mqtt:2"]
    assert [letter["reading"]["id"] for _, letter in letters] == ["mqtt:1"]


def test_an_unavailable_service_is_tried_again_and_readings_of_two_sources_go_apart(tmp_path: Path):
    service = Service(unavailable=3)
    readings = [_reading(0, "a"), _reading(1, "a"), _reading(2, "b"), _reading(3, "a")]
    letters, metrics = _drain(tmp_path, service, readings)
    assert letters == [] and service.stored == ["mqtt:0", "mqtt:1", "mqtt:2", "mqtt:3"]
    assert service.batches[:4] == [["mqtt:0", "mqtt:1"]] * 4 and service.batches[4:] == [["mqtt:2"], ["mqtt:3"]]
    assert metrics.service_retries._value.get() == 3 and metrics.service_up._value.get() == 1


def test_readings_that_alternate_between_assets_share_requests_in_each_assets_order(tmp_path: Path):
    service = Service()
    readings = [_reading(i, asset=f"a-{i % 3}") for i in range(9)]
    letters, metrics = _drain(tmp_path, service, readings)
    assert letters == [] and sorted(service.stored) == sorted(r.reading_id for r in readings)
    assert service.batches == [["mqtt:0", "mqtt:3", "mqtt:6"], ["mqtt:1", "mqtt:4", "mqtt:7"],
                               ["mqtt:2", "mqtt:5", "mqtt:8"]]
    assert service.assets == ["a-0", "a-1", "a-2"]
    assert metrics.applied.labels("s")._value.get() == 9


def test_a_refusal_of_one_asset_holds_back_only_that_assets_later_readings(tmp_path: Path):
    service = Service(refuse={"mqtt:2"})
    readings = [_reading(0, asset="x"), _reading(1, asset="y"), _reading(2, asset="x"), _reading(3, asset="y"),
                _reading(4, asset="x")]
    letters, _ = _drain(tmp_path, service, readings)
    assert [letter["reading"]["id"] for _, letter in letters] == ["mqtt:2"]
    assert [i for i in service.stored if i in {"mqtt:0", "mqtt:4"}] == ["mqtt:0", "mqtt:4"]
    assert sorted(service.stored) == ["mqtt:0", "mqtt:1", "mqtt:3", "mqtt:4"]
    assert service.batches[:2] == [["mqtt:0", "mqtt:2", "mqtt:4"], ["mqtt:1", "mqtt:3"]]


def test_groups_keep_an_assets_run_of_one_kind_and_source(tmp_path: Path):
    readings = [_reading(0, "s"), _reading(1, "s", asset="b"), _reading(2, "t"), _reading(3, "s"),
                _reading(4, "s", asset="b")]
    head = [Queued(i, r, 0.0) for i, r in enumerate(readings)]
    assert [[q.seq for q in g] for g in groups(head)] == [[0], [1, 4]]  # a-1's reading 3 waits behind 2
    assert [[q.seq for q in g] for g in groups(head, {"b": 1})] == [[0], [1]]


def test_a_linger_gathers_readings_that_come_apart_into_one_request(tmp_path: Path):
    service = Service()
    q = ReadingQueue(tmp_path / "queue.db", limit=100)
    conn = q.connect()
    metrics = BridgeMetrics()
    dead = DeadLetters("dl", lambda topic, payload: None, metrics)
    client = ResonanceClient("http://svc", transport=httpx.MockTransport(service), retry=NO_RETRIES)
    poster = Poster(q, client, batch=50, retry_max_s=0.2, dead_letters=dead, metrics=metrics, linger_s=1.5)
    poster.start()
    try:
        for i in range(3):
            q.put(conn, [(_reading(i), time.time())])
            time.sleep(0.1)
        wait_until(lambda: q.count == 0, 20, "the queue drained")
    finally:
        poster.stop()
        client.close()
    assert service.batches == [["mqtt:0", "mqtt:1", "mqtt:2"]]


def test_a_full_batch_goes_without_waiting_for_the_linger(tmp_path: Path):
    service = Service()
    q = ReadingQueue(tmp_path / "queue.db", limit=100)
    conn = q.connect()
    metrics = BridgeMetrics()
    client = ResonanceClient("http://svc", transport=httpx.MockTransport(service), retry=NO_RETRIES)
    poster = Poster(q, client, batch=2, retry_max_s=0.2, dead_letters=DeadLetters("dl", lambda t, p: None, metrics),
                    metrics=metrics, linger_s=30.0)
    poster.start()
    try:
        q.put(conn, [(_reading(0), time.time()), (_reading(1), time.time())])
        wait_until(lambda: q.count == 0, 10, "a full batch posted before the linger ran out")
    finally:
        poster.stop()
        client.close()
    assert service.batches == [["mqtt:0", "mqtt:1"]]


def test_the_queue_files_durability_is_normal_by_default_and_full_on_request(tmp_path: Path):
    for wanted, code in ((None, 1), ("full", 2)):
        path = tmp_path / f"{wanted}.db"
        q = ReadingQueue(path, 10) if wanted is None else ReadingQueue(path, 10, wanted)
        conn = q.connect()
        assert conn.execute("PRAGMA synchronous").fetchone()[0] == code
        assert conn.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
        conn.close()
    with pytest.raises(ValueError, match="synchronous"):
        ReadingQueue(tmp_path / "x.db", 10, "off")
