"""Retracting and correcting stored measurements (docs/sessions.md "Retracting and correcting").

The stored raw measurements are an asset's truth and its trackers follow from them. A
retraction or a correction of one measurement therefore rebuilds that component's tracker
from its configuration and the measurements that remain, each applied as it was (its stored
treatment, app.estimation.guard), so the tracker is bit for bit the one an asset that never
saw the retracted reading would have (same seed). A corrected value is applied under the
component's outlier policy like a new reading (``force`` as for a new reading).

One transaction writes the change to the measurement row, the rebuilt snapshot, the
component's history from the changed measurement on (the rows before it stand) and an audit
record, under the asset's version check: a concurrent writer elsewhere makes the change start
again from what it wrote. The other components of the asset are not touched. A retracted
measurement keeps its row and its number (``seq``); it no longer counts, and its cycles may
be measured again.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, cast

from sqlalchemy import CursorResult, delete, func, select, update
from sqlalchemy.orm import Session, sessionmaker

from app.db.models import Asset, Component, HistoryEntry, Measurement, MeasurementChange, utcnow
from app.db.session import sqlite_write_turn
from app.estimation import Estimator
from app.estimation.guard import ReadingRefused
from app.observability import MEASUREMENT_CHANGES
from app.services import alerts
from app.services.assets import get_asset
from app.services.errors import Conflict, Invalid, NotFound
from app.services.locks import ASSET_LOCKS
from app.services.rebuild import fresh_estimator
from app.services.replay import replayed_step, rewrite_history
from app.services.tracker_store import store_snapshot, tracker_cache

MAX_ATTEMPTS = 8
ACTIONS = ("retract", "correct")


@dataclass(frozen=True)
class Change:
    """A change made: the measurement row after it, its audit record and the component's rebuilt state."""

    measurement: Measurement
    record: MeasurementChange
    state: dict[str, Any]


def _reading(m: Measurement) -> dict[str, Any]:
    return {"value": m.value, "sigma_m": m.sigma_m, "treatment": m.treatment}


def change_measurement(factory: sessionmaker[Session], tenant: str, key_name: str, asset_id: str, seq: int,
                       action: str, value: float | None = None, sigma_m: float | None = None,
                       force: bool = False) -> Change:
    """Retract measurement ``seq`` of the asset, or correct its value and/or sigma_m, and rebuild.

    Raises NotFound (no such asset for the tenant, or no such measurement), Conflict (already
    retracted) or Invalid (a corrected value the guards refuse); nothing is stored then.
    """
    if action not in ACTIONS:
        raise ValueError(f"unknown action {action!r}")
    with ASSET_LOCKS.hold(asset_id):
        for _ in range(MAX_ATTEMPTS):
            with factory() as session:
                change = _attempt(session, tenant, key_name, asset_id, seq, action, value, sigma_m, force)
            tracker_cache().drop(asset_id)
            if change is not None:
                MEASUREMENT_CHANGES.labels(action).inc()
                return change
    raise Conflict(f"asset {asset_id!r} is being updated by other writers; retry the request")


def _attempt(session: Session, tenant: str, key_name: str, asset_id: str, seq: int, action: str,
             value: float | None, sigma_m: float | None, force: bool) -> Change | None:
    """One try; None when another writer bumped the asset's version first."""
    asset = get_asset(session, tenant, asset_id)
    version = asset.version
    row = session.scalar(select(Measurement).where(Measurement.asset_id == asset_id, Measurement.seq == seq))
    if row is None:
        raise NotFound(f"asset {asset_id!r} has no measurement {seq}")
    if row.retracted_at is not None:
        raise Conflict(f"measurement {seq} was retracted at {row.retracted_at.isoformat()}")
    component = next(c for c in asset.components if c.id == row.component_id)
    before = _reading(row)
    new_value = row.value if value is None else float(value)
    new_sigma = row.sigma_m if sigma_m is None else float(sigma_m)
    deriver = alerts.Deriver(session, tenant, asset_id, {component.id: component.fleet}, seq)
    est, history, treatment = _rebuild(session, component, row, action, new_value, new_sigma, force, deriver)
    try:
        with session.no_autoflush:  # the snapshot is made before the write turn, written inside it
            store_snapshot(component, est)
            component.last_cycles = est.cycles if est.updates else None
            component.n_measurements = est.updates
        with sqlite_write_turn(session):
            retracted = asset.retracted_measurements + (action == "retract")
            bumped = cast(CursorResult[Any], session.execute(
                update(Asset).where(Asset.id == asset_id, Asset.version == version)
                .values(version=version + 1, retracted_measurements=retracted)
                .execution_options(synchronize_session=False)))
            if bumped.rowcount != 1:
                session.rollback()
                return None
            if action == "retract":
                row.retracted_at = utcnow()
                after = None
            else:
                row.value, row.sigma_m, row.treatment = new_value, new_sigma, treatment
                after = _reading(row)
            record = MeasurementChange(asset_id=asset_id, component_id=row.component_id, seq=seq, action=action,
                                       before=before, after=after, tenant=tenant, key_name=key_name,
                                       changed_at=utcnow())
            session.add(record)
            stale = delete(HistoryEntry).where(HistoryEntry.asset_id == asset_id,
                                               HistoryEntry.component_id == row.component_id, HistoryEntry.seq >= seq)
            new_events = rewrite_history(session, stale, history, deriver)
            session.commit()
    except BaseException:
        session.rollback()
        raise
    alerts.forget(tenant, asset_id)
    if new_events:
        alerts.wake_delivery()
    return Change(row, record, est.state())


def _rebuild(session: Session, component: Component, row: Measurement, action: str, value: float,
             sigma_m: float | None, force: bool,
             deriver: alerts.Deriver | None = None) -> tuple[Estimator, list[dict[str, Any]], str]:
    """The component's tracker rebuilt without ``row`` (retract) or with its new reading (correct).

    Returns the tracker, the history rows from ``row`` on (those before it do not change) and
    the corrected reading's treatment. ``deriver`` derives the alert events from ``row`` on again.
    """
    remaining = session.scalars(
        select(Measurement).where(Measurement.asset_id == component.asset_id,
                                  Measurement.component_id == component.id,
                                  Measurement.retracted_at.is_(None))
        .order_by(Measurement.seq)).all()
    est = fresh_estimator(component)
    history: list[dict[str, Any]] = []
    treatment = row.treatment
    for m in remaining:
        if m.seq < row.seq:  # before the change the history stands as stored: no summaries to make
            est.update(m.cycles, m.value, sigma_m=m.sigma_m, treatment=m.treatment)
            continue
        if m.seq == row.seq:
            if action == "retract":
                continue
            treatment = _apply_correction(est, m, value, sigma_m, force)
            applied = treatment
        else:
            applied = m.treatment
            est.update(m.cycles, m.value, sigma_m=m.sigma_m, treatment=applied)
        history.append(replayed_step(component.asset_id, component.id, est, applied, m.seq, m.cycles,
                                     m.received_at, deriver))
    return est, history, treatment


def _apply_correction(est: Estimator, m: Measurement, value: float, sigma_m: float | None, force: bool) -> str:
    """The corrected reading, applied under the policy like a new one; Invalid if the guards refuse it."""
    try:
        return est.update(m.cycles, value, sigma_m=sigma_m, force=force)
    except ReadingRefused as exc:
        raise Invalid(str(exc), errors=[{"loc": ["value"], "msg": str(exc)}],
                      extra={"reading": {"component": m.component_id, **exc.check.as_dict()}}) from None
    except ValueError as exc:
        raise Invalid.at([], str(exc)) from exc


def measurement_changes(session: Session, tenant: str, asset_id: str, limit: int,
                        offset: int) -> tuple[list[MeasurementChange], int]:
    """The asset's audit records, oldest first."""
    get_asset(session, tenant, asset_id)
    where = MeasurementChange.asset_id == asset_id
    total = session.scalar(select(func.count()).select_from(MeasurementChange).where(where))
    rows = session.scalars(select(MeasurementChange).where(where).order_by(MeasurementChange.id)
                           .limit(limit).offset(offset)).all()
    return list(rows), int(total or 0)
