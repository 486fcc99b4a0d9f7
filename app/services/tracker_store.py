"""Trackers (each component's estimator): loaded from the database on demand, with a small LRU cache.

A component's tracker is the estimator that follows its crack growth measurement by
measurement; its serialised snapshot is stored with every write. The database is the
truth. A read uses a cached tracker only when it was saved at the asset version the
database holds now, so a tracker written by another process is never shadowed by a
stale copy. A writer may start from the cached trackers without reading the version
first: its write is version-checked, and a stale start makes the write fail and the
request run again from the database. Memory stays bounded whatever the number of assets.
"""

from __future__ import annotations

import threading
import weakref
from collections import OrderedDict
from collections.abc import Callable, Iterable

from sqlalchemy import bindparam, select
from sqlalchemy.engine import Connection, Engine
from sqlalchemy.orm import object_session

from app.db.measurement_writes import ComponentSnapshot
from app.db.models import Asset, Component, ComponentParameters, table_of
from app.estimation import Estimator
from app.estimation.serialization import snapshot_digest
from app.services.errors import asset_not_found
from app.services.rebuild import heal


class TrackerCache:
    """LRU map asset id → (asset version, tenant, {component id: Estimator}, retracted count).

    Bounded by a count of assets (``capacity``) and by the bytes the trackers hold
    (``max_bytes``, :meth:`Estimator.memory_bytes`): the least recently used assets go
    first, and an asset larger than ``max_bytes`` alone is not kept at all. The retracted
    count (``Asset.retracted_measurements``) is what a writer adds to the trackers' update
    counts to number the next measurement.
    """

    def __init__(self, capacity: int, max_bytes: int | None = None) -> None:
        self.capacity = capacity
        self.max_bytes = max_bytes
        self._lock = threading.Lock()
        self._items: OrderedDict[str, tuple[int, str, dict[str, Estimator], int]] = OrderedDict()
        self._sizes: dict[str, int] = {}
        self.bytes = 0

    def get(self, asset_id: str, version: int) -> dict[str, Estimator] | None:
        """The trackers cached at exactly ``version``, else None."""
        with self._lock:
            item = self._items.get(asset_id)
            if item is None or item[0] != version:
                return None
            self._items.move_to_end(asset_id)
            return item[2]

    def latest(self, asset_id: str, tenant: str) -> tuple[int, dict[str, Estimator], int] | None:
        """(version, trackers, retracted count) as this process last saw them, for ``tenant``'s asset; else None.

        Another process may have written the asset since: a writer using this
        must check the version when it writes (see app.services.measurements).
        """
        with self._lock:
            item = self._items.get(asset_id)
            if item is None or item[1] != tenant:
                return None
            self._items.move_to_end(asset_id)
            return item[0], item[2], item[3]

    def put(self, asset_id: str, version: int, trackers: dict[str, Estimator], tenant: str,
            retracted: int = 0) -> None:
        if self.capacity <= 0:
            return
        size = sum(est.memory_bytes() for est in trackers.values()) if self.max_bytes is not None else 0
        with self._lock:
            self._forget(asset_id)
            if self.max_bytes is not None and size > self.max_bytes:
                return
            self._items[asset_id] = (version, tenant, trackers, retracted)
            self._sizes[asset_id] = size
            self.bytes += size
            while len(self._items) > self.capacity or (self.max_bytes is not None and self.bytes > self.max_bytes):
                oldest = next(iter(self._items))
                self._forget(oldest)

    def _forget(self, asset_id: str) -> None:
        if self._items.pop(asset_id, None) is not None:
            self.bytes -= self._sizes.pop(asset_id, 0)

    def drop(self, asset_id: str) -> None:
        with self._lock:
            self._forget(asset_id)

    def clear(self) -> None:
        with self._lock:
            self._items.clear()
            self._sizes.clear()
            self.bytes = 0


_cache: TrackerCache | None = None


def tracker_cache() -> TrackerCache:
    """This process's cache of trackers, sized by the settings on first use."""
    global _cache
    if _cache is None:
        from app.config import get_settings

        settings = get_settings()
        _cache = TrackerCache(settings.session_cache_size, settings.session_cache_bytes)
    return _cache


def load_trackers(asset: Asset) -> dict[str, Estimator]:
    """The asset's trackers at its stored version, from the cache or the database.

    Callers hold the asset's lock (:data:`app.services.locks.ASSET_LOCKS`), so a
    writer may update the returned trackers in place; if its write then fails
    it must :meth:`TrackerCache.drop` the asset so the next load reads the
    database again.
    """
    return _trackers_at(asset.id, asset.version, asset.tenant, asset.retracted_measurements, lambda: [
        (c.id, c.state, c.parameters.snapshot if c.parameters is not None else None) for c in asset.components],
        lambda: _engine_of(asset))


def _engine_of(asset: Asset) -> Engine:
    """The engine of the session ``asset`` was loaded in."""
    session = object_session(asset)
    if session is None:
        raise RuntimeError(f"asset {asset.id} is not attached to a session")
    return session.get_bind().engine


def _trackers_at(asset_id: str, version: int, tenant: str, retracted: int,
                 snapshots: Callable[[], Iterable[tuple[str, bytes, bytes | None]]],
                 engine: Callable[[], Engine]) -> dict[str, Estimator]:
    """The cached trackers of ``asset_id`` at ``version``, else restored from ``snapshots()`` and cached.

    A snapshot that cannot be read (checksum, truncation, unknown format) is rebuilt from the
    component's stored measurements and written back (:func:`app.services.rebuild.heal`), so
    the request is answered as if it had been read.
    """
    cache = tracker_cache()
    cached = cache.get(asset_id, version)
    if cached is not None:
        return cached
    trackers: dict[str, Estimator] = {}
    for cid, state, parameters in snapshots():
        try:
            trackers[cid] = restore(state, parameters)
        except ValueError as exc:
            trackers[cid] = heal(engine(), asset_id, cid, exc)
    cache.put(asset_id, version, trackers, tenant, retracted)
    return trackers


#: The parameter snapshot the database holds for a tracker in memory, while that tracker lives.
_STORED_PARAMETERS: weakref.WeakKeyDictionary[Estimator, bytes] = weakref.WeakKeyDictionary()


def restore(state: bytes, parameters: bytes | None) -> Estimator:
    """A tracker from its stored snapshot (``parameters`` empty or None when the state holds them)."""
    est = Estimator.from_bytes(state, parameters or None)
    if parameters:
        _STORED_PARAMETERS[est] = est.parameters_bytes()
    return est


def store_snapshot(component: Component, est: Estimator) -> None:
    """Set ``component``'s state and parameter row to ``est``'s snapshot (ORM; committed by the caller)."""
    parameters = est.parameters_bytes()
    component.state = est.to_bytes(detach_parameters=True)
    if component.parameters is None:
        component.parameters = ComponentParameters(digest=snapshot_digest(parameters), snapshot=parameters)
    else:
        component.parameters.digest, component.parameters.snapshot = snapshot_digest(parameters), parameters


def snapshot_for_write(component_id: str, est: Estimator) -> ComponentSnapshot:
    """``est`` as the write phase of a measurement stores it (app.db.measurement_writes).

    The parameter snapshot is left out when the database already holds it: the parameters
    change only at resampling, and the snapshot is the same object until they do. The write
    of the parameter row is version-checked by its digest besides, so leaving it out only
    saves a statement.
    """
    state = est.to_bytes(detach_parameters=True)
    parameters = est.parameters_bytes()
    if _STORED_PARAMETERS.get(est) is parameters:
        return ComponentSnapshot(component_id, state, est.cycles, est.updates)
    return ComponentSnapshot(component_id, state, est.cycles, est.updates, (snapshot_digest(parameters), parameters))


def mark_stored(est: Estimator) -> None:
    """Record, once its write committed, that the database holds ``est``'s parameter snapshot."""
    _STORED_PARAMETERS[est] = est.parameters_bytes()


# Statements of the hot path, built once (building one costs about as much as running it).
_ASSETS, _COMPONENTS, _PARAMETERS = table_of(Asset), table_of(Component), table_of(ComponentParameters)
_VERSION = (select(_ASSETS.c.tenant, _ASSETS.c.version, _ASSETS.c.retracted_measurements)
            .where(_ASSETS.c.id == bindparam("b_asset")))
_VERSION_FOR_UPDATE = _VERSION.with_for_update()
_SNAPSHOTS = (
    select(_COMPONENTS.c.id, _COMPONENTS.c.state, _PARAMETERS.c.snapshot)
    .select_from(_COMPONENTS.outerjoin(_PARAMETERS, (_PARAMETERS.c.asset_id == _COMPONENTS.c.asset_id)
                                       & (_PARAMETERS.c.component_id == _COMPONENTS.c.id)))
    .where(_COMPONENTS.c.asset_id == bindparam("b_asset")).order_by(_COMPONENTS.c.position)
)


def load_trackers_for_write(conn: Connection, tenant: str, asset_id: str,
                            lock_row: bool = False) -> tuple[int, dict[str, Estimator], int]:
    """(stored version, trackers in component order, retracted count) with as little reading as possible.

    The hot path of every measurement: one indexed read of the asset's version,
    and the components' snapshots only when the cache does not hold that
    version. The caller holds the asset's lock and checks the version again
    when it writes, so a concurrent writer elsewhere makes the write fail
    rather than interleave. ``lock_row`` reads the asset ``FOR UPDATE`` (a
    row lock until the transaction ends; SQLite, which has none, ignores it).
    """
    query = _VERSION_FOR_UPDATE if lock_row and conn.dialect.name != "sqlite" else _VERSION
    row = conn.execute(query, {"b_asset": asset_id}).first()
    if row is None or row.tenant != tenant:
        raise asset_not_found(asset_id)
    version, retracted = int(row.version), int(row.retracted_measurements)
    trackers = _trackers_at(asset_id, version, tenant, retracted,
                            lambda: conn.execute(_SNAPSHOTS, {"b_asset": asset_id}).all(), lambda: conn.engine)
    return version, trackers, retracted
