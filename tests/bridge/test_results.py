"""The results publisher without a broker: a broker link that acknowledges or not, and a mock
service. A summary stays due and the feed's cursor stays put until the broker has the message;
an unavailable service is waited for; a deleted asset's summaries are dropped; a reading stored
while its summary was in flight gets its own; a new publisher on the same file goes on from the
cursor, neither repeating nor missing an event."""

from __future__ import annotations

import json
import threading
import time
from contextlib import closing
from pathlib import Path
from typing import Any

import httpx
import pytest

from app.bridge.mapping import EventPublishSettings, Publish, RulPublishSettings
from app.bridge.ops import BridgeMetrics
from app.bridge.queue import ReadingQueue
from app.bridge.results import ResultsPublisher, event_message, rul_message
from app.bridge.topics import TopicTemplate
from app.client import NO_RETRIES, ResonanceClient
from app.client import models as m
from tests.bridge.live import wait_until


class Info:
    """paho's ``MQTTMessageInfo`` as the publisher uses it."""

    def __init__(self, link: Link) -> None:
        self.link = link

    def is_published(self) -> bool:
        return self.link.acknowledging

    def wait_for_publish(self, timeout: float | None = None) -> None:
        time.sleep(min(timeout or 0.01, 0.01))


class Link:
    """A broker link that keeps what it is asked to publish; while not ``acknowledging``, the broker
    never acknowledges it."""

    def __init__(self, connected: bool = True, acknowledging: bool = True) -> None:
        self.connected, self.acknowledging = connected, acknowledging
        self.sent: list[tuple[str, dict[str, Any], int, bool]] = []
        self.on_publish: Any = None
        self._lock = threading.Lock()

    def publish(self, topic: str, payload: bytes, qos: int = 1, retain: bool = False) -> Info:
        with self._lock:
            self.sent.append((topic, json.loads(payload), qos, retain))
        if self.on_publish is not None:
            self.on_publish()
        return Info(self)

    def acked(self) -> list[tuple[str, dict[str, Any], int, bool]]:
        with self._lock:
            return list(self.sent) if self.acknowledging else []


def _rul_stats(median: float) -> dict[str, Any]:
    return {"mean": median * 1.1, "median": median, "sd": median / 4,
            "quantiles": {"0.05": median * 0.7, "0.5": median, "0.95": median * 1.5}}


def _rul_block(median: float, cycles: float) -> dict[str, Any]:
    return {"cycles_now": cycles, "as_of_cycles": cycles, "rul_cycles": _rul_stats(median), "censored_fraction": 0.0,
            "eol_cycles": _rul_stats(median + cycles), "failure_probability": {"horizon_cycles": None, "p": 1.0},
            "reliability": [], "histogram": {"edges": [], "counts": []}}


def _event(position: int, asset: str = "a-1", kind: str = "raised", component: str = "c1") -> dict[str, Any]:
    return {"id": f"00000000-0000-4000-8000-{position:012d}", "position": position, "type": kind, "rule": "r-1",
            "asset": asset, "component": component, "seq": position, "cycles": 100.0 * position,
            "values": {"crack_mean_m": 0.011, "at_least": 0.0105}, "time": "2026-03-01T00:00:00Z",
            "superseded_at": None, "acknowledged": None}


class Service:
    """A mock service: ``GET /v1/assets/{id}/rul`` and ``GET /v1/events`` (``after`` a position)."""

    def __init__(self) -> None:
        self.median = 1000.0
        self.unavailable = 0
        self.gone: set[str] = set()
        self.events: list[dict[str, Any]] = []
        self.requests: list[str] = []

    def __call__(self, request: httpx.Request) -> httpx.Response:
        self.requests.append(f"{request.method} {request.url.path}?{request.url.query.decode()}")
        if self.unavailable:
            self.unavailable -= 1
            return httpx.Response(503, json={"status": 503, "title": "Service Unavailable", "detail": "database"})
        path = request.url.path
        if path == "/v1/events":
            after = int(request.url.params.get("after") or 0)
            limit = int(request.url.params["limit"])
            later = [e for e in self.events if e["position"] > after]
            page = later[:limit]
            return httpx.Response(200, json={"items": page, "next": str(page[-1]["position"] if page else after),
                                             "more": len(later) > limit})
        asset = path.split("/")[3]
        if asset in self.gone:
            return httpx.Response(404, json={"status": 404, "title": "Not Found",
                                             "detail": f"asset {asset!r} not found"})
        block = _rul_block(self.median, 300.0)
        return httpx.Response(200, json={"asset_id": asset, "components": [{"id": "c1", "life": 1, **block},
                                                                           {"id": "c2", "life": 2, **block}],
                                         "system": block})


def _publish(rul: bool = True, events: str | None = None, timeout_s: float = 0.3) -> Publish:
    return Publish("plant-a", timeout_s,
                   RulPublishSettings() if rul else None,
                   TopicTemplate.parse("r/{tenant}/{asset}/{component}/rul", ("tenant", "asset", "component"))
                   if rul else None,
                   EventPublishSettings(poll_s=0.1, start=events) if events else None,  # type: ignore[arg-type]
                   TopicTemplate.parse("r/{tenant}/{asset}/{component}/{type}",
                                       ("tenant", "asset", "component", "type")) if events else None,
                   frozenset({"a-1", "a-2"}))


class Rig:
    def __init__(self, tmp: Path, service: Service, link: Link, publish: Publish) -> None:
        self.queue = ReadingQueue(tmp / "queue.db", limit=100)
        self.conn = self.queue.connect()
        self.metrics = BridgeMetrics()
        self.client = ResonanceClient("http://svc", transport=httpx.MockTransport(service), retry=NO_RETRIES)
        self.publisher = ResultsPublisher(publish, self.queue, self.client, link, self.metrics, retry_max_s=0.2,
                                          service_url="http://svc")

    def due(self, *pairs: tuple[str, str]) -> None:
        self.queue.remove(self.conn, [], list(pairs))
        self.publisher.notify()

    def published(self, kind: str) -> float:
        return self.metrics.published.labels(kind)._value.get()

    def __enter__(self) -> Rig:
        self.publisher.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.publisher.stop()
        self.client.close()
        self.conn.close()


def test_a_due_summary_is_published_and_cleared(tmp_path: Path):
    link, service = Link(), Service()
    with Rig(tmp_path, service, link, _publish()) as rig:
        rig.due(("a-1", "c1"), ("a-1", "c2"), ("a-1", "c1"))
        wait_until(lambda: rig.queue.due_count(rig.conn) == 0, 10, "the summaries published")
        assert [(t, q, r) for t, _, q, r in link.sent] == [("r/plant-a/a-1/c1/rul", 1, True),
                                                          ("r/plant-a/a-1/c2/rul", 1, True)]
        body = link.sent[0][1]
        assert (body["median"], body["q05"], body["q95"]) == (1000.0, 700.0, 1500.0)
        assert (body["tenant"], body["asset"], body["component"], body["cycles_now"]) == ("plant-a", "a-1", "c1", 300)
        assert link.sent[1][1]["life"] == 2
        assert service.requests == ["GET /v1/assets/a-1/rul?quantiles=0.05%2C0.5%2C0.95"]  # one read per asset
        assert rig.published("rul") == 2


def test_a_summary_the_broker_does_not_acknowledge_stays_due_and_goes_again(tmp_path: Path):
    link, service = Link(acknowledging=False), Service()
    with Rig(tmp_path, service, link, _publish()) as rig:
        rig.due(("a-1", "c1"))
        wait_until(lambda: len(link.sent) >= 2, 10, "the summary sent again")
        assert rig.queue.due_count(rig.conn) == 1 and rig.published("rul") == 0
        assert rig.metrics.publish_retries.labels("rul")._value.get() >= 1
        link.acknowledging = True
        wait_until(lambda: rig.queue.due_count(rig.conn) == 0, 10, "the summary published")
        assert rig.published("rul") == 1


def test_nothing_is_sent_while_the_broker_is_away_and_the_summary_waits(tmp_path: Path):
    link, service = Link(connected=False), Service()
    with Rig(tmp_path, service, link, _publish()) as rig:
        rig.due(("a-1", "c1"))
        time.sleep(0.5)
        assert link.sent == [] and rig.queue.due_count(rig.conn) == 1
        assert rig.metrics.rul_due._value.get() == 1
        link.connected = True
        wait_until(lambda: rig.queue.due_count(rig.conn) == 0, 10, "the summary published")
        assert len(link.sent) == 1


def test_an_unavailable_service_is_waited_for_and_a_deleted_asset_dropped(tmp_path: Path):
    link, service = Link(), Service()
    service.unavailable, service.gone = 3, {"a-2"}
    with Rig(tmp_path, service, link, _publish()) as rig:
        rig.due(("a-2", "c1"), ("a-1", "c1"))
        wait_until(lambda: rig.queue.due_count(rig.conn) == 0, 10, "the due list emptied")
        assert [t for t, _, _, _ in link.sent] == ["r/plant-a/a-1/c1/rul"]
        assert len(service.requests) >= 5  # three unavailable, the deleted asset, the other


def test_a_reading_stored_while_its_summary_is_in_flight_gets_a_summary_of_its_own(tmp_path: Path):
    link, service = Link(), Service()
    with Rig(tmp_path, service, link, _publish()) as rig:
        other = rig.queue.connect()

        def a_reading_meanwhile() -> None:
            if len(link.sent) == 1:
                service.median = 900.0
                rig.queue.remove(other, [], [("a-1", "c1")])

        link.on_publish = a_reading_meanwhile
        rig.due(("a-1", "c1"))
        wait_until(lambda: len(link.sent) == 2 and rig.queue.due_count(rig.conn) == 0, 10, "published twice")
        assert [b["median"] for _, b, _, _ in link.sent] == [1000.0, 900.0]
        other.close()


def test_events_go_out_once_in_order_and_a_new_publisher_goes_on_from_the_cursor(tmp_path: Path):
    link, service = Link(), Service()
    service.events = [_event(1), _event(2, asset="elsewhere"), _event(3, kind="cleared"), _event(4, asset="a-2")]
    publish = _publish(rul=False, events="beginning")
    with Rig(tmp_path, service, link, publish) as rig:
        wait_until(lambda: rig.publisher.events_after == "4", 10, "the feed read")
        assert [(t, b["id"]) for t, b, _, _ in link.sent] == [
            ("r/plant-a/a-1/c1/raised", _event(1)["id"]), ("r/plant-a/a-1/c1/cleared", _event(3)["id"]),
            ("r/plant-a/a-2/c1/raised", _event(4)["id"])]
        assert link.sent[0][1] == event_message("plant-a", m.AlertEventPublic.model_validate(_event(1)))
        assert all(q == 1 and not r for _, _, q, r in link.sent)
        link.acknowledging = False
        service.events.append(_event(5))
        wait_until(lambda: len(link.sent) >= 4, 10, "the fifth event sent")
        time.sleep(0.3)
        assert rig.publisher.events_after == "4" and rig.published("event") == 3
    reopened = ReadingQueue(tmp_path / "queue.db", 100)
    with closing(reopened.connect()) as conn:
        assert reopened.state(conn, rig.publisher.cursor_key) == "4"

    link = Link()
    service.events.append(_event(6, asset="a-1", component="c/2"))  # a component no topic can hold
    with Rig(tmp_path, service, link, publish) as again:
        wait_until(lambda: again.publisher.events_after == "6", 10, "the feed read on")
        assert [b["id"] for _, b, _, _ in link.sent] == [_event(5)["id"]]
        assert again.metrics.events_position._value.get() == 6


def test_a_first_start_from_now_passes_over_the_feeds_past(tmp_path: Path):
    link, service = Link(), Service()
    service.events = [_event(p) for p in range(1, 1502)]  # more than a page of the feed
    with Rig(tmp_path, service, link, _publish(rul=False, events="now")) as rig:
        wait_until(lambda: rig.publisher.events_after == "1501", 10, "the feed's end found")
        service.events.append(_event(1502))
        wait_until(lambda: len(link.sent) == 1, 10, "the new event published")
        assert link.sent[0][1]["position"] == 1502


def test_the_feed_unavailable_moves_no_cursor(tmp_path: Path):
    link, service = Link(), Service()
    service.events, service.unavailable = [_event(1)], 2
    with Rig(tmp_path, service, link, _publish(rul=False, events="beginning")) as rig:
        wait_until(lambda: rig.published("event") == 1, 10, "the event published once the feed answers")
        assert len(link.sent) == 1 and rig.publisher.events_after == "1"


@pytest.mark.parametrize("median", [None, 1234.5])
def test_the_rul_message_says_what_the_service_said(median: float | None):
    block = {"id": "c1", "life": 3, **_rul_block(median or 0.0, 500.0)}
    if median is None:
        block["rul_cycles"] = {"mean": None, "median": None, "sd": None, "quantiles": {"0.05": 10.0, "0.5": None,
                                                                                       "0.95": None}}
    body = rul_message("t", "a-1", m.ComponentRul.model_validate(block))
    assert (body["median"], body["q05"], body["q95"]) == ((None, 10.0, None) if median is None
                                                          else (1234.5, 1234.5 * 0.7, 1234.5 * 1.5))
    assert body["life"] == 3 and body["cycles_now"] == 500.0 and json.dumps(body, allow_nan=False)
