"""From the local queue to the service: the oldest readings first, in batches of one asset and
source, through the typed client. A reading leaves the queue once the service has stored it (or
already held it: a duplicate), or refused it (dead-lettered); while the service is unavailable
the same batch is tried again, with a growing, jittered wait."""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

from app.bridge.intake import DeadLetters
from app.bridge.mqtt import jittered
from app.bridge.ops import BridgeMetrics
from app.bridge.queue import Queued, ReadingQueue
from app.client import ResonanceClient, ResonanceConnectionError, ResonanceError, UnexpectedAnswer

log = logging.getLogger("app.bridge.poster")

#: answers that say nothing against the readings: the same batch is sent again later
#: (a key refused or rotated, a proxy's timeout, a rate limit, and every 5xx)
RETRY_STATUSES = frozenset({401, 403, 408, 425, 429})
FIRST_RETRY_S = 0.25


@dataclass(frozen=True)
class Refusal:
    """The service refused a batch: the item it names (``None``: the batch as a whole)."""

    index: int | None
    error: ResonanceError


def refused_index(error: ResonanceError, kind: str) -> int | None:
    """The batch item a problem's field errors name (``["body", "measurements", 3, …]``), if one."""
    member = "measurements" if kind == "measurement" else "loads"
    for entry in error.errors:
        loc = list(entry.get("loc") or [])
        for i, part in enumerate(loc[:-1]):
            if part == member and isinstance(loc[i + 1], int):
                return int(loc[i + 1])
    return None


class Poster:
    """The thread that drains the queue into the service."""

    def __init__(self, queue: ReadingQueue, client: ResonanceClient, batch: int, retry_max_s: float,
                 dead_letters: DeadLetters, metrics: BridgeMetrics,
                 rul_due: Callable[[], None] | None = None) -> None:
        """``rul_due``: with RUL summaries published, called once a stored batch has marked its
        components due (in the queue file, with the readings' removal)."""
        self.queue, self.client, self.batch, self.retry_max_s = queue, client, batch, retry_max_s
        self.dead_letters, self.metrics, self.rul_due = dead_letters, metrics, rul_due
        self._stopping = threading.Event()
        self._limit = batch
        self._delay = FIRST_RETRY_S
        self._down_since: float | None = None
        self.service_up: bool | None = None
        self._thread = threading.Thread(target=self._run, name="bridge-poster", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self, timeout: float = 30.0) -> None:
        """Finish the request in flight, then stop (what is queued stays queued)."""
        self._stopping.set()
        self.queue.wake()
        self._thread.join(timeout)

    @property
    def alive(self) -> bool:
        return self._thread.is_alive() or self._stopping.is_set()

    def _run(self) -> None:
        conn = self.queue.connect()
        try:
            while not self._stopping.is_set():
                if not self.queue.wait_for_readings(0.5):
                    continue
                head = self.queue.head(conn, self._limit)
                if head:
                    self._deliver(conn, _group(head))
        except Exception:  # pragma: no cover - a bug: logged, and /healthz turns 503
            log.exception("the poster stopped")
            raise
        finally:
            conn.close()

    def _deliver(self, conn: Any, group: Sequence[Queued]) -> None:
        first = group[0].reading
        bodies = [q.reading.body for q in group]
        try:
            if first.kind == "measurement":
                answer: Any = self.client.post_measurements(first.asset, bodies)
            else:
                answer = self.client.post_loads(first.asset, bodies)
        except ResonanceConnectionError as exc:
            self._unavailable(str(exc))
            return
        except UnexpectedAnswer as exc:
            self._unavailable(f"an answer that does not read as the service's: {exc}")
            return
        except ResonanceError as exc:
            if exc.status >= 500 or exc.status in RETRY_STATUSES:
                self._unavailable(f"HTTP {exc.status} {exc.title}: {exc.detail}", status=exc.status)
                return
            self._available()
            self._refused(conn, group, Refusal(refused_index(exc, first.kind), exc))
            return
        self._available()
        # a duplicate marks its component too: its first post may have been stored by a bridge killed
        # before it could say so, and the summary that should follow it is then still owed
        due = [(first.asset, str(q.reading.body["component"])) for q in group] if self.rul_due else []
        self.queue.remove(conn, group, due)
        if self.rul_due is not None:
            self.rul_due()
        now = time.time()
        self.metrics.applied.labels(first.source).inc(answer.applied)
        self.metrics.duplicates.labels(first.source).inc(answer.duplicates)
        for q in group:
            self.metrics.delivery.observe(max(0.0, now - q.received_at))
        log.debug("stored %d readings of %s (%d applied, %d duplicates)", len(group), first.source, answer.applied,
                  answer.duplicates, extra={"fields": {"source": first.source, "asset": first.asset}})
        self._limit = self.batch

    def _refused(self, conn: Any, group: Sequence[Queued], refusal: Refusal) -> None:
        index = refusal.index
        if index is None or index >= len(group):
            if len(group) > 1:
                self._limit = 1  # which reading? one at a time until past it
                return
            index = 0
        if index > 0:
            self._limit = index  # the readings before it first
            return
        item, error = group[0], refusal.error
        reading = item.reading
        self.metrics.refused.labels(reading.source, str(error.status)).inc()
        log.warning("the service refused a reading: HTTP %s %s: %s", error.status, error.title, error.detail,
                    extra={"fields": {"source": reading.source, "topic": reading.topic, "asset": reading.asset,
                                      "reading_id": reading.reading_id, "status": error.status,
                                      "problem": error.problem}})
        self.dead_letters.send("refused", source=reading.source, topic=reading.topic,
                               detail=error.detail or error.title, status=error.status, problem=error.problem,
                               reading=reading)
        self.queue.remove(conn, [item])
        self._limit = self.batch

    def _available(self) -> None:
        if self._down_since is not None:
            log.info("the service answers again after %.1f s; %d readings are queued",
                     time.monotonic() - self._down_since, self.queue.count)
        self._down_since = None
        self._delay = FIRST_RETRY_S
        self.service_up = True
        self.metrics.service_up.set(1)

    def _unavailable(self, why: str, status: int | None = None) -> None:
        wait = jittered(self._delay)
        if self._down_since is None:
            self._down_since = time.monotonic()
            log.warning("the service is unavailable (%s); readings wait in the queue (%d now), next attempt in "
                        "%.1f s", why, self.queue.count, wait, extra={"fields": {"status": status}})
        self.service_up = False
        self.metrics.service_up.set(0)
        self.metrics.service_retries.inc()
        self._delay = min(self._delay * 2, self.retry_max_s)
        self._stopping.wait(wait)


def _group(head: Sequence[Queued]) -> list[Queued]:
    """The leading readings that go in one request: one kind, one asset, one source."""
    first = head[0].reading
    group = [head[0]]
    for q in head[1:]:
        r = q.reading
        if (r.kind, r.asset, r.source) != (first.kind, first.asset, first.source):
            break
        group.append(q)
    return group
