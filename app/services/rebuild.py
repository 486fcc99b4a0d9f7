"""Rebuilding a component's tracker from its stored raw measurements (SPEC §5 sessions).

The raw measurements are an asset's truth; a tracker is what the engine makes of them.
Replaying them — each with the treatment it was applied with (app.estimation.guard) — from
the component's configuration and seed gives the tracker bit for bit. Three things replay:
``POST /replay`` (every component, app.services.replay), a retraction or correction (one
component, app.services.corrections) and a stored snapshot that cannot be read (one
component, :func:`heal`, called when trackers are loaded).

Healing runs on a small pool of background threads and the request waits for it for at
most ``REBUILD_BUDGET_S``. A rebuild that takes longer (a long history at many particles)
answers 503 with ``Retry-After`` and goes on; it writes its result back when it is done, and
requests that arrive meanwhile wait for the same rebuild rather than start another.
"""

from __future__ import annotations

import copy
import logging
import threading
import time
from collections.abc import Iterable
from concurrent.futures import Future, ThreadPoolExecutor
from concurrent.futures import TimeoutError as FutureTimeout
from dataclasses import dataclass, field
from typing import Any, Protocol

from sqlalchemy import select, update
from sqlalchemy.engine import Engine

from app.config import get_settings
from app.db.models import Component, ComponentParameters, Measurement, table_of
from app.db.session import holds_write_turn, write_turn
from app.estimation import Estimator
from app.estimation.bounds import STORED
from app.estimation.config import EstimatorConfig, ModelConfig
from app.estimation.serialization import snapshot_digest
from app.observability import SESSIONS_REBUILT
from app.services.errors import ServiceError

logger = logging.getLogger("app.services.rebuild")


class StoredReading(Protocol):
    cycles: float
    value: float
    sigma_m: float | None
    treatment: str


def fresh_estimator(component: Any) -> Estimator:
    """A component's tracker before any measurement, from its stored configuration and seed
    (read back as it was stored, even outside a bound added since: :data:`~app.estimation.bounds.STORED`)."""
    model = ModelConfig.model_validate(component.model, context=STORED)
    estimator = EstimatorConfig.model_validate(component.estimator, context=STORED)
    return Estimator.create(model=model, estimator=estimator, n_particles=component.n_particles,
                            disturbance_scale=component.disturbance_scale, seed=component.seed)


def replay_readings(est: Estimator, readings: Iterable[StoredReading]) -> Estimator:
    """Apply stored readings to ``est`` in order, each as it was applied (its treatment); no checks."""
    for m in readings:
        est.update(m.cycles, m.value, sigma_m=m.sigma_m, treatment=m.treatment)
    return est


_COMPONENTS, _MEASUREMENTS, _PARAMETERS = table_of(Component), table_of(Measurement), table_of(ComponentParameters)


class RebuildInProgress(ServiceError):
    """A tracker being rebuilt for longer than a request may wait (503 with Retry-After)."""

    status = 503
    title = "Service Unavailable"
    type = "urn:resonance:problem:session-rebuilding"


@dataclass
class _Rebuild:
    """One component's rebuild: its tracker once replayed, then once written back."""

    rebuilt: Future[Estimator] = field(default_factory=Future)
    stored: Future[None] = field(default_factory=Future)


_IN_FLIGHT: dict[tuple[str, str], _Rebuild] = {}
_IN_FLIGHT_LOCK = threading.Lock()
#: Two at a time per process: a rebuild is CPU work, and the requests must keep a core.
_REBUILDERS = ThreadPoolExecutor(max_workers=2, thread_name_prefix="resonance-rebuild")


def heal(engine: Engine, asset_id: str, component_id: str, error: Exception) -> Estimator:
    """The tracker of a component whose stored snapshot cannot be read, rebuilt and written back.

    Logged as a WARNING (asset, component and the reason, never the blob) and counted in
    ``resonance_sessions_rebuilt_total``, once per rebuild however many requests wait for
    it. The caller gets its own copy of the rebuilt tracker. The snapshot is written back in
    its own short transaction, only while the component still holds the unreadable one and
    its count of measurements, so a writer that stored a good one meanwhile is never
    overwritten. Raises :class:`RebuildInProgress` when the rebuild outlasts
    ``REBUILD_BUDGET_S``; it goes on in the background.
    """
    settings = get_settings()
    deadline = time.monotonic() + settings.rebuild_budget_s
    job = _rebuild_of(engine, asset_id, component_id, error)
    try:
        est = job.rebuilt.result(timeout=settings.rebuild_budget_s)
    except FutureTimeout:
        raise RebuildInProgress(
            f"the stored session of asset {asset_id!r} component {component_id!r} could not be read and is "
            "being rebuilt from its measurements; retry after the time in Retry-After",
            headers={"Retry-After": str(settings.outage_retry_after_s)}) from None
    if not holds_write_turn():  # the write-back needs the turn this thread holds: let it follow
        try:
            job.stored.result(timeout=max(0.0, deadline - time.monotonic()))
        except FutureTimeout:
            pass  # it is written back when it can be; the tracker itself is ready
    return copy.deepcopy(est)


def _rebuild_of(engine: Engine, asset_id: str, component_id: str, error: Exception) -> _Rebuild:
    """The rebuild in flight for this component, or a new one started on the pool."""
    key = (asset_id, component_id)
    with _IN_FLIGHT_LOCK:
        job = _IN_FLIGHT.get(key)
        if job is not None:
            return job
        job = _IN_FLIGHT[key] = _Rebuild()
    SESSIONS_REBUILT.inc()
    logger.warning("stored session of asset %s component %s cannot be read (%s); rebuilding it from "
                   "its measurements", asset_id, component_id, error)
    _REBUILDERS.submit(_run, engine, asset_id, component_id, job)
    return job


def _run(engine: Engine, asset_id: str, component_id: str, job: _Rebuild) -> None:
    """Replay the component's stored readings, hand the tracker to the waiters, write it back."""
    try:
        try:
            with engine.connect() as conn:
                row = conn.execute(select(_COMPONENTS).where(_COMPONENTS.c.asset_id == asset_id,
                                                             _COMPONENTS.c.id == component_id)).one()
                readings = conn.execute(
                    select(_MEASUREMENTS.c.cycles, _MEASUREMENTS.c.value, _MEASUREMENTS.c.sigma_m,
                           _MEASUREMENTS.c.treatment)
                    .where(_MEASUREMENTS.c.asset_id == asset_id, _MEASUREMENTS.c.component_id == component_id,
                           _MEASUREMENTS.c.retracted_at.is_(None))
                    .order_by(_MEASUREMENTS.c.seq)).all()
            est = replay_readings(fresh_estimator(row), readings)
        except BaseException as exc:  # the waiters raise it
            job.rebuilt.set_exception(exc)
            return
        job.rebuilt.set_result(est)
        if est.updates != row.n_measurements:
            # the stored count and the stored readings disagree: answer from the readings, write nothing
            logger.warning("asset %s component %s: %d stored readings against a count of %d; the rebuilt "
                           "session is used but not stored", asset_id, component_id, est.updates,
                           row.n_measurements)
            return
        try:
            _write_back(engine, asset_id, component_id, row.state, est)
        except Exception:
            logger.exception("the rebuilt session of asset %s component %s could not be written back; "
                             "it is rebuilt again when next loaded", asset_id, component_id)
    finally:
        with _IN_FLIGHT_LOCK:
            _IN_FLIGHT.pop((asset_id, component_id), None)
        if not job.stored.done():
            job.stored.set_result(None)


def _write_back(engine: Engine, asset_id: str, component_id: str, unreadable: bytes, est: Estimator) -> None:
    parameters = est.parameters_bytes()
    with write_turn(engine), engine.begin() as tx:
        done = tx.execute(update(_COMPONENTS)
                          .where(_COMPONENTS.c.asset_id == asset_id, _COMPONENTS.c.id == component_id,
                                 _COMPONENTS.c.state == unreadable,
                                 _COMPONENTS.c.n_measurements == est.updates)
                          .values(state=est.to_bytes(detach_parameters=True))).rowcount
        if done != 1:
            return
        values = {"digest": snapshot_digest(parameters), "snapshot": parameters}
        if tx.execute(update(_PARAMETERS).where(_PARAMETERS.c.asset_id == asset_id,
                                                _PARAMETERS.c.component_id == component_id)
                      .values(**values)).rowcount == 0:
            tx.execute(_PARAMETERS.insert().values(asset_id=asset_id, component_id=component_id, **values))
