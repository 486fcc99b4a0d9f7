"""From the local queue to the service: the oldest readings first, through the typed client. The
queue's head is split by asset, each asset's leading readings of one kind and source going in one
request, so readings that alternate between assets still share requests while each asset's
readings reach the service in the order they came. A reading leaves the queue once the service has
stored it (or already held it: a duplicate), or refused it (dead-lettered); while the service is
unavailable the same batch is tried again, with a growing, jittered wait.

With a linger (``[service] linger_ms``), a reading that finds the queue short of a full batch waits
until it is that old, so readings that come close together share a request: fewer requests, less
CPU in the bridge and in the service, at the cost of up to the linger in latency."""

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
                 rul_due: Callable[[], None] | None = None, linger_s: float = 0.0) -> None:
        """``rul_due``: with RUL summaries published, called once a stored batch has marked its
        components due (in the queue file, with the readings' removal). ``linger_s``: how old the
        oldest reading may get waiting for others to fill a batch."""
        if batch < 1 or linger_s < 0:
            raise ValueError(f"batch must be at least 1 and linger_s not negative, not {batch} and {linger_s}")
        self.queue, self.client, self.batch, self.retry_max_s = queue, client, batch, retry_max_s
        self.dead_letters, self.metrics, self.rul_due = dead_letters, metrics, rul_due
        self.linger_s = linger_s
        self._stopping = threading.Event()
        #: an asset's readings per request while the service refuses one of its batch (else ``batch``)
        self._limits: dict[str, int] = {}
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
                self._linger()
                if self._stopping.is_set():
                    break  # stopped while lingering: the readings stay queued
                for group in groups(self.queue.head(conn, self.batch), self._limits):
                    if not self._deliver(conn, group) or self._stopping.is_set():
                        break  # the service is unavailable: the head again after the wait
        except Exception:  # pragma: no cover - a bug: logged, and /healthz turns 503
            log.exception("the poster stopped")
            raise
        finally:
            conn.close()

    def _linger(self) -> None:
        """Wait until the oldest queued reading is ``linger_s`` old or a full batch is queued."""
        while self.linger_s > 0 and not self._stopping.is_set():
            age = self.queue.oldest_age_s()
            if age >= self.linger_s or self.queue.count >= self.batch:
                return
            self.queue.wait_for_count(self.batch, self.linger_s - age)

    def _deliver(self, conn: Any, group: Sequence[Queued]) -> bool:
        """Post one group; ``False`` when the service is unavailable (nothing else is tried then)."""
        first = group[0].reading
        bodies = [q.reading.body for q in group]
        try:
            if first.kind == "measurement":
                answer: Any = self.client.post_measurements(first.asset, bodies)
            else:
                answer = self.client.post_loads(first.asset, bodies)
        except ResonanceConnectionError as exc:
            self._unavailable(str(exc))
            return False
        except UnexpectedAnswer as exc:
            self._unavailable(f"an answer that does not read as the service's: {exc}")
            return False
        except ResonanceError as exc:
            if exc.status >= 500 or exc.status in RETRY_STATUSES:
                self._unavailable(f"HTTP {exc.status} {exc.title}: {exc.detail}", status=exc.status)
                return False
            self._available()
            self._refused(conn, group, Refusal(refused_index(exc, first.kind), exc))
            return True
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
        self._limits.pop(first.asset, None)
        return True

    def _refused(self, conn: Any, group: Sequence[Queued], refusal: Refusal) -> None:
        index = refusal.index
        asset = group[0].reading.asset
        if index is None or index >= len(group):
            if len(group) > 1:
                self._limits[asset] = 1  # which reading? one at a time until past it
                return
            index = 0
        if index > 0:
            self._limits[asset] = index  # the readings before it first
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
        self._limits.pop(asset, None)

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


def groups(head: Sequence[Queued], limits: dict[str, int] | None = None) -> list[list[Queued]]:
    """The requests the queue's head makes, in the order of their first readings: for each asset,
    its leading readings of one kind and source (at most ``limits[asset]`` of them). Each asset's
    readings keep the order they came in; the rest of the head waits for the next round."""
    limits = limits or {}
    out: dict[str, list[Queued]] = {}
    closed: set[str] = set()
    for q in head:
        r = q.reading
        if r.asset in closed:
            continue
        group = out.get(r.asset)
        if group is None:
            out[r.asset] = [q]
        elif (r.kind, r.source) != (group[0].reading.kind, group[0].reading.source) \
                or len(group) >= limits.get(r.asset, len(head)):
            closed.add(r.asset)
        else:
            group.append(q)
    return [group[:limits.get(asset, len(group))] for asset, group in out.items()]
