"""The local queue (order, bound, a restart, a repeat) and the poster that drains it: a refused
reading is dead-lettered and the others go on in order, an unavailable service is tried again."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import httpx

from app.bridge.intake import DeadLetters
from app.bridge.ops import BridgeMetrics
from app.bridge.poster import Poster
from app.bridge.queue import ReadingQueue
from app.bridge.readings import Reading
from app.client import NO_RETRIES, ResonanceClient
from tests.bridge.live import wait_until


def _reading(i: int, source: str = "s", kind: str = "measurement") -> Reading:
    body = {"component": "c1", "cycles": float(i), "value": 0.01 + i * 1e-5, "id": f"mqtt:{i}"}
    return Reading(f"mqtt:{i}", kind, "a-1", source, "t/c1", body)  # type: ignore[arg-type]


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
        self.stored: list[str] = []

    def __call__(self, request: httpx.Request) -> httpx.Response:
        items = json.loads(request.content)["measurements"]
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


def _drain(tmp_path: Path, service: Service, readings: list[Reading]) -> tuple[list[tuple[str, Any]], BridgeMetrics]:
    q = ReadingQueue(tmp_path / "queue.db", limit=100)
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
