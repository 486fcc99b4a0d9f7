"""When a session's snapshot is written (docs/sessions.md, "Persistence": the log-structured design).

Under ``SESSION_WRITE_MODE=log`` (the default) a change that appends records commits them, not
the particle cloud. A component's snapshot is written, off the request path, by this process's
snapshotter thread:

* once ``SNAPSHOT_EVERY`` (32) of its records came after its stored snapshot;
* once the oldest of them is ``SNAPSHOT_INTERVAL_S`` (60) old (a timer looks at the cached
  assets every second at most);
* when the cache lets its asset go to make room, and for every cached asset at shutdown.

So a load replays at most ``SNAPSHOT_EVERY`` records plus those that arrived within
``SNAPSHOT_INTERVAL_S`` (and the few that arrive while a snapshot is being written), as long as
snapshots can be written. One that cannot be written (a full disk, the database away) loses
nothing — the records are the truth — and is tried again at the next trigger, no sooner than a
pause that doubles up to ``SNAPSHOT_INTERVAL_S``. A snapshot is made under its asset's lock, of
a session exactly as its last commit left it, and stored only over an older one
(app.db.snapshot_writes). Under ``SESSION_WRITE_MODE=snapshot`` every change stores its
snapshots itself and the snapshotter has nothing to do.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass
from datetime import timedelta

from sqlalchemy.engine import Engine

from app.config import get_settings
from app.db.asset_writes import ComponentSnapshot
from app.db.models import utcnow
from app.db.session import get_engine
from app.db.snapshot_writes import store_snapshot
from app.estimation import Estimator
from app.observability import SNAPSHOT_FAILURES, SNAPSHOTS_WRITTEN
from app.services import session_store
from app.services.locks import ASSET_LOCKS
from app.services.rebuild import snapshot_of

logger = logging.getLogger("app.services.snapshots")
#: Longest pause of the snapshotter between looks at the cached assets' ages.
TICK_S = 1.0


def log_mode() -> bool:
    """Whether changes commit records alone and snapshots are written apart (SESSION_WRITE_MODE=log)."""
    return get_settings().session_write_mode == "log"


@dataclass(eq=False)
class _Job:
    engine: Engine | None
    asset_id: str
    sessions: dict[str, Estimator]
    trigger: str


class Snapshotter:
    """This process's thread that writes due snapshots, and the rules of when one is due."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._queue: OrderedDict[tuple[str, int], _Job] = OrderedDict()
        self._wake = threading.Event()
        self._idle = threading.Event()
        self._idle.set()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # --- when -----------------------------------------------------------------------------
    @staticmethod
    def _due(sessions: dict[str, Estimator], by_age: bool = True) -> bool:
        settings = get_settings()
        oldest = utcnow() - timedelta(seconds=settings.snapshot_interval_s)
        now = time.monotonic()
        for est in sessions.values():
            pos = session_store.position(est)
            if pos is None or not pos.pending or now < pos.retry_at:
                continue
            if len(pos.pending) >= settings.snapshot_every or (by_age and pos.pending[0][1] <= oldest):
                return True
        return False

    def after_commit(self, engine: Engine, asset_id: str, sessions: dict[str, Estimator]) -> None:
        """After a change committed records to ``sessions`` without their snapshots: queue them if due."""
        if self._due(sessions):
            self.enqueue(engine, asset_id, sessions, "records")

    def evicted(self, asset_id: str, sessions: dict[str, Estimator]) -> None:
        """The cache let ``asset_id`` go: queue what its sessions hold beyond their snapshots."""
        if log_mode() and any((pos := session_store.position(est)) is not None and pos.pending
                              for est in sessions.values()):
            self.enqueue(None, asset_id, sessions, "eviction")

    def enqueue(self, engine: Engine | None, asset_id: str, sessions: dict[str, Estimator], trigger: str) -> None:
        with self._lock:
            key = (asset_id, id(sessions))
            if key not in self._queue:
                self._queue[key] = _Job(engine, asset_id, sessions, trigger)
            self._idle.clear()
            self._start()
        self._wake.set()

    # --- the thread ------------------------------------------------------------------------
    def _start(self) -> None:
        if self._thread is None or not self._thread.is_alive():
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name="resonance-snapshots", daemon=True)
            self._thread.start()

    def start(self) -> None:
        """Start the thread (it starts by itself with the first queued snapshot too)."""
        with self._lock:
            self._start()

    def _run(self) -> None:
        while not self._stop.is_set():
            self._wake.wait(min(TICK_S, get_settings().snapshot_interval_s / 4))
            self._wake.clear()
            if self._stop.is_set():
                return
            self._queue_aged()
            while (job := self._next()) is not None and not self._stop.is_set():
                self.write(job)
            with self._lock:
                if not self._queue:
                    self._idle.set()

    def _next(self) -> _Job | None:
        with self._lock:
            if not self._queue:
                return None
            return self._queue.popitem(last=False)[1]

    def _queue_aged(self) -> None:
        """Queue the cached assets whose oldest record beyond their snapshot is SNAPSHOT_INTERVAL_S old."""
        for asset_id, sessions in session_store.session_cache().entries():
            if self._due(sessions):
                self.enqueue(None, asset_id, sessions, "interval")

    def drain(self, timeout: float = 30.0) -> bool:
        """Wait until every queued snapshot has been written or given up (True), at most ``timeout``."""
        self._wake.set()
        return self._idle.wait(timeout)

    def shutdown(self, timeout: float = 10.0) -> None:
        """Stop the thread and write what every cached asset holds beyond its snapshots, within ``timeout``."""
        ends = time.monotonic() + timeout
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout)
        with self._lock:
            queued = list(self._queue.values())
            self._queue.clear()
        cached = {(job.asset_id, id(job.sessions)): job for job in queued}
        for asset_id, sessions in session_store.session_cache().entries():
            cached.setdefault((asset_id, id(sessions)), _Job(None, asset_id, sessions, "shutdown"))
        for job in cached.values():
            if time.monotonic() > ends:
                logger.warning("shutdown: %d snapshots left unwritten (their records are stored)", len(cached))
                break
            self.write(job, at_shutdown=True)
        self._idle.set()

    def reset(self) -> None:
        """Forget every queued snapshot (a test that changes databases)."""
        with self._lock:
            self._queue.clear()
            self._idle.set()

    # --- one asset --------------------------------------------------------------------------
    def write(self, job: _Job, at_shutdown: bool = False) -> int:
        """Snapshot the sessions of ``job`` that hold records beyond their stored snapshots; how many were stored."""
        engine = job.engine or get_engine()
        made: list[tuple[Estimator, ComponentSnapshot]] = []
        with ASSET_LOCKS.hold(job.asset_id):
            now = time.monotonic()
            for cid, est in job.sessions.items():
                pos = session_store.position(est)
                if pos is None or not pos.pending or not pos.clean(est) or (now < pos.retry_at and not at_shutdown):
                    continue
                made.append((est, snapshot_of(cid, est, pos.seq, session_store.parameters_stored(est))))
        stored = 0
        for est, snapshot in made:
            try:
                written = store_snapshot(engine, job.asset_id, snapshot)
            except Exception as exc:  # noqa: BLE001 - the records are stored; the next trigger tries again
                self._failed(job, est, snapshot, exc)
                continue
            with ASSET_LOCKS.hold(job.asset_id):
                session_store.snapshot_stored(est, snapshot.seq, est.parameters_bytes() if written else None)
            if written:
                stored += 1
                SNAPSHOTS_WRITTEN.labels(job.trigger if not at_shutdown else "shutdown").inc()
        return stored

    @staticmethod
    def _failed(job: _Job, est: Estimator, snapshot: ComponentSnapshot, exc: Exception) -> None:
        SNAPSHOT_FAILURES.inc()
        pos = session_store.position(est)
        if pos is not None:
            pos.failures += 1
            pos.retry_at = time.monotonic() + min(get_settings().snapshot_interval_s, 2.0 ** pos.failures)
        logger.warning("the snapshot of asset %s component %s at record %d could not be written (%s: %s); its "
                       "records are stored and it is tried again later", job.asset_id, snapshot.component_id,
                       snapshot.seq, type(exc).__name__, str(exc).splitlines()[0] if str(exc) else "")


SNAPSHOTTER = Snapshotter()


def evicted(asset_id: str, sessions: dict[str, Estimator]) -> None:
    """The session cache's eviction hook."""
    SNAPSHOTTER.evicted(asset_id, sessions)


session_store.on_eviction(evicted)
