"""Sessions (each component's estimator): the latest snapshot and the log after it, with a small LRU cache.

A component's session is the estimator that follows its crack measurement by measurement. The
database is the truth: its records (the log) and, per component, the latest snapshot, which
holds every record up to ``snapshot_seq``. Loading a session restores the snapshot and replays
the component's records after it, each with its stored treatment: bit for bit the session that
applied them one by one, on the same platform (a snapshot from another platform, or one that
cannot be read, is rebuilt from all the records: app.services.rebuild).

A read uses a cached session only when it was saved at the asset version the database holds
now, so a session written by another process is never shadowed by a stale copy. A writer may
start from the cached sessions without reading the version first: its write is version-checked,
and a stale start makes the write fail and the change run again from the database. Memory stays
bounded whatever the number of assets; an asset the cache lets go is handed to the hooks
registered with :func:`on_eviction` (the snapshotter, app.services.snapshots, writes what its
sessions hold beyond their snapshots).

Each session in memory has a :class:`LogPosition`: the update count it had at its last commit,
the asset's last record it holds, and the records it holds that its stored snapshot does not
(what a snapshot of it would spare the next load).
"""

from __future__ import annotations

import threading
import weakref
from collections import OrderedDict, deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from datetime import datetime
from typing import Any

from sqlalchemy.engine import Connection

from app.db import asset_reads
from app.estimation import Estimator, platform
from app.observability import RECORDS_REPLAYED
from app.services.errors import asset_not_found
from app.services.locks import COMPUTE_TURN
from app.services.rebuild import apply_record, attach_loads, heal

#: On a server database a load is checked against the version again (its reads are separate statements).
LOAD_ATTEMPTS = 4


@dataclass
class LogPosition:
    """Where one session in memory stands in its component's log."""

    #: the session's update count at its last commit: one with more was changed by a write that did not commit
    updates: int
    #: the asset's last record the session holds (what its snapshot would be stored at)
    seq: int
    #: (seq, received_at) of the records it holds that its stored snapshot does not, oldest first
    pending: deque[tuple[int, datetime]] = field(default_factory=deque)
    #: the parameter snapshot the database holds for it, when known (the object ``parameters_bytes()``
    #: gives while the parameters last: they change only at resampling)
    parameters: bytes | None = None
    #: after a failed snapshot: no new try before this (time.monotonic) and how many failed in a row
    retry_at: float = 0.0
    failures: int = 0

    def clean(self, est: Estimator) -> bool:
        """Whether ``est`` is still exactly what its last commit left (so it may be snapshotted)."""
        return est.updates == self.updates


_POSITIONS: weakref.WeakKeyDictionary[Estimator, LogPosition] = weakref.WeakKeyDictionary()


def position(est: Estimator) -> LogPosition | None:
    return _POSITIONS.get(est)


def place(est: Estimator, seq: int, pending: Iterable[tuple[int, datetime]] = (),
          parameters: bytes | None = None) -> LogPosition:
    """Record that ``est`` (as it is now, committed) holds the asset's records up to ``seq``, of which
    ``pending`` are not in its stored snapshot."""
    pos = _POSITIONS[est] = LogPosition(est.updates, seq, deque(pending), parameters)
    return pos


def committed(est: Estimator, records: Iterable[tuple[int, datetime]]) -> None:
    """After a commit that applied ``records`` (seq, received_at) to ``est`` and stored no snapshot of it."""
    pos = _POSITIONS.get(est)
    if pos is None:
        pos = _POSITIONS[est] = LogPosition(est.updates, 0)
    for seq, at in records:
        pos.pending.append((seq, at))
        pos.seq = max(pos.seq, seq)
    pos.updates = est.updates


def snapshot_stored(est: Estimator, seq: int, parameters: bytes | None) -> None:
    """After a snapshot holding ``est``'s records up to ``seq`` was stored (``parameters``: its parameter
    snapshot, when it was this one that stored them)."""
    pos = _POSITIONS.get(est)
    if pos is None:
        return
    while pos.pending and pos.pending[0][0] <= seq:
        pos.pending.popleft()
    if parameters is not None:
        pos.parameters = parameters
    pos.failures, pos.retry_at = 0, 0.0


def parameters_stored(est: Estimator) -> bool:
    """Whether the database holds ``est``'s current parameter snapshot (the same object while they last)."""
    pos = _POSITIONS.get(est)
    return pos is not None and pos.parameters is est.parameters_bytes()


@dataclass(eq=False)
class CachedAsset:
    version: int
    tenant: str
    sessions: dict[str, Estimator]
    retracted: int
    size: int = 0


class SessionCache:
    """LRU map asset id → (asset version, tenant, {component id: Estimator}, retracted count).

    Bounded by a count of assets (``capacity``) and by the bytes the sessions hold
    (``max_bytes``, :meth:`Estimator.memory_bytes`): the least recently used assets go
    first, and an asset larger than ``max_bytes`` alone is not kept at all. The retracted
    count (``Asset.retracted_measurements``) is what a writer adds to the sessions' update
    counts to number the next record. An asset that goes to make room (not one dropped or
    replaced) is handed to ``on_evict`` with its sessions, outside the cache's lock.
    """

    def __init__(self, capacity: int, max_bytes: int | None = None,
                 on_evict: Callable[[str, dict[str, Estimator]], None] | None = None) -> None:
        self.capacity = capacity
        self.max_bytes = max_bytes
        self.on_evict = on_evict
        self._lock = threading.Lock()
        self._items: OrderedDict[str, CachedAsset] = OrderedDict()
        self.bytes = 0

    def get(self, asset_id: str, version: int) -> dict[str, Estimator] | None:
        """The sessions cached at exactly ``version``, else None."""
        with self._lock:
            item = self._items.get(asset_id)
            if item is None or item.version != version:
                return None
            self._items.move_to_end(asset_id)
            return item.sessions

    def latest(self, asset_id: str, tenant: str) -> tuple[int, dict[str, Estimator], int] | None:
        """(version, sessions, retracted count) as this process last saw them, for ``tenant``'s asset; else None.

        Another process may have written the asset since: a writer using this
        must check the version when it writes (see app.services.write_unit).
        """
        with self._lock:
            item = self._items.get(asset_id)
            if item is None or item.tenant != tenant:
                return None
            self._items.move_to_end(asset_id)
            return item.version, item.sessions, item.retracted

    def put(self, asset_id: str, version: int, sessions: dict[str, Estimator], tenant: str,
            retracted: int = 0) -> None:
        if self.capacity <= 0:
            return
        size = sum(est.memory_bytes() for est in sessions.values()) if self.max_bytes is not None else 0
        evicted: list[tuple[str, dict[str, Estimator]]] = []
        with self._lock:
            self._forget(asset_id)
            if self.max_bytes is not None and size > self.max_bytes:
                evicted.append((asset_id, sessions))
            else:
                self._items[asset_id] = CachedAsset(version, tenant, sessions, retracted, size)
                self.bytes += size
                while len(self._items) > self.capacity or (self.max_bytes is not None
                                                           and self.bytes > self.max_bytes):
                    oldest = next(iter(self._items))
                    evicted.append((oldest, self._items[oldest].sessions))
                    self._forget(oldest)
        if self.on_evict is not None:
            for gone, its_sessions in evicted:
                self.on_evict(gone, its_sessions)

    def _forget(self, asset_id: str) -> None:
        item = self._items.pop(asset_id, None)
        if item is not None:
            self.bytes -= item.size

    def drop(self, asset_id: str) -> None:
        with self._lock:
            self._forget(asset_id)

    def clear(self) -> None:
        with self._lock:
            self._items.clear()
            self.bytes = 0

    def entries(self) -> list[tuple[str, dict[str, Estimator]]]:
        """(asset id, sessions) of every cached asset, least recently used first (no use is recorded)."""
        with self._lock:
            return [(asset_id, item.sessions) for asset_id, item in self._items.items()]


_cache: SessionCache | None = None
#: Told of every asset this process's cache lets go (the snapshotter registers itself: this module
#: stays below it and never imports it).
_EVICTION_HOOKS: list[Callable[[str, dict[str, Estimator]], None]] = []


def on_eviction(hook: Callable[[str, dict[str, Estimator]], None]) -> None:
    """Have ``hook`` told of every asset the process's cache lets go, with its sessions."""
    if hook not in _EVICTION_HOOKS:
        _EVICTION_HOOKS.append(hook)


def _evicted(asset_id: str, sessions: dict[str, Estimator]) -> None:
    for hook in _EVICTION_HOOKS:
        hook(asset_id, sessions)


def session_cache() -> SessionCache:
    """This process's cache of sessions, sized by the settings on first use."""
    global _cache
    if _cache is None:
        from app.config import get_settings

        settings = get_settings()
        _cache = SessionCache(settings.session_cache_size, settings.session_cache_bytes, _evicted)
    return _cache


def restore(state: bytes, parameters: bytes | None) -> Estimator:
    """A session from a stored snapshot (``parameters`` empty or None when the state holds them)."""
    return Estimator.from_bytes(state, parameters or None)


def _restore_asset(conn: Connection, asset_id: str) -> dict[str, Estimator]:
    """Every component's session: its snapshot and its records after it, replayed; in component order.

    A snapshot that cannot be read (checksum, truncation, unknown format) or that was made on
    another platform is rebuilt from all the component's records and written back
    (:func:`app.services.rebuild.heal`), so the request is answered as if it had been read.
    """
    rows = asset_reads.snapshots(conn, asset_id)
    first = min((int(r.snapshot_seq) for r in rows), default=0)
    tails: dict[str, list[Any]] = {str(r.id): [] for r in rows}
    for record in asset_reads.records_after(conn, asset_id, first):
        tails[record.component_id].append(record)
    sessions: dict[str, Estimator] = {}
    loads = asset_reads.loads(conn, asset_id)
    for r in rows:
        cid, after = str(r.id), int(r.snapshot_seq)
        if not platform.same(r.snapshot_platform):
            est, seq = heal(conn.engine, asset_id, cid, f"made on {r.snapshot_platform}, loaded on "
                            f"{platform.current()}", r.state, other_platform=True)
            sessions[cid] = est
            place(est, seq)
            continue
        try:
            est = restore(r.state, r.parameters)
        except ValueError as exc:
            est, seq = heal(conn.engine, asset_id, cid, exc, r.state)
            sessions[cid] = est
            place(est, seq)
            continue
        attach_loads({cid: est}, loads)
        tail = [record for record in tails[cid] if record.seq > after]
        for record in tail:
            with COMPUTE_TURN:
                apply_record(est, record)
        RECORDS_REPLAYED.observe(len(tail))
        sessions[cid] = est
        place(est, max([after, *(int(record.seq) for record in tail)]),
              [(int(record.seq), record.received_at) for record in tail],
              est.parameters_bytes() if r.parameters else None)
    return sessions


def load(conn: Connection, tenant: str, asset_id: str,
         lock_row: bool = False, keep: bool = True) -> tuple[int, dict[str, Estimator], int]:
    """(stored version, sessions in component order, retracted count) with as little reading as possible.

    One indexed read of the asset's version, and the snapshots and the records after them only
    when the cache does not hold that version. The caller holds the asset's lock and checks the
    version again when it writes, so a concurrent writer elsewhere makes the write fail rather
    than interleave. ``lock_row`` reads the asset ``FOR UPDATE`` (a row lock until the
    transaction ends). On a server database, whose separate statements each see the latest
    commits, a load is used only if the version is still the one read first. ``keep=False`` leaves
    the cache as it was when it does not hold the asset (a read over many assets, such as the
    summary of all of a tenant's, does not push out the ones being written).
    """
    cache = session_cache()
    for _ in range(LOAD_ATTEMPTS):
        row = asset_reads.head(conn, asset_id, lock_row=lock_row)
        if row is None or row.tenant != tenant:
            raise asset_not_found(asset_id)
        version, retracted = int(row.version), int(row.retracted_measurements)
        cached = cache.get(asset_id, version)
        if cached is not None:
            return version, cached, retracted
        sessions = _restore_asset(conn, asset_id)
        if lock_row or conn.dialect.name == "sqlite" or asset_reads.version(conn, asset_id) == version:
            if keep:
                cache.put(asset_id, version, sessions, tenant, retracted)
            return version, sessions, retracted
    return version, sessions, retracted  # written meanwhile, again and again: used once, not cached

