"""OPC UA into the local queue: a subscription (asyncua) to each ``opcua`` source's value node and
its cycle-counter node (docs/bridge.md, "OPC UA").

Each data change of a value node is a reading: the node's value in the source's unit, the
cycle counter's latest value, and the value's source timestamp, with the id ``opcua:`` and 40 hex
digits of the SHA-256 of the node id, the asset, the component and that timestamp. A reading is committed
to the queue file together with its node's source timestamp; a data change whose source
timestamp is not newer than the last one committed (the value the server sends again when a
subscription is made, after a reconnect or a restart) is a duplicate, and is not queued again.

The subscription runs in an asyncio loop of its own thread; a connection that fails or is lost
is made again after a wait that doubles from ``reconnect_min_s`` to ``reconnect_max_s``, each a
random half to all of it. OPC UA has no acknowledgement of a notification by the client: what
changes while the bridge is away is not read, only each node's value once it is back.
"""

from __future__ import annotations

import asyncio
import hashlib
import logging
import math
import sqlite3
import threading
import time
from collections import deque
from collections.abc import Iterable
from dataclasses import dataclass
from datetime import datetime, timezone
from typing import Any

from asyncua import Client, ua
from asyncua.common.subscription import DataChangeEvent, OverflowPolicy, StatusChangeEvent

from app.bridge.intake import DeadLetters
from app.bridge.mapping import OpcUaSettings, Source
from app.bridge.mqtt import jittered
from app.bridge.ops import BridgeMetrics
from app.bridge.queue import ReadingQueue
from app.bridge.readings import ID_HEX_DIGITS, Reading, make_reading

log = logging.getLogger("app.bridge.opcua")

ID_PREFIX = "opcua:"
#: the changes of a cycle counter kept to find the one of a value's time
COUNTER_HISTORY = 256
#: the queue file's key of a value node's last committed source timestamp
_STATE_KEY = "opcua:{node}"


def reading_id(node: str, asset: str, component: str, source_timestamp: datetime) -> str:
    """The id of the reading of a data change: its node id, the asset and component it feeds, and
    the value's source timestamp (as UTC, to the microsecond), hashed. The same value sent again
    gives the same id."""
    stamp = source_timestamp.astimezone(timezone.utc).isoformat(timespec="microseconds")
    text = f"{node}\n{asset}\n{component}\n{stamp}"
    return ID_PREFIX + hashlib.sha256(text.encode()).hexdigest()[:ID_HEX_DIGITS]


def node_key(text: str) -> str:
    """A node id in the one spelling asyncua gives it (``ns=2;s=…``, ``i=2258``)."""
    return str(ua.NodeId.from_string(text).to_string())


class NotAReading(ValueError):
    """A data change that gives no reading: why."""


@dataclass(frozen=True)
class Change:
    """One data change of a node, as read from the server."""

    node: str
    value: Any
    status: str | None
    source_timestamp: datetime | None

    @classmethod
    def of(cls, node: str, value: Any, data_value: Any) -> Change:
        status = None
        code = getattr(data_value, "StatusCode", None)
        if code is not None and not code.is_good():
            status = code.name
        stamp = getattr(data_value, "SourceTimestamp", None) or getattr(data_value, "ServerTimestamp", None)
        if stamp is not None and stamp.tzinfo is None:
            stamp = stamp.replace(tzinfo=timezone.utc)
        return cls(node, value, status, stamp)

    def number(self, what: str) -> float:
        if self.status is not None:
            raise NotAReading(f"the {what} node {self.node} has the status {self.status}")
        if isinstance(self.value, bool) or not isinstance(self.value, int | float):
            raise NotAReading(f"the {what} node {self.node} holds {self.value!r}, not a number")
        if not math.isfinite(self.value):
            raise NotAReading(f"the {what} node {self.node} holds {self.value}, not a finite number")
        return float(self.value)


class OpcUaReader:
    """From data changes to readings: the latest cycle count of each counter node, the last source
    timestamp committed of each value node. Used by one thread (the link's)."""

    def __init__(self, sources: Iterable[Source], queue: ReadingQueue, conn: sqlite3.Connection,
                 dead_letters: DeadLetters, metrics: BridgeMetrics) -> None:
        self.sources = tuple(sources)
        self.queue, self.conn, self.dead_letters, self.metrics = queue, conn, dead_letters, metrics
        self.by_value: dict[str, list[Source]] = {}
        self.by_counter: dict[str, list[Source]] = {}
        for s in self.sources:  # by the node ids as the server writes them back
            self.by_value.setdefault(node_key(s.value[0]), []).append(s)
            self.by_counter.setdefault(node_key(s.cycles[0]), []).append(s)
        #: each counter's latest changes, oldest first
        self.cycles: dict[str, deque[Change]] = {}
        self.last: dict[str, datetime] = {}
        for node in self.by_value:
            text = queue.state(conn, _STATE_KEY.format(node=node))
            if text is not None:
                self.last[node] = datetime.fromisoformat(text)

    @property
    def nodes(self) -> list[str]:
        """Every node to subscribe to, each once: the value nodes, then the counters."""
        return list(dict.fromkeys([*self.by_value, *self.by_counter]))

    def changes(self, batch: Iterable[Change]) -> None:
        """The data changes of one or more publishes, in the order the server sent them: the
        counters' first (a value's cycles may come after it in the same publish), then each
        value's, read into a reading of each of its sources and committed (or dead-lettered)."""
        batch = list(batch)
        for change in batch:
            if change.node in self.by_counter:
                self.cycles.setdefault(change.node, deque(maxlen=COUNTER_HISTORY)).append(change)
        for change in batch:
            self._value(change)

    def _value(self, change: Change) -> None:
        sources = self.by_value.get(change.node, [])
        for source in sources:
            self.metrics.received.labels(source.name).inc()
        if not sources:
            return
        stamp, last = change.source_timestamp, self.last.get(change.node)
        if stamp is not None and last is not None and stamp <= last:
            for source in sources:  # sent again (a new subscription sends the current value): read once
                self.metrics.duplicates.labels(source.name).inc()
            return
        readings: list[Reading] = []
        rejected: list[tuple[Source, str]] = []
        for source in sources:
            try:
                readings.append(self._reading(source, change))
            except NotAReading as exc:
                rejected.append((source, str(exc)))
        while self.queue.room() < len(readings) and self.queue.count > 0:
            self.queue.wait_for_room(0.5)  # bounded: the subscription waits (the server's queue keeps changes)
        self._keep(change, readings)  # first: a value sent again is neither queued nor dead-lettered twice
        for source, reason in rejected:
            self._reject(source, change, reason)

    def _keep(self, change: Change, readings: list[Reading]) -> None:
        """Commit ``readings`` and their node's source timestamp, in one transaction."""
        stamp = change.source_timestamp
        if stamp is None:
            return
        key, text = _STATE_KEY.format(node=change.node), stamp.isoformat()

        def keep(conn: sqlite3.Connection) -> None:
            self.queue.set_state(conn, key, text)

        now = time.time()
        self.queue.put(self.conn, [(r, now) for r in readings], keep)
        self.last[change.node] = stamp

    def _reading(self, source: Source, change: Change) -> Reading:
        stamp = change.source_timestamp
        if stamp is None:
            raise NotAReading(f"the value node {change.node} gave no source timestamp")
        value = change.number("value")
        cycles = self._cycles_at(source.cycles[0], stamp).number("cycle counter")
        component = source.component or source.components[0]
        rid = reading_id(change.node, source.asset, component, stamp)
        return make_reading(source, component, f"opcua:{change.node}", rid, stamp, cycles, value)

    def _cycles_at(self, node: str, stamp: datetime) -> Change:
        """The counter's change that goes with a value of ``stamp``: its last one at or before it,
        else (the counter's changes are all later) its earliest known."""
        history = self.cycles.get(node_key(node))
        if not history:
            raise NotAReading(f"the cycle counter {node} has given no value yet")
        before = [c for c in history if c.source_timestamp is not None and c.source_timestamp <= stamp]
        return before[-1] if before else history[0]

    def _reject(self, source: Source, change: Change, reason: str) -> None:
        self.metrics.malformed.labels(source.name).inc()
        log.warning("a data change gave no reading: %s", reason,
                    extra={"fields": {"source": source.name, "node": change.node}})
        self.dead_letters.send("malformed", source=source.name, topic=f"opcua:{change.node}", detail=reason)


class OpcUaLink:
    """The subscription's thread: connects, subscribes, hands each data change to the reader, and
    connects again when the connection is lost. :meth:`start`, :meth:`stop`."""

    def __init__(self, settings: OpcUaSettings, sources: Iterable[Source], queue: ReadingQueue,
                 dead_letters: DeadLetters, metrics: BridgeMetrics) -> None:
        self.settings, self.sources = settings, tuple(sources)
        self.queue, self.dead_letters, self.metrics = queue, dead_letters, metrics
        self._stopping = threading.Event()
        self._subscribed = threading.Event()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread = threading.Thread(target=self._run, name="bridge-opcua", daemon=True)
        self._delay = settings.reconnect_min_s

    @property
    def subscribed(self) -> bool:
        return self._subscribed.is_set()

    @property
    def alive(self) -> bool:
        return self._thread.is_alive() or self._stopping.is_set()

    def start(self) -> None:
        self._thread.start()

    def stop(self, timeout: float = 10.0) -> None:
        self._stopping.set()
        self._thread.join(timeout)

    def _run(self) -> None:
        conn = self.queue.connect()
        try:
            reader = OpcUaReader(self.sources, self.queue, conn, self.dead_letters, self.metrics)
            asyncio.run(self._main(reader))
        except Exception:  # pragma: no cover - a bug: logged, and /healthz turns 503
            log.exception("the OPC UA subscription stopped")
            raise
        finally:
            conn.close()

    async def _main(self, reader: OpcUaReader) -> None:
        s = self.settings
        while not self._stopping.is_set():
            try:
                await self._session(reader)
            except (OSError, asyncio.TimeoutError, ConnectionError, ua.UaError) as exc:
                wait = jittered(self._delay)
                log.warning("the OPC UA server at %s cannot be read (%s); next attempt in %.1f s", s.url,
                            exc or type(exc).__name__, wait, extra={"fields": {"server": s.url}})
                self._delay = min(self._delay * 2, s.reconnect_max_s)
                await self._sleep(wait)
                continue
            finally:
                if self._subscribed.is_set():
                    self._subscribed.clear()
                    self.metrics.opcua_connected.set(0)
            if self._stopping.is_set():
                break
            wait = jittered(self._delay)
            log.warning("the OPC UA subscription ended; next attempt in %.1f s", wait,
                        extra={"fields": {"server": s.url}})
            await self._sleep(wait)

    async def _sleep(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while not self._stopping.is_set() and time.monotonic() < end:
            await asyncio.sleep(min(0.1, max(0.0, end - time.monotonic())))

    async def _session(self, reader: OpcUaReader) -> None:
        s = self.settings
        client = Client(s.url, timeout=s.timeout_s, watchdog_intervall=1.0)
        await client.connect()
        try:
            params = ua.CreateSubscriptionParameters()
            params.RequestedPublishingInterval = s.publishing_ms
            params.RequestedLifetimeCount = 10000
            params.RequestedMaxKeepAliveCount = client.get_keepalive_count(s.publishing_ms)
            params.MaxNotificationsPerPublish = 10000
            params.PublishingEnabled = True
            params.Priority = 0
            sub = await client.create_subscription(params, None, queue_maxsize=100_000,
                                                   overflow=OverflowPolicy.DISCONNECT)
            async with sub:
                nodes = reader.nodes
                handles = await sub.subscribe_data_change([client.get_node(n) for n in nodes],
                                                          queuesize=s.queue_size,
                                                          sampling_interval=ua.Duration(s.sampling_ms))
                failed = [(n, h) for n, h in zip(nodes, handles, strict=True) if isinstance(h, ua.StatusCode)]
                for node, code in failed:
                    log.error("the OPC UA server refused to watch the node %s: %s", node, code.name,
                              extra={"fields": {"server": s.url, "node": node}})
                if failed:
                    raise ConnectionError(f"{len(failed)} of the mapping's nodes cannot be watched")
                self._subscribed.set()
                self._delay = s.reconnect_min_s
                self.metrics.opcua_connected.set(1)
                log.info("subscribed to %d nodes of the OPC UA server at %s", len(nodes), s.url,
                         extra={"fields": {"server": s.url}})
                await self._consume(client, sub, reader)
        finally:
            try:
                await asyncio.wait_for(client.disconnect(), timeout=5)
            except (OSError, asyncio.TimeoutError, ConnectionError, ua.UaError):
                pass

    async def _consume(self, client: Client, sub: Any, reader: OpcUaReader) -> None:
        while not self._stopping.is_set():
            event = await sub.next_event(timeout=0.5)
            if event is None:
                if client.uaclient.state.value in ("disconnected", "disconnecting"):
                    raise ConnectionError("the connection to the OPC UA server was lost")
                continue
            batch: list[Change] = []
            while event is not None and len(batch) < 1000:  # a publish's changes arrive together
                if isinstance(event, StatusChangeEvent):
                    code = event.notification.Status
                    if not code.is_good():
                        await asyncio.to_thread(reader.changes, batch)
                        raise ConnectionError(f"the subscription's status is {code.name}")
                elif isinstance(event, DataChangeEvent):
                    batch.append(Change.of(event.node.nodeid.to_string(), event.value,
                                           event.data.monitored_item.Value))
                event = await sub.next_event(timeout=0.02)
            await asyncio.to_thread(reader.changes, batch)
