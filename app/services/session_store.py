"""Estimator sessions: loaded from the database on demand, with a small LRU cache.

The database is the truth. A cached session is used only when it was saved at
the asset version the database holds now, so a session written by another
process is never shadowed by a stale copy, and memory stays bounded whatever
the number of assets.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable, Iterable

from sqlalchemy import bindparam, select
from sqlalchemy.engine import Connection

from app.db.models import Asset, Component
from app.estimation import Estimator
from app.services.errors import NotFound


class SessionCache:
    """LRU map asset id → (asset version, {component id: Estimator})."""

    def __init__(self, capacity: int) -> None:
        self.capacity = capacity
        self._lock = threading.Lock()
        self._items: OrderedDict[str, tuple[int, dict[str, Estimator]]] = OrderedDict()

    def get(self, asset_id: str, version: int) -> dict[str, Estimator] | None:
        with self._lock:
            item = self._items.get(asset_id)
            if item is None or item[0] != version:
                return None
            self._items.move_to_end(asset_id)
            return item[1]

    def put(self, asset_id: str, version: int, sessions: dict[str, Estimator]) -> None:
        if self.capacity <= 0:
            return
        with self._lock:
            self._items[asset_id] = (version, sessions)
            self._items.move_to_end(asset_id)
            while len(self._items) > self.capacity:
                self._items.popitem(last=False)

    def drop(self, asset_id: str) -> None:
        with self._lock:
            self._items.pop(asset_id, None)

    def clear(self) -> None:
        with self._lock:
            self._items.clear()


_cache: SessionCache | None = None


def session_cache() -> SessionCache:
    global _cache
    if _cache is None:
        from app.config import get_settings

        _cache = SessionCache(get_settings().session_cache_size)
    return _cache


def load_sessions(asset: Asset) -> dict[str, Estimator]:
    """The asset's estimators at its stored version, from the cache or the database.

    Callers hold the asset's lock (:data:`app.services.locks.ASSET_LOCKS`), so a
    writer may update the returned sessions in place; if its write then fails
    it must :meth:`SessionCache.drop` the asset so the next load reads the
    database again.
    """
    return _sessions_at(asset.id, asset.version, lambda: [(c.id, c.state) for c in asset.components])


def _sessions_at(asset_id: str, version: int,
                 snapshots: Callable[[], Iterable[tuple[str, bytes]]]) -> dict[str, Estimator]:
    """The cached sessions of ``asset_id`` at ``version``, else restored from ``snapshots()`` and cached."""
    cache = session_cache()
    cached = cache.get(asset_id, version)
    if cached is not None:
        return cached
    sessions = {cid: Estimator.from_bytes(blob) for cid, blob in snapshots()}
    cache.put(asset_id, version, sessions)
    return sessions


def asset_not_found(asset_id: str) -> NotFound:
    """The 404 for an asset that does not exist or belongs to another tenant."""
    return NotFound(f"asset {asset_id!r} does not exist")


# Statements of the hot path, built once (building one costs about as much as running it).
_ASSETS, _COMPONENTS = Asset.__table__, Component.__table__
_VERSION = select(_ASSETS.c.tenant, _ASSETS.c.version).where(_ASSETS.c.id == bindparam("b_asset"))
_VERSION_FOR_UPDATE = _VERSION.with_for_update()
_SNAPSHOTS = (select(_COMPONENTS.c.id, _COMPONENTS.c.state)
              .where(_COMPONENTS.c.asset_id == bindparam("b_asset")).order_by(_COMPONENTS.c.position))


def load_sessions_for_write(conn: Connection, tenant: str, asset_id: str,
                            lock_row: bool = False) -> tuple[int, dict[str, Estimator]]:
    """(stored version, sessions in component order) with as little reading as possible.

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
    version = int(row.version)
    return version, _sessions_at(asset_id, version, lambda: conn.execute(_SNAPSHOTS, {"b_asset": asset_id}).all())
