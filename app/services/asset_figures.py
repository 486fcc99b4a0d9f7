"""The ranking figures of one asset (:class:`AssetFigures`), as the overview reads them
(``GET /v1/assets/summary``, app.services.asset_summary), computed from its sessions as the RUL read
gives them.

The figures depend on the asset's stored version alone, so each is computed once per version and
kept (:class:`FiguresCache`, bounded in bytes): a tenant's 500 assets cost one indexed read of their
versions and a dictionary look-up each, and only the assets written since are computed again. An
asset the session cache does not hold is restored for the read without being put in it
(:func:`app.services.session_store.load` with ``keep=False``), so a summary never pushes out the
sessions writers are using.

The figures computed are stored too (``asset_figures``, :func:`store_figures`, in the background) and
read back by a worker that does not keep them (:func:`stored_figures`), when their version is the
asset's and their :func:`engine_key` the running code's. Measured on the bench's 500-asset plant (2
shared cores, docs/ui.md "What it costs"): computing every asset's figures, 1.7–2.0 s (0.9 s
restoring, 1.2 s of quadrature RUL under cProfile); reading them stored, 0.17–0.27 s.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import struct
import threading
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from sqlalchemy import delete, insert, select
from sqlalchemy.engine import Engine
from sqlalchemy.exc import SQLAlchemyError
from sqlalchemy.orm import Session

from app import __version__
from app.db.models import Asset, StoredFigures
from app.estimation import Estimator, platform
from app.estimation.rul.distribution import RulDistribution, series_system
from app.estimation.stats import weighted_quantiles
from app.services import session_store
from app.services.errors import NotFound
from app.services.locks import ASSET_LOCKS
from app.services.readouts import SYSTEM_SAMPLES

#: bytes of figures kept per worker at most (a single-component asset of N particles holds about
#: 48·N bytes; the least recently used go first)
CACHE_BYTES = 256 * 1024**2
#: the layout of a stored figures payload (:func:`encode`); a change of it, or of how the figures are
#: computed, takes the next number, so rows stored before are computed again
FIGURES_FORMAT = 1
#: assets read or written per statement (SQLite's bound parameters are limited)
STORE_CHUNK = 400

# the name the log lines have always carried
log = logging.getLogger("app.services.asset_summary")


@dataclass(frozen=True)
class ComponentFigures:
    id: str
    rul_q05: float | None
    rul_median: float | None
    crack_m: float
    critical_crack_m: float
    inspected: bool
    as_of_cycles: float

    @property
    def crack_ratio(self) -> float | None:
        return self.crack_m / self.critical_crack_m if self.critical_crack_m > 0 else None


@dataclass(frozen=True)
class AssetFigures:
    """What the summary shows of one asset at one version; ``times`` and ``within`` are the system RUL's
    finite failure times, sorted, and the probability of failing at or before each."""

    version: int
    components: tuple[ComponentFigures, ...]
    rul_q05: float | None
    rul_median: float | None
    rul_q95: float | None
    times: np.ndarray
    within: np.ndarray

    @property
    def size(self) -> int:
        return int(self.times.nbytes + self.within.nbytes) + 200 * (1 + len(self.components))

    @property
    def inspected(self) -> bool:
        return any(c.inspected for c in self.components)

    @property
    def driving(self) -> ComponentFigures:
        """The component first to fail by its RUL 5 % quantile (one that never fails after any that
        does; among those, the largest crack ratio first, then the asset's order)."""
        def key(c: ComponentFigures) -> tuple[float, float]:
            return (math.inf if c.rul_q05 is None else c.rul_q05, -(c.crack_ratio or 0.0))
        return min(self.components, key=key)

    def failure_probability(self, horizon: float) -> float:
        """P(RUL ≤ ``horizon``) of the system, as ``GET …/rul?horizon_cycles=`` gives it."""
        k = int(np.searchsorted(self.times, horizon, side="right"))
        return float(min(max(self.within[k - 1], 0.0), 1.0)) if k else 0.0


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


@dataclass(frozen=True)
class _Sorted:
    """A RUL distribution sorted once: its times and weights, ascending, and the probability of failing
    at or before each time."""

    times: np.ndarray
    weights: np.ndarray
    within: np.ndarray

    @classmethod
    def of(cls, dist: RulDistribution) -> _Sorted:
        times, weights = np.asarray(dist.times, dtype=float), np.asarray(dist.weights, dtype=float)
        order = np.argsort(times)  # ties need no order (app.estimation.stats)
        return cls(times[order], weights[order], np.cumsum(weights[order]))

    def quantiles(self, levels: Sequence[float]) -> list[float | None]:
        """The weighted quantiles (app.estimation.stats.weighted_quantiles) of the sorted sample."""
        return [_finite(q) for q in weighted_quantiles(self.times, self.weights, levels,
                                                       order=np.arange(self.times.size))]


def _component(cid: str, est: Estimator) -> tuple[ComponentFigures, RulDistribution | None, _Sorted | None]:
    try:
        dist: RulDistribution | None = est.rul_distribution()
    except ValueError:  # a load history since the last reading too long to join the duty: no RUL to rank by
        dist = None
    ranked = None if dist is None else _Sorted.of(dist)
    q05, q50 = (None, None) if ranked is None else ranked.quantiles([0.05, 0.5])
    c = est.cloud
    w = c.weights()
    crack = float(np.dot(w, c.a) / w.sum())
    figures = ComponentFigures(id=cid, rul_q05=q05, rul_median=q50, crack_m=crack,
                               critical_crack_m=float(est.model.a_crit), inspected=est.updates > 0,
                               as_of_cycles=float(est.as_of_cycles))
    return figures, dist, ranked


def figures_of(seed: int, version: int, sessions: dict[str, Estimator]) -> AssetFigures:
    """An asset's figures from its sessions at ``version`` (in component order)."""
    parts = [_component(cid, est) for cid, est in sessions.items()]
    components = tuple(f for f, _, _ in parts)
    if any(d is None for _, d, _ in parts):
        empty = np.zeros(0)
        return AssetFigures(version, components, None, None, None, empty, empty)
    dists = [d for _, d, _ in parts if d is not None]
    if len(dists) == 1:
        system = _Sorted.of(dists[0]) if parts[0][2] is None else parts[0][2]
    else:  # the series system exactly as the RUL read draws it
        system = _Sorted.of(series_system(dists, np.random.default_rng([seed, version, 7]), SYSTEM_SAMPLES))
    q05, q50, q95 = system.quantiles([0.05, 0.5, 0.95])
    finite = np.isfinite(system.times)
    return AssetFigures(version=version, components=components, rul_q05=q05, rul_median=q50, rul_q95=q95,
                        times=system.times[finite].copy(), within=system.within[finite].copy())


class FiguresCache:
    """asset id → its figures at one version, least recently used first out past ``max_bytes``."""

    def __init__(self, max_bytes: int = CACHE_BYTES) -> None:
        self.max_bytes = max_bytes
        self._lock = threading.Lock()
        self._items: OrderedDict[str, tuple[str, AssetFigures]] = OrderedDict()
        self.bytes = 0

    def get(self, asset_id: str, tenant: str, version: int) -> AssetFigures | None:
        with self._lock:
            item = self._items.get(asset_id)
            if item is None or item[0] != tenant or item[1].version != version:
                return None
            self._items.move_to_end(asset_id)
            return item[1]

    def put(self, asset_id: str, tenant: str, figures: AssetFigures) -> None:
        with self._lock:
            old = self._items.pop(asset_id, None)
            if old is not None:
                self.bytes -= old[1].size
            if figures.size > self.max_bytes:
                return
            self._items[asset_id] = (tenant, figures)
            self.bytes += figures.size
            while self.bytes > self.max_bytes:
                _, (_, gone) = self._items.popitem(last=False)
                self.bytes -= gone.size

    def clear(self) -> None:
        with self._lock:
            self._items.clear()
            self.bytes = 0

    def __len__(self) -> int:
        with self._lock:
            return len(self._items)


FIGURES = FiguresCache()


def _figures(db: Session, tenant: str, asset_id: str, version: int, seed: int) -> AssetFigures | None:
    """The asset's figures at its stored version (``version``, or a later one written meanwhile); None
    once it is gone."""
    cached = FIGURES.get(asset_id, tenant, version)
    if cached is not None:
        return cached
    conn = db.connection()
    with ASSET_LOCKS.hold(asset_id):
        try:
            now, sessions, _ = session_store.load(conn, tenant, asset_id, keep=False)
        except NotFound:
            return None
        figures = figures_of(seed, now, sessions)
    FIGURES.put(asset_id, tenant, figures)
    return figures


def engine_key() -> str:
    """What the stored figures depend on besides the asset's version: the figures format, the package
    version and the platform (numpy build, machine, SIMD kernels); a row of another key is not used."""
    text = json.dumps({"format": FIGURES_FORMAT, "version": __version__, "platform": platform.current()},
                      sort_keys=True)
    return f"{FIGURES_FORMAT}:{hashlib.sha256(text.encode()).hexdigest()}"


def encode(figures: AssetFigures) -> bytes:
    """A payload of ``asset_figures``: a 4-byte length, a JSON header (the scalars and components), then
    the failure times and the probabilities within them, float64 little-endian."""
    head = json.dumps({"version": figures.version, "q": [figures.rul_q05, figures.rul_median, figures.rul_q95],
                       "n": int(figures.times.size),
                       "components": [[c.id, c.rul_q05, c.rul_median, c.crack_m, c.critical_crack_m, c.inspected,
                                       c.as_of_cycles] for c in figures.components]}).encode()
    return (struct.pack("<I", len(head)) + head + figures.times.astype("<f8").tobytes()
            + figures.within.astype("<f8").tobytes())


def decode(payload: bytes) -> AssetFigures:
    """The figures of :func:`encode`; ValueError for a payload that is not one."""
    try:
        (size,) = struct.unpack_from("<I", payload)
        head = json.loads(payload[4:4 + size])
        n = int(head["n"])
        body = np.frombuffer(payload, dtype="<f8", offset=4 + size)
        if body.size != 2 * n:
            raise ValueError(f"{body.size} numbers for {n} failure times")
        components = tuple(ComponentFigures(str(c[0]), c[1], c[2], float(c[3]), float(c[4]), bool(c[5]), float(c[6]))
                           for c in head["components"])
        q05, q50, q95 = head["q"]
        return AssetFigures(int(head["version"]), components, q05, q50, q95, body[:n].astype(float),
                            body[n:].astype(float))
    except (struct.error, KeyError, TypeError, IndexError, json.JSONDecodeError) as exc:
        raise ValueError(f"not a figures payload: {exc}") from exc


def stored_figures(db: Session, tenant: str, asset_ids: Sequence[str]) -> dict[str, AssetFigures]:
    """The stored figures of the tenant's ``asset_ids`` computed by this code on this platform (the
    caller compares their version with the asset's); an unreadable row is left out."""
    key, out = engine_key(), {}
    for k in range(0, len(asset_ids), STORE_CHUNK):
        chunk = list(asset_ids[k:k + STORE_CHUNK])
        rows = db.execute(select(StoredFigures.asset_id, StoredFigures.payload)
                               .join(Asset, Asset.id == StoredFigures.asset_id)
                               .where(Asset.tenant == tenant, StoredFigures.engine == key,
                                      StoredFigures.asset_id.in_(chunk)))
        for aid, payload in rows:
            try:
                out[aid] = decode(payload)
            except ValueError:
                log.warning("stored figures of asset %s are unreadable: computed again", aid)
    return out


def store_figures(engine: Engine, computed: Sequence[tuple[str, AssetFigures]]) -> None:
    """Store ``computed`` (asset id, figures) in ``asset_figures``, in place of what each asset had; an
    asset deleted meanwhile, or a database that refuses the write, leaves them unstored (logged): they are
    a cache, computed again when missing."""
    key = engine_key()
    try:
        with engine.begin() as conn:
            for k in range(0, len(computed), STORE_CHUNK):
                chunk = computed[k:k + STORE_CHUNK]
                ids = [aid for aid, _ in chunk]
                conn.execute(delete(StoredFigures).where(StoredFigures.asset_id.in_(ids)))
                live = set(conn.execute(select(Asset.id).where(Asset.id.in_(ids))).scalars())
                rows = [{"asset_id": aid, "version": f.version, "engine": key, "payload": encode(f)}
                        for aid, f in chunk if aid in live]
                if rows:
                    conn.execute(insert(StoredFigures), rows)
    except SQLAlchemyError as exc:
        log.warning("the figures of %d assets were not stored (%s): they are computed again after a restart",
                    len(computed), type(exc).__name__)


class _Storer:
    """Stores computed figures in a background thread, so a summary never waits for the write (on SQLite a
    writer may hold the database for seconds); ``wait`` for the tests."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._threads: list[threading.Thread] = []

    def submit(self, engine: Engine, computed: Sequence[tuple[str, AssetFigures]]) -> None:
        thread = threading.Thread(target=store_figures, args=(engine, list(computed)), daemon=True,
                                  name="resonance-figures-store")
        with self._lock:
            self._threads = [t for t in self._threads if t.is_alive()] + [thread]
        thread.start()

    def wait(self, timeout: float = 30.0) -> None:
        with self._lock:
            threads = list(self._threads)
        for t in threads:
            t.join(timeout)


STORER = _Storer()


def asset_figures(db: Session, tenant: str, asset_id: str, version: int, seed: int) -> AssetFigures | None:
    """The asset's figures at its stored version, computed once per version and kept (as the summary
    reads them); None once the asset is gone."""
    return _figures(db, tenant, asset_id, version, seed)
