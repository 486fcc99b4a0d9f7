"""Rebuilding a component's session from its stored records (SPEC §5 sessions).

The records are an asset's truth; a session is what the engine makes of them. Replaying them —
each with the treatment it was applied with (app.estimation.guard) — from the component's
configuration and seed gives the session bit for bit on one platform. Three things replay:
``POST /replay`` (every component, app.services.replay), a retraction or correction (one
component, app.services.corrections), and a load whose stored snapshot cannot be continued
(:func:`heal`, called when sessions are loaded): a snapshot that cannot be read, or one made on
another platform (app.estimation.platform), whose continuation here would be neither that
platform's bits nor this one's.

Healing runs on a small pool of background threads and the request waits for it for at most
``REBUILD_BUDGET_S``. A rebuild that takes longer (a long history at many particles) answers 503
with ``Retry-After`` and goes on; it writes its result back when it is done, and requests that
arrive meanwhile wait for the same rebuild rather than start another.
"""

from __future__ import annotations

import copy
import logging
import threading
import time
from collections.abc import Iterable, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from concurrent.futures import TimeoutError as FutureTimeout
from dataclasses import dataclass, field
from typing import Any, Protocol

from sqlalchemy import func, select
from sqlalchemy.engine import Engine

from app.config import get_settings
from app.db import asset_reads
from app.db.asset_reads import LifeEntry, merged
from app.db.asset_writes import ComponentSnapshot
from app.db.models import Component, Measurement, table_of
from app.db.session import holds_write_turn
from app.db.snapshot_writes import store_snapshot
from app.estimation import Estimator, platform
from app.estimation.bounds import STORED
from app.estimation.config import ModelConfig
from app.estimation.duty import load_ratio
from app.estimation.estimator_config import EstimatorConfig
from app.estimation.serialization import snapshot_digest
from app.observability import SESSIONS_REBUILT, SESSIONS_REBUILT_ON_OTHER_PLATFORM, SNAPSHOTS_WRITTEN
from app.services.errors import ServiceError
from app.services.participants import Step

logger = logging.getLogger("app.services.rebuild")


class StoredReading(Protocol):
    cycles: float
    value: float
    sigma_m: float | None
    treatment: str


def fresh_estimator(component: Any) -> Estimator:
    """A component's session before any record, from its stored configuration and seed
    (read back as it was stored, even outside a bound added since: :data:`~app.estimation.bounds.STORED`),
    with the particle count and disturbance scale it was created with (``initial`` once a life record
    changed them, SPEC §8)."""
    model = ModelConfig.model_validate(component.model, context=STORED)
    estimator = EstimatorConfig.model_validate(component.estimator, context=STORED)
    initial = getattr(component, "initial", None) or {}
    return Estimator.create(model=model, estimator=estimator,
                            n_particles=initial.get("n_particles", component.n_particles),
                            disturbance_scale=initial.get("disturbance_scale", component.disturbance_scale),
                            seed=component.seed)


class StoredLoad(Protocol):
    @property
    def component_id(self) -> str: ...
    @property
    def cycles(self) -> float: ...
    @property
    def kind(self) -> str: ...
    @property
    def value(self) -> float: ...


def load_schedule(est: Estimator, records: Iterable[StoredLoad]) -> list[tuple[float, float]]:
    """One component's load records (in cycle order) as the engine's (start_cycles, L/L_ref) schedule."""
    return [(float(r.cycles), load_ratio(est.model, r.kind, r.value)) for r in records]


def give_loads(est: Estimator, records: Sequence[StoredLoad]) -> None:
    """Set ``est``'s load history from its component's records in cycle order (the last one's load, as
    given, is what its default duty states)."""
    last = records[-1] if records else None
    est.set_loads(load_schedule(est, records), None if last is None else (last.kind, float(last.value)))


def attach_loads(sessions: dict[str, Estimator], records: Iterable[StoredLoad]) -> None:
    """Give each session its component's declared load history (SPEC §7.1): an input like the
    readings, read from the records, never from a snapshot; components without records keep none."""
    by_component: dict[str, list[StoredLoad]] = {}
    for r in records:
        by_component.setdefault(r.component_id, []).append(r)
    for cid, est in sessions.items():
        give_loads(est, sorted(by_component.get(cid, ()), key=lambda r: r.cycles))


def apply_record(est: Estimator, record: StoredReading | LifeEntry) -> str:
    """Apply one stored record to ``est`` as it was applied, without checks: a reading with its
    treatment (the answer), a life record (SPEC §8) as it says (the answer is its kind)."""
    if isinstance(record, LifeEntry):
        return apply_life_record(est, record.record)
    return est.update(record.cycles, record.value, sigma_m=record.sigma_m, treatment=record.treatment)


def apply_life_record(est: Estimator, record: Any) -> str:
    """Apply a stored reconfiguration or renewal (app.services.life_records) to ``est``; its kind."""
    details = record.details
    if record.kind == "reconfiguration":
        est.reconfigure(n_particles=int(details["n_particles"]["after"]),
                        disturbance_scale=float(details["disturbance_scale"]["after"]),
                        after_cycles=record.after_cycles)
    elif record.kind == "renewal":
        est.renew(float(record.cycles), details["renewal"], details["crack_m"])
    else:
        raise ValueError(f"unknown life record kind {record.kind!r}")
    return str(record.kind)


def step_of(est: Estimator, record: Any, applied: str) -> Step:
    """The step a replay reports for one applied record of ``est`` (a reading or a life record)."""
    life = None if is_reading(record) else applied
    return Step(record.component_id, est, est.state(), applied, int(record.seq), float(record.cycles),
                record.received_at, life_record=life)


def is_reading(record: Any) -> bool:
    """Whether a log entry is a reading (it has a history row and alert evaluation), not a life record."""
    return not isinstance(record, LifeEntry)


def replay_readings(est: Estimator, readings: Iterable[StoredReading | LifeEntry]) -> Estimator:
    """Apply stored records to ``est`` in order, each as it was applied; no checks."""
    for m in readings:
        apply_record(est, m)
    return est


def snapshot_of(component_id: str, est: Estimator, seq: int, parameters_stored: bool = False) -> ComponentSnapshot:
    """``est`` as a snapshot row stores it, holding the asset's records up to ``seq``, made on this platform."""
    parameters = est.parameters_bytes()
    return ComponentSnapshot(component_id, est.to_bytes(detach_parameters=True), est.cycles if est.updates else None,
                             est.updates, seq, platform.current(),
                             None if parameters_stored else (snapshot_digest(parameters), parameters))


_COMPONENTS, _MEASUREMENTS = table_of(Component), table_of(Measurement)


class RebuildInProgress(ServiceError):
    """A session being rebuilt for longer than a request may wait (503 with Retry-After)."""

    status = 503
    title = "Service Unavailable"
    type = "urn:resonance:problem:session-rebuilding"


@dataclass
class _Rebuild:
    """One component's rebuild: (its session, the asset's last record it holds) once replayed, then once
    written back."""

    rebuilt: Future[tuple[Estimator, int]] = field(default_factory=Future)
    stored: Future[None] = field(default_factory=Future)


_IN_FLIGHT: dict[tuple[str, str], _Rebuild] = {}
_IN_FLIGHT_LOCK = threading.Lock()
#: Two at a time per process: a rebuild is CPU work, and the requests must keep a core.
_REBUILDERS = ThreadPoolExecutor(max_workers=2, thread_name_prefix="resonance-rebuild")


def heal(engine: Engine, asset_id: str, component_id: str, error: Exception | str, stored: bytes,
         other_platform: bool = False) -> tuple[Estimator, int]:
    """The session of a component whose stored snapshot cannot be continued, rebuilt from all its records
    and written back; with the asset's last record it holds.

    ``error`` says why (an unreadable snapshot's error, or that it came from another platform,
    ``other_platform``); ``stored`` is the stored state it replaces. Logged as a WARNING (asset,
    component and the reason, never the blob) and counted (``resonance_sessions_rebuilt_total``,
    or ``resonance_sessions_rebuilt_on_other_platform_total``), once per rebuild however many
    requests wait for it. The caller gets its own copy of the rebuilt session. The snapshot is
    written back in its own short transaction, only while the component still holds the state it
    replaces, so a writer that stored another meanwhile is never overwritten; a platform rebuild
    also marks the component ``rebuilt_on_other_platform``. Raises :class:`RebuildInProgress`
    when the rebuild outlasts ``REBUILD_BUDGET_S``; it goes on in the background.
    """
    settings = get_settings()
    deadline = time.monotonic() + settings.rebuild_budget_s
    job = _rebuild_of(engine, asset_id, component_id, error, stored, other_platform)
    try:
        est, seq = job.rebuilt.result(timeout=settings.rebuild_budget_s)
    except FutureTimeout:
        raise RebuildInProgress(
            f"the stored session of asset {asset_id!r} component {component_id!r} cannot be continued and is "
            "being rebuilt from its measurements; retry after the time in Retry-After",
            headers={"Retry-After": str(settings.outage_retry_after_s)}) from None
    if not holds_write_turn():  # the write-back needs the turn this thread holds: let it follow
        try:
            job.stored.result(timeout=max(0.0, deadline - time.monotonic()))
        except FutureTimeout:
            pass  # it is written back when it can be; the session itself is ready
    return copy.deepcopy(est), seq


def _rebuild_of(engine: Engine, asset_id: str, component_id: str, error: Exception | str, stored: bytes,
                other_platform: bool) -> _Rebuild:
    """The rebuild in flight for this component, or a new one started on the pool."""
    key = (asset_id, component_id)
    with _IN_FLIGHT_LOCK:
        job = _IN_FLIGHT.get(key)
        if job is not None:
            return job
        job = _IN_FLIGHT[key] = _Rebuild()
    if other_platform:
        SESSIONS_REBUILT_ON_OTHER_PLATFORM.inc()
        logger.warning("the stored session of asset %s component %s was made on another platform (%s); "
                       "rebuilding it from its measurements", asset_id, component_id, error)
    else:
        SESSIONS_REBUILT.inc()
        logger.warning("stored session of asset %s component %s cannot be read (%s); rebuilding it from "
                       "its measurements", asset_id, component_id, error)
    _REBUILDERS.submit(_run, engine, asset_id, component_id, stored, other_platform, job)
    return job


def _run(engine: Engine, asset_id: str, component_id: str, stored: bytes, other_platform: bool,
         job: _Rebuild) -> None:
    """Replay the component's stored records, hand the session to the waiters, write it back."""
    try:
        try:
            with engine.connect() as conn:
                row = conn.execute(select(_COMPONENTS).where(_COMPONENTS.c.asset_id == asset_id,
                                                             _COMPONENTS.c.id == component_id)).one()
                # the asset's last record, read with the component's in one transaction (SQLite) or
                # before them (elsewhere: a record committed in between is only replayed twice over)
                seq = int(conn.execute(select(func.coalesce(func.max(_MEASUREMENTS.c.seq), 0))
                                       .where(_MEASUREMENTS.c.asset_id == asset_id)).scalar_one())
                readings = conn.execute(
                    select(_MEASUREMENTS.c.component_id, _MEASUREMENTS.c.seq, _MEASUREMENTS.c.cycles,
                           _MEASUREMENTS.c.value, _MEASUREMENTS.c.sigma_m, _MEASUREMENTS.c.treatment)
                    .where(_MEASUREMENTS.c.asset_id == asset_id, _MEASUREMENTS.c.component_id == component_id,
                           _MEASUREMENTS.c.retracted_at.is_(None), _MEASUREMENTS.c.seq <= seq)
                    .order_by(_MEASUREMENTS.c.seq)).all()
                loads = [r for r in asset_reads.loads(conn, asset_id) if r.component_id == component_id]
                lives = [r for r in asset_reads.life_records(conn, asset_id) if r.component_id == component_id]
            est = fresh_estimator(row)
            attach_loads({component_id: est}, loads)
            est = replay_readings(est, merged(readings, lives))
        except BaseException as exc:  # the waiters raise it
            job.rebuilt.set_exception(exc)
            return
        job.rebuilt.set_result((est, seq))
        try:
            if store_snapshot(engine, asset_id, snapshot_of(component_id, est, seq), replacing=stored,
                              other_platform=other_platform):
                SNAPSHOTS_WRITTEN.labels("rebuild").inc()
        except Exception:
            logger.exception("the rebuilt session of asset %s component %s could not be written back; "
                             "it is rebuilt again when next loaded", asset_id, component_id)
    finally:
        with _IN_FLIGHT_LOCK:
            _IN_FLIGHT.pop((asset_id, component_id), None)
        if not job.stored.done():
            job.stored.set_result(None)
