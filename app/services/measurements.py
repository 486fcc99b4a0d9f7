"""Applying measurements to estimator sessions, durably and exactly once (SPEC §5).

A request runs in two phases under the asset's in-process lock:

1. *compute* — take the components' sessions at a known asset version (the
   ones this process cached after its own last write of the asset, or read
   from the database) and any stored measurements the request could
   duplicate; classify every measurement (new, duplicate, or 409 conflict) and
   update the estimators in memory;
2. *write* — in one transaction, bump the asset's version (only if it is still
   the version the sessions were taken at), store the raw measurements, the
   per-measurement history and the serialised sessions, and commit.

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
from functools import lru_cache
from typing import Any

from sqlalchemy import bindparam, delete, insert, or_, select, update
from sqlalchemy.engine import Connection, Dialect, Engine
from sqlalchemy.orm import Session, sessionmaker

from app.db.driver import DriverStatement, driver_cursor, insert_all_columns
from app.db.models import Asset, Component, ComponentParameters, HistoryEntry, Measurement, utcnow
from app.db.session import committer_for, sqlite_write_turn, write_turn
from app.estimation import Estimator
from app.estimation.guard import ReadingRefused
from app.estimation.serialization import snapshot_digest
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
from app.services.assets import get_asset
from app.services.errors import Conflict, Invalid
from app.services.locks import ASSET_LOCKS, COMPUTE_TURN
from app.services.rebuild import fresh_estimator
from app.services.session_store import (
    load_sessions_for_write,
    mark_stored,
    parameters_to_store,
    session_cache,
    store_snapshot,
)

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


@dataclass(frozen=True)
class _ItemPlaces:
    """Where item ``i`` of a request sits in it, for the errors' ``loc``."""

    prefix: list[str | int]
    indexed: bool = True

    def __call__(self, i: int) -> list[str | int]:
        return [*self.prefix, i] if self.indexed else list(self.prefix)


@dataclass(frozen=True)
class _Known:
    component: str
    cycles: float
    value: float
    retracted: bool = False


def _could_repeat(items: Sequence[MeasurementIn], sessions: dict[str, Estimator]) -> tuple[set, set]:
    """(cycles, client ids) by which the batch could repeat stored measurements.

    Cycles strictly increase per component, so a measurement after its
    component's last applied cycles can only repeat a stored one through its
    client id; for the usual stream (no id, no old cycles value) both are empty.
    """
    cycles = {m.cycles for m in items if sessions[m.component].updates and m.cycles <= sessions[m.component].cycles}
    return cycles, {m.id for m in items if m.id is not None}


def _existing(conn: Connection, asset_id: str, items: Sequence[MeasurementIn],
              sessions: dict[str, Estimator]) -> tuple[dict, dict]:
    """Stored measurements the batch could repeat: by client id and by (component, cycles);
    nothing is read when it can repeat none (see :func:`_could_repeat`)."""
    cycles, ids = _could_repeat(items, sessions)
    if not cycles and not ids:
        return {}, {}
    table = Measurement.__table__
    clause = table.c.cycles.in_(cycles) if cycles else None
    if ids:
        by_id = table.c.client_id.in_(ids)
        clause = by_id if clause is None else or_(clause, by_id)
    rows = conn.execute(
        select(table.c.client_id, table.c.component_id, table.c.cycles, table.c.value, table.c.retracted_at)
        .where(table.c.asset_id == asset_id, clause)
    ).all()
    by_client = {r.client_id: _Known(r.component_id, r.cycles, r.value, r.retracted_at is not None)
                 for r in rows if r.client_id}
    # a retracted reading no longer holds its cycles: another may be measured there
    by_cycles = {(r.component_id, r.cycles): _Known(r.component_id, r.cycles, r.value)
                 for r in rows if r.retracted_at is None}
    return by_client, by_cycles


def _classify(m: MeasurementIn, loc: list[str | int], last: float | None,
              by_client: dict, by_cycles: dict) -> bool:
    """True for a duplicate of an applied measurement, False for a new one; Conflict otherwise."""
    this = _Known(m.component, m.cycles, m.value)
    if m.id is not None and m.id in by_client:
        if by_client[m.id].retracted:
            raise Conflict(f"measurement id {m.id!r} belongs to a retracted measurement; send the reading with a new id",
                           errors=[{"loc": [*loc, "id"], "msg": "id of a retracted measurement"}])
        if by_client[m.id] == this:
            return True
        raise Conflict(f"measurement id {m.id!r} was already applied with different content",
                       errors=[{"loc": [*loc, "id"], "msg": "id already used for another measurement"}])
    known = by_cycles.get((m.component, m.cycles))
    if known is not None:
        if known.value == m.value:
            return True
        raise Conflict(
            f"component {m.component!r} already has value {known.value!r} at cycles {m.cycles!r}",
            errors=[{"loc": [*loc, "value"], "msg": "conflicts with the value already applied"}])
    if last is not None and m.cycles <= last:
        raise Conflict(
            f"cycles must increase per component: {m.component!r} was last measured at {last!r}",
            errors=[{"loc": [*loc, "cycles"], "msg": f"not after the last applied cycles {last!r}"}])
    return False


def history_summary(state: dict[str, Any], treatment: str = "normal") -> dict[str, Any]:
    """The history row's summary of a component's state after one measurement applied so."""
    return {**{key: state.get(key) for key in HISTORY_KEYS}, "treatment": treatment}


def apply_measurements(factory: sessionmaker[Session], tenant: str, asset_id: str,
                       items: Sequence[MeasurementIn],
                       loc_prefix: Sequence[str | int] = ("body", "measurements"),
                       indexed: bool = True) -> BatchResult:
    """Apply a batch all-or-nothing; raises NotFound, Invalid or Conflict without storing anything.

    An error names the item's place as ``loc_prefix`` and its index in ``items``, or
    ``loc_prefix`` alone when not ``indexed`` (one streamed line or message).
    """
    with ASSET_LOCKS.hold(asset_id):
        for attempt in range(MAX_ATTEMPTS):
            exclusive = attempt >= OPTIMISTIC_ATTEMPTS
            result = _attempt(factory, tenant, asset_id, items, _ItemPlaces(list(loc_prefix), indexed), exclusive)
            if result is not None:
                return result
    raise Conflict(f"asset {asset_id!r} is being updated by other writers; retry the request")


def _attempt(factory: sessionmaker[Session], tenant: str, asset_id: str,
             items: Sequence[MeasurementIn], places: "_ItemPlaces",
             exclusive: bool = False) -> BatchResult | None:
    """One try at a batch; None when another process wrote the asset first (try again).

    Optimistic tries compute and hand the write to the group committer, whose
    version check fails if another process got there first. They start from
    the sessions this process cached after its last write of the asset when the
    batch needs nothing else from the database (new measurements after each
    component's last cycles, no client ids: the usual stream), and read the
    version and sessions otherwise. An ``exclusive`` try (after optimistic ones
    lost such races) cannot lose: it holds the SQLite write turn, or a row lock
    on the asset elsewhere, from the read to its own commit.
    """
    engine = factory.kw["bind"]
    cached = None if exclusive else session_cache().latest(asset_id, tenant)
    if cached is not None and not _needs_read(items, cached[1]):
        return _apply(engine, None, tenant, asset_id, *cached, items, places, exclusive=False)
    with engine.connect() as conn, (write_turn(engine) if exclusive else nullcontext()):
        version, sessions, retracted = load_sessions_for_write(conn, tenant, asset_id, lock_row=exclusive)
        return _apply(engine, conn, tenant, asset_id, version, sessions, retracted, items, places, exclusive)


def _needs_read(items: Sequence[MeasurementIn], sessions: dict[str, Estimator]) -> bool:
    """Whether classifying ``items`` needs the database (:func:`_could_repeat`), or a component is unknown."""
    if any(m.component not in sessions for m in items):
        return True
    cycles, ids = _could_repeat(items, sessions)
    return bool(cycles or ids)


def _apply(engine: Engine, conn: Connection | None, tenant: str, asset_id: str, version: int,
           sessions: dict[str, Estimator], retracted: int, items: Sequence[MeasurementIn],
           places: _ItemPlaces, exclusive: bool) -> BatchResult | None:
    """Classify and compute the batch on ``sessions`` (at ``version``) and write it; None if the write lost.

    ``conn`` holds the read transaction the sessions came from, or is None when
    they came from the cache and the batch needs no read. ``retracted`` is the
    asset's count of retracted measurements (they keep their numbers).
    """
    cache = session_cache()
    for i, m in enumerate(items):
        if m.component not in sessions:
            raise Invalid.at([*places(i), "component"],
                             f"asset has no component {m.component!r} "
                             f"(components: {', '.join(sessions)})")
    try:
        by_client, by_cycles = _existing(conn, asset_id, items, sessions) if conn is not None else ({}, {})
        alerting = alerts.context(engine, conn, tenant, asset_id, version, sessions)
        result, rows, history = _compute(asset_id, sessions, retracted, items, places, by_client, by_cycles,
                                         alerting)
        for cid, est in sessions.items():
            if cid not in result.states:
                result.states[cid] = est.state()
        result.states = {cid: result.states[cid] for cid in sessions}
        if not rows:
            if conn is not None:
                conn.rollback()
            return result
        touched = [cid for cid in sessions if any(r["component_id"] == cid for r in rows)]
        with COMPUTE_TURN:
            snapshots = [{"b_asset": asset_id, "b_id": cid, "b_state": sessions[cid].to_bytes(detach_parameters=True),
                          "b_last": sessions[cid].cycles, "b_count": sessions[cid].updates}
                         for cid in touched]
            parameters = [{"b_asset": asset_id, "b_id": cid, "b_digest": snapshot_digest(blob), "b_snapshot": blob}
                          for cid in touched if (blob := parameters_to_store(sessions[cid])) is not None]
        dialect = engine.dialect
        writes = _Writes.prepare(dialect, asset_id, version, snapshots, parameters, rows, history,
                                 alerting.prepare(dialect))
        if exclusive:
            written = _write(driver_cursor(conn), writes, dialect)
            if written:
                conn.commit()
            else:
                conn.rollback()
        else:
            if conn is not None:
                conn.rollback()  # end the read transaction; the write is committed with others
            written = committer_for(engine).submit(lambda cursor: _write(cursor, writes, dialect))
        if not written:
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
        mark_stored(sessions[cid])
    cache.put(asset_id, version + 1, sessions, tenant, retracted)
    alerts.committed(alerting, version + 1)
    MEASUREMENTS_APPLIED.inc(result.applied)
    return result


# Statements of the write phase: Core statements, compiled once per dialect and run on the
# driver's cursor (app/db/driver.py: through Core each would cost several times its SQL).
_ASSETS = Asset.__table__
_COMPONENTS = Component.__table__
_PARAMETERS = ComponentParameters.__table__


@dataclass(frozen=True)
class _Statements:
    bump_version: DriverStatement
    save_snapshot: DriverStatement
    #: Rewrites a parameter row only when its digest changed (no page is written otherwise).
    save_parameters: DriverStatement
    insert_measurements: DriverStatement
    insert_history: DriverStatement


@lru_cache(maxsize=16)
def _statements(dialect: Dialect) -> _Statements:
    return _Statements(
        bump_version=DriverStatement(
            update(_ASSETS)
            .where(_ASSETS.c.id == bindparam("b_asset"), _ASSETS.c.version == bindparam("b_version"))
            .values(version=bindparam("b_next")), dialect),
        save_snapshot=DriverStatement(
            update(_COMPONENTS)
            .where(_COMPONENTS.c.asset_id == bindparam("b_asset"), _COMPONENTS.c.id == bindparam("b_id"))
            .values(state=bindparam("b_state"), last_cycles=bindparam("b_last"),
                    n_measurements=bindparam("b_count")), dialect),
        save_parameters=DriverStatement(
            update(_PARAMETERS)
            .where(_PARAMETERS.c.asset_id == bindparam("b_asset"),
                   _PARAMETERS.c.component_id == bindparam("b_id"),
                   _PARAMETERS.c.digest != bindparam("b_digest"))
            .values(digest=bindparam("b_digest"), snapshot=bindparam("b_snapshot")), dialect),
        insert_measurements=DriverStatement(insert_all_columns(Measurement.__table__), dialect),
        insert_history=DriverStatement(insert_all_columns(HistoryEntry.__table__), dialect),
    )


@dataclass(frozen=True)
class _Writes:
    """What one request stores, as the driver's parameters of each write statement.

    Made (values converted by their column types, the history summaries serialised)
    before the write turn is taken, so the turn, which every writer of every worker
    queues for, is held for the statements and the commit alone.
    """

    #: the asset version the request was computed at (the bump checks it)
    version: int
    bump: tuple | dict
    snapshots: list[tuple | dict]
    parameters: list[tuple | dict]
    measurements: list[tuple | dict]
    history: list[tuple | dict]
    #: the alert events and outbox rows, and the check of the rules they were evaluated with
    alerts: alerts.AlertWrites | None = None

    @classmethod
    def prepare(cls, dialect: Dialect, asset_id: str, version: int, snapshots: list[dict[str, Any]],
                parameters: list[dict[str, Any]], measurements: list[dict[str, Any]],
                history: list[dict[str, Any]], alert_writes: alerts.AlertWrites | None = None) -> "_Writes":
        sql = _statements(dialect)
        return cls(
            version=version,
            bump=sql.bump_version.parameters({"b_asset": asset_id, "b_version": version, "b_next": version + 1}),
            snapshots=[sql.save_snapshot.parameters(v) for v in snapshots],
            parameters=[sql.save_parameters.parameters(v) for v in parameters],
            measurements=[sql.insert_measurements.parameters(v) for v in measurements],
            history=[sql.insert_history.parameters(v) for v in history],
            alerts=alert_writes,
        )


def _write(cursor: Any, writes: _Writes, dialect: Dialect) -> bool:
    """The write phase on a DB-API cursor in the caller's transaction; False (nothing
    written) when another writer bumped the version first."""
    sql = _statements(dialect)
    if writes.alerts is not None and not writes.alerts.current(cursor):
        return False  # the tenant's rules changed since they were evaluated: compute again
    if sql.bump_version.run(cursor, writes.bump) != 1:
        return False
    sql.save_snapshot.run_many(cursor, writes.snapshots)
    sql.save_parameters.run_many(cursor, writes.parameters)
    sql.insert_measurements.run_many(cursor, writes.measurements)
    sql.insert_history.run_many(cursor, writes.history)
    if writes.alerts is not None:
        writes.alerts.write(cursor)
    return True


def _compute(asset_id: str, sessions: dict[str, Estimator], retracted: int, items: Sequence[MeasurementIn],
             places: _ItemPlaces, by_client: dict, by_cycles: dict,
             alerting: alerts.AlertContext | None = None) -> tuple[BatchResult, list[dict], list[dict]]:
    """Classify and apply the batch in memory; the rows to store. Every applied measurement is one update.

    A reading the guards refuse (app.estimation.guard) refuses the batch: 422 at its ``value``,
    with the guards' reading in the problem's ``reading`` member. ``alerting`` evaluates the
    alert rules on the state each applied measurement produced (app.services.alerts).
    """
    result = BatchResult()
    last = {cid: (est.cycles if est.updates else None) for cid, est in sessions.items()}
    seq = sum(est.updates for est in sessions.values()) + retracted
    rows: list[dict[str, Any]] = []
    history: list[dict[str, Any]] = []
    received_at = utcnow()
    for i, m in enumerate(items):
        est = sessions[m.component]
        if _classify(m, places(i), last[m.component], by_client, by_cycles):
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
                raise Invalid(str(exc), errors=[{"loc": [*places(i), "value"], "msg": str(exc)}],
                              extra={"reading": {"item": i, "component": m.component, **exc.check.as_dict()}}
                              ) from None
            except ValueError as exc:
                raise Invalid.at(places(i), str(exc)) from exc
            ESTIMATOR_UPDATE_SECONDS.observe(time.perf_counter() - start)
            state = est.state()
            if alerting is not None:
                alerting.evaluate(m.component, est, state, treatment, seq + 1, m.cycles, received_at)
        if treatment != "normal":
            MEASUREMENTS_GUARDED.labels(treatment).inc()
        if state["degenerate"]:
            note_degenerate(asset_id, m.component, m.cycles)
        seq += 1
        last[m.component] = m.cycles
        known = _Known(m.component, m.cycles, m.value)
        by_cycles[(m.component, m.cycles)] = known
        if m.id is not None:
            by_client[m.id] = known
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


def note_degenerate(asset_id: str, component: str, cycles: float) -> None:
    """Log and count an update that left a cloud degenerate (the engine has rejuvenated it)."""
    DEGENERATE_UPDATES.inc()
    logger.warning("degenerate update: asset %s component %s at cycles %g; the cloud was rejuvenated",
                   asset_id, component, cycles)


def replay(factory: sessionmaker[Session], tenant: str, asset_id: str) -> dict[str, Estimator]:
    """Rebuild every component's session from its configuration and the stored raw measurements."""
    cache = session_cache()
    with ASSET_LOCKS.hold(asset_id), factory() as session:
        asset = get_asset(session, tenant, asset_id)
        sessions = {c.id: fresh_estimator(c) for c in asset.components}
        stored = session.scalars(
            select(Measurement).where(Measurement.asset_id == asset_id, Measurement.retracted_at.is_(None))
            .order_by(Measurement.seq)
        ).all()
        history = []
        deriver = alerts.Deriver(session, tenant, asset_id, {c.id: c.fleet for c in asset.components}, 0)
        for m in stored:
            est = sessions[m.component_id]
            est.update(m.cycles, m.value, sigma_m=m.sigma_m, treatment=m.treatment)
            state = est.state()
            if state["degenerate"]:
                note_degenerate(asset_id, m.component_id, m.cycles)
            deriver.observe(m.component_id, est, state, m.treatment, m.seq, m.cycles, m.received_at)
            history.append({"asset_id": asset_id, "component_id": m.component_id, "seq": m.seq,
                            "cycles": m.cycles, "summary": history_summary(state, m.treatment)})
        try:
            with session.no_autoflush:  # snapshots made before the write turn, written inside it
                for comp in asset.components:
                    store_snapshot(comp, sessions[comp.id])
            with sqlite_write_turn(session):
                session.execute(update(Asset).where(Asset.id == asset_id)
                                .values(version=Asset.version + 1))
                session.execute(delete(HistoryEntry).where(HistoryEntry.asset_id == asset_id))
                if history:
                    session.execute(insert(HistoryEntry), history)
                new_events = deriver.write()
                session.commit()
        except BaseException:
            session.rollback()
            raise
        finally:
            cache.drop(asset_id)
            alerts.forget(tenant, asset_id)
        if new_events:
            alerts.wake_delivery()
        return sessions
