"""From the broker into the local queue: each message is read into readings, which are committed
to the queue file before the message is acknowledged; what cannot be read is dead-lettered and
acknowledged. Messages are taken in the order they came; when the queue is full the intake waits
and acknowledges nothing, so the broker keeps them (and stops sending at its in-flight window)."""

from __future__ import annotations

import base64
import json
import logging
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime, timezone
from typing import TYPE_CHECKING, Any

from app.bridge.mapping import Mapping
from app.bridge.mqtt import Incoming
from app.bridge.ops import BridgeMetrics
from app.bridge.queue import ReadingQueue
from app.bridge.readings import Reading, Rejected, readings_of

if TYPE_CHECKING:  # imported only with a Sparkplug B source (it needs protobuf)
    from app.bridge.sparkplug import SparkplugRead, SparkplugReader

log = logging.getLogger("app.bridge.intake")

#: messages read into the queue in one transaction at most
INTAKE_BATCH = 256


class DeadLetters:
    """Publishes what the bridge could not deliver to the mapping's dead-letter topic, as JSON."""

    def __init__(self, topic: str, publish: Callable[[str, bytes], object], metrics: BridgeMetrics) -> None:
        self.topic, self._publish, self.metrics = topic, publish, metrics

    def send(self, reason: str, *, source: str, topic: str, detail: str, payload: bytes | None = None,
             status: int | None = None, problem: dict[str, Any] | None = None,
             reading: Reading | None = None) -> None:
        letter: dict[str, Any] = {"reason": reason, "source": source, "topic": topic, "detail": detail,
                                  "at": datetime.now(timezone.utc).isoformat()}
        if status is not None:
            letter["status"] = status
        if problem is not None:
            letter["problem"] = problem
        if reading is not None:
            letter.update(asset=reading.asset, kind=reading.kind, reading=reading.body)
        if payload is not None:
            try:
                letter["payload"] = payload.decode("utf-8")
            except UnicodeDecodeError:
                letter["payload_base64"] = base64.b64encode(payload).decode("ascii")
        self._publish(self.topic, json.dumps(letter, default=str).encode("utf-8"))
        self.metrics.dead_letters.labels(reason).inc()


@dataclass
class _Read:
    message: Incoming
    readings: list[Reading]
    rejected: list[Rejected]
    #: a Sparkplug B message: what it left of its edge node's state, and what it did not apply
    sparkplug: SparkplugRead | None = None


class Intake:
    """The thread that moves messages from paho's callback into the queue."""

    def __init__(self, mapping: Mapping, queue: ReadingQueue, ack: Callable[[Incoming], bool],
                 dead_letters: DeadLetters, metrics: BridgeMetrics, sparkplug: SparkplugReader | None = None) -> None:
        self.mapping, self.queue, self.ack = mapping, queue, ack
        self.dead_letters, self.metrics = dead_letters, metrics
        self.sparkplug = sparkplug
        #: the cycle counters' latest counts, and those changed since the last commit
        conn = queue.connect()
        try:
            self.counters = queue.counters(conn)
        finally:
            conn.close()
        self._counted: dict[tuple[str, str], float] = {}
        self._inbox: deque[Incoming] = deque()
        self._arrived = threading.Condition()
        self._stopping = threading.Event()
        self._thread = threading.Thread(target=self._run, name="bridge-intake", daemon=True)

    def offer(self, message: Incoming) -> None:
        """A message from the broker (paho's thread; returns at once)."""
        with self._arrived:
            self._inbox.append(message)
            self._arrived.notify()

    def start(self) -> None:
        self._thread.start()

    def stop(self, timeout: float = 10.0) -> None:
        self._stopping.set()
        with self._arrived:
            self._arrived.notify_all()
        self.queue.wake()
        self._thread.join(timeout)

    @property
    def alive(self) -> bool:
        return self._thread.is_alive() or self._stopping.is_set()

    def _take(self) -> list[Incoming]:
        with self._arrived:
            while not self._inbox and not self._stopping.is_set():
                self._arrived.wait(0.5)
            return [self._inbox.popleft() for _ in range(min(INTAKE_BATCH, len(self._inbox)))]

    def _run(self) -> None:
        conn = self.queue.connect()
        try:
            while not self._stopping.is_set():
                batch = self._take()
                if batch:
                    self._handle(conn, [self._read(m) for m in batch])
        except Exception:  # pragma: no cover - a bug: logged, and /healthz turns 503
            log.exception("the intake stopped")
            raise
        finally:
            conn.close()

    def _read(self, message: Incoming) -> _Read:
        if self.sparkplug is not None and self.sparkplug.handles(message.topic):
            spb = self.sparkplug.read(message.topic, message.payload)
            for name in spb.sources:
                self.metrics.received.labels(name).inc()
            return _Read(message, spb.readings, spb.rejected, spb)
        before = dict(self.counters)
        readings, rejected = readings_of(self.mapping, message.topic, message.payload, self.counters)
        self._counted.update({k: v for k, v in self.counters.items() if before.get(k) != v})
        names = [source.name for source, _ in self.mapping.matching(message.topic)] or [""]
        for name in names:
            self.metrics.received.labels(name).inc()
        return _Read(message, readings, rejected)

    def _handle(self, conn: Any, pending: list[_Read]) -> None:
        while pending:
            room, count = self.queue.room(), self.queue.count
            take: list[_Read] = []
            n = 0
            for item in pending:
                k = len(item.readings)
                if k and n + k > room and not (n == 0 and count == 0):
                    break
                take.append(item)
                n += k
            if not take:
                with self._arrived:
                    self.metrics.held.set(len(pending) + len(self._inbox))
                if self._stopping.is_set():
                    return  # not acknowledged: the broker sends them again
                self.queue.wait_for_room(0.5)
                continue
            readings = [r for item in take for r in item.readings]
            fresh = self.queue.put(conn, [(r, item.message.received_at) for item in take for r in item.readings],
                                   self._state_of(take))
            for reading, new in zip(readings, fresh, strict=True):
                if not new:  # the same message again while its reading waits in the queue
                    self.metrics.duplicates.labels(reading.source).inc()
            for item in take:
                for rejected in item.rejected:
                    self._reject(item.message, rejected)
                if item.sparkplug is not None:
                    self._sparkplug_after(item.message, item.sparkplug)
                self.ack(item.message)
            pending = pending[len(take):]
        self.metrics.held.set(0)

    def _state_of(self, take: list[_Read]) -> Callable[[Any], None] | None:
        """What the queue's transaction writes besides the readings: the Sparkplug B state ``take`` left,
        and the cycle counters' counts read since the last commit."""
        reader = self.sparkplug
        states = [item.sparkplug for item in take if item.sparkplug is not None]
        counts, self._counted = self._counted, {}
        if (reader is None or not states) and not counts:
            return None

        def also(conn: Any) -> None:
            if reader is not None and states:
                reader.save(conn, states)
            if counts:
                self.queue.save_counters(conn, counts)
        return also

    def _sparkplug_after(self, message: Incoming, read: SparkplugRead) -> None:
        """A Sparkplug B message read once before (counted a duplicate), or one whose readings were
        not applied (dead-lettered with the reason)."""
        if read.duplicate:
            for name in read.sources:
                self.metrics.duplicates.labels(name).inc()
        for dropped in read.dropped:
            self.metrics.sparkplug_not_applied.labels(dropped.source, dropped.reason).inc()
            log.warning("a Sparkplug B message is not applied: %s", dropped.detail,
                        extra={"fields": {"source": dropped.source, "topic": message.topic, "reason": dropped.reason}})
            self.dead_letters.send(dropped.reason, source=dropped.source, topic=message.topic, detail=dropped.detail,
                                   payload=message.payload)

    def _reject(self, message: Incoming, rejected: Rejected) -> None:
        self.metrics.malformed.labels(rejected.source).inc()
        log.warning("a message gave no reading: %s", rejected.reason,
                    extra={"fields": {"source": rejected.source, "topic": message.topic}})
        self.dead_letters.send("malformed", source=rejected.source, topic=message.topic, detail=rejected.reason,
                               payload=message.payload)
