"""Results out (docs/bridge.md, "Results out"): each mapped component's RUL summary once the service
has stored a reading of it, and every alert event of the mapped assets, published to the broker
as JSON on the topics of the mapping's ``[publish]`` table.

The bridge learns of results through the service's public API only: the RUL endpoint
(``GET /v1/assets/{id}/rul``) and the alert event feed (``GET /v1/events``, read by cursor).
What is still to publish is kept in the queue file, so a restart neither loses nor repeats it:

- the poster marks a component *due* in the transaction that takes its readings out of the queue;
  the publisher reads its RUL, publishes it, and clears the mark once the broker has acknowledged
  the message (a reading stored meanwhile marks it again);
- the event feed's cursor moves past an event only once the broker has acknowledged it.

Publishing runs in a thread of its own and touches nothing of the readings' path: a broker or
service that does not answer delays the results, never a reading.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections.abc import Callable
from datetime import datetime, timezone
from typing import TYPE_CHECKING, Any, Protocol

from app.bridge.mapping import EventPublishSettings, Publish, RulPublishSettings
from app.bridge.mqtt import jittered
from app.bridge.ops import BridgeMetrics
from app.bridge.poster import RETRY_STATUSES
from app.bridge.queue import Due, ReadingQueue
from app.bridge.topics import check_topic_value
from app.client import ResonanceClient, ResonanceConnectionError, ResonanceError, UnexpectedAnswer

if TYPE_CHECKING:
    from app.client import models as m

log = logging.getLogger("app.bridge.results")

#: the quantiles asked of the RUL endpoint, and their names in a published summary
QUANTILES = {0.05: "q05", 0.5: "q50", 0.95: "q95"}
#: components whose summary is read and published in one round at most
DUE_BATCH = 50
#: alert events read from the feed in one request at most
FEED_PAGE = 200
FIRST_RETRY_S = 0.25


class Sent(Protocol):
    """What the broker link answers to a publish (paho's ``MQTTMessageInfo``)."""

    def wait_for_publish(self, timeout: float | None = None) -> None: ...

    def is_published(self) -> bool: ...


class Link(Protocol):
    """The part of :class:`app.bridge.mqtt.MqttLink` the publisher uses."""

    @property
    def connected(self) -> bool: ...

    def publish(self, topic: str, payload: bytes, qos: int = 1, retain: bool = False) -> Sent: ...


class ResultsSink(Protocol):
    """Where a component's results are written besides the broker (the OPC UA server of
    ``[publish.opcua]``, :mod:`app.bridge.opcua_server`)."""

    @property
    def ready(self) -> bool: ...

    def write(self, asset: str, component: str, rul: m.ComponentRul, state: m.ComponentState | None) -> bool: ...


class Blocked(Exception):
    """The broker or the service cannot take the next result now: wait, then try it again."""


def quantile_of(stats: m.RulStats, q: float) -> float | None:
    for key, value in stats.quantiles.items():
        try:
            if abs(float(key) - q) < 1e-9:
                return value
        except ValueError:
            continue
    return None


def rul_message(tenant: str, asset: str, rul: m.ComponentRul, now: datetime | None = None) -> dict[str, Any]:
    """The JSON published for one component: its RUL in cycles from its clock (median, 5 % and 95 %
    quantiles, mean and sd of the failing share), the censored share and the failure probability,
    the end of life in cycles, and where it stands (``life``, ``cycles_now``, ``as_of_cycles``)."""
    stats, eol = rul.rul_cycles, rul.eol_cycles
    message: dict[str, Any] = {
        "tenant": tenant, "asset": asset, "component": rul.id, "life": rul.life,
        "cycles_now": rul.cycles_now, "as_of_cycles": rul.as_of_cycles,
        "median": stats.median, "mean": stats.mean, "sd": stats.sd,
        **{name: quantile_of(stats, q) for q, name in QUANTILES.items() if name != "q50"},
        "censored_fraction": rul.censored_fraction,
        "failure_probability": rul.failure_probability.model_dump(mode="json"),
        "eol_cycles": {"median": eol.median, **{name: quantile_of(eol, q) for q, name in QUANTILES.items()
                                                if name != "q50"}},
        "assumed_duty": None if rul.assumed_duty is None else [b.model_dump(mode="json") for b in rul.assumed_duty],
        "published_at": (now or datetime.now(timezone.utc)).isoformat(),
    }
    return message


def event_message(tenant: str, event: m.AlertEventPublic) -> dict[str, Any]:
    """The JSON published for one alert event: the feed's event as the service gives it (``id`` is
    unique: a subscriber de-duplicates by it), with the tenant."""
    return {"tenant": tenant, **event.model_dump(mode="json")}


class ResultsPublisher:
    """The thread that publishes results; :meth:`notify` wakes it when a summary is due."""

    def __init__(self, publish: Publish, queue: ReadingQueue, client: ResonanceClient, link: Link,
                 metrics: BridgeMetrics, retry_max_s: float, service_url: str,
                 clock: Callable[[], float] = time.monotonic, sink: ResultsSink | None = None) -> None:
        """``sink``: where each component's RUL and state are written too (the OPC UA server)."""
        self.publish, self.queue, self.client, self.link = publish, queue, client, link
        self.sink = sink
        self.metrics, self.retry_max_s, self.clock = metrics, retry_max_s, clock
        #: the feed's cursor belongs to one service and tenant: another's positions mean nothing here
        self.cursor_key = f"events.after {service_url} {publish.tenant}"
        self._stopping = threading.Event()
        self._wake = threading.Event()
        self._delay = FIRST_RETRY_S
        self._blocked_since: float | None = None
        self._next_poll = 0.0
        self.events_after: str | None = None
        self.due_now = 0
        self._thread = threading.Thread(target=self._run, name="bridge-results", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self, timeout: float = 30.0) -> None:
        """Stop after the message in flight (what is still due stays due, the cursor where it is)."""
        self._stopping.set()
        self._wake.set()
        self._thread.join(timeout)

    def notify(self) -> None:
        """A summary is due (the poster's thread; returns at once)."""
        self._wake.set()

    @property
    def alive(self) -> bool:
        return self._thread.is_alive() or self._stopping.is_set()

    # --- the loop ------------------------------------------------------------------------------------
    def _run(self) -> None:
        conn = self.queue.connect()
        try:
            while not self._stopping.is_set():
                try:
                    worked = False
                    if self.publish.rul is not None or self.sink is not None:
                        worked = self._publish_due(conn, self.publish.rul) or worked
                    if self.publish.events is not None and self.clock() >= self._next_poll:
                        worked = self._publish_events(conn, self.publish.events) or worked
                except Blocked as exc:
                    self._blocked(str(exc))
                    continue
                finally:
                    self._gauges(conn)
                self._unblocked()
                if not worked:
                    self._wake.wait(0.5)
                    self._wake.clear()
        except Exception:  # pragma: no cover - a bug: logged, and /healthz turns 503
            log.exception("the results publisher stopped")
            raise
        finally:
            conn.close()

    def _gauges(self, conn: Any) -> None:
        self.due_now = self.queue.due_count(conn)
        self.metrics.rul_due.set(self.due_now)
        if self.events_after is not None and self.events_after.isdigit():
            self.metrics.events_position.set(int(self.events_after))

    def _blocked(self, why: str) -> None:
        wait = jittered(self._delay)
        if self._blocked_since is None:
            self._blocked_since = self.clock()
            log.warning("results wait: %s; next attempt in %.1f s", why, wait,
                        extra={"fields": {"rul_due": self.due_now}})
        self._delay = min(self._delay * 2, self.retry_max_s)
        self._stopping.wait(wait)

    def _unblocked(self) -> None:
        if self._blocked_since is not None:
            log.info("results are published again after %.1f s", self.clock() - self._blocked_since)
        self._blocked_since = None
        self._delay = FIRST_RETRY_S

    # --- to the broker ---------------------------------------------------------------------------------
    def _send(self, kind: str, topic: str, body: dict[str, Any], qos: int, retain: bool) -> None:
        """Publish ``body`` and wait until the broker has it (QoS 1, 2: its acknowledgement; QoS 0:
        written to the connection), else :class:`Blocked` (it is published again later; a copy paho
        still holds may reach the broker as well: at least once)."""
        if not self.link.connected:
            raise Blocked("the broker is not connected")
        payload = json.dumps(body, allow_nan=False, separators=(",", ":")).encode("utf-8")
        info = self.link.publish(topic, payload, qos, retain)
        deadline = self.clock() + self.publish.timeout_s
        try:
            while not info.is_published():
                if self._stopping.is_set() or self.clock() >= deadline:
                    self.metrics.publish_retries.labels(kind).inc()
                    raise Blocked(f"the broker did not acknowledge a message to {topic} within "
                                  f"{self.publish.timeout_s:g} s")
                info.wait_for_publish(0.1)
        except (RuntimeError, ValueError) as exc:  # paho: not connected, its queue full
            self.metrics.publish_retries.labels(kind).inc()
            raise Blocked(f"the message to {topic} was not sent: {exc}") from None

    # --- from the service -------------------------------------------------------------------------------
    def _service_call(self, what: str, call: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
        """``call(*args, **kwargs)``, with the service's unavailability as :class:`Blocked`; other
        refusals raised."""
        try:
            return call(*args, **kwargs)
        except ResonanceConnectionError as exc:
            raise Blocked(f"the service is unavailable for {what} ({exc})") from None
        except UnexpectedAnswer as exc:
            raise Blocked(f"the service answered {what} with a body that does not read as its own ({exc})") from None
        except ResonanceError as exc:
            if exc.status >= 500 or exc.status in RETRY_STATUSES:
                raise Blocked(f"the service answered {what} with HTTP {exc.status} {exc.title}") from None
            raise

    def _publish_due(self, conn: Any, rul: RulPublishSettings | None) -> bool:
        """Publish the summaries due, oldest first (to the broker with ``rul``, to the sink with one);
        whether there were any."""
        due = self.queue.due(conn, DUE_BATCH)
        if not due:
            return False
        if rul is not None and not self.link.connected:
            raise Blocked("the broker is not connected")
        if self.sink is not None and not self.sink.ready:
            raise Blocked("the OPC UA server of [publish.opcua] is not serving yet")
        by_asset: dict[str, list[Due]] = {}
        for d in due:
            by_asset.setdefault(d.asset, []).append(d)
        for asset, items in by_asset.items():
            try:
                answer: m.AssetRul = self._service_call(f"the RUL of asset {asset}", self.client.read_asset_rul,
                                                        asset, quantiles=tuple(QUANTILES))
            except ResonanceError as exc:
                # the asset is gone (404), or a refusal no retry mends: its summaries cannot be had
                dropped = self.queue.drop_due(conn, asset)
                log.warning("no RUL summary of asset %s can be published: HTTP %s %s: %s (%d dropped)", asset,
                            exc.status, exc.title, exc.detail, dropped,
                            extra={"fields": {"asset": asset, "status": exc.status}})
                continue
            by_id = {c.id: c for c in answer.components}
            states: dict[str, m.ComponentState] = {}
            if self.sink is not None:
                try:
                    state: m.AssetState = self._service_call(f"the state of asset {asset}",
                                                             self.client.read_asset_state, asset)
                    states = {c.id: c for c in state.components}
                except ResonanceError as exc:  # the RUL was read: its variables are written without the state
                    log.warning("the state of asset %s cannot be read: HTTP %s %s", asset, exc.status, exc.title,
                                extra={"fields": {"asset": asset, "status": exc.status}})
            for d in items:
                component = by_id.get(d.component)
                if component is None:
                    log.warning("the service gives no RUL for component %r of asset %s; none published",
                                d.component, asset, extra={"fields": {"asset": asset, "component": d.component}})
                    self.queue.done(conn, d)
                    continue
                if self.sink is not None and self.sink.write(asset, d.component, component, states.get(d.component)):
                    self.metrics.published.labels("opcua").inc()
                if rul is not None:
                    topic = self.publish.rul_topic_for(asset, d.component)
                    self._send("rul", topic, rul_message(self.publish.tenant, asset, component), rul.qos, rul.retain)
                    self.metrics.published.labels("rul").inc()
                    log.debug("published the RUL of %s/%s to %s", asset, d.component, topic,
                              extra={"fields": {"asset": asset, "component": d.component, "topic": topic}})
                self.queue.done(conn, d)
        return True

    def _feed_end(self) -> str:
        """The feed's cursor after its last event now (for a first start with ``start = "now"``)."""
        after: str | None = None
        while True:
            page: m.AlertEventsPublic = self._service_call("the event feed", self.client.list_alert_events, after,
                                                           limit=1000)
            after = page.next
            if not page.more:
                return after

    def _publish_events(self, conn: Any, events: EventPublishSettings) -> bool:
        """Publish the mapped assets' events after the cursor, moving it past each once the broker has
        it; whether the feed had any."""
        after = self.events_after or self.queue.state(conn, self.cursor_key)
        if after is None:
            after = "0" if events.start == "beginning" else self._feed_end()
            self.queue.set_state(conn, self.cursor_key, after)
            log.info("the alert event feed is read from position %s on", after,
                     extra={"fields": {"after": after, "start": events.start}})
        self.events_after = after
        try:
            page: m.AlertEventsPublic = self._service_call("the event feed", self.client.list_alert_events, after,
                                                           limit=FEED_PAGE)
        except ResonanceError as exc:
            raise Blocked(f"the service refused the event feed after {after}: HTTP {exc.status} {exc.title}: "
                          f"{exc.detail}") from None
        for event in page.items:
            sent = event.asset in self.publish.assets and self._send_event(event, events)
            self.queue.set_state(conn, self.cursor_key, str(event.position))
            self.events_after = str(event.position)
            if sent:
                self.metrics.published.labels("event").inc()
        if page.next != self.events_after:
            self.queue.set_state(conn, self.cursor_key, page.next)
            self.events_after = page.next
        if not page.more:
            self._next_poll = self.clock() + events.poll_s
        return bool(page.items)

    def _send_event(self, event: m.AlertEventPublic, events: EventPublishSettings) -> bool:
        """Publish one event (:class:`Blocked` when the broker does not take it); ``False`` for an
        event whose component cannot go into a topic (logged, and passed over)."""
        try:
            check_topic_value("component", event.component)
        except ValueError as exc:
            log.warning("alert event %s is not published: %s", event.id, exc,
                        extra={"fields": {"event": event.id, "asset": event.asset}})
            return False
        topic = self.publish.event_topic_for(event.asset, event.component, event.type)
        self._send("event", topic, event_message(self.publish.tenant, event), events.qos, events.retain)
        log.debug("published alert event %s (%s) to %s", event.id, event.type, topic,
                  extra={"fields": {"event": event.id, "asset": event.asset, "topic": topic}})
        return True
