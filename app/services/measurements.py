"""Applying measurements to the components' trackers, durably and exactly once (SPEC §5).

A request runs in two phases under the asset's in-process lock:

1. *compute* — take the components' trackers (app.services.tracker_store) at a
   known asset version (the ones this process cached after its own last write
   of the asset, or read from the database) and any stored measurements the
   request could duplicate; classify every measurement (new, duplicate, or 409
   conflict: app.services.duplicates) and update the trackers in memory;
2. *write* — in one transaction, bump the asset's version (only if it is still
   the version the trackers were taken at), store the raw measurements, the
   per-measurement history and the serialised trackers, and commit
   (app.db.measurement_writes).

A rejected request therefore changes nothing, an acknowledged one is on disk,
and a writer in another process that got there first makes the version check
fail, so the request is recomputed from the new state rather than interleaved.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Sequence
from contextlib import nullcontext
from dataclasses import dataclass, field
from typing import Any

from sqlalchemy.engine import Connection, Engine

from app.db.measurement_writes import MeasurementWrites, store
from app.db.models import utcnow
from app.db.session import write_turn
from app.estimation import Estimator
from app.estimation.guard import ReadingRefused
from app.observability import (
    DEGENERATE_UPDATES,
    ESTIMATOR_UPDATE_SECONDS,
    MEASUREMENT_DUPLICATES,
    MEASUREMENTS_APPLIED,
    MEASUREMENTS_GUARDED,
    MEASUREMENTS_REFUSED,
)
from app.schemas.assets import MeasurementIn
from app.services import alerts
from app.services.duplicates import Classifier, needs_read
from app.services.errors import Conflict, Invalid, ServiceError
from app.services.locks import ASSET_LOCKS, COMPUTE_TURN
from app.services.tracker_store import load_trackers_for_write, mark_stored, snapshot_for_write, tracker_cache

MAX_ATTEMPTS = 8
#: Attempts that read without locking; later ones lock the asset from the read to the commit.
OPTIMISTIC_ATTEMPTS = 2
HISTORY_KEYS = ("crack_m", "log10_c", "m", "disturbance", "ess", "predicted_crack_m", "margin_m", "degenerate")
logger = logging.getLogger("app.services.measurements")


@dataclass
class Outcome:
    """What happened to one measurement, with its component's state right after it."""

    component: str
    cycles: float
    applied: bool
    duplicate: bool
    state: dict[str, Any]


@dataclass
class BatchResult:
    applied: int = 0
    duplicates: int = 0
    outcomes: list[Outcome] = field(default_factory=list)
    #: every component's state after the batch, in the asset's component order
    states: dict[str, dict[str, Any]] = field(default_factory=dict)


def apply_measurements(engine: Engine, tenant: str, asset_id: str, items: Sequence[MeasurementIn]) -> BatchResult:
    """Apply a batch all-or-nothing; raises NotFound, Invalid or Conflict without storing anything.

    An error about one item carries its index in ``items`` (``ServiceError.item``) and field
    locations relative to it; the web layer says where the items were in the request.
    """
    with ASSET_LOCKS.hold(asset_id):
        for attempt in range(MAX_ATTEMPTS):
            exclusive = attempt >= OPTIMISTIC_ATTEMPTS
            result = _attempt(engine, tenant, asset_id, items, exclusive)
            if result is not None:
                return result
    raise Conflict(f"asset {asset_id!r} is being updated by other writers; retry the request")


def _attempt(engine: Engine, tenant: str, asset_id: str, items: Sequence[MeasurementIn],
             exclusive: bool = False) -> BatchResult | None:
    """One try at a batch; None when another process wrote the asset first (try again).

    Optimistic tries compute and hand the write to the group committer, whose
    version check fails if another process got there first. They start from
    the trackers this process cached after its last write of the asset when the
    batch needs nothing else from the database (new measurements after each
    component's last cycles, no client ids: the usual stream), and read the
    version and trackers otherwise. An ``exclusive`` try (after optimistic ones
    lost such races) cannot lose: it holds the SQLite write turn, or a row lock
    on the asset elsewhere, from the read to its own commit.
    """
    cached = None if exclusive else tracker_cache().latest(asset_id, tenant)
    if cached is not None and not needs_read(items, cached[1]):
        return _apply(engine, None, tenant, asset_id, *cached, items, exclusive=False)
    with engine.connect() as conn, (write_turn(engine) if exclusive else nullcontext()):
        version, trackers, retracted = load_trackers_for_write(conn, tenant, asset_id, lock_row=exclusive)
        return _apply(engine, conn, tenant, asset_id, version, trackers, retracted, items, exclusive)


def _apply(engine: Engine, conn: Connection | None, tenant: str, asset_id: str, version: int,
           trackers: dict[str, Estimator], retracted: int, items: Sequence[MeasurementIn],
           exclusive: bool) -> BatchResult | None:
    """Classify and compute the batch on ``trackers`` (at ``version``) and write it; None if the write lost.

    ``conn`` holds the read transaction the trackers came from, or is None when
    they came from the cache and the batch needs no read. ``retracted`` is the
    asset's count of retracted measurements (they keep their numbers).
    """
    cache = tracker_cache()
    for i, m in enumerate(items):
        if m.component not in trackers:
            raise _of_item(Invalid.at(["component"], f"asset has no component {m.component!r} "
                                                     f"(components: {', '.join(trackers)})"), i)
    try:
        classifier = Classifier.read(conn, asset_id, items, trackers)
        alerting = alerts.context(engine, conn, tenant, asset_id, version, trackers)
        result, rows, history = _compute(asset_id, trackers, retracted, items, classifier, alerting)
        result.states = {cid: result.states[cid] if cid in result.states else est.state()
                         for cid, est in trackers.items()}
        if not rows:
            if conn is not None:
                conn.rollback()
            return result
        touched = [cid for cid in trackers if any(r["component_id"] == cid for r in rows)]
        with COMPUTE_TURN:
            snapshots = [snapshot_for_write(cid, trackers[cid]) for cid in touched]
        writes = MeasurementWrites.prepare(engine.dialect, asset_id, version, snapshots, rows, history,
                                           alerting.prepare(engine.dialect))
        if not store(engine, writes, conn, exclusive):
            cache.drop(asset_id)
            alerts.forget(tenant, asset_id)
            return None
    except BaseException:
        if conn is not None:
            conn.rollback()
        cache.drop(asset_id)
        alerts.forget(tenant, asset_id)
        raise
    for cid in touched:
        mark_stored(trackers[cid])
    cache.put(asset_id, version + 1, trackers, tenant, retracted)
    alerts.committed(alerting, version + 1)
    MEASUREMENTS_APPLIED.inc(result.applied)
    return result


def _of_item(exc: ServiceError, i: int) -> ServiceError:
    """``exc`` marked as the failure of item ``i``."""
    exc.item = i
    return exc


def _compute(asset_id: str, trackers: dict[str, Estimator], retracted: int, items: Sequence[MeasurementIn],
             classifier: Classifier,
             alerting: alerts.AlertContext | None = None) -> tuple[BatchResult, list[dict], list[dict]]:
    """Classify and apply the batch in memory; the rows to store. Every applied measurement is one update.

    A reading the guards refuse (app.estimation.guard) refuses the batch: 422 at its ``value``,
    with the guards' reading in the problem's ``reading`` member. ``alerting`` evaluates the
    alert rules on the state each applied measurement produced (app.services.alerts).
    """
    result = BatchResult()
    seq = sum(est.updates for est in trackers.values()) + retracted
    rows: list[dict[str, Any]] = []
    history: list[dict[str, Any]] = []
    received_at = utcnow()
    for i, m in enumerate(items):
        est = trackers[m.component]
        try:
            duplicate = classifier.is_duplicate(m)
        except ServiceError as exc:
            raise _of_item(exc, i) from None
        if duplicate:
            result.duplicates += 1
            MEASUREMENT_DUPLICATES.inc()
            state = result.states.get(m.component) or est.state()
            result.states[m.component] = state
            result.outcomes.append(Outcome(m.component, m.cycles, False, True, state))
            continue
        with COMPUTE_TURN:
            start = time.perf_counter()
            try:
                treatment = est.update(m.cycles, m.value, sigma_m=m.sigma_m, force=m.force)
            except ReadingRefused as exc:
                MEASUREMENTS_REFUSED.labels(exc.check.verdict).inc()
                raise _of_item(Invalid(str(exc), errors=[{"loc": ["value"], "msg": str(exc)}], extra={
                    "reading": {"item": i, "component": m.component, **exc.check.as_dict()}}), i) from None
            except ValueError as exc:
                raise _of_item(Invalid.at([], str(exc)), i) from exc
            ESTIMATOR_UPDATE_SECONDS.observe(time.perf_counter() - start)
            state = est.state()
            if alerting is not None:
                alerting.evaluate(m.component, est, state, treatment, seq + 1, m.cycles, received_at)
        if treatment != "normal":
            MEASUREMENTS_GUARDED.labels(treatment).inc()
        if state["degenerate"]:
            note_degenerate(asset_id, m.component, m.cycles)
        seq += 1
        classifier.applied(m)
        rows.append({"asset_id": asset_id, "component_id": m.component, "seq": seq, "client_id": m.id,
                     "cycles": m.cycles, "value": m.value, "sigma_m": m.sigma_m,
                     "timestamp": m.timestamp, "received_at": received_at, "treatment": treatment,
                     "retracted_at": None})
        history.append({"asset_id": asset_id, "component_id": m.component, "seq": seq,
                        "cycles": m.cycles, "summary": history_summary(state, treatment)})
        result.applied += 1
        result.states[m.component] = state
        result.outcomes.append(Outcome(m.component, m.cycles, True, False, state))
    return result, rows, history


def history_summary(state: dict[str, Any], treatment: str = "normal") -> dict[str, Any]:
    """The history row's summary of a component's state after one measurement applied so."""
    return {**{key: state.get(key) for key in HISTORY_KEYS}, "treatment": treatment}


def note_degenerate(asset_id: str, component: str, cycles: float) -> None:
    """Log and count an update that left a cloud degenerate (the engine has rejuvenated it)."""
    DEGENERATE_UPDATES.inc()
    logger.warning("degenerate update: asset %s component %s at cycles %g; the cloud was rejuvenated",
                   asset_id, component, cycles)
